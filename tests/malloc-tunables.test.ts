/** A large encode runs in a child process with glibc's malloc on transparent huge pages, a --basis auto encode in one with two arenas (bin/malloc-tunables.mjs, bin/rti.mjs). */
import { spawn, spawnSync } from 'node:child_process';
import { promises as fs } from 'node:fs';
import path from 'node:path';
import sharp from 'sharp';
import { describe, expect, it } from 'vitest';
// @ts-expect-error plain JavaScript module without types
import { ARENA_TUNABLE, arenaEnv, asksAuto, decodedBytes, encodeEnv, imageSize, inputBytes, LARGE_INPUT_BYTES, TUNABLE, tunedEnv } from '../bin/malloc-tunables.mjs';
import { captureFixture } from './helpers.ts';

const ROOT = path.resolve(import.meta.dirname, '..');
const RTI = path.join(ROOT, 'bin/rti.mjs');
// loaded before the CLI in the parent and (through execArgv) in the child and its worker threads: says which process got the tunable
const REPORT = `data:text/javascript,import{isMainThread}from"node:worker_threads";if(isMainThread&&process.env.GLIBC_TUNABLES)process.stderr.write("tunables "+process.env.GLIBC_TUNABLES+" pid "+process.pid+"\\n")`;

describe('malloc tunables', () => {
  const capture = captureFixture({ width: 64, height: 48, lights: 12, format: 'png' });

  it('adds hugetlb to the environment on Linux only, keeps other tunables, and leaves a set one or RTI_MALLOC=default alone', () => {
    expect(tunedEnv({ PATH: '/bin' }, 'linux')).toEqual({ PATH: '/bin', GLIBC_TUNABLES: TUNABLE });
    expect(tunedEnv({ GLIBC_TUNABLES: 'glibc.malloc.arena_max=4' }, 'linux').GLIBC_TUNABLES).toBe('glibc.malloc.arena_max=4:glibc.malloc.hugetlb=1');
    expect(tunedEnv({ GLIBC_TUNABLES: 'glibc.malloc.tcache_count=0' }, 'linux').GLIBC_TUNABLES).toBe(`glibc.malloc.tcache_count=0:${TUNABLE}`);
    expect(tunedEnv({ GLIBC_TUNABLES: 'glibc.malloc.hugetlb=0' }, 'linux')).toBeUndefined();
    expect(tunedEnv({ GLIBC_TUNABLES: 'glibc.malloc.arena_max=2:glibc.malloc.hugetlb=1' }, 'linux')).toBeUndefined();
    expect(tunedEnv({ RTI_MALLOC: 'default' }, 'linux')).toBeUndefined();
    expect(tunedEnv({}, 'darwin')).toBeUndefined();
    expect(tunedEnv({}, 'win32')).toBeUndefined();
  });

  it('runs --basis auto on Linux with glibc kept to two arenas (arena_max=2 alone on a small input), once, keeping other tunables', () => {
    expect(asksAuto(['x.lp', '--basis', 'auto', '--target-psnr', '33'])).toBe(true);
    expect(asksAuto(['x.lp', '--basis=auto'])).toBe(true);
    expect(asksAuto(['x.lp', '--basis', 'pca', 'auto'])).toBe(false);
    expect(encodeEnv([capture.lp, '--basis', 'auto'], {}, 'linux')?.GLIBC_TUNABLES).toBe(ARENA_TUNABLE);
    expect(encodeEnv([capture.lp, '--basis', 'auto'], { GLIBC_TUNABLES: 'glibc.malloc.tcache_count=0' }, 'linux')?.GLIBC_TUNABLES).toBe(`glibc.malloc.tcache_count=0:${ARENA_TUNABLE}`);
    // the child it starts (arena_max set) encodes in its own process, as does a set arena_max
    expect(encodeEnv([capture.lp, '--basis', 'auto'], { GLIBC_TUNABLES: ARENA_TUNABLE }, 'linux')).toBeUndefined();
    expect(encodeEnv([capture.lp, '--basis', 'auto'], { GLIBC_TUNABLES: 'glibc.malloc.arena_max=4' }, 'linux')).toBeUndefined();
    expect(encodeEnv([capture.lp, '--basis', 'auto'], { RTI_MALLOC: 'default' }, 'linux')).toBeUndefined();
    expect(encodeEnv([capture.lp, '--basis', 'auto'], {}, 'darwin')).toBeUndefined();
    expect(encodeEnv([capture.lp, '--basis', 'pca'], {}, 'linux')).toBeUndefined();
    expect(arenaEnv({ PATH: '/bin' })).toEqual({ PATH: '/bin', GLIBC_TUNABLES: ARENA_TUNABLE });
  });

  it.runIf(process.platform === 'linux')('encodes --basis auto in a child with arena_max=2, passing its output through', async () => {
    const out = path.join(capture.dir, 'out-auto');
    const r = spawnSync(process.execPath, ['--import', REPORT, RTI, 'encode', capture.lp, '-o', out, '--basis', 'auto', '--max-bpp', '2', '--json'], { encoding: 'utf8', env: { ...process.env, GLIBC_TUNABLES: '' } });
    expect(r.status).toBe(0);
    expect(r.stderr.split('\n').filter((l) => l.startsWith('tunables ')).map((l) => l.replace(/ pid \d+$/, ''))).toEqual([`tunables ${ARENA_TUNABLE}`]);
    expect(JSON.parse(r.stdout.trim()).auto).toBeDefined();
    await fs.access(path.join(out, 'info.json'));
  });

  it("sizes the capture a command line names by its .lp folder's files, and tunes only large ones", async () => {
    const folder = path.dirname(capture.lp);
    let total = 0;
    for (const f of await fs.readdir(folder)) total += (await fs.stat(path.join(folder, f))).size;
    expect(total).toBeGreaterThan(0);
    expect(inputBytes(['-o', path.join(capture.dir, 'out'), capture.lp, '--basis', 'ptm'])).toBe(total);
    expect(inputBytes([folder])).toBe(total);
    expect(inputBytes([path.join(capture.dir, 'missing.lp')])).toBe(0);
    expect(inputBytes([capture.dir])).toBe(0); // a folder without an .lp
    expect(total).toBeLessThan(LARGE_INPUT_BYTES);
    expect(encodeEnv([capture.lp], {}, 'linux')).toBeUndefined();
    expect(encodeEnv([capture.lp], { RTI_MALLOC: 'hugetlb' }, 'linux')?.GLIBC_TUNABLES).toBe(TUNABLE);
    expect(encodeEnv([capture.lp], { RTI_MALLOC: 'hugetlb' }, 'darwin')).toBeUndefined();
  });

  it('sizes the decoded stack from the .lp rows and the first image\'s header (JPEG, PNG), and tunes a large one whose files are small', async () => {
    // the PNG capture: 12 images of 64 × 48, 8 bits
    expect(decodedBytes([capture.lp])).toBe(12 * 64 * 48 * 3);
    const big = path.join(capture.dir, 'big');
    await fs.mkdir(big);
    // ten black 4096² JPEGs with EXIF (an APP1 segment before the frame header) compress to a few kB each
    const black = await sharp({ create: { width: 4096, height: 4096, channels: 3, background: '#000' } }).withMetadata({ exif: { IFD0: { Copyright: 'test' } } }).jpeg().toBuffer();
    expect(imageSize(black)).toEqual({ width: 4096, height: 4096, bits: 8 });
    const rows = ['10'];
    for (let i = 0; i < 10; i++) {
      await fs.writeFile(path.join(big, `b${i}.jpg`), black);
      rows.push(`b${i}.jpg 0 0 1`);
    }
    await fs.writeFile(path.join(big, 'dirs.lp'), rows.join('\n'));
    expect(inputBytes([big])).toBeLessThan(LARGE_INPUT_BYTES);
    expect(decodedBytes([big])).toBe(10 * 4096 * 4096 * 3);
    expect(encodeEnv([path.join(big, 'dirs.lp')], {}, 'linux')?.GLIBC_TUNABLES).toBe(TUNABLE);
    const png16 = await sharp({ create: { width: 7, height: 5, channels: 3, background: '#808080' } }).toColourspace('rgb16').png().toBuffer();
    expect(imageSize(png16)).toEqual({ width: 7, height: 5, bits: 16 });
    expect(imageSize(Buffer.from('not an image'))).toBeUndefined();
  });

  it.runIf(process.platform === 'linux')('runs the encode in a child with the tunable, passing its output and exit code through', async () => {
    const out = path.join(capture.dir, 'out-child');
    const env = { ...process.env, RTI_MALLOC: 'hugetlb', GLIBC_TUNABLES: '' };
    const r = spawnSync(process.execPath, ['--import', REPORT, RTI, 'encode', capture.lp, '-o', out, '--basis', 'ptm', '--exact-basis', '--json'], { encoding: 'utf8', env });
    expect(r.status).toBe(0);
    // only the child reports: the parent started without the tunable
    expect(r.stderr.split('\n').filter((l) => l.startsWith('tunables ')).map((l) => l.replace(/ pid \d+$/, ''))).toEqual([`tunables ${TUNABLE}`]);
    const json = JSON.parse(r.stdout.trim());
    expect(json.basis).toBe('ptm');
    expect(json.planes).toBe(18);
    await fs.access(path.join(out, 'info.json'));
    // a small capture without RTI_MALLOC encodes in the one process
    const plain = spawnSync(process.execPath, ['--import', REPORT, RTI, 'encode', capture.lp, '-o', out, '--basis', 'ptm', '--exact-basis', '--json', '--force'], { encoding: 'utf8', env: { ...process.env, GLIBC_TUNABLES: '' } });
    expect(plain.status).toBe(0);
    expect(plain.stderr).not.toMatch(/tunables/);
    // a user mistake: the child's one-line error and exit code 1
    const bad = spawnSync(process.execPath, [RTI, 'encode', capture.lp, '-o', out, '--basis', 'ptm'], { encoding: 'utf8', env });
    expect(bad.status).toBe(1);
    expect(bad.stderr.trim().split('\n')).toHaveLength(1);
    expect(bad.stderr).toMatch(/^error: .*already exists/);
  }, 60_000);

  it.runIf(process.platform === 'linux')('passes a signal sent to the CLI on to the encode, and ends by it', async () => {
    const env = { ...process.env, RTI_MALLOC: 'hugetlb', GLIBC_TUNABLES: '' };
    const proc = spawn(process.execPath, ['--import', REPORT, RTI, 'encode', capture.lp, '-o', path.join(capture.dir, 'out-signal'), '--basis', 'ptm'], { env, stdio: ['ignore', 'ignore', 'pipe'] });
    let stderr = '';
    proc.stderr.on('data', (d: Buffer) => {
      if (!stderr.includes('tunables') && (stderr += d.toString()).includes('tunables')) proc.kill('SIGTERM');
    });
    const [code, signal] = await new Promise<[number | null, string | null]>((resolve) => proc.on('exit', (c, s) => resolve([c, s])));
    expect(code).toBeNull();
    expect(signal).toBe('SIGTERM');
    // the encode ended before the CLI did (not left running on its own)
    const child = Number(/tunables \S+ pid (\d+)/.exec(stderr)![1]);
    expect(child).not.toBe(proc.pid);
    expect(() => process.kill(child, 0)).toThrow(/ESRCH/);
  }, 60_000);
});
