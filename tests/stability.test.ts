/**
 * Stability guards (docs/stability): data-chosen order and ridge for ill-conditioned
 * light sets, too-few-lights messages, coverage warnings, and the viewer's
 * extrapolation guard (finite, in 0…1, no blow-up at grazing lights). Synthetic
 * captures generated here, ground truth from core's scene; the RELIGHT sweep skips
 * with a message when ../shared/data is absent.
 */
import { describe, expect, it } from 'vitest';
import path from 'node:path';
import { existsSync } from 'node:fs';
import { domeLights, type Vec3 } from '../core/lights.ts';
import { createSyntheticScene, renderSyntheticImage } from '../core/synthetic.ts';
import { createModel, computeRenderWeights, effectiveLight } from '../core/model.ts';
import { renderImage, toBytes } from '../core/render.ts';
import { psnr } from '../core/metrics.ts';
import { blockedLeaveOneOutPsnr, choiceProjection, chooseTermFit, coverageGaps, isBand, isRing, twoRings, designCondition, elevationBlocks, elevationDegrees, fitColumns, fitDesign, guardLight, leadingColumns, lightWarnings, lightRange, lrgbLeaveOneOutPsnr, nestedOrders, neighbourBlocks, orderCap, ridgeLeaveOneOut, RIDGE_CANDIDATES, termOrderCap, termOrders, sampleGram, sanitizeLight, UNDETERMINED_CONDITION, zonalCentring } from '../core/stability.ts';
import { centreColumns, designMatrix, leaveOneOutFromGram, meanPsnrOfErrors, ridgeProjection, stridedSampleGram } from '../core/fit.ts';
import { multiply } from '../core/linalg.ts';
import { encodeStack } from '../encoder/encode.ts';
import { loadDataset } from '../encoder/evaluate.ts';
import { writeSampleCapture } from '../encoder/sample.ts';
import { GAP_SWITCH_MARGIN_DB, LPTM_SWITCH_MARGIN_DB, SWITCH_MARGIN_DB, switchMargin, termFitWithNote } from '../encoder/fits.ts';
import { srgbToLinear, srgbToLinearAll } from '../core/color.ts';
import { heldOutPsnr as studyPsnr, realCases, writeLightFile } from '../bench/stability-cases.ts';
import { readCapture } from '../encoder/read-stack.ts';
import { sweepDirections, sweepModel } from '../bench/stability-sweep.ts';
import { makeTempDir, SHARED_DATA } from './helpers.ts';

const SIZE = 48;
const SEED = 3;
const scene = createSyntheticScene({ width: SIZE, height: SIZE, seed: SEED });

function fromAngles(elevationDeg: number, azimuthDeg: number): Vec3 {
  const e = (elevationDeg * Math.PI) / 180;
  const a = (azimuthDeg * Math.PI) / 180;
  return [Math.cos(e) * Math.cos(a), Math.cos(e) * Math.sin(a), Math.sin(e)];
}

/** 15 lights in one quadrant of azimuth (10°–70°), at 15°–75° of elevation. */
function quadrantLights(): Vec3[] {
  return [15, 30, 45, 60, 75].flatMap((e) => [10, 40, 70].map((a) => fromAngles(e, a)));
}

/** `count` lights evenly around a ring at one elevation. */
function ringLights(count: number, elevation: number): Vec3[] {
  return Array.from({ length: count }, (_, i) => fromAngles(elevation, (360 * i) / count));
}

async function encodeLights(lights: Vec3[], basis: 'ptm' | 'hsh' | 'pca' | 'lptm', planes: number, exactBasis = false) {
  const dir = await makeTempDir('rti-stability-');
  const { lp } = await writeSampleCapture(path.join(dir, 'capture'), { width: SIZE, height: SIZE, seed: SEED, lights, format: 'png' });
  const result = await encodeStack({ input: lp, output: path.join(dir, 'out'), basis, planes, quality: 95, colorProfile: 'sRGB', threads: 1, exactBasis });
  return { result, dataset: await loadDataset(path.join(dir, 'out')) };
}

function heldOutPsnr(ds: Awaited<ReturnType<typeof loadDataset>>, lights: Vec3[], guard = true): number {
  const model = guard ? ds.model : createModel(ds.model.info, undefined, { extrapolation: 'none' });
  return lights.reduce((s, l) => s + psnr(toBytes(renderImage(model, ds.planes, l)), renderSyntheticImage(scene, l)), 0) / lights.length;
}

describe('extrapolation guard (core/stability.ts, used by computeRenderWeights)', () => {
  const range = lightRange(domeLights(24, 30))!;
  it('turns any light into a finite unit light on the upper hemisphere', () => {
    for (const l of [[Number.NaN, 0, 1], [0, 0, 0], [1, 0, -0.5], [Infinity, 1, 1], [0, 0, -1]] as Vec3[]) {
      for (const out of [sanitizeLight(l), guardLight(range, l)]) {
        expect(out.every(Number.isFinite)).toBe(true);
        expect(Math.hypot(...out)).toBeCloseTo(1, 9);
        expect(out[2]).toBeGreaterThanOrEqual(0);
      }
    }
  });
  it('leaves lights inside the captured range alone and raises lower ones to the lowest capture elevation', () => {
    const inside = fromAngles(50, 20);
    expect(guardLight(range, inside)).toEqual(inside.map((v) => expect.closeTo(v, 12)));
    const low = guardLight(range, fromAngles(5, 20));
    expect(low[2]).toBeCloseTo(range.minZ, 9);
    expect(Math.atan2(low[1], low[0])).toBeCloseTo((20 * Math.PI) / 180, 9);
  });
  it('pulls a light far from every capture light back to within the radius', () => {
    const quadrant = lightRange([fromAngles(40, 30), fromAngles(50, 45), fromAngles(35, 60), fromAngles(60, 40)])!;
    const far = guardLight(quadrant, fromAngles(40, 210));
    const nearest = Math.min(...[0, 1, 2, 3].map((i) => Math.hypot(far[0] - quadrant.lights[3 * i], far[1] - quadrant.lights[3 * i + 1], far[2] - quadrant.lights[3 * i + 2])));
    expect(nearest).toBeLessThanOrEqual(quadrant.radius + 1e-9);
  });
});

