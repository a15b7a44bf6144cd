/**
 * computePlanes: the streaming path (a separable fit handed over up front, projected in
 * groups as images decode) gives the same planes and samples as the whole-stack path;
 * a speculative fit is re-projected when the choice it depends on goes the other way.
 */
import { inOrder } from '../encoder/in-order.ts';
import { describe, expect, it } from 'vitest';
import { computePlanes } from '../encoder/pipeline.ts';
import { streamsStack } from '../encoder/encode.ts';
import { decodeImage, InputError, readCapture } from '../encoder/read-stack.ts';
import { groupColumns, integerSteps, PlaneAccumulator } from '../core/project.ts';
import { buildTermFit, makeLut, samplePixels } from '../encoder/fits.ts';
import path from 'node:path';
import { promises as fs } from 'node:fs';
import sharp from 'sharp';
import { domeLights } from '../core/lights.ts';
import { makeCapture, makeTempDir } from './helpers.ts';

describe('computePlanes', () => {
  it('streams a separable fit to the same planes and samples as the whole-stack path', async () => {
    const { lp } = await makeCapture({ width: 61, height: 37, lights: 25 });
    const capture = await readCapture(lp);
    const lights = capture.images.map((i) => i.light);
    const lut = makeLut(8, 'sRGB');
    const options = { capture, lut, threads: 2, samplePixels: samplePixels(61 * 37, 500, 3) };
    const fit = buildTermFit('hsh', 27, lights);
    const streamed = await computePlanes({ ...options, groupImages: 4 }, fit);
    const whole = await computePlanes(options, () => fit);
    expect(streamed.samples).toEqual(whole.samples);
    expect(streamed.planes.length).toBe(27);
    let worst = 0;
    streamed.planes.forEach((p, j) => p.forEach((v, i) => (worst = Math.max(worst, Math.abs(v - whole.planes[j][i])))));
    expect(worst).toBeLessThan(1e-5);
  });

  it('streams in fixed groups of images summed in index order: the planes do not depend on which decode finishes first', async () => {
    const { lp } = await makeCapture({ width: 61, height: 37, lights: 22 });
    const capture = await readCapture(lp);
    const lights = capture.images.map((i) => i.light);
    const lut = makeLut(8, 'sRGB');
    const fit = buildTermFit('ptm', 18, lights);
    const streamed = await computePlanes({ capture, lut, threads: 2, samplePixels: samplePixels(61 * 37, 200, 3), groupImages: 5 }, fit);
    const n = capture.images.length;
    const images = await Promise.all(capture.images.map((im) => decodeImage(im, capture)));
    const acc = PlaneAccumulator.create(61, 37, fit.outputs, 5, lut)!;
    for (let a = 0; a < n; a += 5) {
      const z = Math.min(n, a + 5);
      acc.add(images.slice(a, z), groupColumns('separable', fit.projection, fit.outputs, n, a, z - a), 0, 37, integerSteps('separable', fit.projection, fit.outputs, n, lut));
    }
    streamed.planes.forEach((p, j) => expect(Buffer.from(p.buffer, p.byteOffset, p.byteLength).equals(Buffer.from(acc.planes[j].buffer, acc.planes[j].byteOffset, acc.planes[j].byteLength))).toBe(true));
    // a memory budget that leaves no room for images: the smallest groups (4), the planes those give
    const tight = await computePlanes({ capture, lut, threads: 2, samplePixels: samplePixels(61 * 37, 200, 3), streamBytes: 1 }, fit);
    const four = await computePlanes({ capture, lut, threads: 2, samplePixels: samplePixels(61 * 37, 200, 3), groupImages: 4 }, fit);
    const same = (a: Float32Array[], b: Float32Array[]) => a.every((p, j) => Buffer.from(p.buffer, p.byteOffset, p.byteLength).equals(Buffer.from(b[j].buffer, b[j].byteOffset, b[j].byteLength)));
    expect(same(tight.planes, four.planes)).toBe(true);
    expect(same(tight.planes, streamed.planes)).toBe(false);
  });

  it('decodes and projects a large stack on worker threads to the planes of one thread, confirmed or replaced', async () => {
    // 640 × 480 is over the size at which the stack goes to worker threads; plain
    // generated images (the synthetic scene would take seconds to render at this size)
    const dir = await makeTempDir();
    const rows = ['9'];
    for (const [i, l] of domeLights(9, 20).entries()) {
      const px = new Uint8Array(640 * 480 * 3).map((_, k) => (k * (i + 3) * 2654435761) >>> 24);
      await sharp(px, { raw: { width: 640, height: 480, channels: 3 } }).png({ compressionLevel: 1 }).toFile(path.join(dir, `i${i}.png`));
      rows.push(`i${i}.png ${l.join(' ')}`);
    }
    await fs.writeFile(path.join(dir, 'dirs.lp'), rows.join('\n') + '\n');
    const capture = await readCapture(path.join(dir, 'dirs.lp'));
    const lights = capture.images.map((i) => i.light);
    // (images this small are projected on the calling thread unless told otherwise)
    const base = { capture, lut: makeLut(8, 'sRGB'), samplePixels: samplePixels(640 * 480, 500, 3), parallelFromPixels: 640 * 480 };
    // (element loops: toEqual on millions of floats takes seconds)
    const differing = (a: Float32Array[], b: Float32Array[]): number => a.reduce((n, p, j) => n + p.reduce((m, v, i) => m + (v === b[j][i] ? 0 : 1), 0), 0);
    const worst = (a: Float32Array[], b: Float32Array[]): number => a.reduce((w, p, j) => p.reduce((m, v, i) => Math.max(m, Math.abs(v - b[j][i]) / (1 + Math.abs(b[j][i]))), w), 0);
    // each worker adds its images' share to every band: the planes equal one thread's to
    // float32 rounding, and do not depend on timing (two runs, the same bits); three
    // workers, so that some add neither first nor last
    const k = 5;
    const joint = { mode: 'joint' as const, projection: Float32Array.from({ length: k * 3 * 9 }, (_, i) => Math.sin(i * 1.7) * 0.3), offset: Float32Array.from({ length: k }, (_, i) => i * 0.1 - 0.2), outputs: k, planes: k };
    const jointOne = await computePlanes({ ...base, threads: 1 }, () => joint);
    const jointThree = await computePlanes({ ...base, threads: 3 }, () => joint);
    expect(jointOne.planes[0].buffer).not.toBeInstanceOf(SharedArrayBuffer);
    expect(jointThree.planes[0].buffer).toBeInstanceOf(SharedArrayBuffer);
    expect(jointThree.samples).toEqual(jointOne.samples);
    expect(worst(jointThree.planes, jointOne.planes)).toBeLessThan(1e-6);
    expect(differing((await computePlanes({ ...base, threads: 3 }, () => joint)).planes, jointThree.planes)).toBe(0);
    const display = { ...buildTermFit('hsh', 12, lights), lut: makeLut(8, 'sRGB') };
    const linear = { ...buildTermFit('hsh', 12, lights), lut: makeLut(8, 'RGB') };
    const one = await computePlanes({ ...base, threads: 1 }, () => display);
    const two = await computePlanes({ ...base, threads: 2 }, () => display);
    expect(two.planes.length).toBe(12);
    expect(worst(two.planes, one.planes)).toBeLessThan(1e-6);
    const replaced = await computePlanes({ ...base, threads: 2 }, () => ({ fit: display, confirm: Promise.resolve(linear) }));
    expect(worst(replaced.planes, (await computePlanes({ ...base, threads: 1 }, () => linear)).planes)).toBeLessThan(1e-6);
    expect(worst(replaced.planes, one.planes)).toBeGreaterThan(1e-3);
    const lrgb = { ...buildTermFit('lptm', 9, lights), lut: makeLut(8, 'sRGB') };
    const lrgbOne = await computePlanes({ ...base, threads: 1 }, () => lrgb);
    for (const threads of [2, 3]) {
      const lrgbMany = await computePlanes({ ...base, threads }, () => lrgb);
      expect(lrgbMany.planes[0].buffer).toBeInstanceOf(SharedArrayBuffer);
      expect(worst(lrgbMany.planes, lrgbOne.planes)).toBeLessThan(1e-6);
    }
    // an image that cannot be decoded, on a worker: the user's error, naming the file
    await fs.writeFile(path.join(dir, 'i7.png'), 'not a png');
    await expect(computePlanes({ ...base, threads: 2 }, () => joint)).rejects.toThrow(/i7\.png: cannot decode the image/);
    await expect(computePlanes({ ...base, threads: 2 }, () => joint)).rejects.toBeInstanceOf(InputError);
  });

  it('re-projects when a speculative fit is replaced, and keeps it when confirmed', async () => {
    const { lp } = await makeCapture({ width: 40, height: 30, lights: 20 });
    const capture = await readCapture(lp);
    const lights = capture.images.map((i) => i.light);
    const options = { capture, lut: makeLut(8, 'sRGB'), threads: 2, samplePixels: samplePixels(40 * 30, 300, 3) };
    const display = { ...buildTermFit('ptm', 18, lights), lut: makeLut(8, 'sRGB') };
    const linear = { ...buildTermFit('ptm', 18, lights), lut: makeLut(8, 'RGB') };
    const direct = await computePlanes(options, () => linear);
    const replaced = await computePlanes(options, () => ({ fit: display, confirm: Promise.resolve(linear) }));
    const kept = await computePlanes(options, () => ({ fit: display, confirm: Promise.resolve(null) }));
    const keptDirect = await computePlanes(options, () => display);
    expect(replaced.fit).toBe(linear);
    expect(replaced.planes).toEqual(direct.planes);
    expect(kept.fit).toBe(display);
    expect(kept.planes).toEqual(keptDirect.planes);
    // the two fits differ, so the comparison above can fail
    expect(kept.planes[0]).not.toEqual(direct.planes[0]);
  });
});

