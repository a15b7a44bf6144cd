/**
 * --basis auto: the choice on a measured curve (a stand-in estimator, so the rule itself
 * is tested), and the whole encode on the synthetic capture.
 */
import { describe, expect, it } from 'vitest';
import path from 'node:path';
import { promises as fs } from 'node:fs';
import { AUTO_PCA_SCHEDULES, autoFamilies, BUDGET_MARGIN, chooseAutomatically, overBudget, SCREEN_MARGIN_DB, TARGET_MARGIN_DB, type AutoPoint } from '../encoder/auto.ts';
import { candidateKey, encoderSample, estimateCapture, estimateFamily, estimateFold, estimateInput, followGuardChoice, foldCost, mergeFolds, tileLayout, ESTIMATE_RANDOM_PIXELS, type Estimate, type EstimateInput, type Family } from '../encoder/estimate.ts';
import { EstimatorPool } from '../encoder/estimate-pool.ts';
import { buildPcaModel } from '../encoder/fits.ts';
import { srgbToLinearAll } from '../core/color.ts';
import { decodeImage, gatherImageSamples, readCapture } from '../encoder/read-stack.ts';
import { makeLut } from '../encoder/fits.ts';
import { encodeStack } from '../encoder/encode.ts';
import { summary } from '../encoder/cli.ts';
import { domeLights } from '../core/lights.ts';
import { hasSharedData, makeCapture, makeTempDir, SHARED_DATA } from './helpers.ts';
import { writeSampleCapture } from '../encoder/sample.ts';

const PIXELS = 1_000_000;

/** Estimates from a table: planes → [psnr, bpp, standard error] at quality 80. */
function estimator(table: Record<number, [number, number, number?]>): (f: Family) => Promise<Estimate[]> {
  return async (f) =>
    f.planes.map((k) => ({
      candidate: { basis: f.basis, planes: k, quality: 80, resolution: f.resolution, colorProfile: f.colorProfile },
      psnr: table[k][0],
      standardError: table[k][2] ?? 0,
      bpp: table[k][1],
      fixedBytes: 1000,
    }));
}

const family: Family = { basis: 'pca', planes: [3, 6, 9, 12], qualities: [80], resolution: 16, colorProfile: 'sRGB' };
const curve = estimator({ 3: [30.0, 0.2], 6: [31.2, 0.3], 9: [32.1, 0.45], 12: [32.5, 0.6] });

describe('chooseAutomatically', () => {
  it('picks the smallest candidate estimated at least the margin above the target', async () => {
    expect(TARGET_MARGIN_DB).toBeGreaterThan(0);
    expect(TARGET_MARGIN_DB).toBeLessThan(1.2); // 31.2 (6 planes) is under 31 + margin
    const c = await chooseAutomatically(curve, [family], PIXELS, { targetPsnr: 31 });
    expect(c.met).toBe(true);
    expect(c.chosen.candidate.planes).toBe(9);
    expect(c.curve).toHaveLength(4);
    expect(c.pareto.map((p) => p.candidate.planes)).toEqual([3, 6, 9, 12]);
  });

  it('widens the margin by an uncertain estimate', async () => {
    // 9 planes: 32.1 ± 1.5 dB needs 31 + (1.5 − 0.3) = 32.2; 12 planes (32.5 ± 0.2) clears it
    const uncertain = estimator({ 3: [30.0, 0.2], 6: [31.2, 0.3], 9: [32.1, 0.45, 1.5], 12: [32.5, 0.6, 0.2] });
    const c = await chooseAutomatically(uncertain, [family], PIXELS, { targetPsnr: 31 });
    expect(c.chosen.candidate.planes).toBe(12);
  });

  it('takes a candidate that reaches the target without the margin when none has it', async () => {
    const c = await chooseAutomatically(curve, [family], PIXELS, { targetPsnr: 32.4 });
    expect(c.met).toBe(true);
    expect(c.chosen.candidate.planes).toBe(12);
  });

  it('says so and writes the most accurate when no candidate reaches the target', async () => {
    const c = await chooseAutomatically(curve, [family], PIXELS, { targetPsnr: 40 });
    expect(c.met).toBe(false);
    expect(c.chosen.candidate.planes).toBe(12);
    expect(c.message).toMatch(/no candidate is estimated to reach 40 dB/);
  });

  it('with a byte budget, picks the most accurate that fits, or the smallest', async () => {
    const fits = await chooseAutomatically(curve, [family], PIXELS, { maxBpp: 0.35 });
    expect(fits.met).toBe(true);
    expect(fits.chosen.candidate.planes).toBe(6);
    expect(fits.chosen.bytes).toBe(0.3 * PIXELS + 1000);
    // the budget keeps room for the estimate's error: 9 planes (0.45 bpp) fits 0.46 bpp, not with the margin
    expect(BUDGET_MARGIN).toBeGreaterThan(0.45 / 0.46 - 1 + 0.02);
    expect((await chooseAutomatically(curve, [family], PIXELS, { maxBpp: 0.46 })).chosen.candidate.planes).toBe(6);
    expect((await chooseAutomatically(curve, [family], PIXELS, { maxBpp: 0.45 * (1 + BUDGET_MARGIN) + 0.01 })).chosen.candidate.planes).toBe(9);
    const tight = await chooseAutomatically(curve, [family], PIXELS, { maxBytes: 100 });
    expect(tight.met).toBe(false);
    expect(tight.chosen.candidate.planes).toBe(3);
  });
});