describe('leave-one-out', () => {
  it('exact ridge leave-one-out matches the hat-matrix formula where that is exact', () => {
    const lights = domeLights(20, 15);
    const t = 6;
    const a = new Float64Array(20 * t);
    lights.forEach((l, i) => a.set([1, l[0], l[1], l[0] * l[0], l[0] * l[1], l[1] * l[1]], i * t));
    const y = new Float64Array(20 * 5).map((_, k) => Math.sin(k * 1.7) + 0.3 * Math.cos(k * 0.3));
    const g = sampleGram(y, 20, 5);
    const p = ridgeProjection(a, 20, t, 0); // λ = 0: plain least squares, where e_i = r_i / (1 − H_ii) is exact
    const h = new Float64Array(400);
    multiply(h, a, p, 20, t, 20);
    const exact = ridgeLeaveOneOut(a, 20, t, 0, g, 5);
    const shortcut = leaveOneOutFromGram(h, g, 20, 5);
    for (let i = 0; i < 20; i++) expect(exact[i]).toBeCloseTo(shortcut[i], 6);
  });

  const ptmRows = (lights: Vec3[]): Float64Array => {
    const a = new Float64Array(lights.length * 6);
    lights.forEach((l, i) => a.set([1, l[0], l[1], l[0] * l[0], l[0] * l[1], l[1] * l[1]], i * 6));
    return a;
  };
  /** Brute force: refit without light i and `out`, predict light i, mean squared error over the columns. */
  const refitError = (a: Float64Array, y: Float64Array, n: number, t: number, cols: number, lambda: number, i: number, out: number[]): number => {
    const keep = Array.from({ length: n }, (_, r) => r).filter((r) => r !== i && !out.includes(r));
    const sub = new Float64Array(keep.length * t);
    keep.forEach((r, o) => sub.set(a.subarray(r * t, (r + 1) * t), o * t));
    const p = ridgeProjection(sub, keep.length, t, lambda);
    let e = 0;
    for (let c = 0; c < cols; c++) {
      let pred = 0;
      for (let q = 0; q < t; q++) {
        let coef = 0;
        keep.forEach((r, o) => (coef += p[q * keep.length + o] * y[r * cols + c]));
        pred += a[i * t + q] * coef;
      }
      e += (y[i * cols + c] - pred) ** 2;
    }
    return e / cols;
  };

  it('neighbour blocks: each light is predicted without the lights within the radius, as a brute-force refit', () => {
    const lights = domeLights(18, 15);
    const a = ptmRows(lights);
    const y = new Float64Array(18 * 4).map((_, k) => Math.sin(k * 0.9) + 0.5);
    const blocks = neighbourBlocks(lights, 0.6, 7);
    expect(blocks.some((b) => b.length > 0)).toBe(true);
    for (const [i, b] of blocks.entries()) {
      expect(b).not.toContain(i);
      expect(18 - 1 - b.length).toBeGreaterThanOrEqual(7);
      for (const j of b) expect(Math.hypot(lights[i][0] - lights[j][0], lights[i][1] - lights[j][1], lights[i][2] - lights[j][2])).toBeLessThan(0.6);
    }
    const blocked = ridgeLeaveOneOut(a, 18, 6, 1e-3, sampleGram(y, 18, 4), 4, blocks);
    for (let i = 0; i < 18; i++) expect(blocked[i]).toBeCloseTo(refitError(a, y, 18, 6, 4, 1e-3, i, blocks[i]), 8);
    // extrapolating over a block costs more than leaving one light out
    const plain = ridgeLeaveOneOut(a, 18, 6, 1e-3, sampleGram(y, 18, 4), 4);
    expect(blocked.reduce((x, v) => x + v, 0)).toBeGreaterThan(plain.reduce((x, v) => x + v, 0));
  });

  it('predicting through another design (predictAt), with blocks: each light as a brute-force refit without its block, predicted at its own row', () => {
    const lights = domeLights(16, 15);
    const a = ptmRows(lights);
    const y = new Float64Array(16 * 5).map((_, k) => Math.sin(k * 0.55) + 0.6);
    // predicted at a perturbed design (as the PCA kernel choice predicts through its grid lookup)
    const at = a.map((v, k) => v * (1 + 0.1 * Math.cos(k)));
    const blocks = neighbourBlocks(lights, 0.5, 7);
    const errors = ridgeLeaveOneOut(a, 16, 6, 1e-2, sampleGram(y, 16, 5), 5, blocks, at);
    for (let i = 0; i < 16; i++) {
      const keep = Array.from({ length: 16 }, (_, r) => r).filter((r) => r !== i && !blocks[i].includes(r));
      const sub = new Float64Array(keep.length * 6);
      keep.forEach((r, o) => sub.set(a.subarray(r * 6, (r + 1) * 6), o * 6));
      const p = ridgeProjection(sub, keep.length, 6, 1e-2);
      let e = 0;
      for (let c = 0; c < 5; c++) {
        let pred = 0;
        for (let q = 0; q < 6; q++) keep.forEach((r, o) => (pred += at[i * 6 + q] * p[q * keep.length + o] * y[r * 5 + c]));
        e += (y[i * 5 + c] - pred) ** 2;
      }
      expect(errors[i]).toBeCloseTo(e / 5, 9);
    }
  });

  it('storage noise: every order and ridge scored as leave-one-out plus the shared 8-bit step of its coefficient ranges (the ranges from the fit of all lights)', () => {
    const lights = domeLights(24, 15);
    const a = ptmRows(lights);
    const cols = 40;
    const y = new Float64Array(24 * cols).map((_, k) => 0.5 + 0.4 * Math.sin(k * 0.37) * Math.cos(k * 0.011));
    const g = sampleGram(y, 24, cols);
    const choice = chooseTermFit(a, 24, 6, [1, 3, 6], g, cols, { y, columns: cols });
    expect(choice.tried).toHaveLength(3 * RIDGE_CANDIDATES.length);
    for (const tried of choice.tried) {
      const k = tried.terms;
      const ak = new Float64Array(24 * k);
      for (let i = 0; i < 24; i++) for (let q = 0; q < k; q++) ak[i * k + q] = a[i * 6 + q];
      // brute force: the coefficients P·Y of the fit on all lights, their widest range over 255 levels
      const p = ridgeProjection(ak, 24, k, tried.lambda);
      let widest = 0;
      for (let q = 0; q < k; q++) {
        let lo = Infinity;
        let hi = -Infinity;
        for (let c = 0; c < cols; c++) {
          let v = 0;
          for (let i = 0; i < 24; i++) v += p[q * 24 + i] * y[i * cols + c];
          lo = Math.min(lo, v);
          hi = Math.max(hi, v);
        }
        widest = Math.max(widest, hi - lo);
      }
      const errors = ridgeLeaveOneOut(ak, 24, k, tried.lambda, g, cols);
      for (let i = 0; i < 24; i++) {
        let w2 = 0;
        for (let q = 0; q < k; q++) w2 += ak[i * k + q] ** 2;
        errors[i] += (widest / 255) ** 2 * 0.25 * w2;
      }
      expect(tried.looPsnr).toBeCloseTo(meanPsnrOfErrors(errors), 8);
    }
  });

  it('the Gram matrix of every step-th sample column, read in place, is that of the columns copied out (bit for bit, with and without a curve)', () => {
    const n = 40;
    const columns = 3 * 5003;
    const y = new Float32Array(n * columns).map((_, k) => ((k * 7919) % 1000) / 1000);
    for (const curve of [undefined, srgbToLinear]) {
      const step = 3;
      const k = Math.ceil(columns / step);
      const copied = new Float64Array(n * k);
      for (let i = 0; i < n; i++) for (let j = 0; j < k; j++) copied[i * k + j] = curve ? curve(y[i * columns + j * step]) : y[i * columns + j * step];
      const strided = stridedSampleGram(y, n, columns, step, curve);
      expect(strided).not.toBeNull();
      expect(Array.from(strided!)).toEqual(Array.from(sampleGram(copied, n, k)));
    }
  });

  it('elevation blocks: the lowest and the highest third of the lights, each left out together and the only lights scored, as a brute-force refit', () => {
    // 15 lights at 15 distinct elevations (10°…80°), azimuths spread
    const lights = Array.from({ length: 15 }, (_, i) => fromAngles(10 + 5 * i, 137 * i));
    const held = elevationBlocks(lights, 6)!;
    const low = [0, 1, 2, 3, 4];
    const high = [10, 11, 12, 13, 14];
    expect([...held.scored!].sort((x, y) => x - y)).toEqual([...low, ...high]);
    for (const third of [low, high]) for (const i of third) expect([...held.blocks[i]].sort((x, y) => x - y)).toEqual(third.filter((j) => j !== i));
    for (let i = 5; i < 10; i++) expect(held.blocks[i]).toEqual([]);
    const a = ptmRows(lights);
    const y = new Float64Array(15 * 4).map((_, k) => Math.cos(k * 0.7) + 0.5);
    const g = sampleGram(y, 15, 4);
    const score = blockedLeaveOneOutPsnr(a, 15, 6, { terms: 6, lambda: 1e-3 }, g, 4, held.blocks, undefined, held.scored);
    const errors = held.scored!.map((i) => refitError(a, y, 15, 6, 4, 1e-3, i, held.blocks[i]));
    expect(score).toBeCloseTo(meanPsnrOfErrors(Float64Array.from(errors)), 8);
    // too few lights left to fit: no elevation blocks
    expect(elevationBlocks(lights.slice(0, 7), 6)).toBeNull();
    expect(elevationBlocks(lights.slice(0, 8), 6)).not.toBeNull();
    expect(elevationBlocks(lights.slice(0, 5), 1)).toBeNull();
  });

  it('lrgb leave-one-out: equals the rgb one where colour is albedo × luminance, and is worse where colour changes with the light', () => {
    const lights = domeLights(16, 15);
    const a = ptmRows(lights);
    const pixels = 5;
    const y = new Float64Array(16 * 3 * pixels);
    const albedo = [0.5, 0.3, 0.2];
    const shade = (l: Vec3, p: number): number => 0.2 + 0.5 * l[2] + 0.1 * p * l[0] + 0.05 * Math.sin(7 * l[1]);
    const fill = (tint: (l: Vec3, c: number) => number): void =>
      lights.forEach((l, i) => {
        for (let p = 0; p < pixels; p++) for (let c = 0; c < 3; c++) y[i * 3 * pixels + 3 * p + c] = albedo[c] * shade(l, p) * tint(l, c);
      });
    fill(() => 1);
    const grey = lrgbLeaveOneOutPsnr(a, 16, 6, { terms: 6, lambda: 1e-6 }, y, 3 * pixels);
    expect(grey.lrgb).toBeCloseTo(grey.rgb, 6);
    fill((l, c) => (c === 0 ? 1 + 0.8 * l[0] : 1)); // red highlight towards +x
    const tinted = lrgbLeaveOneOutPsnr(a, 16, 6, { terms: 6, lambda: 1e-6 }, y, 3 * pixels);
    expect(tinted.lrgb).toBeLessThan(tinted.rgb - 1);
  });
});