describe('inOrder (the decoders\' and the plane writer\'s runner)', () => {
  const tick = (ms: number) => new Promise((r) => setTimeout(r, ms));

  it('starts tasks in order, at most `limit` at a time, and stops starting when proceed says no', async () => {
    const starts: number[] = [];
    let running = 0;
    let most = 0;
    const task = async (j: number) => {
      starts.push(j);
      most = Math.max(most, ++running);
      await tick(j % 2 ? 5 : 1);
      running--;
    };
    expect(await inOrder(7, 3, task)).toBe(7);
    expect(starts).toEqual([0, 1, 2, 3, 4, 5, 6]);
    expect(most).toBe(3);
    let asked = 0;
    expect(await inOrder(10, 2, async () => void (await tick(1)), () => ++asked <= 4)).toBe(4);
    expect(asked).toBe(5);
  });

  it('throws the first failure once the running tasks have settled, and starts no more', async () => {
    const settled: number[] = [];
    const task = async (j: number) => {
      await tick(j === 1 ? 1 : 10);
      if (j === 1) throw new Error('bad image 1');
      settled.push(j);
    };
    await expect(inOrder(6, 2, task)).rejects.toThrow('bad image 1');
    // 0 was still running when 1 failed: it is awaited before the throw, and nothing else starts
    expect(settled).toEqual([0]);
  });
});