describe('screening', () => {
  const hsh: Family = { basis: 'hsh', planes: [12, 27], qualities: [80], resolution: 16, colorProfile: 'sRGB' };
  const point = (f: Family, k: number, psnr: number, bpp: number): Estimate => ({
    candidate: { basis: f.basis, planes: k, quality: 80, resolution: f.resolution, colorProfile: f.colorProfile },
    psnr,
    standardError: 0,
    bpp,
    fixedBytes: 1000,
  });
  /** pca as in `curve`; hsh on the screening fold and on all folds as given; counts the full measurements asked for. */
  function screenedEstimator(hshScreen: [number, number][], hshAll: [number, number][]) {
    const asked: string[] = [];
    const estimate = async (f: Family, folds: 'screen' | 'all'): Promise<Estimate[]> => {
      if (folds === 'all') asked.push(f.only ? `${f.basis} ${f.only.join(' ')}` : f.basis);
      if (f.basis === 'pca') return curve(f);
      // as the estimator does: a family with `only` gives just those candidates
      return (folds === 'screen' ? hshScreen : hshAll).map(([psnr, bpp], j) => point(f, f.planes[j], psnr, bpp)).filter((e) => !f.only || f.only.includes(candidateKey(e.candidate)));
    };
    return { estimate, asked };
  }

  it('measures no further a term family that a candidate beats on the screening fold by the margin with no more bytes', async () => {
    // hsh 12 at 30.0 − margin − 0.1 dB for 0.25 bpp: beaten by pca 3 (30.0 dB, 0.2 bpp); hsh 27 by pca 12
    const { estimate, asked } = screenedEstimator(
      [
        [30.0 - SCREEN_MARGIN_DB - 0.1, 0.25],
        [32.5 - SCREEN_MARGIN_DB - 0.1, 0.7],
      ],
      [
        [40, 0.25],
        [40, 0.7],
      ],
    );
    const c = await chooseAutomatically(estimate, [family, hsh], PIXELS, { targetPsnr: 31 });
    expect(asked).toEqual(['pca']);
    expect(c.screenedOut.map((p) => p.candidate.planes)).toEqual([12, 27]);
    expect(c.curve.every((p) => p.candidate.basis === 'pca')).toBe(true);
    expect(c.chosen.candidate).toMatchObject({ basis: 'pca', planes: 9 });
  });

  it('measures on all folds only the candidates of a family the screening fold does not rule out, and may choose one', async () => {
    // hsh 12 (25 dB at 0.25 bpp) is beaten by pca 3 (30 dB at 0.2 bpp); hsh 27 only 0.5 dB
    // under pca 12 on the screening fold (less than the margin), and better on all folds
    const { estimate, asked } = screenedEstimator(
      [
        [25, 0.25],
        [32.0, 0.7],
      ],
      [
        [25, 0.25],
        [32.6, 0.5],
      ],
    );
    expect(SCREEN_MARGIN_DB).toBeGreaterThan(0.5);
    const c = await chooseAutomatically(estimate, [family, hsh], PIXELS, { targetPsnr: 32.2 });
    expect(asked.sort()).toEqual(['hsh 27/80', 'pca']);
    expect(c.screenedOut.map((p) => `${p.candidate.basis} ${p.candidate.planes}`)).toEqual(['hsh 12']);
    expect(c.curve).toHaveLength(5);
    expect(c.chosen.candidate).toMatchObject({ basis: 'hsh', planes: 27 });
  });
});

describe('candidates and the basis guard', () => {
  it('leaves out the ptm, lptm and hsh candidates the guard would not write as asked (half the quadrants empty), and writes its choice with its estimate', async () => {
    const half = domeLights(60, 10, 0.4).filter((l) => l[0] > 0.05);
    const names = (fams: Family[]): string[] => fams.flatMap((f) => f.planes.map((p) => `${f.basis}${p}`));
    expect(names(autoFamilies(half.length, 'sRGB', 48 * 48))).toEqual(expect.arrayContaining(['ptm18', 'lptm9', 'hsh12', 'hsh27', 'hsh48']));
    const kept = names(autoFamilies(half.length, 'sRGB', 48 * 48, half));
    expect(kept.filter((n) => !n.startsWith('pca'))).toEqual(['hsh12']);
    expect(names(autoFamilies(60, 'sRGB', 48 * 48, domeLights(60, 10, 0.4)))).toEqual(names(autoFamilies(60, 'sRGB', 48 * 48)));
    const { dir, lp } = await makeCapture({ lights: half });
    const r = await encodeStack({ input: lp, output: path.join(dir, 'out'), basis: 'auto', targetPsnr: 60, threads: 1 });
    expect(kept).toContain(`${r.basis}${r.planes}`);
    expect(r.estimatedPsnr).toBe(r.auto!.chosen.psnr);
  });
});