describe('encoder guards', () => {
  it('fits linear values mapped column by column as it fits a linear copy of the samples (the same fit, notes and basis)', () => {
    // display values as the encoder gathers them (float32 of k/255), more columns than the
    // choice reads (TERM_CHOICE_COLUMNS, STORAGE_COLUMNS, the lrgb penalty's pixels), so each strides
    const pixels = 12000;
    const band = Array.from({ length: 24 }, (_, i): Vec3 => {
      const el = ((20 + (i % 4) * 9) * Math.PI) / 180;
      const az = (i * 2 * Math.PI) / 24;
      return [Math.cos(el) * Math.cos(az), Math.cos(el) * Math.sin(az), Math.sin(el)];
    });
    let noted = 0;
    for (const lights of [domeLights(30, 15), band]) {
      const n = lights.length;
      const y = new Float32Array(n * 3 * pixels);
      for (let p = 0; p < pixels; p++) {
        const nx = 0.5 * Math.sin(p * 0.37);
        const ny = 0.5 * Math.cos(p * 0.71);
        const nz = Math.sqrt(1 - nx * nx - ny * ny);
        lights.forEach((l, i) => {
          // colour that changes with the light (channel c sharper), which lptm's albedo × luminance cannot hold
          const shade = Math.max(0, nx * l[0] + ny * l[1] + nz * l[2]);
          for (let c = 0; c < 3; c++) y[i * 3 * pixels + 3 * p + c] = Math.round(255 * Math.min(1, shade ** (1 + c + (p % 3)) * (0.5 + 0.1 * Math.sin(p)))) / 255;
        });
      }
      const copy = srgbToLinearAll(y);
      for (const [basis, planes] of [['ptm', 18], ['lptm', 9], ['hsh', 27]] as const) {
        const notes: string[][] = [[], []];
        // (exactBasis: a better basis is only suggested, its estimate and this one's in the note)
        const mapped = termFitWithNote(basis, planes, lights, { y, columns: 3 * pixels, curve: srgbToLinear }, (m) => notes[0].push(m), 'suggest');
        const whole = termFitWithNote(basis, planes, lights, { y: copy, columns: 3 * pixels }, (m) => notes[1].push(m), 'suggest');
        expect(notes[0]).toEqual(notes[1]);
        noted += notes[0].length;
        expect([mapped.basis, mapped.planes]).toEqual([whole.basis, whole.planes]);
        expect(Array.from(mapped.fit.projection)).toEqual(Array.from(whole.fit.projection));
      }
    }
    // (the guard had something to say: ridge, order or basis chosen from the samples)
    expect(noted).toBeGreaterThan(0);
  });

  it('refuses too few lights with a message naming the count, the need and the way out', async () => {
    await expect(encodeLights(domeLights(7, 20), 'hsh', 27)).rejects.toThrow(/7 lights is too few for --basis hsh with 27 planes \(needs at least 9\); use fewer planes or a lower-order basis/);
  });

  it('warns, between the terms and 1.5× the terms, that the fit is fragile', async () => {
    const { result } = await encodeLights(domeLights(12, 15), 'hsh', 27);
    expect(result.warnings.join('\n')).toMatch(/12 lights for --basis hsh with 27 planes \(9 unknowns per channel, fewer than 1.5× as many lights\)/);
  });

  it('names the unsampled part of the hemisphere for a one-quadrant stack', async () => {
    const lights = quadrantLights();
    expect(coverageGaps(lights).map((g) => g.message)).toEqual([
      'no light in the upper-left quadrant at any elevation',
      'no light in the lower-left quadrant at any elevation',
      'no light in the lower-right quadrant at any elevation',
    ]);
    const { result, dataset } = await encodeLights(lights, 'ptm', 18);
    expect(result.warnings.join('\n')).toMatch(/no light in the lower-left quadrant at any elevation/);
    expect(dataset.model.info.rti?.warnings?.join('\n')).toMatch(/unsampled/);
    expect(coverageGaps(domeLights(48, 10)).length).toBe(0);
    expect(coverageGaps(domeLights(48, 45)).map((g) => g.message)).toContain('no light in the lower-left quadrant below 40° elevation');
  });

  it('tells a ring (under 10° of elevation), a band (under 50°) and two rings (two such groups at least 10° apart) from a dome', () => {
    const ring16 = Array.from({ length: 16 }, (_, i) => fromAngles(30 + (i % 3), 22.5 * i));
    expect([isRing(ring16), isBand(ring16), twoRings(ring16)]).toEqual([true, true, null]);
    const band = Array.from({ length: 16 }, (_, i) => fromAngles(36 + (20 * i) / 15, 137 * i));
    expect([isRing(band), isBand(band), twoRings(band)]).toEqual([false, true, null]);
    const dome = domeLights(48, 10);
    expect([isRing(dome), isBand(dome), twoRings(dome)]).toEqual([false, false, null]);
    const two = [...Array.from({ length: 8 }, (_, i) => fromAngles(10, 45 * i)), ...Array.from({ length: 8 }, (_, i) => fromAngles(30 + (i % 2), 45 * i + 20))];
    const means = twoRings(two);
    expect(means?.[0]).toBeCloseTo(10, 6);
    expect(means?.[1]).toBeCloseTo(30.5, 6);
    // rings closer than 10°, or a group wider than a ring, are not two rings
    expect(twoRings([...two.slice(0, 8), ...two.slice(8).map((l, i) => fromAngles(18, 45 * i))])).toBeNull();
    expect(twoRings([...two.slice(0, 8), ...two.slice(8).map((l, i) => fromAngles(30 + 2 * i, 45 * i))])).toBeNull();
  });

  it('says where a band of elevations leaves lights to extrapolate: below its lowest light and above its highest', () => {
    // 16 lights at 36°–56°, spread around
    const band = Array.from({ length: 16 }, (_, i) => fromAngles(36 + (20 * i) / 15, 137 * i));
    const said = lightWarnings(band, 'ptm', 6).join('\n');
    expect(said).toMatch(/the lowest light is at 36° elevation; lower lights are extrapolated/);
    expect(said).toMatch(/the highest light is at 56° elevation; lights nearer the camera's axis are extrapolated/);
    // a full dome: neither
    expect(lightWarnings(domeLights(48, 10), 'ptm', 6).join('\n')).not.toMatch(/lowest light|highest light/);
  });

  it('regularizes an ill-conditioned system (all lights within 12° of one direction): held-out error near a well-spread reference', async () => {
    // lights in a small cone; held out: other lights in the same cone (interpolation)
    const cone = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11].map((k) => fromAngles(60 + 10 * Math.cos(k * 2.4), 30 + 14 * Math.sin(k * 2.4) * (k / 12)));
    const heldOut = [fromAngles(62, 28), fromAngles(57, 35), fromAngles(66, 31)];
    const { result, dataset } = await encodeLights(cone, 'hsh', 27);
    const text = result.warnings.join('\n');
    expect(text).toMatch(/ill-conditioned \(condition number [\d.]+e\+\d+\)/);
    const guarded = heldOutPsnr(dataset, heldOut);
    const reference = heldOutPsnr((await encodeLights(domeLights(48, 10), 'hsh', 27)).dataset, heldOut);
    // stated margin: within 3 dB of the 48-light dome fit at the same lights
    expect(guarded).toBeGreaterThan(reference - 3);
  });

  it('falls back to a lower order when the lights cannot support the one asked (hsh 16 terms, 18 lights)', async () => {
    const lights = domeLights(18, 10, 0.4);
    const heldOut = domeLights(12, 12, 1.234);
    const high = heldOutPsnr((await encodeLights(lights, 'hsh', 48)).dataset, heldOut);
    const lower = heldOutPsnr((await encodeLights(lights, 'hsh', 27)).dataset, heldOut);
    expect(high).toBeGreaterThan(lower - 0.5);
  });

  it('keeps pca (9 planes) within 0.5 dB of hsh (12 planes) at unseen lights with few lights: 6 over the dome, 8 in one quadrant', async () => {
    const heldOut = domeLights(24, 15, 1.234);
    const quadrant = domeLights(64, 10, 0.4).filter((l) => l[0] > 0 && l[1] > 0).slice(0, 8);
    for (const lights of [domeLights(6, 10, 0.4), quadrant]) {
      const pca = heldOutPsnr((await encodeLights(lights, 'pca', 9)).dataset, heldOut);
      const hsh = heldOutPsnr((await encodeLights(lights, 'hsh', 12)).dataset, heldOut);
      expect(pca).toBeGreaterThan(hsh - 0.5);
    }
  });

  it('writes hsh 12 planes instead of ptm where leave-one-out says it is clearly better (8 lights), and ptm with --exact-basis', async () => {
    const lights = domeLights(8, 10, 0.4);
    const heldOut = domeLights(24, 15, 1.234);
    const swapped = await encodeLights(lights, 'ptm', 18);
    expect(swapped.result.basis).toBe('hsh');
    expect(swapped.result.planes).toBe(12);
    expect(swapped.dataset.model.info.type).toBe('hsh');
    expect(swapped.result.warnings.join('\n')).toMatch(/--basis ptm with 18 planes: .*leave-one-out estimates --basis hsh --planes 12 [\d.]+ dB better.*writing that instead \(--exact-basis keeps ptm\)/);
    const exact = await encodeLights(lights, 'ptm', 18, true);
    expect(exact.result.basis).toBe('ptm');
    expect(exact.dataset.model.info.type).toBe('ptm');
    expect(exact.result.warnings.join('\n')).toMatch(/consider it/);
    // the swap pays on unseen lights (the stated margin: at least 1 dB here)
    expect(heldOutPsnr(swapped.dataset, heldOut)).toBeGreaterThan(heldOutPsnr(exact.dataset, heldOut) + 1);
  });

  it('on one quadrant of lights, writes hsh 12 planes for ptm and lptm whatever leave-one-out says, which extrapolates better; ptm with --exact-basis', async () => {
    const lights = quadrantLights();
    const heldOut = domeLights(24, 15, 1.234);
    for (const basis of ['ptm', 'lptm'] as const) {
      const planes = basis === 'ptm' ? 18 : 9;
      const swapped = await encodeLights(lights, basis, planes);
      expect([swapped.result.basis, swapped.result.planes]).toEqual(['hsh', 12]);
      expect(swapped.result.warnings.join('\n')).toMatch(
        new RegExp(`--basis ${basis} with ${planes} planes: the lights leave 3 of the 4 quadrants unsampled at every elevation.*writing --basis hsh --planes 12 instead \\(--exact-basis keeps ${basis}\\)`),
      );
      const exact = await encodeLights(lights, basis, planes, true);
      expect(exact.result.basis).toBe(basis);
      expect(exact.result.warnings.join('\n')).toMatch(/consider --basis hsh --planes 12/);
      expect(heldOut.length).toBe(24);
      expect(heldOutPsnr(swapped.dataset, heldOut)).toBeGreaterThan(heldOutPsnr(exact.dataset, heldOut) + 1);
    }
  });

  it('on one quadrant or one half of the lights, writes hsh 12 planes for hsh 27 and 48 (its first 4 terms); with --exact-basis keeps them and suggests it', async () => {
    const quadrant = quadrantLights();
    const half = [15, 35, 55, 75].flatMap((e) => [-80, -50, -20, 10, 40, 70].map((a) => fromAngles(e, a)));
    const heldOut = domeLights(24, 15, 1.234);
    for (const [lights, planes, empty] of [
      [quadrant, 27, 3],
      [half, 48, 2],
    ] as const) {
      const swapped = await encodeLights([...lights], 'hsh', planes);
      expect([swapped.result.basis, swapped.result.planes]).toEqual(['hsh', 12]);
      expect(swapped.result.warnings.join('\n')).toMatch(
        new RegExp(`--basis hsh with ${planes} planes: the lights leave ${empty} of the 4 quadrants unsampled at every elevation.*writing --basis hsh --planes 12 instead \\(--exact-basis keeps hsh\\)`),
      );
      const exact = await encodeLights([...lights], 'hsh', planes, true);
      expect([exact.result.basis, exact.result.planes]).toEqual(['hsh', planes]);
      expect(exact.result.warnings.join('\n')).toMatch(/consider --basis hsh --planes 12/);
      // the bar of issue 5 compares a basis with its lower orders: what is written is hsh's first order;
      // on this smooth scene the higher orders extrapolate about as well (within 1 dB either way)
      expect(Math.abs(heldOutPsnr(swapped.dataset, heldOut) - heldOutPsnr(exact.dataset, heldOut))).toBeLessThan(1);
    }
  });

  it('records no held-out estimate where the guard wrote another basis or order than the one the estimate measured', async () => {
    const quadrant = quadrantLights();
    const dir = await makeTempDir('rti-stability-');
    const { lp } = await writeSampleCapture(path.join(dir, 'capture'), { width: SIZE, height: SIZE, seed: SEED, lights: quadrant, format: 'png' });
    for (const [basis, planes] of [['hsh', 27], ['ptm', 18]] as const) {
      const swapped = await encodeStack({ input: lp, output: path.join(dir, `out-${basis}`), basis, planes, threads: 1 });
      expect([swapped.basis, swapped.planes]).toEqual(['hsh', 12]);
      expect(swapped.estimatedPsnr).toBeUndefined();
      const kept = await encodeStack({ input: lp, output: path.join(dir, `exact-${basis}`), basis, planes, threads: 1, exactBasis: true });
      expect([kept.basis, kept.planes]).toEqual([basis, planes]);
      expect(kept.estimatedPsnr).toBeGreaterThan(10);
    }
  });

  it('keeps a stack large enough to stream whole where the layout calls for the other basis (one quadrant for ptm, a ring for hsh 27), and swaps it', async () => {
    const quadrant = quadrantLights();
    const ring = ringLights(16, 20);
    for (const [lights, basis, planes, written] of [
      [quadrant, 'ptm', 18, 'hsh'],
      [quadrant, 'hsh', 27, 'hsh'],
      [ring, 'hsh', 27, 'ptm'],
    ] as const) {
      const dir = await makeTempDir('rti-stability-');
      const { lp } = await writeSampleCapture(path.join(dir, 'capture'), { width: SIZE, height: SIZE, seed: SEED, lights: [...lights], format: 'png' });
      const r = await encodeStack({ input: lp, output: path.join(dir, 'out'), basis, planes, quality: 95, colorProfile: 'sRGB', threads: 1, streamAboveBytes: 0 });
      expect([r.basis, r.planes]).toEqual([written, written === 'hsh' ? 12 : 18]);
    }
  });

  it('with one quadrant unsampled, scores ptm against hsh 12 planes with neighbour blocks, and what it writes stays within 1.5 dB of ptm on unseen lights', async () => {
    const lights = [15, 35, 55, 75].flatMap((e) => [100, 150, 200, 250, 300, 340].map((a) => fromAngles(e, a)));
    const heldOut = domeLights(24, 15, 1.234);
    const swapped = await encodeLights(lights, 'ptm', 18);
    expect(swapped.result.basis).toBe('hsh');
    expect(swapped.result.warnings.join('\n')).toMatch(/leave-one-out \(each light with its neighbours within \d+°, [\d.]+ on average, as the lights leave parts of the hemisphere unsampled\) estimates --basis hsh --planes 12/);
    // here the swap costs about 1.2 dB: blocked leave-one-out, which leaves out ~10 of the
    // 24 lights with each, overstates what ptm loses beyond the lights when only a quarter
    // of the azimuths is missing (in the stability study blocking still misses the bar
    // less often than plain leave-one-out: 12 of 301 encodes against 15)
    const exact = await encodeLights(lights, 'ptm', 18, true);
    expect(heldOutPsnr(swapped.dataset, heldOut)).toBeGreaterThan(heldOutPsnr(exact.dataset, heldOut) - 1.5);
  });

  it('ptm swaps at the smaller margin where the lights leave parts of the hemisphere unsampled', () => {
    expect(switchMargin('ptm')).toBe(SWITCH_MARGIN_DB);
    expect(switchMargin('ptm', true)).toBe(GAP_SWITCH_MARGIN_DB);
    expect(GAP_SWITCH_MARGIN_DB).toBeLessThan(SWITCH_MARGIN_DB);
    expect(switchMargin('hsh', true)).toBe(SWITCH_MARGIN_DB);
    expect(switchMargin('lptm')).toBe(LPTM_SWITCH_MARGIN_DB);
  });

  const realrti = path.join(SHARED_DATA, 'realrti', 'item3', 'dirs.lp');
  const haveItem3 = existsSync(realrti);
  if (!haveItem3) console.log(`SKIPPED item3 gap-margin case: ${realrti} not found`);
  it.skipIf(!haveItem3)('item3 with a quarter of its lights (two quadrants unsampled below 40°): ptm is written as hsh 12 planes, which holds the held-out photos better', async () => {
    const dir = await makeTempDir('rti-gap-margin-');
    const c = (await realCases('item3', realrti, dir, false)).find((k) => k.condition === 'light count' && k.level.startsWith('1/4'))!;
    const score = async (exactBasis: boolean): Promise<{ basis: string; said: string; psnr: number }> => {
      const output = path.join(dir, `out-${exactBasis}`);
      const r = await encodeStack({ input: c.lp, output, basis: 'ptm', planes: 18, quality: 90, colorProfile: 'sRGB', threads: 1, exactBasis });
      const ds = await loadDataset(output);
      return { basis: r.basis, said: r.warnings.join('\n'), psnr: studyPsnr(ds.model, ds.planes, c.heldOut) };
    };
    const swapped = await score(false);
    const gain = Number(/estimates --basis hsh --planes 12 ([\d.]+) dB better/.exec(swapped.said)?.[1]);
    // a gain the plain margin would not have acted on
    expect(gain).toBeGreaterThanOrEqual(GAP_SWITCH_MARGIN_DB);
    expect(gain).toBeLessThan(SWITCH_MARGIN_DB);
    expect(swapped.basis).toBe('hsh');
    const exact = await score(true);
    expect(exact.basis).toBe('ptm');
    expect(swapped.psnr).toBeGreaterThan(exact.psnr + 1);
  }, 120_000);

  const haveBands = existsSync(path.join(SHARED_DATA, 'realrti', 'item9', 'dirs.lp')) && existsSync(path.join(SHARED_DATA, 'realrti', 'item1', 'dirs.lp'));
  if (!haveBands) console.log(`SKIPPED band-of-elevations cases: realrti item1/item9 not found under ${SHARED_DATA}`);
  it.skipIf(!haveBands)('on a band of elevations (the lights within 10° of the median), weighs ptm against hsh 12 planes by how they extrapolate in elevation: item9 is written as hsh 12 planes (better on its held-out photos), item1 keeps ptm (better there)', async () => {
    const dir = await makeTempDir('rti-band-');
    const run = async (item: string, exactBasis: boolean, streamAboveBytes?: number): Promise<{ basis: string; said: string; psnr: number; stages: Set<string> }> => {
      const c = (await realCases(item, path.join(SHARED_DATA, 'realrti', item, 'dirs.lp'), dir, false)).find((k) => k.level.startsWith('ring'))!;
      const output = path.join(dir, `out-${item}-${exactBasis}-${streamAboveBytes ?? "default"}`);
      const stages = new Set<string>();
      const r = await encodeStack({ input: c.lp, output, basis: 'ptm', planes: 18, quality: 90, colorProfile: 'sRGB', threads: 1, exactBasis, streamAboveBytes, onProgress: (p) => stages.add(p.stage) });
      const ds = await loadDataset(output);
      return { basis: r.basis, said: r.warnings.join('\n'), psnr: studyPsnr(ds.model, ds.planes, c.heldOut), stages };
    };
    const item9 = await run('item9', false);
    expect(item9.basis).toBe('hsh');
    expect(item9.stages.has('sample')).toBe(false);
    // a stack large enough to stream is sampled first on a band (each image decoded and
    // dropped), so that the guard sees every image's samples, then streams with its choice
    const streamed = await run('item9', false, 0);
    expect(streamed.basis).toBe('hsh');
    expect(streamed.stages.has('sample')).toBe(true);
    expect(Math.abs(streamed.psnr - item9.psnr)).toBeLessThan(0.05);
    expect(item9.said).toMatch(/cross-validation over elevation \(the lowest and the highest third of the lights left out in turn, as they span only \d+° of elevation\) estimates --basis hsh --planes 12 [\d.]+ dB better.*writing that instead/);
    const item9Exact = await run('item9', true);
    expect(item9Exact.basis).toBe('ptm');
    expect(item9.psnr).toBeGreaterThan(item9Exact.psnr + 1);
    // leave-one-out around item1's band preferred hsh 12 planes by more than the 1 dB margin, and it is worse on held-out photos
    const item1 = await run('item1', false);
    expect(item1.basis).toBe('ptm');
  }, 180_000);

  if (!haveItem3) console.log(`SKIPPED hsh band cases: ${realrti} not found`);
  it.skipIf(!haveItem3)('writes hsh 27 as hsh 12 planes on a band of low lights, whose higher orders extrapolate badly upwards (by cross-validation over elevation), and keeps hsh 27 on a band around the median, where they hold', async () => {
    const dir = await makeTempDir('rti-hband-');
    const cases = await realCases('item3', realrti, dir, false);
    const all = cases.find((k) => k.level.startsWith('all'))!;
    const train = (await readCapture(all.lp, {})).images.map((im) => ({ name: im.file, light: im.light }));
    const el = train.map((t) => elevationDegrees(t.light));
    const sorted = [...el].sort((a, b) => a - b);
    const median = sorted[Math.floor(sorted.length / 2)];
    const run = async (name: string, subset: typeof train, exactBasis: boolean): Promise<{ planes: number; said: string; psnr: number }> => {
      const lp = await writeLightFile(path.join(path.dirname(all.lp), `${name}.lp`), subset);
      const output = path.join(dir, `out-${name}-${exactBasis}`);
      const r = await encodeStack({ input: lp, output, basis: 'hsh', planes: 27, quality: 90, colorProfile: 'sRGB', threads: 1, exactBasis });
      const ds = await loadDataset(output);
      return { planes: r.planes, said: r.warnings.join('\n'), psnr: studyPsnr(ds.model, ds.planes, all.heldOut) };
    };
    const low = train.filter((_, i) => el[i] <= sorted[Math.floor(sorted.length * 0.4)]);
    const capped = await run('low', low, false);
    expect(capped.planes).toBe(12);
    expect(capped.said).toMatch(/cross-validation over elevation .* estimates its first 4 terms \(--planes 12\) [\d.]+ dB better.*writing that instead/);
    const asked = await run('low', low, true);
    expect(asked.planes).toBe(27);
    expect(capped.psnr).toBeGreaterThan(asked.psnr + 1);
    // within 15° of the median elevation the higher orders hold (2 dB and more better than hsh 12 on held-out photos): kept
    const middle = await run('middle', train.filter((_, i) => Math.abs(el[i] - median) <= 15), false);
    expect(middle.planes).toBe(27);
  }, 120_000);

  it('writes lptm as hsh 12 planes unless leave-one-out finds lptm 0.5 dB better: where hsh 12 is estimated better, and where it is estimated a little worse', async () => {
    const heldOut = domeLights(24, 15, 1.234);
    // 16 lights: hsh 12 estimated better (as ptm would only be suggested it: under SWITCH_MARGIN_DB), and it pays
    const swapped = await encodeLights(domeLights(16, 15), 'lptm', 9);
    const said = swapped.result.warnings.join('\n');
    const gain = Number(/estimates --basis hsh --planes 12 ([\d.]+) dB better/.exec(said)?.[1]);
    expect(gain).toBeGreaterThan(0);
    expect(gain).toBeLessThan(SWITCH_MARGIN_DB);
    expect(said).toMatch(/writing that instead \(--exact-basis keeps lptm\)/);
    expect(swapped.result.basis).toBe('hsh');
    const exact = await encodeLights(domeLights(16, 15), 'lptm', 9, true);
    expect(exact.result.basis).toBe('lptm');
    expect(heldOutPsnr(swapped.dataset, heldOut)).toBeGreaterThan(heldOutPsnr(exact.dataset, heldOut));
    // 32 lights: hsh 12 estimated a little worse, within LPTM_SWITCH_MARGIN_DB: still written
    const near = await encodeLights(domeLights(32, 15), 'lptm', 9);
    const nearSaid = near.result.warnings.join('\n');
    const worse = Number(/estimates --basis hsh --planes 12 ([\d.]+) dB worse on unseen lights, within the 0\.5 dB that lptm must win by/.exec(nearSaid)?.[1]);
    expect(worse).toBeGreaterThan(0);
    expect(worse).toBeLessThan(-LPTM_SWITCH_MARGIN_DB);
    expect(near.result.basis).toBe('hsh');
    const nearExact = await encodeLights(domeLights(32, 15), 'lptm', 9, true);
    // (on these unseen lights hsh 12 is in fact 0.07 dB better: the swap costs less than the estimate said)
    expect(heldOutPsnr(near.dataset, heldOut)).toBeGreaterThan(heldOutPsnr(nearExact.dataset, heldOut) - 0.25);
  });

  it('keeps lptm where leave-one-out finds it 0.5 dB better than hsh 12 planes, and there it stays within 0.5 dB of hsh 12 on unseen lights', async () => {
    const heldOut = domeLights(24, 15, 1.234);
    const kept = await encodeLights(domeLights(32, 30), 'lptm', 9);
    expect(kept.result.basis).toBe('lptm');
    expect(kept.result.warnings.join('\n')).not.toMatch(/--basis hsh --planes 12/);
    const hsh = await encodeLights(domeLights(32, 30), 'hsh', 12);
    // (0.22 dB under it here: within the stability bar's 0.5 dB)
    expect(heldOutPsnr(kept.dataset, heldOut)).toBeGreaterThan(heldOutPsnr(hsh.dataset, heldOut) - 0.5);
  });

  it('writes pca as hsh 12 planes where its kernel choice keeps the 4-term trend alone (few lights), which does at least as well on unseen lights; pca with --exact-basis, which suggests it', async () => {
    const heldOut = domeLights(24, 15, 1.234);
    for (const n of [6, 8]) {
      const lights = domeLights(n, 10, 0.4);
      const swapped = await encodeLights(lights, 'pca', 9);
      expect([swapped.result.basis, swapped.result.planes], `${n} lights`).toEqual(['hsh', 12]);
      expect(swapped.result.warnings.join('\n')).toMatch(/pca: with these \d+ lights leave-one-out keeps no kernel over the grid's 4-term HSH trend.*writing that instead \(--exact-basis keeps pca\)/);
      const exact = await encodeLights(lights, 'pca', 9, true);
      expect(exact.result.basis).toBe('pca');
      expect(exact.result.warnings.join('\n')).toMatch(/4-term HSH trend.*consider it/);
      expect(heldOutPsnr(swapped.dataset, heldOut), `${n} lights`).toBeGreaterThan(heldOutPsnr(exact.dataset, heldOut) - 0.05);
    }
    // with lights enough for a kernel, pca stays pca
    const dome = await encodeLights(domeLights(32, 10, 0.4), 'pca', 9);
    expect(dome.result.basis).toBe('pca');
  }, 60_000);

  it('writes ptm for hsh 27/48 on a ring of lights at one elevation, which ptm holds better at other elevations; hsh with --exact-basis', async () => {
    const heldOut = domeLights(24, 15, 1.234);
    // (12 lights hold hsh 27 to its first 4 terms, which ptm beats; 16 lights give hsh 48 6 terms, which ptm matches)
    for (const [planes, count, margin] of [
      [27, 12, 0.5],
      [48, 16, -0.5],
    ]) {
      const ring = ringLights(count, 20);
      const swapped = await encodeLights(ring, 'hsh', planes);
      expect([swapped.result.basis, swapped.result.planes]).toEqual(['ptm', 18]);
      expect(swapped.dataset.model.info.type).toBe('ptm');
      expect(swapped.result.warnings.join('\n')).toMatch(new RegExp(`--basis hsh with ${planes} planes: the ${count} lights lie within 0\\.0° of elevation \\(a ring\\).*writing --basis ptm --planes 18 instead \\(--exact-basis keeps hsh\\)`));
      // only the basis written is fitted and reported: no note on the hsh fit that was not made
      expect(swapped.result.warnings.filter((w) => w.startsWith(`--basis hsh with ${planes} planes`) && !/a ring/.test(w))).toEqual([]);
      const exactSaid = (await encodeLights(ring, 'hsh', planes, true)).result.warnings;
      expect(exactSaid.some((w) => w.startsWith(`--basis hsh with ${planes} planes`) && !/a ring/.test(w))).toBe(true);
      const exact = await encodeLights(ring, 'hsh', planes, true);
      expect(exact.result.basis).toBe('hsh');
      expect(exact.result.warnings.join('\n')).toMatch(/a ring.*consider --basis ptm --planes 18/);
      expect(heldOutPsnr(swapped.dataset, heldOut)).toBeGreaterThan(heldOutPsnr(exact.dataset, heldOut) + margin);
    }
    // lights spread over elevations keep hsh
    const { result } = await encodeLights(domeLights(16, 15), 'hsh', 27);
    expect(result.basis).toBe('hsh');
    expect(result.warnings.join('\n')).not.toMatch(/a ring/);
  });

  it('on lights at two elevations (10° and 30°), fits hsh 27/48 as the 6 terms the lights determine, says so, and writes no ptm for it (unseen lights within 0.5 dB of hsh 12 planes); writes ptm/lptm as hsh 12 planes', async () => {
    // two rings cannot separate HSH's three terms of m = 0 (condition number ~1e10): the full
    // 9 terms held these unseen lights 5.5 dB under hsh 12 planes in the stability study
    const lights = [...ringLights(16, 10), ...ringLights(16, 30).map((l) => fromAngles(elevationDegrees(l), (Math.atan2(l[1], l[0]) * 180) / Math.PI + 11.25))];
    const heldOut = domeLights(24, 15, 1.234);
    const hsh12 = heldOutPsnr((await encodeLights(lights, 'hsh', 12)).dataset, heldOut);
    for (const planes of [27, 48]) {
      const { result, dataset } = await encodeLights(lights, 'hsh', planes);
      expect([result.basis, result.planes]).toEqual(['hsh', planes]);
      const said = result.warnings.join('\n');
      expect(said).toMatch(new RegExp(`--basis hsh with ${planes} planes: the lights lie at too few elevations to determine all ${planes / 3} terms; fitting at most 6 of the ${planes / 3} terms \\(orders 0–1 and the two sectoral terms of order 2\\) \\(the planes of terms 6, 7, 8(, 10, 11, 12, 13, 14, 15, 16)? left zero\\)`));
      expect(said).not.toMatch(/--basis ptm --planes 18/);
      // the planes of H₂^0 and H₂^±1 (terms 6–8, 1-based) carry nothing
      for (const t of [5, 6, 7]) expect(dataset.planes[t].every((v, i) => v === dataset.planes[t][i % 3]), `term ${t + 1}`).toBe(true);
      expect(heldOutPsnr(dataset, heldOut), `hsh ${planes}`).toBeGreaterThan(hsh12 - 0.5);
    }
    // ptm and lptm are written as hsh 12 planes there (TWO_RINGS_GAP_DEGREES), which hold these lights better; --exact-basis keeps them
    for (const [basis, planes] of [['ptm', 18], ['lptm', 9]] as const) {
      const swapped = await encodeLights(lights, basis, planes);
      expect([swapped.result.basis, swapped.result.planes]).toEqual(['hsh', 12]);
      expect(swapped.result.warnings.join('\n')).toMatch(new RegExp(`--basis ${basis} with ${planes} planes: the 32 lights lie at two elevations \\(10° and 30°\\).*writing --basis hsh --planes 12 instead \\(--exact-basis keeps ${basis}\\)`));
      const exact = await encodeLights(lights, basis, planes, true);
      expect(exact.result.basis).toBe(basis);
      expect(heldOutPsnr(swapped.dataset, heldOut), basis).toBeGreaterThan(heldOutPsnr(exact.dataset, heldOut) + 1);
    }
    // one ring, or lights spread over elevations: no such swap
    for (const spread of [ringLights(16, 30), domeLights(32, 10)]) expect((await encodeLights(spread, 'ptm', 18)).result.warnings.join('\n')).not.toMatch(/two elevations/);
  }, 60_000);

  it('on a band of elevations, takes hsh\'s terms in fit order and goes no lower than its 6 (first 4 and sectoral of order 2) where the lights carry 9; fewer lights keep the cap at 4', () => {
    expect(fitColumns('hsh', 9)).toEqual([0, 1, 2, 3, 4, 8, 5, 6, 7]);
    expect(fitColumns('hsh', 16)).toEqual([0, 1, 2, 3, 4, 8, 5, 6, 7, 9, 10, 11, 12, 13, 14, 15]);
    expect(fitColumns('hsh', 4)).toEqual([0, 1, 2, 3]);
    expect(fitColumns('ptm', 6)).toEqual([0, 1, 2, 3, 4, 5]);
    const band = domeLights(24, 36).filter((l) => elevationDegrees(l) <= 60);
    const n = band.length;
    expect(n).toBeGreaterThanOrEqual(14);
    const a = fitDesign(band, 'hsh', 9);
    const natural = designMatrix(band, 'hsh', 9);
    for (let i = 0; i < n; i++) expect([5, 6, 7, 8].map((j) => a[i * 9 + j])).toEqual([8, 5, 6, 7].map((j) => natural[i * 9 + j]));
    expect(termOrders('hsh', 9, n, true, a)).toEqual([6, 9]);
    expect(termOrders('hsh', 16, 24, true, fitDesign(domeLights(24, 36), 'hsh', 16))).toEqual([6, 9, 16]);
    expect(termOrders('hsh', 9, n, false, a)).toEqual([1, 4, 9]);
    expect(termOrders('hsh', 9, 11, true, a)).toEqual([1, 4, 9]);
    expect(termOrders('ptm', 6, n, true, fitDesign(band, 'ptm', 6))).toEqual([1, 3, 6]);
    // lights at two elevations: 9 terms are not determined (UNDETERMINED_CONDITION), 6 are
    const two = [...ringLights(8, 10), ...ringLights(8, 30)];
    const a2 = fitDesign(two, 'hsh', 9);
    expect(designCondition(a2, 16, 9)).toBeGreaterThan(UNDETERMINED_CONDITION);
    expect(termOrders('hsh', 9, 16, true, a2)).toEqual([6]);
    // the projection of 6 terms in fit order lands in the terms' own rows, the others zero
    const p6 = choiceProjection(a, n, 9, 6, 0.01, fitColumns('hsh', 9));
    const direct = ridgeProjection(leadingColumns(a, n, 9, 6), n, 6, 0.01);
    for (const [row, term] of [0, 1, 2, 3, 4, 8].entries()) expect(Array.from(p6.subarray(term * n, (term + 1) * n))).toEqual(Array.from(direct.subarray(row * n, (row + 1) * n)));
    for (const term of [5, 6, 7]) expect(p6.subarray(term * n, (term + 1) * n).every((v) => v === 0)).toBe(true);
  });

  it('on a ring of lights at one elevation, keeps ptm and weighs no hsh 12 planes against ptm or lptm (HSH cannot determine its elevation term there)', async () => {
    // 12 lights at 20°: leave-one-out around the ring prefers hsh 12 planes by about 4 dB,
    // and at other elevations it is about 1 dB worse than ptm (4 dB before both fitted the
    // ring's undetermined change with elevation as none: zonalCentring)
    const ring = ringLights(12, 20);
    const heldOut = domeLights(24, 15, 1.234);
    const hsh = await encodeLights(ring, 'hsh', 12);
    for (const [basis, planes] of [['ptm', 18], ['lptm', 9]] as const) {
      const written = await encodeLights(ring, basis, planes, basis === 'lptm');
      expect([written.result.basis, written.result.planes]).toEqual([basis, planes]);
      expect(written.result.warnings.join('\n')).not.toMatch(/--basis hsh --planes 12/);
      expect(heldOutPsnr(written.dataset, heldOut)).toBeGreaterThan(heldOutPsnr(hsh.dataset, heldOut) + 0.5);
    }
  });

  it('on a ring of lights, fits the change with elevation the lights leave undetermined as none (hsh below 30°) or as a matte surface brightens (ptm), where the ridge would darken the image towards the pole', () => {
    const grey = (lights: Vec3[], basis: 'ptm' | 'hsh', terms: number, centred: boolean, linear = false): number => {
      // a uniform grey (1 at every light) fitted with the smallest ridge, evaluated at the pole
      const n = lights.length;
      const a = centred ? fitDesign(lights, basis, terms, linear) : designMatrix(lights, basis, terms);
      const columns = fitColumns(basis, terms);
      const p = centred ? choiceProjection(a, n, terms, terms, RIDGE_CANDIDATES[0], columns, zonalCentring(lights, basis, terms, linear)) : ridgeProjection(a, n, terms, RIDGE_CANDIDATES[0]);
      const pole = designMatrix([[0, 0, 1]], basis, terms);
      let v = 0;
      for (let r = 0; r < terms; r++) for (let i = 0; i < n; i++) v += p[r * n + i] * pole[r];
      return v;
    };
    const ring20 = ringLights(16, 20);
    expect(zonalCentring(ring20, 'ptm', 6)).not.toBeNull();
    expect(zonalCentring(ring20, 'hsh', 4)).not.toBeNull();
    expect(zonalCentring(ring20, 'hsh', 9)).not.toBeNull();
    // the smallest coefficients: PTM's constant split between 1 and x² + y² (0.72 of it at the pole), HSH's nearly black
    expect(grey(ring20, 'ptm', 6, false)).toBeLessThan(0.75);
    expect(grey(ring20, 'hsh', 4, false)).toBeLessThan(0.1);
    for (const [basis, terms] of [['hsh', 4], ['hsh', 9]] as const) expect(grey(ring20, basis, terms, true)).toBeCloseTo(1, 4);
    // ptm: as a matte surface under a light at the pole, 1 / sin 20° times as bright in linear values, to the 1/2.2 in display values
    const z0 = Math.sin((20 * Math.PI) / 180);
    expect(grey(ring20, 'ptm', 6, true, true)).toBeCloseTo(1 / z0, 3);
    expect(grey(ring20, 'ptm', 6, true)).toBeCloseTo(Math.pow(1 / z0, 1 / 2.2), 3);
    // hsh above 30°: its smallest coefficients brighten the image towards the pole, and stay
    const ring45 = ringLights(16, 45);
    expect(zonalCentring(ring45, 'hsh', 4)).toBeNull();
    expect(grey(ring45, 'hsh', 4, false)).toBeGreaterThan(1.2);
    expect(zonalCentring(ring45, 'ptm', 6)).not.toBeNull();
    // lights spread over elevations, or a band, are fitted as they are
    expect(zonalCentring(domeLights(24, 10), 'ptm', 6)).toBeNull();
    expect(zonalCentring(Array.from({ length: 16 }, (_, i) => fromAngles(20 + (20 * i) / 15, 137 * i)), 'hsh', 4)).toBeNull();
    // the centred fit spans the same functions: on the ring's own lights it fits a capture as the plain one does
    const n = ring20.length;
    const y = Float64Array.from({ length: n }, (_, i) => 0.4 + 0.2 * Math.cos((2 * Math.PI * i) / n) + 0.1 * Math.sin((4 * Math.PI * i) / n));
    const fitted = (p: Float64Array): number[] => {
      const a = designMatrix(ring20, 'ptm', 6);
      return Array.from({ length: n }, (_, i) => {
        let v = 0;
        for (let r = 0; r < 6; r++) for (let j = 0; j < n; j++) v += a[i * 6 + r] * p[r * n + j] * y[j];
        return v;
      });
    };
    const plain = fitted(ridgeProjection(designMatrix(ring20, 'ptm', 6), n, 6, RIDGE_CANDIDATES[0]));
    const centred = fitted(choiceProjection(fitDesign(ring20, 'ptm', 6), n, 6, 6, RIDGE_CANDIDATES[0], fitColumns('ptm', 6), zonalCentring(ring20, 'ptm', 6)));
    centred.forEach((v, i) => expect(v).toBeCloseTo(plain[i], 5));
    centred.forEach((v, i) => expect(v).toBeCloseTo(y[i], 5));
  });

  it('fits ptm on a ring of lights (20°–60°) to brighten towards the pole as a matte surface does: closer to the scene at unseen lights than the same fit held flat in elevation', () => {
    const heldOut = domeLights(24, 15, 1.234);
    const pixels = SIZE * SIZE * 3;
    const truth = heldOut.map((l) => renderSyntheticImage(scene, l));
    for (const elevation of [20, 40, 60]) {
      const ring = ringLights(16, elevation);
      const n = ring.length;
      const images = ring.map((l) => renderSyntheticImage(scene, l));
      const centring = zonalCentring(ring, 'ptm', 6)!;
      expect(centring.lift).toBeDefined();
      const flat = Object.assign(Float64Array.from(centring), { lift: undefined });
      const held = designMatrix(heldOut, 'ptm', 6);
      const score = (c: typeof centring): number => {
        // (fitDesign's constant column holds the lift; the flat fit takes the design centred alone; ptm's fit order is its own)
        const a = c.lift ? fitDesign(ring, 'ptm', 6) : centreColumns(designMatrix(ring, 'ptm', 6), n, 6, c);
        const p = choiceProjection(a, n, 6, 6, RIDGE_CANDIDATES[0], fitColumns('ptm', 6), c);
        let total = 0;
        heldOut.forEach((_, h) => {
          const out = new Uint8Array(pixels);
          for (let k = 0; k < pixels; k++) {
            let v = 0;
            for (let r = 0; r < 6; r++) {
              let coefficient = 0;
              for (let i = 0; i < n; i++) coefficient += p[r * n + i] * images[i][k];
              v += held[h * 6 + r] * coefficient;
            }
            out[k] = Math.max(0, Math.min(255, Math.round(v)));
          }
          total += psnr(out, truth[h]);
        });
        return total / heldOut.length;
      };
      expect(score(centring), `${elevation}°`).toBeGreaterThan(score(flat) + 0.1);
    }
  });

  it('on a ring of lights at 20°, renders the image towards the pole no darker than on the ring, ptm 2 dB better than hsh 12 planes at unseen lights, and pca 9 planes within 1.5 dB of hsh 12 at 15°', async () => {
    const ring = ringLights(16, 20);
    const heldOut = domeLights(24, 15, 1.234);
    const mean = (ds: Awaited<ReturnType<typeof loadDataset>>, l: Vec3): number => renderImage(ds.model, ds.planes, l).reduce((x, v) => x + v, 0);
    const truthMean = (l: Vec3): number => renderSyntheticImage(scene, l).reduce((x, v) => x + v, 0) / 255;
    // the lit scene itself is brighter at the pole than under the ring
    expect(truthMean([0, 0, 1])).toBeGreaterThan(truthMean(ring[0]));
    const ptm = await encodeLights(ring, 'ptm', 18);
    const hsh = await encodeLights(ring, 'hsh', 12);
    for (const [{ dataset, result }, how] of [[ptm, 'brightening towards the pole as a matte surface does'], [hsh, 'doing neither']] as const) {
      expect(mean(dataset, [0, 0, 1])).toBeGreaterThan(0.98 * mean(dataset, ring[0]));
      expect(result.warnings.join('\n')).toContain(`the 16 lights lie within 0.0° of elevation (a ring), which cannot show whether the image brightens or darkens as the light rises or falls; fitted as ${how}`);
    }
    // ptm, brightening as a matte surface does, is the better of the two there (hsh 27/48 on a ring are written as ptm: encoder/fits.ts layoutSwap)
    expect(heldOutPsnr(ptm.dataset, heldOut)).toBeGreaterThan(heldOutPsnr(hsh.dataset, heldOut) + 2);
    // pca's HSH trend is centred as hsh 12's terms are (it had chosen the 4-term trend and gone dark towards the pole at 15°)
    const ring15 = ringLights(16, 15);
    const [pca15, hsh15] = [await encodeLights(ring15, 'pca', 9), await encodeLights(ring15, 'hsh', 12)];
    expect(heldOutPsnr(pca15.dataset, heldOut)).toBeGreaterThan(heldOutPsnr(hsh15.dataset, heldOut) - 1.5);
    // above 30° hsh keeps its own smallest coefficients, and says nothing of it
    expect((await encodeLights(ringLights(16, 45), 'hsh', 12)).result.warnings.join('\n')).not.toMatch(/fitted as doing neither/);
  });

  it('writes ptm 18 for lptm on a ring of lights (hsh 12 cannot stand in there), which does better at unseen lights; lptm with --exact-basis, which suggests it', async () => {
    const heldOut = domeLights(24, 15, 1.234);
    for (const elevation of [20, 70]) {
      const ring = ringLights(16, elevation);
      const swapped = await encodeLights(ring, 'lptm', 9);
      expect([swapped.result.basis, swapped.result.planes]).toEqual(['ptm', 18]);
      expect(swapped.dataset.model.info.colorspace).toBe('rgb');
      expect(swapped.result.warnings.join('\n')).toMatch(/--basis lptm with 9 planes: the 16 lights lie within 0\.0° of elevation \(a ring\), where hsh 12 planes cannot stand in for it.*writing --basis ptm --planes 18 instead \(--exact-basis keeps lptm\)/);
      const exact = await encodeLights(ring, 'lptm', 9, true);
      expect(exact.result.basis).toBe('lptm');
      expect(exact.result.warnings.join('\n')).toMatch(/a ring\), where hsh 12 planes cannot stand in.*consider --basis ptm --planes 18/);
      const hsh = await encodeLights(ring, 'hsh', 12);
      const [written, asked, lower] = [swapped, exact, hsh].map((e) => heldOutPsnr(e.dataset, heldOut));
      // on unseen lights over the hemisphere ptm does better than lptm, and stays within the stability bar of hsh 12 planes
      expect(written, `${elevation}°`).toBeGreaterThan(asked);
      expect(written, `${elevation}°`).toBeGreaterThan(lower - 0.5);
    }
  });

  it('fits hsh 9/16 terms with at least 1.5 lights per term (lower orders below that, never under 4 terms); ptm keeps its 6', () => {
    expect(orderCap(nestedOrders('hsh', 9), 9, 11)).toBe(4);
    expect(orderCap(nestedOrders('hsh', 9), 9, 14)).toBe(9);
    expect(orderCap(nestedOrders('hsh', 16), 16, 20)).toBe(9);
    expect(orderCap(nestedOrders('hsh', 16), 16, 24)).toBe(16);
    expect(orderCap(nestedOrders('hsh', 4), 4, 5)).toBe(1); // core's rule; the encoder keeps hsh at 4 terms
    expect([termOrderCap('hsh', 4, 5), termOrderCap('hsh', 9, 11), termOrderCap('hsh', 16, 20), termOrderCap('ptm', 6, 6)]).toEqual([4, 4, 9, 6]);
  });

  it('with 11 lights, writes hsh 27 planes as its first 4 terms (as good as hsh 12 planes on unseen lights) and says so; hsh 12 planes with 5 lights keeps its 4 terms', async () => {
    const lights = domeLights(11, 15);
    const heldOut = domeLights(24, 15, 1.234);
    const capped = await encodeLights(lights, 'hsh', 27);
    expect(capped.result.warnings.join('\n')).toMatch(/--basis hsh with 27 planes: 11 lights are fewer than 1\.5 per term for all 9 terms; fitting at most 4 \(higher planes left zero\)/);
    const four = await encodeLights(lights, 'hsh', 12);
    expect(Math.abs(heldOutPsnr(capped.dataset, heldOut) - heldOutPsnr(four.dataset, heldOut))).toBeLessThan(0.3);
    const few = await encodeLights(domeLights(5, 15), 'hsh', 12);
    // (on this scene 1 and 4 terms score alike at 5 lights; on the real captures 1 term lost 3–11 dB)
    expect(few.result.warnings.join('\n')).not.toMatch(/fitting at most/);
  });

  it('keeps ptm on well-spread lights, where it is as good as hsh 12 planes', async () => {
    const { result } = await encodeLights(domeLights(48, 10), 'ptm', 18);
    expect(result.basis).toBe('ptm');
    expect(result.warnings.join('\n')).not.toMatch(/better on unseen lights/);
  });

  it('keeps well-spread lights essentially as before (full order, tiny ridge)', async () => {
    const { result } = await encodeLights(domeLights(48, 10), 'hsh', 27);
    expect(result.warnings.join('\n')).not.toMatch(/prefers|ill-conditioned|fragile/);
  });
});