describe('streamsStack (which ptm/hsh stacks are held whole)', () => {
  const stack = (side: number, lights: number): number => side * side * 3 * lights;
  const planes = (side: number, n: number): number => side * side * 4 * n;

  it('holds the small captures, streams from 1024² × 60 and always above 1 GiB', () => {
    // realrti item11's size (567 × 534, 54 lights), even with hsh 48's planes
    expect(streamsStack(567 * 534 * 3 * 54, 567 * 534 * 4 * 48)).toBe(false);
    // held whole these peaked over the bar (1.3 × stack + 300 MB): 563 MB against 545, 1456 against 1281
    expect(streamsStack(stack(1024, 60), planes(1024, 27))).toBe(true);
    expect(streamsStack(stack(2048, 60), planes(2048, 18))).toBe(true);
    expect(streamsStack(stack(1024, 60), planes(1024, 18))).toBe(true);
    expect(streamsStack(1.1 * 2 ** 30, 0)).toBe(true);
    // a stack that fits with room: many lights, few planes
    expect(streamsStack(stack(640, 120), planes(640, 12))).toBe(false);
  });

  it('follows an explicit threshold when given one', () => {
    expect(streamsStack(stack(2048, 60), planes(2048, 18), 2 ** 31)).toBe(false);
    expect(streamsStack(1000, 0, 999)).toBe(true);
  });
});