describe('the choice is written as measured', () => {
  it('writes a term-basis choice the guard would swap for another (lptm for hsh 12 on 16 lights) as chosen, with its estimate, smaller than the swap', async () => {
    const { lp, dir } = await makeCapture({ width: 48, height: 48, lights: 16 });
    // an encode of lptm 9 planes alone writes hsh 12 instead: leave-one-out prefers it
    const fixed = await encodeStack({ input: lp, output: path.join(dir, 'lptm'), basis: 'lptm', planes: 9, quality: 50, threads: 1 });
    expect([fixed.basis, fixed.planes]).toEqual(['hsh', 12]);
    const walk = await encodeStack({ input: lp, output: path.join(dir, 'walk'), basis: 'auto', targetPsnr: 90, threads: 1 });
    const lptm = walk.auto!.pareto.find((p) => p.candidate.basis === 'lptm');
    expect(lptm).toBeDefined();
    // the budget of that front point (and the margin): the most accurate candidate within it is the point itself
    const r = await encodeStack({ input: lp, output: path.join(dir, 'auto'), basis: 'auto', maxBytes: Math.ceil(lptm!.bytes * (1 + BUDGET_MARGIN)), threads: 1 });
    expect(r.auto!.chosen.candidate).toEqual(lptm!.candidate);
    expect([r.basis, r.planes, r.quality]).toEqual(['lptm', 9, lptm!.candidate.quality]);
    expect(r.estimatedPsnr).toBe(lptm!.psnr);
    expect(r.warnings.some((m) => m.includes('instead') || m.includes('consider'))).toBe(false);
    expect(r.bytes).toBeLessThan(fixed.bytes);
    // the estimate counts each file's JPEG markers and tables once, not scaled with the tiles' pixels (at 48² they made it a quarter low)
    expect(r.bytes).toBeLessThanOrEqual(Math.ceil(lptm!.bytes * (1 + BUDGET_MARGIN)));
    expect(Math.abs(r.bytes / lptm!.bytes - 1)).toBeLessThan(0.1);
  });

  it('says when the files exceed a byte budget the estimate fitted', () => {
    const choice = { met: true, chosen: { bytes: 950 } as AutoPoint };
    expect(overBudget(1001, { maxBytes: 1000 }, 100, choice)).toBe('--basis auto: the dataset is 1001 bytes, over the budget of 1000 (estimated on image tiles: 950)');
    expect(overBudget(1000, { maxBytes: 1000 }, 100, choice)).toBeUndefined();
    expect(overBudget(1001, { maxBpp: 10 }, 100, choice)).toMatch(/over the budget of 1000 /);
    expect(overBudget(1001, { targetPsnr: 30 }, 100, choice)).toBeUndefined();
    // no candidate fitted: the walk said so already
    expect(overBudget(1001, { maxBytes: 1000 }, 100, { ...choice, met: false })).toBeUndefined();
  });
});

describe('per-file quality candidates', () => {
  it('pca families carry the schedules; the estimator measures them as candidates with fileQualities', async () => {
    const fams = autoFamilies(30, 'sRGB', 48 * 48);
    for (const f of fams) expect(f.schedules ?? []).toEqual(f.basis === 'pca' ? AUTO_PCA_SCHEDULES : []);
    const { lp } = await makeCapture({ width: 48, height: 48, lights: 30 });
    const capture = await readCapture(lp);
    const candidate = { basis: 'pca' as const, planes: 6, quality: 65, resolution: 8, colorProfile: 'sRGB' as const };
    const uniform = await estimateCapture(lp, candidate);
    const mixed = await estimateCapture(lp, { ...candidate, fileQualities: [95, 65] });
    expect(capture.images.length).toBe(30);
    expect(mixed.candidate.fileQualities).toEqual([95, 65]);
    expect(mixed.candidate.quality).toBe(65);
    expect(uniform.candidate.fileQualities).toBeUndefined();
    expect(mixed.bpp).toBeGreaterThan(uniform.bpp);
  });
});

