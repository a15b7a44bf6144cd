/** An interrupted `rti encode` leaves nothing half written, and with --force keeps the dataset it was replacing (encoder/unfinished.ts). */
import { spawn } from 'node:child_process';
import { promises as fs } from 'node:fs';
import path from 'node:path';
import { describe, expect, it } from 'vitest';
import { removeUnfinished, trackUnfinished } from '../encoder/unfinished.ts';
import { captureFixture, makeTempDir } from './helpers.ts';

const ROOT = path.resolve(import.meta.dirname, '..');

/** A module loaded before the CLI that sends the process SIGINT once `fs.promises[method]` has made a path containing `marker`, as a user's Ctrl-C at that moment would. */
function interruptAfter(method: 'mkdir' | 'rename', marker: string): string {
  const code = `import fs from "node:fs";
const original = fs.promises.${method};
fs.promises.${method} = async function (...args) {
  const result = await original.apply(this, args);
  if (String(args[${method === 'rename' ? 1 : 0}]).includes(${JSON.stringify(marker)})) {
    process.kill(process.pid, "SIGINT");
    await new Promise((resolve) => setTimeout(resolve, 2000));
  }
  return result;
};`;
  return `data:text/javascript,${encodeURIComponent(code)}`;
}

function runCli(preload: string, args: string[]): Promise<{ code: number | null; signal: string | null; stderr: string }> {
  return new Promise((resolve) => {
    const proc = spawn(process.execPath, ['--import', preload, path.join(ROOT, 'bin/rti.mjs'), ...args], { stdio: ['ignore', 'ignore', 'pipe'], env: { ...process.env, RTI_MALLOC: 'default' } });
    let stderr = '';
    proc.stderr.on('data', (d: Buffer) => (stderr += d.toString()));
    proc.on('exit', (code, signal) => resolve({ code, signal, stderr }));
  });
}

describe('an interrupted encode', () => {
  const capture = captureFixture({ width: 64, height: 48, lights: 16, format: 'png' });

  it('removes its temporary folder and ends by the signal', async () => {
    const out = path.join(capture.dir, 'results', 'coin');
    const r = await runCli(interruptAfter('mkdir', '.tmp-'), ['encode', capture.lp, '-o', out, '--basis', 'ptm']);
    expect(r.signal).toBe('SIGINT');
    expect(r.stderr).not.toMatch(/error/);
    // the folder was made (the interrupt came after it), and nothing of it is left
    expect(await fs.readdir(path.dirname(out))).toEqual([]);
  }, 60_000);

  it('with --force, puts back the dataset it had moved aside', async () => {
    const out = path.join(capture.dir, 'forced');
    await fs.mkdir(out);
    await fs.writeFile(path.join(out, 'info.json'), '{"before": true}');
    const r = await runCli(interruptAfter('rename', '.old-'), ['encode', capture.lp, '-o', out, '--basis', 'ptm', '--force']);
    expect(r.signal).toBe('SIGINT');
    expect(await fs.readFile(path.join(out, 'info.json'), 'utf8')).toBe('{"before": true}');
    expect((await fs.readdir(capture.dir)).filter((f) => f.startsWith('forced'))).toEqual(['forced']);
  }, 60_000);

  it('keeps a replacement already in place and removes the old copy', async () => {
    const base = await makeTempDir();
    const output = path.join(base, 'coin');
    const old = path.join(base, 'coin.old-1');
    const temporary = path.join(base, 'coin.tmp-1');
    await fs.mkdir(output);
    await fs.mkdir(old);
    await fs.mkdir(temporary);
    trackUnfinished(old, output);
    trackUnfinished(temporary);
    removeUnfinished();
    expect(await fs.readdir(base)).toEqual(['coin']);
    // a second call has nothing left to do
    removeUnfinished();
    expect(await fs.readdir(base)).toEqual(['coin']);
    await fs.rm(base, { recursive: true, force: true });
  });
});
