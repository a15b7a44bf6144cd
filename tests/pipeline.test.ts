/**
 * computePlanes: the streaming path (a separable fit handed over up front, projected in
 * groups as images decode) gives the same planes and samples as the whole-stack path;
 * a speculative fit is re-projected when the choice it depends on goes the other way.
 */
import { describe, expect, it } from 'vitest';
import { computePlanes } from '../encoder/pipeline.ts';
import { readCapture } from '../encoder/read-stack.ts';
import { buildTermFit, makeLut, samplePixels } from '../encoder/fits.ts';
import { makeCapture } from './helpers.ts';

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