describe('encode --basis auto', () => {
  it('chooses, records the choice and its estimate, and reports it', async () => {
    const { lp, dir } = await makeCapture({ width: 48, height: 48, lights: 30 });
    const r = await encodeStack({ input: lp, output: path.join(dir, 'auto'), basis: 'auto', targetPsnr: 25 });
    expect(r.auto).toBeDefined();
    expect(r.auto!.curve.length).toBeGreaterThan(10);
    expect(r.estimatedPsnr).toBe(r.auto!.chosen.psnr);
    expect(r.basis).toBe(r.auto!.chosen.candidate.basis);
    expect(r.info.rti?.estimatedPsnr).toBeCloseTo(r.estimatedPsnr!, 2);
    expect((r.info.rti?.auto as { met: boolean }).met).toBe(r.auto!.met);
    expect(Number.isFinite(r.bytes) && r.bytes > 0).toBe(true);
    // the colour profile is chosen on the configuration before the walk (the defaults), and the summary says which
    expect(r.estimates?.map((e) => [e.basis, e.planes, e.quality])).toEqual([['pca', 9, 80], ['pca', 9, 80]]);
    expect(summary(r)).toContain(`(chosen before the walk, on pca 9 planes q80: display ${r.estimates![0].psnr.toFixed(2)} dB vs linear`);
  });

  it('writes the chosen candidate\'s JPEG qualities, not the --file-qualities given', async () => {
    const { lp, dir } = await makeCapture({ width: 32, height: 32, lights: 24 });
    const r = await encodeStack({ input: lp, output: path.join(dir, 'auto-fq'), basis: 'auto', targetPsnr: 25, fileQualities: [97, 93] });
    const chosen = r.auto!.chosen.candidate;
    expect(r.quality).toBe(chosen.quality);
    expect(r.fileQualities).toEqual(chosen.fileQualities);
    expect(r.info.rti?.fileQualities).toEqual(chosen.fileQualities);
  });

  it('an unreachable target is a warning and the most accurate candidate', async () => {
    const { lp, dir } = await makeCapture({ width: 32, height: 32, lights: 24 });
    const r = await encodeStack({ input: lp, output: path.join(dir, 'auto'), basis: 'auto', targetPsnr: 90 });
    expect(r.auto!.met).toBe(false);
    expect(r.warnings.some((m) => m.includes('no candidate is estimated to reach 90 dB'))).toBe(true);
    const best = Math.max(...r.auto!.curve.map((p) => p.psnr));
    expect(r.estimatedPsnr).toBe(best);
    // the estimates on worker threads equal those on the calling thread
    const inline = await encodeStack({ input: lp, output: path.join(dir, 'auto-inline'), basis: 'auto', targetPsnr: 90, threads: 1 });
    expect(inline.auto!.curve.map((p) => [p.candidate, p.psnr, p.bytes])).toEqual(r.auto!.curve.map((p) => [p.candidate, p.psnr, p.bytes]));
  });
});

describe('encode --basis auto on a real capture', async () => {
  const item7 = path.join(SHARED_DATA, 'realrti', 'item7');
  const have = await hasSharedData();
  it.skipIf(!have)('writes the same dataset on worker threads (the pca fit built during the walk) as on one thread (built after it)', async () => {
    // realrti item7 at 33 dB: a pca candidate on the finest grid (docs/bench/auto.md)
    const dir = await makeTempDir();
    const two = await encodeStack({ input: item7, output: path.join(dir, 'two'), basis: 'auto', targetPsnr: 33, threads: 2 });
    expect([two.basis, two.resolution]).toEqual(['pca', 16]);
    const one = await encodeStack({ input: item7, output: path.join(dir, 'one'), basis: 'auto', targetPsnr: 33, threads: 1 });
    expect(one.auto!.chosen.candidate).toEqual(two.auto!.chosen.candidate);
    for (const file of ['info.json', ...Array.from({ length: Math.ceil(two.planes / 3) }, (_, j) => `plane_${j}.jpg`)])
      expect(await fs.readFile(path.join(dir, 'one', file)), file).toEqual(await fs.readFile(path.join(dir, 'two', file)));
  });
});

