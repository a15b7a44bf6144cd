/**
 * computePlanes: the streaming path (a separable fit handed over up front, projected in
 * groups as images decode) gives the same planes and samples as the whole-stack path;
 * a speculative fit is re-projected when the choice it depends on goes the other way.
 */
import { describe, expect, it } from 'vitest';
import { computePlanes } from '../encoder/pipeline.ts';
import { readCapture } from '../encoder/read-stack.ts';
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

  it('projects a large stack on worker threads over shared memory to the same planes as one thread, confirmed or replaced', async () => {
    // 640 × 480 is over the size at which the projection goes to worker threads; plain
    // generated images (the synthetic scene would take seconds to render at this size)
    const dir = await makeTempDir();
    const rows = ['8'];
    for (const [i, l] of domeLights(8, 20).entries()) {
      const px = new Uint8Array(640 * 480 * 3).map((_, k) => (k * (i + 3) * 2654435761) >>> 24);
      await sharp(px, { raw: { width: 640, height: 480, channels: 3 } }).png({ compressionLevel: 1 }).toFile(path.join(dir, `i${i}.png`));
      rows.push(`i${i}.png ${l.join(' ')}`);
    }
    await fs.writeFile(path.join(dir, 'dirs.lp'), rows.join('\n') + '\n');
    const capture = await readCapture(path.join(dir, 'dirs.lp'));
    const lights = capture.images.map((i) => i.light);
    const base = { capture, lut: makeLut(8, 'sRGB'), samplePixels: samplePixels(640 * 480, 500, 3) };
    const display = { ...buildTermFit('hsh', 12, lights), lut: makeLut(8, 'sRGB') };
    const linear = { ...buildTermFit('hsh', 12, lights), lut: makeLut(8, 'RGB') };
    const one = await computePlanes({ ...base, threads: 1 }, () => display);
    const two = await computePlanes({ ...base, threads: 2 }, () => display);
    expect(one.planes[0].buffer).not.toBeInstanceOf(SharedArrayBuffer);
    expect(two.planes[0].buffer).toBeInstanceOf(SharedArrayBuffer);
    // (element loops: toEqual on millions of floats takes seconds)
    const differing = (a: Float32Array[], b: Float32Array[]): number => a.reduce((n, p, j) => n + p.reduce((m, v, i) => m + (v === b[j][i] ? 0 : 1), 0), 0);
    expect(two.planes.length).toBe(12);
    expect(differing(two.planes, one.planes)).toBe(0);
    const replaced = await computePlanes({ ...base, threads: 2 }, () => ({ fit: display, confirm: Promise.resolve(linear) }));
    expect(differing(replaced.planes, (await computePlanes({ ...base, threads: 1 }, () => linear)).planes)).toBe(0);
    expect(differing(replaced.planes, one.planes)).toBeGreaterThan(0);
    // lptm (albedo × luminance, the JavaScript kernel) takes the same path
    const lrgb = { ...buildTermFit('lptm', 9, lights), lut: makeLut(8, 'sRGB') };
    const lrgbTwo = await computePlanes({ ...base, threads: 2 }, () => lrgb);
    expect(lrgbTwo.planes[0].buffer).toBeInstanceOf(SharedArrayBuffer);
    expect(differing(lrgbTwo.planes, (await computePlanes({ ...base, threads: 1 }, () => lrgb)).planes)).toBe(0);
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