describe('grazing lights and the render guard', () => {
  it('renders finite values in 0…1 at the horizon and below the lowest light, closer to the truth than the raw extrapolation', async () => {
    const lights = domeLights(32, 35);
    const grazing = [fromAngles(0, 10), fromAngles(8, 100), fromAngles(15, 200), fromAngles(20, 300)];
    for (const basis of ['ptm', 'hsh', 'pca'] as const) {
      const { dataset } = await encodeLights(lights, basis, basis === 'ptm' ? 18 : 27);
      for (const l of grazing) {
        const w = computeRenderWeights(dataset.model, l);
        expect([...w.base, ...w.matrices].every(Number.isFinite)).toBe(true);
        const img = renderImage(dataset.model, dataset.planes, l);
        expect(img.every((v) => v >= 0 && v <= 1)).toBe(true);
        expect(effectiveLight(dataset.model, l)[2]).toBeCloseTo(dataset.model.lightRange!.minZ, 6);
      }
      const guarded = heldOutPsnr(dataset, grazing);
      const raw = heldOutPsnr(dataset, grazing, false);
      // stated margin: the guard (raise + cosine fade) beats the raw extrapolation by at least 1 dB and stays above 15 dB
      expect(guarded, `${basis}: guarded ${guarded.toFixed(2)} vs unguarded ${raw.toFixed(2)} dB`).toBeGreaterThan(raw + 1);
      expect(guarded).toBeGreaterThan(15);
    }
  }, 60_000);

  const samples = path.join(SHARED_DATA, 'relight-samples');
  const have = existsSync(samples);
  if (!have) console.log(`SKIPPED relight-samples sweep: ${samples} not found`);
  it.skipIf(!have)('RELIGHT samples: finite weights and pixels in 0…1 at every sweep direction (horizon included)', async () => {
    for (const name of ['ptm', 'lptm', 'hsh', 'rbf27', 'bilinear18', 'ycc1044']) {
      const ds = await loadDataset(path.join(samples, name));
      const s = sweepModel(ds.model, ds.planes, sweepDirections(5, 16), 211);
      expect(s.nonFiniteWeights, name).toBe(0);
      expect(s.outOfRange, name).toBe(0);
    }
  }, 60_000);
});