describe('estimator', () => {
  it('measures a pca candidate whose planes above the storage noise are fewer than asked as the encoder writes it (fewer files)', async () => {
    // a matte scene without noise: rank 3 in the light, so components past the first few
    // are below the 8-bit storage noise and pcaFitFromModel drops them (it once crashed,
    // or scored missing planes as black, by describing the asked-for planes)
    const lights = domeLights(30, 15);
    const { layout, sample } = encoderSample(64, 64);
    const s = sample.length;
    const display = new Float64Array(lights.length * 3 * s);
    for (let k = 0; k < s; k++) {
      const p = sample[k];
      const nx = 0.4 * Math.sin(p * 0.37);
      const ny = 0.4 * Math.cos(p * 0.23);
      const nz = Math.sqrt(1 - nx * nx - ny * ny);
      lights.forEach((l, i) => {
        const shade = Math.max(0, nx * l[0] + ny * l[1] + nz * l[2]);
        for (let c = 0; c < 3; c++) display[i * 3 * s + 3 * k + c] = Math.round(255 * shade * (0.5 + 0.15 * c)) / 255;
      });
    }
    const data = estimateInput(lights, display, s, layout, ESTIMATE_RANDOM_PIXELS);
    const [three, six, twelve] = await estimateFamily(data, { basis: 'pca', planes: [3, 6, 12], qualities: [80], resolution: 8, colorProfile: 'sRGB' });
    // 12 asked, 6 above the noise: the same two files as 6 planes, the same estimate
    expect(Number.isFinite(twelve.psnr)).toBe(true);
    expect([twelve.psnr, twelve.bpp]).toEqual([six.psnr, six.bpp]);
    expect(six.bpp).toBeGreaterThan(three.bpp);
    expect(twelve.psnr).toBeGreaterThan(three.psnr - 0.5);
  });

  it('estimates a ptm/hsh candidate with the order and ridge the basis guard writes: hsh 48 on 24 lights, written as 9 terms, as hsh 27', async () => {
    // each fold's 21–22 lights would give the full 16 terms with the smallest ridge 1.9 dB under hsh 27's estimate
    const dir = await makeTempDir();
    const { lp } = await writeSampleCapture(path.join(dir, 'capture'), { width: 96, height: 96, seed: 5, lights: domeLights(24, 10), format: 'png' });
    const run = (planes: number) => encodeStack({ input: lp, output: path.join(dir, `out${planes}`), basis: 'hsh', planes, quality: 90, threads: 1 });
    const [h48, h27] = [await run(48), await run(27)];
    expect(h48.warnings.join('\n')).toMatch(/prefers 9 of the 16 terms/);
    expect(Math.abs(h48.estimatedPsnr! - h27.estimatedPsnr!)).toBeLessThan(0.5);
  });
});

