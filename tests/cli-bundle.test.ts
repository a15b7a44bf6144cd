/** The encoder's JavaScript bundle (bin/cli-bundle.mjs), which the CLI runs from: current with the sources, and encoding exactly as they do. */
import { spawn, spawnSync } from 'node:child_process';
import { promises as fs, readFileSync } from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { describe, expect, it } from 'vitest';
// @ts-expect-error plain JavaScript module without types
import { cliModule, sourceHash } from '../bin/cli-bundle.mjs';
import { encodeStack } from '../encoder/encode.ts';
import { captureFixture } from './helpers.ts';

const ROOT = path.resolve(import.meta.dirname, '..');

describe('encoder bundle', () => {
  const capture = captureFixture({ width: 320, height: 240, lights: 16, format: 'jpg' });

  it('is made from the current sources, and the CLI runs from it', async () => {
    const url: string | null = await cliModule('rti.mjs');
    expect(url).not.toBeNull();
    const file = fileURLToPath(url!);
    expect(path.relative(ROOT, file).split(path.sep).slice(0, 2)).toEqual(['dist', 'cli']);
    expect(readFileSync(path.join(path.dirname(file), 'sources.sha256'), 'utf8').trim()).toBe(sourceHash());
    const r = spawnSync(process.execPath, [path.join(ROOT, 'bin/rti.mjs'), '--help'], { encoding: 'utf8' });
    expect(r.status).toBe(0);
    expect(r.stdout).toContain('rti encode');
  });

  it('writes the same dataset as the TypeScript sources, on worker threads', async () => {
    const bundled = await import((await cliModule('encode.mjs'))!);
    // projected on worker threads (not by default at this size), so the bundle's worker scripts run too
    const options = { input: capture.lp, basis: 'ptm' as const, threads: 2, parallelFromPixels: 320 * 240 };
    const a = await bundled.encodeStack({ ...options, output: path.join(capture.dir, 'bundle') });
    const b = await encodeStack({ ...options, output: path.join(capture.dir, 'source') });
    expect(a.bytes).toBe(b.bytes);
    const files = (await fs.readdir(path.join(capture.dir, 'source'))).sort();
    expect((await fs.readdir(path.join(capture.dir, 'bundle'))).sort()).toEqual(files);
    for (const f of files) expect(await fs.readFile(path.join(capture.dir, 'bundle', f))).toEqual(await fs.readFile(path.join(capture.dir, 'source', f)));
  }, 120_000);

  it('is made once when several CLIs start together without one, each of them running', async () => {
    // (inside the repository: the bundle imports sharp and the rest from its node_modules)
    await fs.mkdir(path.join(ROOT, 'dist'), { recursive: true });
    const bundles = await fs.mkdtemp(path.join(ROOT, 'dist', 'test-bundles-'));
    await fs.rm(bundles, { recursive: true });
    try {
      const runs = Array.from({ length: 4 }, () =>
        new Promise<{ code: number | null; out: string }>((resolve) => {
          const child = spawn(process.execPath, [path.join(ROOT, 'bin/rti.mjs'), '--help'], { env: { ...process.env, RTI_BUNDLE_DIR: bundles } });
          let out = '';
          child.stdout.on('data', (d) => (out += d));
          child.stderr.on('data', (d) => (out += d));
          child.on('close', (code) => resolve({ code, out }));
        }),
      );
      for (const r of await Promise.all(runs)) {
        expect(r.code, r.out).toBe(0);
        expect(r.out).toContain('rti encode');
      }
      expect(await fs.readdir(bundles)).toEqual([sourceHash().slice(0, 16)]);
    } finally {
      await fs.rm(bundles, { recursive: true, force: true });
    }
  }, 60_000);

  it('is not used with RTI_FROM_SOURCE set', async () => {
    process.env.RTI_FROM_SOURCE = '1';
    try {
      expect(await cliModule('rti.mjs')).toBeNull();
    } finally {
      delete process.env.RTI_FROM_SOURCE;
    }
  });
});
