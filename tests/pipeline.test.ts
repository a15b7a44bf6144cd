/**
 * computePlanes: the streaming path (a separable fit handed over up front, projected in
 * groups as images decode) gives the same planes and samples as the whole-stack path;
 * a speculative fit is re-projected when the choice it depends on goes the other way.
 */
import { inOrder } from '../encoder/in-order.ts';
import { describe, expect, it } from 'vitest';
import { computePlanes, groupSizes, termShares } from '../encoder/pipeline.ts';
import { quantileRange } from '../core/quantize.ts';
import { SpilledPlanes } from '../encoder/spill.ts';
import { END, endWorker } from '../encoder/end-worker.ts';
import { Worker } from 'node:worker_threads';
import { RtiError } from '../core/errors.ts';
import { AUTO_TILES, tileLayout, tileMosaicPixels } from '../encoder/estimate.ts';
import { autoWalkRoom, encodeStack, holdsPastBar, smallStackRoom, streamsStack } from '../encoder/encode.ts';
import { EstimatorPool } from '../encoder/estimate-pool.ts';
import { vi } from 'vitest';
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

  it('streams an lrgb (lptm) fit to the planes of the whole-stack path, and settles a guess onto another fit of either kind', async () => {
    const { lp } = await makeCapture({ width: 61, height: 37, lights: 25 });
    const capture = await readCapture(lp);
    const lights = capture.images.map((i) => i.light);
    const lut = makeLut(8, 'sRGB');
    const options = { capture, lut, threads: 2, samplePixels: samplePixels(61 * 37, 500, 3), groupImages: 4 };
    const lrgb = { ...buildTermFit('lptm', 9, lights), lut };
    expect(lrgb.mode).toBe('lrgb');
    const worst = (a: Float32Array[], b: Float32Array[]): number => Math.max(...a.map((p, j) => p.reduce((m, v, i) => Math.max(m, Math.abs(v - b[j][i])), 0)));
    const streamed = await computePlanes(options, lrgb);
    const whole = await computePlanes(options, () => lrgb);
    expect(streamed.planes).toHaveLength(9);
    expect(streamed.samples).toEqual(whole.samples);
    expect(worst(streamed.planes, whole.planes)).toBeLessThan(1e-5);
    // linear values (the same kind of planes, reused) and hsh 12 planes (separable: new ones)
    for (const other of [{ ...lrgb, lut: makeLut(8, 'RGB') }, { ...buildTermFit('hsh', 12, lights), lut }]) {
      const again = await computePlanes(options, { guess: lrgb, settle: async () => other });
      expect(again.fit).toBe(other);
      expect(worst(again.planes, (await computePlanes(options, () => other)).planes)).toBeLessThan(1e-5);
    }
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
    // the planes of summing the images in runs of these sizes, in order
    const inRuns = (sizes: number[]): Float32Array[] => {
      const acc = PlaneAccumulator.create(61, 37, fit.outputs, Math.max(...sizes), lut)!;
      let a = 0;
      for (const size of sizes) {
        acc.add(images.slice(a, a + size), groupColumns('separable', fit.projection, fit.outputs, n, a, size), 0, 37, integerSteps('separable', fit.projection, fit.outputs, n, lut));
        a += size;
      }
      expect(a).toBe(n);
      return acc.planes;
    };
    const same = (a: Float32Array[], b: Float32Array[]) => a.every((p, j) => Buffer.from(p.buffer, p.byteOffset, p.byteLength).equals(Buffer.from(b[j].buffer, b[j].byteOffset, b[j].byteLength)));
    expect(same(streamed.planes, inRuns([5, 5, 5, 5, 2]))).toBe(true);
    // a memory budget that leaves no room for images: the smallest groups (4), in groupSizes' runs
    const tight = await computePlanes({ capture, lut, threads: 2, samplePixels: samplePixels(61 * 37, 200, 3), streamBytes: 1 }, fit);
    expect(groupSizes(n, 4)).toEqual([2, 4, 4, 4, 4, 4]);
    expect(same(tight.planes, inRuns(groupSizes(n, 4)))).toBe(true);
    expect(same(tight.planes, streamed.planes)).toBe(false);
    // room for every image: one group of all, but the last ones halving (the projection left once the decode ends)
    const roomy = await computePlanes({ capture, lut, threads: 2, samplePixels: samplePixels(61 * 37, 200, 3) }, fit);
    expect(groupSizes(n, n)).toEqual([10, 8, 4]);
    expect(same(roomy.planes, inRuns([10, 8, 4]))).toBe(true);
  });

  it('streams a guess, settles it on the samples, and streams again only where the settled fit differs', async () => {
    const { lp } = await makeCapture({ width: 61, height: 37, lights: 25 });
    const capture = await readCapture(lp);
    const lights = capture.images.map((i) => i.light);
    const display = makeLut(8, 'sRGB');
    const options = { capture, lut: display, threads: 2, samplePixels: samplePixels(61 * 37, 500, 3), groupImages: 4 };
    const guess = { ...buildTermFit('ptm', 18, lights), lut: display };
    const whole = await computePlanes(options, () => guess);
    const bits = (p: Float32Array): Buffer => Buffer.from(p.buffer, p.byteOffset, p.byteLength);
    const run = async (settled: typeof guess) => {
      const seen: number[] = [];
      let decodes = 0;
      const r = await computePlanes({ ...options, onDecode: (done, total) => done === total && decodes++ }, {
        guess,
        settle: async (samples) => {
          // the samples of every image, handed over once the last is decoded
          expect(samples).toEqual(whole.samples);
          seen.push(decodes);
          // a speculative result: its whileWaiting runs once the stream is projected
          return { fit: settled, confirm: Promise.resolve(null), whileWaiting: async () => void seen.push(-decodes) };
        },
      });
      return { r, seen, decodes };
    };
    const kept = await run({ ...guess, projection: guess.projection.slice() });
    expect(kept.decodes).toBe(1);
    expect(kept.seen).toEqual([1, -1]);
    const plain = await computePlanes(options, guess);
    kept.r.planes.forEach((p, j) => expect(bits(p).equals(bits(plain.planes[j]))).toBe(true));
    // linear values, then a lower-order basis of the other family: a second pass each, the planes of that fit streamed alone
    for (const other of [{ ...guess, lut: makeLut(8, 'RGB') }, { ...buildTermFit('hsh', 12, lights), lut: display }]) {
      const again = await run(other);
      expect(again.decodes).toBe(2);
      const alone = await computePlanes(options, other);
      expect(again.r.planes.length).toBe(other.planes);
      expect(again.r.fit).toBe(other);
      again.r.planes.forEach((p, j) => expect(bits(p).equals(bits(alone.planes[j]))).toBe(true));
      expect(again.r.samples).toEqual(whole.samples);
    }
  });

  it('streams a separable fit past its pass budget in passes of whole files: the planes of one pass, those of the first passes spilled with their ranges', async () => {
    const { lp } = await makeCapture({ width: 61, height: 37, lights: 25 });
    const capture = await readCapture(lp);
    const lights = capture.images.map((i) => i.light);
    const lut = makeLut(8, 'sRGB');
    const spillFolder = path.join(await makeTempDir('rti-spill-'), 'spill');
    const options = { capture, lut, threads: 2, samplePixels: samplePixels(61 * 37, 500, 3), groupImages: 4 };
    const fit = { ...buildTermFit('hsh', 48, lights), lut };
    const term = 3 * 61 * 37 * 4;
    const bits = (p: Float32Array): Buffer => Buffer.from(p.buffer, p.byteOffset, p.byteLength);
    const once = await computePlanes(options, fit);
    expect(once.spilled).toBeUndefined();
    // 6 terms a pass: 16 terms in passes of 6, 5 and 5; without a spill folder, one pass
    const passing = { ...options, passPlaneBytes: 6 * term, spillFolder };
    expect(termShares(passing, fit)).toEqual([[0, 6], [6, 11], [11, 16]]);
    expect(termShares({ ...passing, spillFolder: undefined }, fit)).toEqual([[0, 16]]);
    expect(termShares({ ...passing, passPlaneBytes: 16 * term }, fit)).toEqual([[0, 16]]);
    const decoded: number[] = [];
    const passed = await computePlanes({ ...passing, onDecode: (done, total) => decoded.push(done / total) }, fit);
    const spilled = passed.spilled!;
    expect(spilled.count).toBe(33);
    expect(passed.planes).toHaveLength(48);
    passed.planes.slice(0, 33).forEach((p) => expect(p.length).toBe(0));
    passed.planes.slice(33).forEach((p, j) => expect(bits(p).equals(bits(once.planes[33 + j]))).toBe(true));
    const back = new Float32Array(61 * 37);
    for (let j = 0; j < 33; j++) {
      await spilled.read(j, back);
      expect(bits(back).equals(bits(once.planes[j]))).toBe(true);
      expect(spilled.ranges[j]).toEqual(quantileRange(once.planes[j]));
    }
    expect(passed.samples).toEqual(once.samples);
    // progress runs once over the three passes
    expect(decoded.every((v, k) => k === 0 || v >= decoded[k - 1])).toBe(true);
    expect(decoded.at(-1)).toBe(1);
    expect(decoded.filter((v) => v === 1)).toHaveLength(1);
    await spilled.remove();
    await expect(fs.stat(spillFolder)).rejects.toThrow();
    // a guess settled on another fit: one that fits in one pass streams once; one of other first terms streams every pass again
    for (const other of [{ ...buildTermFit('hsh', 12, lights), lut }, { ...fit, lut: makeLut(8, 'RGB') }]) {
      const again = await computePlanes(passing, { guess: fit, settle: async () => other });
      expect(again.fit).toBe(other);
      const alone = await computePlanes(options, other);
      expect(again.spilled?.count ?? 0).toBe(other.planes === 48 ? 33 : 0);
      again.planes.slice(again.spilled?.count ?? 0).forEach((p, j) => expect(bits(p).equals(bits(alone.planes[(again.spilled?.count ?? 0) + j]))).toBe(true));
      await again.spilled?.remove();
    }
  });

  it('spills planes to disk and reads them back; a folder it cannot write is a clear error, a cut-short plane too', async () => {
    const dir = await makeTempDir('rti-spill-unit-');
    const spilled = new SpilledPlanes(path.join(dir, 'spill'));
    const planes = [Float32Array.from({ length: 1000 }, (_, i) => Math.sin(i)), Float32Array.from({ length: 1000 }, (_, i) => i / 7)];
    await spilled.add(planes);
    expect(spilled.count).toBe(2);
    expect(spilled.ranges[1]).toEqual(quantileRange(planes[1]));
    const back = new Float32Array(1000);
    await spilled.read(1, back);
    expect(back).toEqual(planes[1]);
    await fs.truncate(path.join(dir, 'spill', 'plane_0.f32'), 100);
    await expect(spilled.read(0, back)).rejects.toThrow(/plane_0\.f32: 100 of 4000 bytes/);
    await spilled.remove();
    await expect(fs.stat(path.join(dir, 'spill'))).rejects.toThrow();
    // under a file: not a folder it can make
    await fs.writeFile(path.join(dir, 'file'), '');
    const blocked = new SpilledPlanes(path.join(dir, 'file', 'spill'));
    const error = await blocked.add(planes).catch((e: unknown) => e);
    expect(error).toBeInstanceOf(RtiError);
    expect((error as Error).message).toMatch(/file\/spill: cannot write the planes of an earlier pass there \(ENOTDIR\)/);
    expect(blocked.count).toBe(0);
  });

  it('reuses a plane accumulator\'s memory for fewer terms or another map, with every row written afresh', async () => {
    const { lp } = await makeCapture({ width: 61, height: 37, lights: 12 });
    const capture = await readCapture(lp);
    const lights = capture.images.map((i) => i.light);
    const images = await Promise.all(capture.images.map((im) => decodeImage(im, capture)));
    const n = images.length;
    const display = makeLut(8, 'sRGB');
    const linear = makeLut(8, 'RGB');
    const ptm = buildTermFit('ptm', 18, lights);
    const hsh = buildTermFit('hsh', 12, lights);
    const first = PlaneAccumulator.create(61, 37, 6, n, display)!;
    first.add(images, groupColumns('separable', ptm.projection, 6, n, 0, n), 0, 37, integerSteps('separable', ptm.projection, 6, n, display));
    expect(first.reuse(9, display)).toBeNull();
    const reused = first.reuse(4, linear)!;
    expect(reused.planes).toHaveLength(12);
    expect(reused.planes[0].buffer).toBe(first.planes[0].buffer);
    reused.add(images, groupColumns('separable', hsh.projection, 4, n, 0, n), 0, 37);
    const fresh = PlaneAccumulator.create(61, 37, 4, n, linear)!;
    fresh.add(images, groupColumns('separable', hsh.projection, 4, n, 0, n), 0, 37);
    reused.planes.forEach((p, j) => expect(Array.from(p)).toEqual(Array.from(fresh.planes[j])));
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

  it('lets the held stack go and streams the planes from a second decode where they would pass holdBytes beside it; holds them under it', async () => {
    const { lp } = await makeCapture({ width: 48, height: 40, lights: 24 });
    const capture = await readCapture(lp);
    const lights = capture.images.map((i) => i.light);
    const lut = makeLut(8, 'sRGB');
    const pixels = 48 * 40;
    const stackBytes = pixels * 3 * lights.length;
    for (const fit of [{ ...buildTermFit('hsh', 27, lights), lut }, { mode: 'joint' as const, projection: Float32Array.from({ length: 4 * 3 * lights.length }, (_, k) => Math.sin(k + 1) / lights.length), offset: Float32Array.from([0.5, 0, 0, 0]), outputs: 4, planes: 4, lut }]) {
      let decoded = 0;
      const options = { capture, lut, threads: 2, samplePixels: samplePixels(pixels, 300, 3), onDecode: (done: number) => void (decoded = Math.max(decoded, done)) };
      const held = await computePlanes(options, () => fit);
      const heldDecodes = decoded;
      decoded = 0;
      // (the planes' 5 bytes a value: one byte too few beside the stack for them)
      let decodes = 0;
      const streamed = await computePlanes({ ...options, holdBytes: stackBytes + fit.planes * pixels * 5 - 1, onDecode: (done: number, total: number) => void (done === total && decodes++) }, () => fit);
      const under = await computePlanes({ ...options, holdBytes: stackBytes + fit.planes * pixels * 5, onDecode: (done: number, total: number) => void (done === total && decodes++) }, () => fit);
      expect(heldDecodes).toBe(lights.length);
      // streamed: the stack decoded twice (held for the fit, then again for the planes); under the limit, once
      expect(decodes).toBe(3);
      expect(streamed.samples).toEqual(held.samples);
      expect(under.planes).toEqual(held.planes);
      expect(streamed.planes.length).toBe(fit.planes);
      let worst = 0;
      streamed.planes.forEach((p, j) => p.forEach((v, i) => (worst = Math.max(worst, Math.abs(v - held.planes[j][i])))));
      expect(worst).toBeLessThan(1e-4);
      // (the planes are not all zeros: the comparison can fail)
      expect(held.planes[1].some((v) => Math.abs(v) > 1e-3)).toBe(true);
    }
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

describe('smallStackRoom (a small held stack within the memory bar: the profile estimate\'s worker, the random samples)', () => {
  const stack = (w: number, h: number, lights: number): number => w * h * 3 * lights;
  const TILES = 27648;

  it('keeps the worker and every random sample on captures of the real ones\' sizes, and without an estimate', () => {
    // realrti item3 (402 × 395, 72 lights) and item11 (567 × 534, 54 lights)
    expect(smallStackRoom(stack(402, 395, 72), 402 * 395, 72, TILES, 60000, true)).toEqual({ worker: true, random: 60000, estimate: true });
    expect(smallStackRoom(stack(567, 534, 54), 567 * 534, 54, TILES, 60000, true)).toEqual({ worker: true, random: 60000, estimate: true });
    expect(smallStackRoom(stack(600, 450, 60), 600 * 450, 60, TILES, 60000, true)).toEqual({ worker: true, random: 60000, estimate: true });
    // (no estimate: no worker to start, the samples as they were where they fit)
    expect(smallStackRoom(stack(402, 395, 72), 402 * 395, 72, TILES, 60000, false)).toEqual({ worker: false, random: 60000, estimate: false });
  });

  it('runs the estimate on this thread, with fewer random samples, where many lights bring a small stack near the bar', () => {
    // 600 × 450 × 120 peaked at 480 MB with the worker (bar 426), 377–385 MB with neither
    const many = smallStackRoom(stack(600, 450, 120), 600 * 450, 120, TILES, 60000, true);
    expect(many.worker).toBe(false);
    expect(many.estimate).toBe(true);
    expect(many.random).toBeLessThan(60000);
    expect(many.random).toBeGreaterThan(20000);
    // what it leaves: the model on this thread under the bar less its margin
    const bytes = 87e6 + stack(600, 450, 120) + 120 * 12 * (TILES + many.random) + 1.0e6 * 120 + 50 * 600 * 450;
    expect(bytes).toBeLessThanOrEqual(1.3 * stack(600, 450, 120) + 300e6 - 30e6);
    // a larger image's planes count too: 1500 × 1000 × 120 peaked at 963–967 MB with the worker (bar 1002), 923 without
    expect(smallStackRoom(stack(1500, 1000, 120), 1500 * 1000, 120, TILES, 60000, true)).toEqual({ worker: false, random: 60000, estimate: true });
    // 600 × 450 × 100 (bar 405 MB): room for fewer, more than the fewest the estimate takes
    const some = smallStackRoom(stack(600, 450, 100), 600 * 450, 100, TILES, 60000, true);
    expect(some).toEqual({ worker: false, random: some.random, estimate: true });
    expect(some.random).toBeGreaterThan(10000);
    expect(some.random).toBeLessThan(60000);
  });

  it('does not estimate the profile where even the fewest samples it takes would pass the bar, and keeps the samples that fit', () => {
    // 120 × 90 × 200 peaked at 334–348 MB with the estimate on this thread (bar 308), 227 MB without
    expect(smallStackRoom(stack(120, 90, 200), 120 * 90, 200, 19200, 10800, true)).toEqual({ worker: false, random: 10800, estimate: false });
    // 200 × 150 × 150 (bar 318 MB, 311–313 MB with the estimate here): all its random pixels, without it
    expect(smallStackRoom(stack(200, 150, 150), 200 * 150, 150, TILES, 30000, true)).toEqual({ worker: false, random: 30000, estimate: false });
    // ptm's, hsh's and lptm's estimates cost less with many lights: ptm 18 peaked at 265 MB there with the worker, 225 at 120 × 90 × 200
    expect(smallStackRoom(stack(200, 150, 150), 200 * 150, 150, TILES, 30000, true, 'ptm')).toEqual({ worker: true, random: 30000, estimate: true });
    expect(smallStackRoom(stack(120, 90, 200), 120 * 90, 200, 19200, 10800, true, 'hsh')).toEqual({ worker: true, random: 10800, estimate: true });
    expect(smallStackRoom(stack(120, 90, 200), 120 * 90, 200, 19200, 10800, true, 'lptm').estimate).toBe(true);
    // and where not even those fit without it, fewer, down to the fewest
    const crowded = smallStackRoom(stack(200, 150, 400), 200 * 150, 400, TILES, 30000, true);
    expect(crowded).toEqual({ worker: false, random: crowded.random, estimate: false });
    expect(crowded.random).toBeLessThan(30000);
    expect(crowded.random).toBeGreaterThanOrEqual(10000);
  });

  it('an encode with many lights on a small stack estimates the profile on this thread (no worker) and still chooses it', async () => {
    const { dir, lp } = await makeCapture({ width: 64, height: 48, lights: 140, format: 'jpg' });
    const out = await makeTempDir();
    // (whether the pool runs its estimates inline, as its input is set: once closed, every pool does)
    const inline: boolean[] = [];
    const original = EstimatorPool.prototype.setInput;
    const setInput = vi.spyOn(EstimatorPool.prototype, 'setInput').mockImplementation(function (this: EstimatorPool, input) {
      inline.push(this.inline);
      return original.call(this, input);
    });
    try {
      const r = await encodeStack({ input: lp, output: path.join(out, 'many'), basis: 'pca', planes: 3, resolution: 8, threads: 2 });
      expect(inline).toEqual([true]);
      expect(r.estimates?.map((e) => e.colorProfile).sort()).toEqual(['RGB', 'sRGB']);
      expect(r.estimates!.every((e) => Number.isFinite(e.psnr))).toBe(true);
    } finally {
      setInput.mockRestore();
      await fs.rm(out, { recursive: true, force: true });
      await fs.rm(dir, { recursive: true, force: true });
    }
  });
  it('an encode of a tiny image under very many lights fits display values without an estimate, and says why', async () => {
    const { dir, lp } = await makeCapture({ width: 64, height: 48, lights: 170, format: 'jpg' });
    const out = await makeTempDir();
    const setInput = vi.spyOn(EstimatorPool.prototype, 'setInput');
    try {
      const r = await encodeStack({ input: lp, output: path.join(out, 'tiny'), basis: 'pca', planes: 3, resolution: 8, threads: 2 });
      expect(setInput).not.toHaveBeenCalled();
      expect(r.estimates).toBeUndefined();
      expect(r.colorProfile).toBe('sRGB');
      expect(r.warnings.some((w) => /170 lights on 64 × 48 pixels: the colour profile is not estimated/.test(w))).toBe(true);
      // ptm's estimate costs less with many lights: it keeps it, on a worker
      const ptm = await encodeStack({ input: lp, output: path.join(out, 'ptm'), basis: 'ptm', threads: 2 });
      expect(ptm.estimates?.map((e) => e.colorProfile).sort()).toEqual(['RGB', 'sRGB']);
      expect((ptm.warnings ?? []).some((w) => /not estimated/.test(w))).toBe(false);
    } finally {
      setInput.mockRestore();
      await fs.rm(out, { recursive: true, force: true });
      await fs.rm(dir, { recursive: true, force: true });
    }
  });
});

describe('autoWalkRoom (--basis auto on a small stack within the memory bar: the walk\'s workers, the random samples)', () => {
  const stack = (w: number, h: number, lights: number): number => w * h * 3 * lights;
  const tiles = (w: number, h: number): number => tileMosaicPixels(w, h, AUTO_TILES);

  it('counts the tile mosaic\'s pixels as tileLayout lays them out', () => {
    for (const [w, h] of [[402, 395], [120, 90], [64, 48], [4096, 4096], [9, 9]]) for (const count of [AUTO_TILES, 12]) expect(tileMosaicPixels(w, h, count)).toBe(tileLayout(w, h, count).pixels.length);
    // --basis auto's mosaic holds no more than the image's pixels (tiles of 32² on 200 × 150), 48² tiles where they fit; the profile's 12 tiles as before
    expect(tileLayout(200, 150, AUTO_TILES).size).toBe(32);
    expect(tileMosaicPixels(200, 150, AUTO_TILES)).toBeLessThanOrEqual(200 * 150);
    expect(tileLayout(320, 320, AUTO_TILES).size).toBe(48);
    expect(tileLayout(200, 150, 12).size).toBe(48);
  });

  it('gives the walk one worker on captures of the real ones\' sizes, with fewer random samples where the bar is near', () => {
    // realrti item3 (402 × 395, 72 lights): two workers and 60 000 random pixels peaked at 454–468 MB (bar 345), one worker and 10 000 at 319–320
    const item3 = autoWalkRoom(stack(402, 395, 72), 72, tiles(402, 395), 60000, 2);
    expect(item3.workers).toBe(1);
    expect(item3.random).toBeGreaterThanOrEqual(10000);
    expect(item3.random).toBeLessThan(30000);
    // item11 (567 × 534, 54 lights): one worker, and more room for random pixels than item3
    const item11 = autoWalkRoom(stack(567, 534, 54), 54, tiles(567, 534), 60000, 2);
    expect(item11.workers).toBe(1);
    expect(item11.random).toBeGreaterThan(item3.random);
    // item3's walk beside its held stack would pass the bar even with the fewest samples: the encoder samples it first (fits false); item11's fits
    expect(item3.fits).toBe(false);
    expect(item11.fits).toBe(true);
    // one thread: never more workers than threads
    expect(autoWalkRoom(stack(402, 395, 72), 72, tiles(402, 395), 60000, 1).workers).toBe(1);
  });

  it('keeps two workers and every random sample where the bar leaves room, and the fewest samples where nothing fits', () => {
    // 2000 × 1500 × 60 (bar 1002 MB) peaked at 844–854 MB with two workers and with one (the choice's planes, after the walk, peak there)
    expect(autoWalkRoom(stack(2000, 1500, 60), 60, tiles(2000, 1500), 60000, 2)).toEqual({ workers: 2, random: 60000, fits: true });
    // 600 × 450 × 120: past the bar beside the held stack (471 MB, bar 426), sampled first 422
    expect(autoWalkRoom(stack(600, 450, 120), 120, tiles(600, 450), 60000, 2)).toEqual({ workers: 1, random: 10000, fits: false });
    // 120 × 90 × 200: the walk alone is past the bar; one worker, the fewest random pixels
    expect(autoWalkRoom(stack(120, 90, 200), 200, tiles(120, 90), 10800, 2)).toEqual({ workers: 1, random: 10000, fits: false });
    expect(autoWalkRoom(stack(120, 90, 200), 200, tiles(120, 90), 5000, 2)).toEqual({ workers: 1, random: 5000, fits: false });
    expect(autoWalkRoom(stack(200, 150, 400), 400, tiles(200, 150), 30000, 2)).toEqual({ workers: 1, random: 10000, fits: false });
  });
});

describe('--basis auto on a small stack whose walk would pass the bar beside the held stack', () => {
  it('samples the stack in a pass of its own, walks, then decodes it again for the planes (the stack not held during the walk)', async () => {
    // 64 × 48 × 120: one walk worker with the fewest samples does not fit beside the held stack (autoWalkRoom fits: false;
    // at 90 lights it does since the walk's tiles are no more than the image's pixels)
    const lights = 120;
    expect(autoWalkRoom(64 * 48 * 3 * lights, lights, tileMosaicPixels(64, 48, AUTO_TILES), 60000, 2).fits).toBe(false);
    const { dir, lp } = await makeCapture({ width: 64, height: 48, lights, format: 'jpg' });
    const out = await makeTempDir();
    const stages: string[] = [];
    try {
      const r = await encodeStack({ input: lp, output: path.join(out, 'auto'), basis: 'auto', targetPsnr: 30, threads: 2, onProgress: (p) => void (stages[stages.length - 1] !== p.stage && stages.push(p.stage)) });
      const walk = stages.indexOf('estimate');
      expect(walk).toBeGreaterThan(stages.indexOf('decode'));
      // decoded again after the walk (held, the stack is decoded once, before it)
      expect(stages.indexOf('decode', walk)).toBeGreaterThan(walk);
      expect(Number.isFinite(r.fitPsnr)).toBe(true);
      expect(Number.isFinite(r.estimatedPsnr)).toBe(true);
    } finally {
      await fs.rm(out, { recursive: true, force: true });
      await fs.rm(dir, { recursive: true, force: true });
    }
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

  it('says which pca stacks holding whole would take to the bar (those go on coefficients at any image size)', () => {
    // held, 2048² pca 9 peaked within 4 MB of the bar with 30 lights (787 against 791), 85 with 60 (1196 against 1281)
    expect(holdsPastBar(stack(2048, 30), planes(2048, 9))).toBe(true);
    expect(holdsPastBar(stack(2048, 60), planes(2048, 9))).toBe(true);
    expect(holdsPastBar(stack(2048, 20), planes(2048, 9))).toBe(true);
    // the real captures and 1024² × 60 are held
    expect(holdsPastBar(567 * 534 * 3 * 54, 567 * 534 * 4 * 24)).toBe(false);
    expect(holdsPastBar(stack(1024, 60), planes(1024, 9))).toBe(false);
  });
});

describe('endWorker (how the encoder ends its worker threads)', () => {
  const worker = (onMessage: string): Worker => new Worker(`const { parentPort } = require('node:worker_threads'); parentPort.on('message', ${onMessage});`, { eval: true });
  const exitCode = (w: Worker): Promise<number> => new Promise((resolve) => w.once('exit', resolve));

  it('asks a worker to end, and it exits on its own (code 0); one that does not is terminated after the timeout; an ended one is left be', async () => {
    const polite = worker(`(m) => { if (m === ${JSON.stringify(END)}) parentPort.close(); }`);
    const politeCode = exitCode(polite);
    await endWorker(polite, 10_000);
    expect(await politeCode).toBe(0);
    const deaf = worker('() => {}');
    const deafCode = exitCode(deaf);
    await endWorker(deaf, 200);
    // (terminated: exit code 1)
    expect(await deafCode).toBe(1);
    await endWorker(deaf, 10_000);
  });
});