describe('estimator, shared fits', () => {
  it('reads the encoder\'s sample matrix in place (float32, in shared memory) with exactly the estimates of a copy of its pixels, on a worker too', async () => {
    // more random pixels than the estimator keeps, so that it reads every k-th of them
    const { lp } = await makeCapture({ width: 160, height: 160, lights: 16 });
    const capture = await readCapture(lp);
    const { layout, sample } = encoderSample(160, 160);
    const n = capture.images.length;
    expect(sample.length - layout.pixels.length).toBeGreaterThan(2 * ESTIMATE_RANDOM_PIXELS);
    const display = new Float32Array(new SharedArrayBuffer(n * 3 * sample.length * 4));
    for (let i = 0; i < n; i++) gatherImageSamples(display, i, sample.length, await decodeImage(capture.images[i], capture), makeLut(8, 'sRGB'), sample);
    const lights = capture.images.map((im) => im.light);
    const copy = estimateInput(lights, display, sample.length, layout, ESTIMATE_RANDOM_PIXELS, [2]);
    const inPlace = estimateInput(lights, display, sample.length, layout, ESTIMATE_RANDOM_PIXELS, [2], true);
    expect(inPlace.display).toBe(display);
    expect(copy.display.length).toBeLessThan(display.length);
    const families: Family[] = [
      { basis: 'pca', planes: [3, 6], qualities: [80], resolution: 8, colorProfile: 'sRGB' },
      { basis: 'pca', planes: [6], qualities: [80], resolution: 8, colorProfile: 'RGB' },
      { basis: 'ptm', planes: [18], qualities: [80], resolution: 8, colorProfile: 'RGB' },
    ];
    const pool = new EstimatorPool(1);
    pool.setInput(inPlace);
    try {
      for (const family of families) {
        const expected = await estimateFamily(copy, family);
        expect(Number.isFinite(expected[0].psnr)).toBe(true);
        expect(await estimateFamily(inPlace, family)).toEqual(expected);
        expect(await pool.estimate(family, [2])).toEqual(expected);
      }
    } finally {
      await pool.close();
    }
  }, 60_000);

  it('fits a ptm/hsh candidate\'s folds with the order and ridge the encoder\'s own fit chose, where it was handed over (followGuardChoice), and else chooses them itself', async () => {
    const { lp } = await makeCapture({ width: 64, height: 64, lights: 30 });
    const capture = await readCapture(lp);
    const { layout, sample } = encoderSample(64, 64, 12, 3000);
    const n = capture.images.length;
    const lights = capture.images.map((im) => im.light);
    const gather = async (): Promise<Float32Array> => {
      const display = new Float32Array(n * 3 * sample.length);
      for (let i = 0; i < n; i++) gatherImageSamples(display, i, sample.length, await decodeImage(capture.images[i], capture), makeLut(8, 'sRGB'), sample);
      return display;
    };
    const family: Family = { basis: 'hsh', planes: [27], qualities: [90], resolution: 8, colorProfile: 'sRGB' };
    const [own] = await estimateFamily(estimateInput(lights, await gather(), sample.length, layout, ESTIMATE_RANDOM_PIXELS, [4], true), family);
    // the same pixels, another matrix (the choices are kept per sample matrix): the constant term alone handed over
    const display = await gather();
    followGuardChoice(display, 'sRGB', 'hsh', 27, { terms: 1, lambda: 1e-6 });
    const input = estimateInput(lights, display, sample.length, layout, ESTIMATE_RANDOM_PIXELS, [4], true);
    const [followed] = await estimateFamily(input, family);
    expect(own.psnr).toBeGreaterThan(followed.psnr + 3);
    // handed over for another profile, basis or planes: not followed
    const other = await gather();
    followGuardChoice(other, 'RGB', 'hsh', 27, { terms: 1, lambda: 1e-6 });
    followGuardChoice(other, 'sRGB', 'hsh', 12, { terms: 1, lambda: 1e-6 });
    expect((await estimateFamily(estimateInput(lights, other, sample.length, layout, ESTIMATE_RANDOM_PIXELS, [4], true), family))[0].psnr).toBe(own.psnr);
  }, 60_000);

  it('a pca candidate measured within a family (more components, other plane counts and qualities) gets the estimate it gets alone, to a few hundredths of a dB', async () => {
    // the colour-profile choice of --basis auto takes its display-value estimate from the walk's family
    const { lp } = await makeCapture({ width: 40, height: 40, lights: 30 });
    const capture = await readCapture(lp);
    const { layout, sample } = encoderSample(40, 40, 24);
    const n = capture.images.length;
    const display = new Float64Array(n * 3 * sample.length);
    for (let i = 0; i < n; i++) {
      const img = await decodeImage(capture.images[i], capture);
      for (let k = 0; k < sample.length; k++) for (let c = 0; c < 3; c++) display[i * 3 * sample.length + 3 * k + c] = img[sample[k] * 3 + c] / 255;
    }
    const data = estimateInput(capture.images.map((im) => im.light), display, sample.length, layout, ESTIMATE_RANDOM_PIXELS, [4]);
    const family: Family = { basis: 'pca', planes: [3, 9, 12], qualities: [50, 80], schedules: [[90, 80]], resolution: 16, colorProfile: 'sRGB' };
    const estimates = await estimateFamily(data, family);
    const find = (planes: number) => estimates.find((e) => e.candidate.planes === planes && e.candidate.quality === 80 && !e.candidate.fileQualities)!;
    const alone = async (planes: number) => (await estimateFamily(data, { ...family, planes: [planes], qualities: [80], schedules: [] }))[0];
    // the largest plane count: its own projection, the same estimate
    const [top, topAlone] = [find(12), await alone(12)];
    expect(top.psnr).toBeGreaterThan(20);
    expect([top.psnr, top.bpp, top.standardError]).toEqual([topAlone.psnr, topAlone.bpp, topAlone.standardError]);
    // a smaller one: the first planes of the largest count's projection, within a few hundredths of a dB of its own
    const [within, nine] = [find(9), await alone(9)];
    expect(Math.abs(within.psnr - nine.psnr)).toBeLessThan(0.05);
    expect(Math.abs(within.bpp / nine.bpp - 1)).toBeLessThan(0.01);
    expect(within.psnr).toBeLessThan(top.psnr);
    // and exactly what the family cut down to it gives (how --basis auto's profile choice measures linear values)
    const [cut] = await estimateFamily(data, { ...family, only: [candidateKey(within.candidate)] });
    expect([cut.psnr, cut.bpp, cut.standardError]).toEqual([within.psnr, within.bpp, within.standardError]);
  });
});

/** The estimator's input for a small synthetic capture (32², 20 lights). */
async function smallInput(): Promise<EstimateInput> {
  const { lp } = await makeCapture({ width: 32, height: 32, lights: 20 });
  const capture = await readCapture(lp);
  const { layout, sample } = encoderSample(32, 32);
  const n = capture.images.length;
  const display = new Float64Array(n * 3 * sample.length);
  for (let i = 0; i < n; i++) {
    const img = await decodeImage(capture.images[i], capture);
    for (let k = 0; k < sample.length; k++) for (let c = 0; c < 3; c++) display[i * 3 * sample.length + 3 * k + c] = img[sample[k] * 3 + c] / 255;
  }
  return estimateInput(capture.images.map((im) => im.light), display, sample.length, layout, ESTIMATE_RANDOM_PIXELS);
}

