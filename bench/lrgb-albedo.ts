/**
 * lptm's albedo, two ways (a study for issue #2: can lptm be made from ptm's linear sums,
 * and so on the JPEG files' coefficients?). On each realrti item (every fifth light held out,
 * as in the bench) a 6-term luminance PTM is fitted per pixel to S = R + G + B of the
 * training photos (ridge λ relative to the Gram's mean diagonal, default 1e-3), and the RGB
 * albedo taken either as the encoder does now, Σ C·S ÷ Σ S² over the training lights (S
 * measured), or against the fitted luminance, Σ C·L̂ ÷ Σ L̂² (L̂ = the PTM at each training
 * light: the least-squares albedo of the model the viewer renders, a · L̂(l), which needs
 * only the linear sums Σ b_k(l_i)·C_i), or against the least-squares (unregularized) fit L̃ of
 * S, Σ C·L̃ ÷ Σ L̃², which the encoder takes on a JPEG stack's coefficients since stop 40
 * (core/fit.ts lrgbTransform: the same linear sums, and no swing with the ridge). Held-out
 * PSNR of a · L̂ on display values, in floats (no 8-bit storage, no JPEG). `LIN=1` fits linear
 * values (rendered back to display values).
 *
 *   npx tsx bench/lrgb-albedo.ts [item1,item3,…] [lambda]
 */
import { existsSync } from 'node:fs';
import path from 'node:path';
import { holdOutSplit } from '../encoder/evaluate.ts';
import { readCapture, decodeImage } from '../encoder/read-stack.ts';
import { designMatrix, ridgeProjection } from '../core/fit.ts';
import { ptmWeights } from '../core/basis/ptm.ts';
import { srgbToLinear, linearToSrgb } from '../core/color.ts';
const LIN = process.env.LIN === '1';
const lut = Float64Array.from({ length: 256 }, (_, v) => (LIN ? srgbToLinear(v / 255) : v / 255));
const out = (v: number) => (LIN ? linearToSrgb(Math.min(1, Math.max(0, v))) : Math.min(1, Math.max(0, v)));
import { REALRTI as R } from './args.ts';
if (!existsSync(R)) {
  console.log(`bench/lrgb-albedo: ${R} not found; skipped`);
  process.exit(0);
}
const items = (process.argv[2] ?? 'item1,item3,item5,item7,item9,item11').split(',');
const lambda = Number(process.argv[3] ?? 1e-3);
for (const item of items) {
  const lp = path.join(R, item, 'dirs.lp');
  const split = await holdOutSplit(lp);
  const cap = await readCapture(lp, { skipMissing: true });
  const trainIdx = cap.images.map((_, i) => i).filter((i) => !split.exclude.includes(i));
  const px = cap.width * cap.height;
  const load = async (i: number) => (await decodeImage(cap.images[i], cap)) as Uint8Array;
  const train = await Promise.all(trainIdx.map(load));
  const test = await Promise.all(split.exclude.map(load));
  const n = train.length, t = 6;
  const a = designMatrix(trainIdx.map((i) => cap.images[i].light), 'ptm', t);
  const p = ridgeProjection(a, n, t, lambda); // t × n
  // the least-squares (unregularized) fit of S, for the third albedo
  const p0 = ridgeProjection(a, n, t, 0);
  const coef = new Float64Array(t);
  const coef0 = new Float64Array(t);
  const testW = split.exclude.map((i) => { const r = new Float64Array(t); ptmWeights(r, cap.images[i].light); return r; });
  const se = { old: new Float64Array(test.length), new: new Float64Array(test.length), ols: new Float64Array(test.length) };
  for (let x = 0; x < px; x++) {
    coef.fill(0);
    coef0.fill(0);
    const sCS = [0, 0, 0];
    let sSS = 0;
    for (let i = 0; i < n; i++) {
      const r = lut[train[i][3 * x]], g = lut[train[i][3 * x + 1]], b = lut[train[i][3 * x + 2]];
      const s = r + g + b;
      for (let k = 0; k < t; k++) {
        coef[k] += p[k * n + i] * s;
        coef0[k] += p0[k * n + i] * s;
      }
      sCS[0] += r * s; sCS[1] += g * s; sCS[2] += b * s; sSS += s * s;
    }
    const nCL = [0, 0, 0];
    let nLL = 0;
    const oCL = [0, 0, 0];
    let oLL = 0;
    for (let i = 0; i < n; i++) {
      let l = 0;
      let l0 = 0;
      for (let k = 0; k < t; k++) {
        l += a[i * t + k] * coef[k];
        l0 += a[i * t + k] * coef0[k];
      }
      const r = lut[train[i][3 * x]], g = lut[train[i][3 * x + 1]], b = lut[train[i][3 * x + 2]];
      nCL[0] += r * l; nCL[1] += g * l; nCL[2] += b * l; nLL += l * l;
      oCL[0] += r * l0; oCL[1] += g * l0; oCL[2] += b * l0; oLL += l0 * l0;
    }
    const oldA = sCS.map((v) => (sSS > 1e-9 ? v / sSS : 1 / 3));
    const newA = nCL.map((v) => (nLL > 1e-9 ? v / nLL : 1 / 3));
    const olsA = oCL.map((v) => (oLL > 1e-9 ? v / oLL : 1 / 3));
    for (let j = 0; j < test.length; j++) {
      let l = 0;
      for (let k = 0; k < t; k++) l += testW[j][k] * coef[k];
      for (let c = 0; c < 3; c++) {
        const truth = test[j][3 * x + c];
        const po = Math.round(out(oldA[c] * l) * 255);
        const pn = Math.round(out(newA[c] * l) * 255);
        const pl = Math.round(out(olsA[c] * l) * 255);
        se.old[j] += (po - truth) ** 2; se.new[j] += (pn - truth) ** 2; se.ols[j] += (pl - truth) ** 2;
      }
    }
  }
  const psnr = (v: Float64Array) => { let s = 0; for (const e of v) s += 10 * Math.log10((255 * 255) / (e / (3 * px))); return s / v.length; };
  console.log(item, LIN ? 'linear' : 'display', 'lambda', lambda, 'measured S', psnr(se.old).toFixed(3), 'fitted L̂', psnr(se.new).toFixed(3), 'diff', (psnr(se.new) - psnr(se.old)).toFixed(3), 'least-squares L̃', psnr(se.ols).toFixed(3), 'diff', (psnr(se.ols) - psnr(se.old)).toFixed(3));
}