describe('estimator input', () => {
  it('keeps random pixels spread over all of the encoder\'s, also where it has fewer than twice as many', () => {
    const layout = tileLayout(300, 200, 4);
    const tiles = layout.pixels.length;
    for (const random of [15000, 60000, 10000, 4000]) {
      const samples = tiles + random;
      const input = estimateInput([[0, 0, 1]], new Float32Array(new SharedArrayBuffer(3 * samples * 4)), samples, layout, ESTIMATE_RANDOM_PIXELS, undefined, true);
      const columns = Array.from(input.randomColumns!);
      expect(columns.length).toBe(Math.min(random, ESTIMATE_RANDOM_PIXELS));
      // every one a random pixel, in order, none twice, from the first to near the last
      expect(columns[0]).toBe(tiles);
      columns.forEach((c, k) => k > 0 && expect(c).toBeGreaterThan(columns[k - 1]));
      expect(columns[columns.length - 1]).toBeGreaterThanOrEqual(samples - Math.ceil(random / columns.length));
    }
  });
});

describe('estimator, part of a family', () => {
  it('a family cut down to some candidates (Family.only) gives exactly their estimates in the whole family, and the pool reuses the whole family\'s folds', async () => {
    const data = await smallInput();
    const family: Family = { basis: 'pca', planes: [3, 6, 9], qualities: [50, 80], schedules: [[90, 80]], resolution: 8, colorProfile: 'sRGB' };
    const whole = await estimateFamily(data, family);
    expect(whole).toHaveLength(9);
    const only = ['3/50', '9/90,80'];
    const part = await estimateFamily(data, { ...family, only });
    expect(part.map((e) => candidateKey(e.candidate))).toEqual(only);
    expect(part).toEqual(whole.filter((e) => only.includes(candidateKey(e.candidate))));
    expect(foldCost({ ...family, only })).toBeLessThan(foldCost(family));
    // in the pool: the whole family's screening fold serves the part, only the other folds are new
    const pool = new EstimatorPool(1);
    pool.setInput(data);
    await pool.estimate(family, [4]);
    expect(pool.foldsAsked).toBe(1);
    // the same family with its fields written in another order is the same fold
    const { basis, planes, qualities, schedules, resolution, colorProfile } = family;
    await pool.estimate({ colorProfile, resolution, schedules, qualities, planes, basis }, [4]);
    expect(pool.foldsAsked).toBe(1);
    const pooled = await pool.estimate({ only, ...family });
    expect(pool.foldsAsked).toBe(3);
    await pool.close();
    expect(pooled).toEqual(part);
  });
});

describe('estimator pool', () => {
  const ptm: Family = { basis: 'ptm', planes: [18], qualities: [80], resolution: 16, colorProfile: 'sRGB' };
  const pca: Family = { basis: 'pca', planes: [3, 6], qualities: [65], resolution: 8, colorProfile: 'RGB' };
  const input = smallInput;

  it('gives the same estimates on a worker, split into folds, with the caller taking queued folds', async () => {
    const data = await input();
    const pool = new EstimatorPool(1);
    pool.setInput(data);
    const both = Promise.all([pool.estimate(ptm), pool.estimate(pca)]);
    await pool.helpInline(); // takes whatever the worker has not started
    const [a, b] = await both;
    await pool.close();
    expect(pool.inline).toBe(true); // closed: no workers left
    expect(a).toEqual(await estimateFamily(data, ptm));
    expect(b).toEqual(await estimateFamily(data, pca));
    expect(b).toHaveLength(2);
  });

  it('gives the same estimates with its workers collecting their garbage after each job (a tight walk)', async () => {
    const data = await input();
    const pool = new EstimatorPool(1, undefined, false, true);
    pool.setInput(data);
    try {
      expect(await pool.estimate(pca)).toEqual(await estimateFamily(data, pca));
    } finally {
      await pool.close();
    }
  });

  it('without workers runs its jobs on this thread one at a time, highest priority first, to the same estimates', async () => {
    const data = await input();
    const pool = new EstimatorPool(0);
    pool.setInput(data);
    const done: string[] = [];
    // (asked in the same turn: the short ptm job first, at a lower priority than the long pca one)
    const short = pool.estimate(ptm, undefined, 1).then((e) => (done.push('ptm'), e));
    const long = pool.estimate(pca, undefined, 2).then((e) => (done.push('pca'), e));
    const [a, b] = await Promise.all([short, long]);
    // (started together, the short one would end first)
    expect(done).toEqual(['pca', 'ptm']);
    expect(a).toEqual(await estimateFamily(data, ptm));
    expect(b).toEqual(await estimateFamily(data, pca));
    await pool.close();
  });

  it('measures a fold asked for twice once, and hands out queued folds by priority', async () => {
    const data = await input();
    const pool = new EstimatorPool(1);
    pool.setInput(data);
    const order: string[] = [];
    const track = (name: string, p: Promise<Estimate[]>) => p.then((e) => (order.push(name), e));
    // the worker takes the first job at once; the other two wait in the queue, the pca one (higher priority) first
    const first = track('ptm f1', pool.estimate(ptm, [1], 0));
    const low = track('ptm f4', pool.estimate(ptm, [4], 1));
    const high = track('pca f4', pool.estimate(pca, [4], 2));
    await Promise.all([first, low, high]);
    expect(order).toEqual(['ptm f1', 'pca f4', 'ptm f4']);
    expect(pool.foldsAsked).toBe(3);
    // all three folds of ptm: folds 1 and 4 are reused, fold 7 is new
    const all = await pool.estimate(ptm);
    expect(pool.foldsAsked).toBe(4);
    await pool.close();
    expect(all).toEqual(await estimateFamily(data, ptm));
  });

  it('released with a fold still running, gives it and any later estimate inline', async () => {
    const data = await input();
    const pool = new EstimatorPool(1);
    pool.setInput(data);
    const running = pool.estimate(ptm, [1]);
    pool.release();
    expect(pool.inline).toBe(true);
    const [a, b] = await Promise.all([running, pool.estimate(pca)]);
    expect(a).toEqual(mergeFolds(data, ptm, [await estimateFold(data, ptm, 1)]));
    expect(b).toEqual(await estimateFamily(data, pca));
    await pool.close();
  });

  it('a lazy pool starts its worker when the input is set, not before, and then estimates as an eager one', async () => {
    // a worker script that cannot load: a worker started fails, and the pool falls back to inline
    const missing = new URL('./no-such-estimate-worker.mjs', import.meta.url);
    const eager = new EstimatorPool(1, missing);
    const lazy = new EstimatorPool(1, missing, true);
    await new Promise((resolve) => setTimeout(resolve, 300));
    expect(eager.inline).toBe(true);
    expect(lazy.inline).toBe(false);
    const data = await input();
    lazy.setInput(data);
    await new Promise((resolve) => setTimeout(resolve, 300));
    expect(lazy.inline).toBe(true);
    await Promise.all([eager.close(), lazy.close()]);
    const working = new EstimatorPool(1, undefined, true);
    working.setInput(data);
    expect(await working.estimate(ptm, [1])).toEqual(mergeFolds(data, ptm, [await estimateFold(data, ptm, 1)]));
    await working.close();
  });

  it('builds a PCA model on a worker among the folds, the same as on this thread; one no longer wanted when its turn comes is not built', async () => {
    const data = await input();
    const n = data.lights.length;
    const request = { maxPlanes: 6, resolution: 8, lights: data.lights, y: data.display, samples: data.samples, linear: true };
    const pool = new EstimatorPool(1);
    pool.setInput(data);
    const fold = pool.estimate(ptm, [1]); // the worker's first job: the rest wait in the queue
    const skipped = pool.buildPca(request, 5, () => false);
    const built = pool.buildPca(request, 5);
    const [model, none] = await Promise.all([built, skipped, fold]);
    await pool.close();
    expect(none).toBeUndefined();
    const here = buildPcaModel(6, 8, data.lights, srgbToLinearAll(data.display), data.samples);
    expect(model!.pca.components).toHaveLength(6 * 3 * 64);
    expect(Array.from(model!.pca.components)).toEqual(Array.from(here.pca.components));
    expect(Array.from(model!.w)).toEqual(Array.from(here.w));
    expect(model!.w).toHaveLength(64 * n);
  });

  it('runs the estimates inline when its worker cannot start', async () => {
    const data = await input();
    const broken = new EstimatorPool(1, new URL('./no-such-worker.mjs', import.meta.url));
    broken.setInput(data);
    const got = await broken.estimate(ptm);
    expect(broken.inline).toBe(true);
    await broken.close();
    expect(got).toEqual(await estimateFamily(data, ptm));
    expect(got[0].psnr).toBeGreaterThan(15);
  });
});

describe('screening, failures', () => {
  it('a failing full measurement while the screening folds run is the walk\'s error, not an unhandled rejection', async () => {
    const family: Family = { basis: 'pca', planes: [3], qualities: [80], resolution: 16, colorProfile: 'sRGB' };
    const hsh: Family = { basis: 'hsh', planes: [12], qualities: [80], resolution: 16, colorProfile: 'sRGB' };
    const unhandled: unknown[] = [];
    const onUnhandled = (e: unknown) => unhandled.push(e);
    process.on('unhandledRejection', onUnhandled);
    const estimate = async (f: Family, folds: 'screen' | 'all'): Promise<Estimate[]> => {
      if (f.basis === 'pca' && folds === 'all') throw new Error('pca fold failed');
      await new Promise((r) => setTimeout(r, 20)); // the screening folds take longer
      return [{ candidate: { basis: f.basis, planes: f.planes[0], quality: 80, resolution: 16, colorProfile: 'sRGB' }, psnr: 30, standardError: 0, bpp: 0.2, fixedBytes: 100 }];
    };
    await expect(chooseAutomatically(estimate, [family, hsh], 1000, { targetPsnr: 25 })).rejects.toThrow('pca fold failed');
    await new Promise((r) => setTimeout(r, 10));
    process.off('unhandledRejection', onUnhandled);
    expect(unhandled).toEqual([]);
  });
});
