/**
 * Fitting math shared by the encoder, the bench and the automatic model choice.
 * Every fit is a linear map from a pixel's N samples (one per capture light) to its
 * coefficients, computed once per dataset; the per-pixel work is a matrix product.
 *
 * - ptm / hsh: ridge least squares, P = (AᵀA + λ·(tr AᵀA / T)·I)⁻¹ Aᵀ (T × N).
 * - pca (RELIGHT "bilinear"): each pixel's samples are resampled onto the octahedral
 *   grid by kernel regression — a low-order HSH trend fitted by least squares plus a
 *   Gaussian-kernel ridge interpolation of the residual (a Gaussian-RBF prior, so
 *   nodes far from every light fall back to the smooth trend instead of exploding):
 *     W = T_g·P_t + K_g·(K + λI)⁻¹·(I − A_t·P_t)              (D × N)
 *   σ, λ, the trend order and its ridge are chosen per dataset by leave-one-out error
 *   on a sample of pixels, of the whole pipeline (resample, then bilinear lookup).
 *   The PCA basis is computed on the resampled grid vectors of a pixel sample.
 */
import { gram, rowGram, solveRidge, symmetricEigen, transpose, multiply } from './linalg.ts';
import { sampleCovariance, sampleGramWasm, stridedSampleGramWasm } from './gram-wasm.ts';
import { domeLights, elevationDegrees, GUARD_MIN_RADIUS, GUARD_SPACING_FACTOR, isRing, medianSpacing, neighbourBlocks, type Vec3 } from './lights.ts';
import { ptmWeights } from './basis/ptm.ts';
import { hshWeights } from './basis/hsh.ts';
import { octahedralNodes, octahedralWeights } from './basis/octahedral.ts';

export type TermBasis = 'ptm' | 'hsh';

/**
 * A sample matrix (N × 3S, column 3s + c: light i's value of channel c at sampled pixel s).
 * The encoder gathers it as float32: its values come from a float32 lookup table, so
 * float32 holds them exactly, in half the memory; every sum over it is taken in float64.
 */
export type SampleMatrix = Float32Array | Float64Array;

/** Design matrix A (N × T): row i holds the basis weights of light i. */
export function designMatrix(lights: readonly Vec3[], basis: TermBasis, terms: number): Float64Array {
  const a = new Float64Array(lights.length * terms);
  const row = new Float64Array(terms);
  lights.forEach((l, i) => {
    if (basis === 'ptm') ptmWeights(row, l);
    else hshWeights(row, l, terms);
    a.set(row, i * terms);
  });
  return a;
}

/** Ridge least-squares projection P (T × N) for design matrix A (N × T); λ is relative to the mean diagonal of AᵀA. */
export function ridgeProjection(a: Float64Array, n: number, t: number, lambda: number): Float64Array {
  return solveRelativeRidge(gram(a, n, t), t, transpose(a, n, t), n, lambda);
}

/** (AᵀA + μI)⁻¹·B (T × M) for a given AᵀA (T × T), with μ = λ times the mean diagonal of AᵀA (ridgeProjection's ridge). */
export function solveRelativeRidge(ata: Float64Array, t: number, b: Float64Array, m: number, lambda: number): Float64Array {
  let trace = 0;
  for (let i = 0; i < t; i++) trace += ata[i * t + i];
  return solveRidge(ata, t, b, m, (lambda * trace) / t);
}

/** Above this many multiply–adds sampleGram takes the WebAssembly kernel (3–4× faster; the same sums in another order). */
const WASM_GRAM_MACS = 1 << 20;

/** G = Y·Yᵀ (N × N) of samples Y (N × C). */
export function sampleGram(y: SampleMatrix, n: number, columns: number): Float64Array {
  const fast = (n * (n + 1) * columns) / 2 > WASM_GRAM_MACS ? sampleGramWasm(y, n, columns) : null;
  if (fast) return fast;
  return sampleGramJs(y, n, columns);
}

/**
 * sampleGram of every `step`-th column of Y (N × C), each value mapped by `curve` when
 * given (C/step columns): read in place by the WebAssembly kernel where sampleGram would
 * take it, otherwise on the columns copied out (strideColumns), the same sums either way.
 */
export function stridedSampleGram(y: SampleMatrix, n: number, columns: number, step: number, curve?: (v: number) => number): Float64Array {
  const k = Math.ceil(columns / step);
  if (step === 1 && !curve) return sampleGram(y, n, columns);
  return ((n * (n + 1) * k) / 2 > WASM_GRAM_MACS ? stridedSampleGramWasm(y, n, columns, step, curve) : null) ?? sampleGram(strideColumns(y, n, columns, step, curve), n, k);
}

/** Every `step`-th column of an N × C matrix (each value mapped by `curve` when given). */
export function strideColumns(y: SampleMatrix, n: number, columns: number, step: number, curve?: (v: number) => number): Float64Array {
  const k = Math.ceil(columns / step);
  const out = new Float64Array(n * k);
  // (two loops, not a test per value: a quarter of the time at 4096²)
  for (let i = 0, o = 0; i < n; i++) {
    const row = i * columns;
    if (curve) for (let j = 0; j < k; j++) out[o++] = curve(y[row + j * step]);
    else for (let j = 0; j < k; j++) out[o++] = y[row + j * step];
  }
  return out;
}

/** sampleGram in plain JavaScript (the reference the kernel is tested against). */
export function sampleGramJs(y: SampleMatrix, n: number, columns: number): Float64Array {
  const g = new Float64Array(n * n);
  for (let i = 0; i < n; i++)
    for (let j = i; j < n; j++) {
      let v = 0;
      const oi = i * columns;
      const oj = j * columns;
      for (let k = 0; k < columns; k++) v += y[oi + k] * y[oj + k];
      g[i * n + j] = g[j * n + i] = v;
    }
  return g;
}

/**
 * Exact leave-one-out mean squared error of each light for ridge least squares with
 * design A (N × T) and relative ridge λ: light i is predicted by the fit on the other
 * N − 1 lights, ŷ_i = h_i·Y, so Σ_c e_ic² = (δ_i − h_i)·G·(δ_i − h_i)ᵀ with G = Y·Yᵀ.
 * Unlike the hat-matrix shortcut it stays right when N is close to T (H_ii → 1).
 * With `blocks`, light i is left out together with blocks[i]; with `predictAt` (N × T),
 * light i is predicted from row i of it instead of A's (e.g. through a grid lookup).
 *
 * Per light it takes O(T³ + T²) after O(N²T) once: the fit without the lights left out
 * (the set L) weighs kept light k by h_k = a_k·u, u = (S_L + μI)⁻¹·p_i with S_L = AᵀA less
 * their rows' a_j·a_jᵀ, so h = A·u − Σ_{j∈L} w_j·e_j (w_j = a_j·u, and a_i·u + 1 for light
 * i, whose h_i is −1), and hᵀGh = uᵀ(AᵀGA)u − 2·Σ_j w_j·(GAu)_j + Σ_{j,k} w_j·w_k·G_jk.
 * (Forming each left-out fit's T × N projection and hᵀGh directly took about 5× as long a
 * call: 2.6 against 0.5 ms at 60 lights and 9 terms, 42 calls in an hsh 27 basis guard.)
 */
export function ridgeLeaveOneOut(
  a: Float64Array,
  n: number,
  t: number,
  lambda: number,
  g: Float64Array,
  columns: number,
  blocks?: readonly (readonly number[])[],
  predictAt: Float64Array = a,
): Float64Array {
  const out = new Float64Array(n);
  const full = gram(a, n, t);
  const ga = new Float64Array(n * t);
  multiply(ga, g, a, n, n, t);
  const agaFull = new Float64Array(t * t);
  multiply(agaFull, transpose(a, n, t), ga, t, n, t);
  const s = new Float64Array(t * t);
  const p = new Float64Array(t);
  const left = new Uint8Array(n);
  const set: number[] = [];
  const w: number[] = [];
  for (let i = 0; i < n; i++) {
    // light i, and with `blocks` the lights near it, left out (each once)
    set.length = 0;
    set.push(i);
    left[i] = 1;
    for (const j of blocks?.[i] ?? [])
      if (!left[j]) {
        left[j] = 1;
        set.push(j);
      }
    for (const j of set) left[j] = 0;
    s.set(full);
    for (const j of set) {
      const o = j * t;
      for (let q = 0; q < t; q++) {
        const aq = a[o + q];
        if (aq !== 0) for (let r = 0; r < t; r++) s[q * t + r] -= aq * a[o + r];
      }
    }
    for (let q = 0; q < t; q++) p[q] = predictAt[i * t + q];
    const u = solveRelativeRidge(s, t, p, 1, lambda);
    let quad = 0;
    for (let q = 0; q < t; q++) {
      let v = 0;
      for (let r = 0; r < t; r++) v += agaFull[q * t + r] * u[r];
      quad += u[q] * v;
    }
    w.length = 0;
    for (const j of set) {
      let v = 0;
      let gv = 0;
      for (let q = 0; q < t; q++) {
        v += a[j * t + q] * u[q];
        gv += ga[j * t + q] * u[q];
      }
      const wj = j === i ? v + 1 : v;
      w.push(wj);
      quad -= 2 * wj * gv;
    }
    for (let x = 0; x < set.length; x++) for (let y = 0; y < set.length; y++) quad += w[x] * w[y] * g[set[x] * n + set[y]];
    out[i] = Math.max(0, quad) / columns;
  }
  return out;
}

function gaussianKernel(a: Readonly<Vec3>, b: Readonly<Vec3>, sigma: number): number {
  const dx = a[0] - b[0];
  const dy = a[1] - b[1];
  const dz = a[2] - b[2];
  return Math.exp(-(dx * dx + dy * dy + dz * dz) / (sigma * sigma));
}

export interface KernelParameters {
  /** Gaussian kernel width over unit light vectors. */
  sigma: number;
  /** Ridge weight of the kernel system (relative to the kernel's unit diagonal); Infinity turns the kernel off (the trend alone). */
  lambda: number;
  /** HSH terms of the trend (1, 4 or 9). */
  trendTerms: number;
  /** Relative ridge of the trend's least squares (see ridgeProjection); TREND_RIDGES[0] when absent. */
  trendLambda?: number;
}

/** Relative ridge weights tried for the kernel's HSH trend; the first is the historical fixed one. */
export const TREND_RIDGES = [1e-6, 1e-3, 1e-2, 3e-2, 0.1, 0.3];

/**
 * The coefficients (T × N projection) of a kernel's HSH trend of `terms` terms from the values
 * at `lights`, with its relative ridge (see ridgeProjection): the trend kernelResampling
 * evaluates at its queries, and what hsh 12 planes hold for a kernel choice that keeps the
 * trend alone (encoder/fits.ts trendTermFit).
 */
export function trendProjection(lights: readonly Vec3[], terms: number, lambda = TREND_RIDGES[0]): Float64Array {
  const a = designMatrix(lights, 'hsh', terms);
  // (on a ring below 30°, its zonal terms centred: zonalCentring)
  const centring = zonalCentring(lights, 'hsh', terms);
  return centring ? centredRidgeProjection(a, lights.length, terms, lambda, centring) : ridgeProjection(a, lights.length, terms, lambda);
}

/**
 * The terms whose change with the light's elevation a ring of lights leaves undetermined:
 * ptm's x² and y² (their sum, 1 − z², is the same at every light of a ring), and hsh's zonal
 * terms beyond the constant (H₁⁰, H₂⁰, H₃⁰: functions of elevation alone), in the basis's
 * own term order.
 */
function zonalTerms(basis: 'ptm' | 'hsh', terms: number): number[] {
  return (basis === 'ptm' ? [3, 5] : [2, 6, 12]).filter((t) => t < terms);
}

/**
 * How a term fit on a ring of lights (isRing: within RING_SPREAD_DEGREES of elevation), whose
 * photos do not set how the image changes with elevation, centres its zonal terms (zonalTerms)
 * on the constant term: per term (in the basis's own order), the lights' mean of that term's
 * column over the constant column, subtracted from it (0 for the others); null where no
 * centring applies. The fit then spans the same functions, but the ridge, which sets the
 * undetermined direction, sets it to an image that does not change with elevation, instead of
 * to the smallest coefficients. Where the photos do set it, only what the ridge adds moves.
 *
 * Only where those smallest coefficients would make the image darker towards the pole than
 * on the ring (a capture of one uniform grey, fitted with the smallest ridge, predicted at
 * the pole), the opposite of how a lit surface behaves. ptm's always do: its constant is
 * split between 1 and x² + y², which vanishes at the pole. hsh's do below 30°, where H₁⁰
 * (∝ 2z − 1) is negative: the ridge there gives a model that is nearly black at the pole
 * from a ring at 20°. Above 30°, H₁⁰ grows towards the pole, and the smallest coefficients
 * brighten the image that way, as a lit surface does; they are kept.
 *
 * The HSH trend of pca's kernel (trendProjection) is centred in the same way, and so is the
 * trend chooseKernel scores.
 *
 * ptm's constant is also lifted (`lift`): its column becomes 1 + β (r₀² − r²) in r² = x² + y²
 * (1 on the ring: the same fit of the ring's photos), so that where the ridge leaves the
 * centred terms at zero the image brightens towards the pole as a matte surface's does, to
 * (1 / z₀)^γ times the ring's at the pole for a ring at height z₀ = sin(elevation): γ = 1 on
 * linear values (n·l grows as z for the light's constant part), 1/2.2 on display values.
 * hsh's H₁⁰ is not lifted. What each choice gained and lost, measured through the encoder:
 * docs/stability/ring-fits.md.
 */
export function zonalCentring(lights: readonly Vec3[], basis: 'ptm' | 'hsh', terms: number, linear = false): Centring | null {
  const zonal = zonalTerms(basis, terms);
  if (zonal.length === 0 || lights.length < terms || !isRing(lights)) return null;
  const n = lights.length;
  // one uniform grey under the lights moved to their mean elevation (what the ridge makes of
  // a ring's undetermined direction), fitted with the smallest ridge, at the pole
  const z = lights.reduce((sum, l) => sum + elevationDegrees(l), 0) / n;
  const onRing = lights.map((l): Vec3 => {
    const r = Math.hypot(l[0], l[1]) || 1;
    const c = Math.cos((z * Math.PI) / 180);
    return [(l[0] / r) * c, (l[1] / r) * c, Math.sin((z * Math.PI) / 180)];
  });
  const p = ridgeProjection(designMatrix(onRing, basis, terms), n, terms, TREND_RIDGES[0]);
  const pole = designMatrix([[0, 0, 1]], basis, terms);
  let atPole = 0;
  for (let r = 0; r < terms; r++) {
    let coefficient = 0;
    for (let i = 0; i < n; i++) coefficient += p[r * n + i];
    atPole += coefficient * pole[r];
  }
  if (!(atPole < 1 - ZONAL_DARKENING)) return null;
  const a = designMatrix(lights, basis, terms);
  const centring: Centring = new Float64Array(terms);
  for (const c of zonal) {
    let mean = 0;
    for (let i = 0; i < n; i++) mean += a[i * terms + c] / a[i * terms];
    centring[c] = mean / n;
  }
  if (basis === 'ptm') {
    // the constant's change with elevation, 1 + β (r₀² − r²) in x² + y² = r², as a matte
    // surface's value: (z / z₀)^γ at the ring and at the pole
    const z0 = Math.sin((z * Math.PI) / 180);
    const r2 = 1 - z0 * z0;
    const beta = r2 > 0 && z0 > 0 ? (Math.pow(1 / z0, linear ? 1 : 1 / DISPLAY_GAMMA) - 1) / r2 : 0;
    const lift = new Float64Array(terms);
    lift[3] = -beta;
    lift[5] = -beta;
    centring.lift = lift;
  }
  return centring;
}

/** The power that takes display (sRGB) values to about linear ones: a matte surface's display value grows as its linear value to the 1/2.2. */
const DISPLAY_GAMMA = 2.2;

/** zonalCentring's centring per term, with `lift`: per term, how much of it the constant's column takes (the constant then changes with elevation as a lit surface does). */
export type Centring = Float64Array & { lift?: Float64Array };

/** `centring` by the terms `columns` lists (its lift too). */
export function remapCentring(centring: Centring, columns: readonly number[], terms: number): Centring {
  const out: Centring = Float64Array.from({ length: terms }, (_, r) => centring[columns[r]]);
  const lift = centring.lift;
  if (lift) out.lift = Float64Array.from({ length: terms }, (_, r) => lift[columns[r]]);
  return out;
}

/**
 * ridgeProjection of a design (N × T, natural term order) with its columns centred as
 * zonalCentring says: the fit of the centred columns, mapped back to the terms (c·(aⱼ − mⱼ·a₀)
 * is c·aⱼ, less c·mⱼ on the constant).
 */
export function centredRidgeProjection(a: Float64Array, n: number, t: number, lambda: number, centring: Float64Array): Float64Array {
  return uncentreProjection(ridgeProjection(centreColumns(a, n, t, centring), n, t, lambda), n, t, centring);
}

/** The design with column j less centring[j] times the constant column (zonalCentring), its constant then lifted (centreRow). */
export function centreColumns(a: Float64Array, n: number, t: number, centring: Centring): Float64Array {
  const out = Float64Array.from(a);
  for (let i = 0; i < n; i++) centreRow(out.subarray(i * t, (i + 1) * t), t, centring);
  return out;
}

/** One row of basis values (the first `t` terms) in the centred terms, in place: term j less centring[j] times the constant, then the constant plus lift[j] times each centred term. */
export function centreRow(row: Float64Array, t: number, centring: Centring): void {
  for (let j = 1; j < t; j++) row[j] -= centring[j] * row[0];
  const lift = centring.lift;
  if (lift) for (let j = 1; j < t; j++) row[0] += lift[j] * row[j];
}

/** A projection (rows = the first `rows` terms) of centred columns mapped back to the terms: the constant's row takes back what they took from it. */
export function uncentreProjection(p: Float64Array, n: number, rows: number, centring: Centring): Float64Array {
  const lift = centring.lift;
  if (lift)
    for (let r = 1; r < rows; r++) {
      const d = lift[r];
      if (d !== 0) for (let i = 0; i < n; i++) p[r * n + i] += d * p[i];
    }
  for (let r = 1; r < rows; r++) {
    const m = centring[r];
    if (m !== 0) for (let i = 0; i < n; i++) p[i] -= m * p[r * n + i];
  }
  return p;
}

/** How much darker at the pole than on the ring (as a share) a uniform grey's fit may be before zonalCentring applies. */
const ZONAL_DARKENING = 1e-3;

/** Linear operator (Q × N) mapping the samples at `lights` to values at `queries`. */
export function kernelResampling(lights: readonly Vec3[], queries: readonly Vec3[], p: KernelParameters): Float64Array {
  const n = lights.length;
  const q = queries.length;
  const t = Math.min(p.trendTerms, n);
  const pt = trendProjection(lights, t, p.trendLambda); // t × n
  const tq = designMatrix(queries, 'hsh', t);
  const out = new Float64Array(q * n);
  multiply(out, tq, pt, q, t, n);
  if (!Number.isFinite(p.lambda)) return out;
  // residual operator R = I − A_t·P_t (n × n)
  const at = designMatrix(lights, 'hsh', t);
  const r = new Float64Array(n * n);
  multiply(r, at, pt, n, t, n);
  for (let i = 0; i < n * n; i++) r[i] = -r[i];
  for (let i = 0; i < n; i++) r[i * n + i] += 1;
  const k = new Float64Array(n * n);
  for (let i = 0; i < n; i++) for (let j = 0; j < n; j++) k[i * n + j] = gaussianKernel(lights[i], lights[j], p.sigma);
  const alpha = solveRidge(k, n, r, n, p.lambda); // (K + λI)⁻¹ R, n × n
  const kq = new Float64Array(q * n);
  for (let i = 0; i < q; i++) for (let j = 0; j < n; j++) kq[i * n + j] = gaussianKernel(queries[i], lights[j], p.sigma);
  const tmp = new Float64Array(q * n);
  multiply(tmp, kq, alpha, q, n, n);
  for (let i = 0; i < q * n; i++) out[i] += tmp[i];
  return out;
}

/** Bilinear lookup matrix B (N × D): row i holds the grid weights of light i. */
export function gridLookup(lights: readonly Vec3[], resolution: number): Float64Array {
  const d = resolution * resolution;
  const b = new Float64Array(lights.length * d);
  lights.forEach((l, i) => {
    const w = octahedralWeights(l, resolution);
    for (let k = 0; k < 4; k++) b[i * d + w.index[k]] += w.weight[k];
  });
  return b;
}

/** Grid resampling operator W (D × N) for a resolution and kernel parameters. */
export function gridResampling(lights: readonly Vec3[], resolution: number, p: KernelParameters): Float64Array {
  return kernelResampling(lights, octahedralNodes(resolution), p);
}

/**
 * Leave-one-out mean squared error of each light for a linear smoother with hat matrix H
 * (N × N) on samples Y (N × S): e_i = (y_i − ŷ_i)/(1 − H_ii). Exact for ridge least squares
 * and kernel ridge; a close approximation for the resample-then-bilinear pipeline.
 */
export function leaveOneOutPerLight(h: Float64Array, y: SampleMatrix, n: number, s: number): Float64Array {
  const fitted = new Float64Array(n * s);
  multiply(fitted, h, y, n, n, s);
  const out = new Float64Array(n);
  for (let i = 0; i < n; i++) {
    const denom = Math.max(0.05, 1 - h[i * n + i]);
    let total = 0;
    for (let j = 0; j < s; j++) {
      const e = (y[i * s + j] - fitted[i * s + j]) / denom;
      total += e * e;
    }
    out[i] = total / s;
  }
  return out;
}

/**
 * The same per-light leave-one-out errors from G = Y·Yᵀ (N × N, computed once for many
 * candidate smoothers): Σ_j e_ij² = (G_ii − 2·H_i·G_i + H_i·G·H_iᵀ) / (1 − H_ii)², divided by S.
 */
export function leaveOneOutFromGram(h: Float64Array, g: Float64Array, n: number, s: number): Float64Array {
  const hg = new Float64Array(n * n);
  multiply(hg, h, g, n, n, n);
  const out = new Float64Array(n);
  for (let i = 0; i < n; i++) {
    let quad = 0;
    for (let k = 0; k < n; k++) quad += hg[i * n + k] * h[i * n + k];
    const denom = Math.max(0.05, 1 - h[i * n + i]);
    out[i] = Math.max(0, g[i * n + i] - 2 * hg[i * n + i] + quad) / (denom * denom * s);
  }
  return out;
}

/** Mean over lights of per-light PSNR (dB, 8-bit display scale) from per-light MSEs in 0…1 units. */
export function meanPsnrOfErrors(per: Float64Array): number {
  let total = 0;
  for (let i = 0; i < per.length; i++) total += per[i] > 1e-12 ? -10 * Math.log10(per[i]) : 100;
  return total / per.length;
}


/** Hat matrix of the grid pipeline at the training lights: B·W (N × N). */
export function gridHatMatrix(lights: readonly Vec3[], resolution: number, w: Float64Array): Float64Array {
  const n = lights.length;
  const d = resolution * resolution;
  const h = new Float64Array(n * n);
  multiply(h, gridLookup(lights, resolution), w, n, d, n);
  return h;
}

export interface KernelChoice extends KernelParameters {
  /** Estimated leave-one-out PSNR (dB), averaged over lights. */
  looPsnr: number;
  /** Every candidate tried, for reports. */
  tried: { sigma: number; lambda: number; trendTerms: number; trendLambda: number; looPsnr: number }[];
}

/** Typical angular spacing (chord length) between a light and its nearest neighbour (0.3 where undefined). */
export function medianNearestDistance(lights: readonly Vec3[]): number {
  return medianSpacing(lights) || 0.3;
}

/** Up to this many lights the pipeline's leave-one-out is exact (a refit without each light); above, the hat-matrix shortcut (its H_ii are small there). */
export const EXACT_LOO_LIGHTS = 24;

/** Squared leave-one-out error of light i predicted by weights w (length N, w[i] unused) over the other lights' samples: (δ_i − w)·G·(δ_i − w)ᵀ / S. */
function looErrorFromWeights(g: Float64Array, n: number, s: number, i: number, w: Float64Array): number {
  let quad = 0;
  for (let r = 0; r < n; r++) {
    const hr = r === i ? 1 : -w[r];
    if (hr === 0) continue;
    let v = 0;
    for (let k = 0; k < n; k++) v += g[r * n + k] * (k === i ? 1 : -w[k]);
    quad += hr * v;
  }
  return Math.max(0, quad) / s;
}

/** The given rows of an N × T matrix. */
function selectRows(a: Float64Array, t: number, keep: readonly number[]): Float64Array {
  const out = new Float64Array(keep.length * t);
  keep.forEach((r, o) => out.set(a.subarray(r * t, (r + 1) * t), o * t));
  return out;
}

/**
 * Lights left out with each light i in the leave-one-out of a sparse or clustered set:
 * i and every light closer to it than the typical distance from a rendered light to its
 * nearest capture light (hemisphere directions, capped at the viewer's pull radius),
 * so that each light is predicted from as far away as unseen lights will be. On a dense
 * dome that distance is below the light spacing and the blocks are single lights. A
 * block never leaves fewer than `minimum` lights.
 */
export function leaveOutBlocks(lights: readonly Vec3[], minimum: number): number[][] {
  const spacing = medianNearestDistance(lights);
  const cap = Math.max(GUARD_MIN_RADIUS, GUARD_SPACING_FACTOR * spacing);
  const queries = domeLights(200, 5, 0.77);
  let reach = 0;
  for (const q of queries) {
    let best = Infinity;
    for (const l of lights) best = Math.min(best, Math.hypot(q[0] - l[0], q[1] - l[1], q[2] - l[2]));
    reach += Math.min(cap, best);
  }
  reach /= queries.length;
  return neighbourBlocks(lights, reach, minimum).map((near, i) => [i, ...near]);
}

/**
 * Choose σ and λ of the grid resampling, the trend order and the trend's ridge by
 * leave-one-out error of the whole pipeline on sample pixels Y (N × S). Candidates
 * scale with the light spacing, so the choice adapts to dense domes and sparse
 * handheld captures alike. The trend's ridge is chosen first, by the exact
 * leave-one-out of the trend alone; the trend alone (kernel off) is a candidate too,
 * and with few lights (where leave-one-out is noisy and blind to extrapolation) a
 * kernel must beat it by KERNEL_MARGIN_DB. Up to EXACT_LOO_LIGHTS lights every
 * candidate is refitted without each light's block (leaveOutBlocks); above, the
 * hat matrix B·W of the candidate gives the leave-one-out error. Kernel matrices are
 * computed once per σ and the grid lookup B only at the 4 nodes around each light.
 */
export function chooseKernel(lights: readonly Vec3[], resolution: number, y: SampleMatrix, s: number, trendTerms = 4): KernelChoice {
  const n = lights.length;
  const spacing = medianNearestDistance(lights);
  const sigmas = [0.6, 0.85, 1.2, 1.7, 2.4, 3.4].map((f) => f * spacing);
  const lambdas = [1e-2, 1e-1, 1, 10];
  // trend 4 as soon as one light is left over (its ridge is chosen below), trend 9 with twice as many lights
  const trends = [1, 4, 9].filter((t) => t <= Math.max(trendTerms, 9) && (t === 1 || (t === 4 ? n > 4 : t < n / 2)));
  const tried: KernelChoice['tried'] = [];
  let best: KernelChoice | null = null;
  let simple: KernelChoice | null = null;
  const g = sampleGram(y, n, s); // Y·Yᵀ, shared by every candidate's LOO error
  const nodes = octahedralNodes(resolution);
  const lookups = lights.map((l) => octahedralWeights(l, resolution));
  /** B·F (N × cols) for F given row by row at the grid nodes: the bilinear lookup at each light. */
  const lookupRows = (cols: number, f: (node: Readonly<Vec3>, row: Float64Array) => void): Float64Array => {
    const out = new Float64Array(n * cols);
    const row = new Float64Array(cols);
    lookups.forEach((w, i) => {
      for (let k = 0; k < 4; k++) {
        f(nodes[w.index[k]], row);
        for (let c = 0; c < cols; c++) out[i * cols + c] += w.weight[k] * row[c];
      }
    });
    return out;
  };
  // per σ: the kernel at the lights (N × N) and looked up from the grid (B·K_g, N × N)
  const kernels = sigmas.map((sigma) => {
    const k = new Float64Array(n * n);
    for (let i = 0; i < n; i++) for (let j = 0; j < n; j++) k[i * n + j] = gaussianKernel(lights[i], lights[j], sigma);
    const bk = lookupRows(n, (node, row) => {
      for (let j = 0; j < n; j++) row[j] = gaussianKernel(node, lights[j], sigma);
    });
    return { sigma, k, bk };
  });
  const exact = n <= EXACT_LOO_LIGHTS;
  // with few lights, each light is predicted without its block (leaveOutBlocks); with many, without itself
  const blocks = exact ? leaveOutBlocks(lights, 5) : lights.map((_, i) => [i]);
  const keeps = blocks.map((b) => lights.map((_, j) => j).filter((j) => !b.includes(j)));
  const consider = (p: KernelParameters, errors: Float64Array): void => {
    const looPsnr = meanPsnrOfErrors(errors);
    tried.push({ sigma: p.sigma, lambda: p.lambda, trendTerms: p.trendTerms, trendLambda: p.trendLambda ?? TREND_RIDGES[0], looPsnr });
    const c = { ...p, looPsnr, tried };
    if (!best || looPsnr > best.looPsnr) best = c;
    if (!Number.isFinite(p.lambda) && p.trendTerms <= 4 && (!simple || p.trendTerms > simple.trendTerms)) simple = c;
  };
  const w = new Float64Array(n);
  for (const trend of trends) {
    // (on a ring below 30°, in the centred terms kernelResampling's trendProjection fits: zonalCentring)
    const centring = zonalCentring(lights, 'hsh', trend);
    const plain = designMatrix(lights, 'hsh', trend);
    const at = centring ? centreColumns(plain, n, trend, centring) : plain;
    const bt = lookupRows(trend, (node, row) => {
      hshWeights(row, node, trend);
      if (centring) centreRow(row, trend, centring);
    });
    // the trend's ridge: exact leave-one-out (or leave-block-out) of the trend alone, through
    // the grid lookup (with many lights only the 4-term trend, the trend-alone candidate, needs it)
    let trendLambda = TREND_RIDGES[0];
    let trendErrors: Float64Array = new Float64Array(n);
    let trendPsnr = -Infinity;
    for (const mu of exact || trend === 4 ? TREND_RIDGES : []) {
      const errors = ridgeLeaveOneOut(at, n, trend, mu, g, s, blocks, bt);
      const psnr = meanPsnrOfErrors(errors);
      if (psnr > trendPsnr) {
        trendPsnr = psnr;
        trendLambda = mu;
        trendErrors = errors;
      }
    }
    // the trend alone is a candidate at 4 terms only (what hsh with 12 planes fits; 9 terms alone lost 0.7 dB on a dense synthetic dome)
    if (trend === 4) consider({ sigma: 0, lambda: Infinity, trendTerms: trend, trendLambda }, trendErrors);
    if (exact) {
      // per left-out light: the trend weights at it and the residual operator of the lights kept
      const parts = keeps.map((keep, i) => {
        const m = keep.length;
        const sub = selectRows(at, trend, keep);
        const pt = ridgeProjection(sub, m, trend, trendLambda);
        const tw = new Float64Array(n);
        trendWeights(tw, bt, pt, trend, i, keep);
        const r = new Float64Array(m * m);
        multiply(r, sub, pt, m, trend, m);
        for (let q = 0; q < m * m; q++) r[q] = -r[q];
        for (let q = 0; q < m; q++) r[q * m + q] += 1;
        return { tw, r };
      });
      for (const { sigma, k, bk } of kernels)
        for (const lambda of lambdas) {
          const errors = new Float64Array(n);
          for (let i = 0; i < n; i++) {
            const keep = keeps[i];
            const m = keep.length;
            // kernel weights at light i from the lights kept: (K_o + λI)⁻¹ B_i K_g,o, applied to their residuals
            const ko = new Float64Array(m * m);
            const bko = new Float64Array(m);
            for (let a = 0; a < m; a++) {
              bko[a] = bk[i * n + keep[a]];
              for (let b = 0; b < m; b++) ko[a * m + b] = k[keep[a] * n + keep[b]];
            }
            const v = solveRidge(ko, m, bko, 1, lambda);
            const r = parts[i].r;
            w.set(parts[i].tw);
            for (let a = 0; a < m; a++) {
              const va = v[a];
              for (let b = 0; b < m; b++) w[keep[b]] += va * r[a * m + b];
            }
            errors[i] = looErrorFromWeights(g, n, s, i, w);
          }
          consider({ sigma, lambda, trendTerms: trend, trendLambda }, errors);
        }
    } else {
      // many lights: the kernel keeps the historical tiny trend ridge (a ridge chosen for the trend alone cost 0.7 dB on a dense synthetic dome)
      const kernelTrendLambda = TREND_RIDGES[0];
      const pt = ridgeProjection(at, n, trend, kernelTrendLambda);
      const r = new Float64Array(n * n); // R = I − A_t·P_t
      multiply(r, at, pt, n, trend, n);
      for (let q = 0; q < n * n; q++) r[q] = -r[q];
      for (let q = 0; q < n; q++) r[q * n + q] += 1;
      const hTrend = new Float64Array(n * n);
      multiply(hTrend, bt, pt, n, trend, n);
      const h = new Float64Array(n * n);
      const kt = new Float64Array(n * n);
      for (const { sigma, k, bk } of kernels)
        for (const lambda of lambdas) {
          // H = B·T_g·P_t + B·K_g·(K + λI)⁻¹·R; (K + λI)⁻¹ is symmetric, so B·K_g·(K + λI)⁻¹ = ((K + λI)⁻¹·(B·K_g)ᵀ)ᵀ
          const x = solveRidge(k, n, transpose(bk, n, n), n, lambda);
          for (let a = 0; a < n; a++) for (let b = 0; b < n; b++) kt[a * n + b] = x[b * n + a];
          multiply(h, kt, r, n, n, n);
          for (let q = 0; q < n * n; q++) h[q] += hTrend[q];
          consider({ sigma, lambda, trendTerms: trend, trendLambda: kernelTrendLambda }, leaveOneOutFromGram(h, g, n, s));
        }
    }
  }
  let chosen = best as unknown as KernelChoice;
  const fallback = simple as KernelChoice | null;
  if (fallback && n < KERNEL_MARGIN_LIGHTS && chosen !== fallback && !(chosen.looPsnr > fallback.looPsnr + KERNEL_MARGIN_DB)) chosen = fallback;
  return chosen;
}

/**
 * With fewer lights than this, a kernel candidate must beat the trend alone (4 terms,
 * what hsh with 12 planes would fit) by KERNEL_MARGIN_DB of leave-one-out PSNR: at 5–11
 * lights the estimate is noisy, and a kernel fitted to a few lights can cost several dB
 * at unseen ones (docs/stability: 2–5 dB below hsh4 on item5, item7, item9).
 */
export const KERNEL_MARGIN_LIGHTS = 12;
export const KERNEL_MARGIN_DB = 1;

/** Weights (length N, zero outside `keep`) at light i of a trend fitted on the lights kept: B_i·T_g·P_t, P_t being T × |keep|. */
function trendWeights(w: Float64Array, bt: Float64Array, pt: Float64Array, t: number, i: number, keep: readonly number[]): void {
  const m = keep.length;
  w.fill(0);
  for (let o = 0; o < m; o++) {
    let v = 0;
    for (let q = 0; q < t; q++) v += bt[i * t + q] * pt[q * m + o];
    w[keep[o]] = v;
  }
}

export interface PcaResult {
  /** Mean vector (M). */
  mean: Float64Array;
  /** Components as rows (k × M), unit length, by decreasing variance. */
  components: Float64Array;
  /** Variance of each component (k). */
  variance: Float64Array;
  /** Total variance (sum of all eigenvalues). */
  totalVariance: number;
}

/** Mean (3N) and covariance (3N × 3N) of samples as 3N-vectors ordered (light, channel), as sampleCovariance gives them. */
export interface SampleMoments {
  mean: Float64Array;
  cov: Float64Array;
}

/**
 * The moments of the samples of some of N lights (`rows`, increasing) from those of all N:
 * sampleCovariance's entry for two rows is the same sum whatever the other rows (each row
 * centred on its own mean, each pair's dot products over the same column chunks), so these
 * are, bit for bit, what it gives on those lights' samples alone. The estimator's folds
 * share one such computation (estimate.ts foldMoments) instead of one per fold and grid.
 */
export function lightsMoments(all: SampleMoments, n: number, rows: readonly number[]): SampleMoments {
  const m = 3 * rows.length;
  const full = 3 * n;
  const index = rows.flatMap((r) => [3 * r, 3 * r + 1, 3 * r + 2]);
  const mean = Float64Array.from(index, (a) => all.mean[a]);
  const cov = new Float64Array(m * m);
  for (let a = 0; a < m; a++) for (let b = 0; b < m; b++) cov[a * m + b] = all.cov[index[a] * full + index[b]];
  return { mean, cov };
}

/** sampleCovariance (core/gram-wasm.ts) in plain JavaScript, through the centred 3N × S matrix: the fallback without WebAssembly SIMD. */
export function sampleCovarianceJs(y: SampleMatrix, n: number, s: number, curve?: (v: number) => number): { mean: Float64Array; cov: Float64Array } {
  const m3 = 3 * n;
  const mean = new Float64Array(m3);
  const x = new Float64Array(m3 * s);
  for (let i = 0; i < n; i++)
    for (let c = 0; c < 3; c++) {
      const src = i * 3 * s + c;
      const dst = (3 * i + c) * s;
      let sum = 0;
      if (curve) for (let j = 0; j < s; j++) sum += x[dst + j] = curve(y[src + 3 * j]);
      else for (let j = 0; j < s; j++) sum += x[dst + j] = y[src + 3 * j];
      const mu = sum / s;
      mean[3 * i + c] = mu;
      for (let j = 0; j < s; j++) x[dst + j] -= mu;
    }
  const cov = rowGram(x, m3, s);
  for (let i = 0; i < m3 * m3; i++) cov[i] /= s;
  return { mean, cov };
}

/**
 * PCA of grid vectors g = (W ⊗ I₃)·y without forming them: the covariance of g is
 * (W ⊗ I₃)·Cov(y)·(W ⊗ I₃)ᵀ, and Cov(y) is only 3N × 3N. `y` is N × 3S (column 3s + c),
 * each value mapped by `curve` when given.
 */
export function gridPrincipalComponents(w: Float64Array, d: number, n: number, y: SampleMatrix, s: number, k: number, moments?: SampleMoments, curve?: (v: number) => number): PcaResult {
  const m3 = 3 * n;
  // mean and covariance of the samples as 3N-vectors ordered (light, channel), unless given (lightsMoments)
  const { mean: meanY, cov: covY } = moments ?? sampleCovariance(y, n, s, curve) ?? sampleCovarianceJs(y, n, s, curve);
  const m = 3 * d;
  // Wk (m × 3N) = W ⊗ I₃ maps a pixel's samples to its grid vector.
  const wk = new Float64Array(m * m3);
  for (let g = 0; g < d; g++) for (let i = 0; i < n; i++) for (let c = 0; c < 3; c++) wk[(3 * g + c) * m3 + 3 * i + c] = w[g * n + i];
  const trueMean = new Float64Array(m);
  multiply(trueMean, wk, meanY, m, m3, 1);
  // The format stores the mean as bytes in 0…255, so extrapolated grid nodes whose mean
  // is negative or above 1 would be clamped — a bias the components could not undo
  // (3–4 dB of held-out PSNR on real captures). Centre the PCA on the storable mean
  // instead: the second moment about it, Cov + δδᵀ, lets the components absorb δ.
  const mean = new Float64Array(m);
  const delta = new Float64Array(m);
  for (let j = 0; j < m; j++) {
    mean[j] = Math.min(255, Math.max(0, Math.round(trueMean[j] * 255))) / 255;
    delta[j] = trueMean[j] - mean[j];
  }
  // Cov' = A·C·Aᵀ with A = [Wk | δ] (m × a) and C = diag(Cov(y), 1) (a × a), a = 3N + 1.
  // Its nonzero eigenpairs come from the small a × a matrix C^½·AᵀA·C^½: if v is an
  // eigenvector there with eigenvalue λ, e = A·C^½·v / √λ is a unit eigenvector of Cov'.
  // So the decomposition costs O(a³) instead of O(m³) (m = 768 at grid 16).
  const a = m3 + 1;
  const big = new Float64Array(m * a);
  for (let r = 0; r < m; r++) {
    big.set(wk.subarray(r * m3, (r + 1) * m3), r * a);
    big[r * a + m3] = delta[r];
  }
  const c = new Float64Array(a * a);
  for (let i = 0; i < m3; i++) for (let j = 0; j < m3; j++) c[i * a + j] = covY[i * m3 + j];
  c[a * a - 1] = 1;
  const ce = symmetricEigen(c, a);
  const root = new Float64Array(a * a); // C^½ = V·diag(√λ)·Vᵀ
  for (let q = 0; q < a; q++) {
    const sq = Math.sqrt(Math.max(0, ce.values[q]));
    if (sq === 0) continue;
    for (let i = 0; i < a; i++) {
      const vi = ce.vectors[q * a + i] * sq;
      for (let j = 0; j < a; j++) root[i * a + j] += vi * ce.vectors[q * a + j];
    }
  }
  const aRoot = new Float64Array(m * a);
  multiply(aRoot, big, root, m, a, a); // A·C^½
  const small = gram(aRoot, m, a); // C^½·AᵀA·C^½
  const eig = symmetricEigen(small, a);
  const kk = Math.min(k, a, m);
  const components = new Float64Array(kk * m);
  for (let q = 0; q < kk; q++) {
    const lambda = eig.values[q];
    if (!(lambda > 1e-18)) continue; // a null direction: leave the component zero
    const inv = 1 / Math.sqrt(lambda);
    for (let r = 0; r < m; r++) {
      let v = 0;
      for (let j = 0; j < a; j++) v += aRoot[r * a + j] * eig.vectors[q * a + j];
      components[q * m + r] = v * inv;
    }
  }
  let total = 0;
  for (let i = 0; i < a; i++) total += Math.max(0, eig.values[i]);
  return { mean, components, variance: eig.values.slice(0, kk), totalVariance: total };
}

/** JFIF RGB → YCbCr (without offsets), rows Y, Cb, Cr. */
const RGB_TO_YCBCR = [
  [0.299, 0.587, 0.114],
  [-0.168736, -0.331264, 0.5],
  [0.5, -0.418688, -0.081312],
];

/**
 * Re-express each group of three components so that JPEG's own colour transform
 * decorrelates them back: the plane file's R, G, B hold M⁻¹·(c₁, c₂, c₃), so its luma
 * channel carries the strongest component c₁ (fine quantization table) and the chroma
 * channels the weaker c₂, c₃. The rendered image is unchanged — the basis vectors of
 * the planes become ẽ_p = Σ_q M_qp e_q — but JPEG errors land where they cost least.
 * A trailing group of fewer than three components is left as it is.
 */
export function alignComponentsToJpeg(pca: PcaResult, m: number): PcaResult {
  const k = pca.components.length / m;
  const components = pca.components.slice();
  for (let g = 0; g + 3 <= k; g += 3) {
    for (let p = 0; p < 3; p++) {
      for (let j = 0; j < m; j++) {
        let v = 0;
        for (let q = 0; q < 3; q++) v += RGB_TO_YCBCR[q][p] * pca.components[(g + q) * m + j];
        components[(g + p) * m + j] = v;
      }
    }
  }
  return { ...pca, components };
}

export interface QuantizedBasis {
  /** RELIGHT basis bytes: (k + 1) × M. */
  bytes: Uint8Array;
  /** range[q] = 127 / max|e_q| (info.json materials[0].range). */
  range: number[];
  /** The basis exactly as a viewer decodes it: mean (M) then k components (k × M). */
  mean: Float64Array;
  components: Float64Array;
}

/** Quantize a PCA basis the way RELIGHT stores it (FORMAT.md, "PCA basis array"). */
export function quantizeBasis(pca: PcaResult, m: number): QuantizedBasis {
  const k = pca.components.length / m;
  const bytes = new Uint8Array((k + 1) * m);
  const mean = new Float64Array(m);
  for (let j = 0; j < m; j++) {
    const b = Math.min(255, Math.max(0, Math.round(pca.mean[j] * 255)));
    bytes[j] = b;
    mean[j] = b / 255;
  }
  const range: number[] = [];
  const components = new Float64Array(k * m);
  for (let q = 0; q < k; q++) {
    let maxAbs = 0;
    for (let j = 0; j < m; j++) maxAbs = Math.max(maxAbs, Math.abs(pca.components[q * m + j]));
    const r = 127 / (maxAbs || 1);
    range.push(r);
    for (let j = 0; j < m; j++) {
      const b = Math.min(255, Math.max(0, Math.round(127 + r * pca.components[q * m + j])));
      bytes[(q + 1) * m + j] = b;
      components[q * m + j] = (b - 127) / r;
    }
  }
  return { bytes, range, mean, components };
}

/**
 * Projection of a pixel's samples (3N, ordered light-major then RGB) onto a quantized
 * PCA basis over the grid: c = pinv(E)·((W ⊗ I₃)·y − μ). Returns P (k × 3N) and offset (k).
 */
export function pcaProjection(basis: QuantizedBasis, w: Float64Array, d: number, n: number): { projection: Float64Array; offset: Float64Array } {
  const m = 3 * d;
  const k = basis.components.length / m;
  // pinv(E) = (E Eᵀ)⁻¹ E, E is k × m (rows nearly orthonormal)
  const eet = new Float64Array(k * k);
  for (let a = 0; a < k; a++)
    for (let b = 0; b < k; b++) {
      let s = 0;
      for (let j = 0; j < m; j++) s += basis.components[a * m + j] * basis.components[b * m + j];
      eet[a * k + b] = s;
    }
  const pinv = solveRidge(eet, k, basis.components.slice(), m, 1e-12);
  const projection = new Float64Array(k * 3 * n);
  for (let q = 0; q < k; q++) {
    for (let i = 0; i < n; i++) {
      for (let c = 0; c < 3; c++) {
        let s = 0;
        for (let g = 0; g < d; g++) s += pinv[q * m + g * 3 + c] * w[g * n + i];
        projection[q * 3 * n + i * 3 + c] = s;
      }
    }
  }
  const offset = new Float64Array(k);
  for (let q = 0; q < k; q++) {
    let s = 0;
    for (let j = 0; j < m; j++) s += pinv[q * m + j] * basis.mean[j];
    offset[q] = -s;
  }
  return { projection, offset };
}

/**
 * What turns a separable PTM fit's planes into lptm's (lrgb) planes: the luminance terms are
 * the sum of the channels' terms (the fit is linear), and each channel's albedo is the
 * least-squares albedo against the least-squares (unregularized) fit L̃ of the luminance
 * S = R + G + B on the terms the fit keeps: Σᵢ Cᵢ·L̃ᵢ ÷ Σᵢ L̃ᵢ² over the training lights. With
 * c = P·C a channel's own terms of the (ridge) fit P and coef the luminance's, M solving
 * Bᵀ = M·P on the kept terms (for a ridge fit M = G + μI, G = BᵀB of the plain design) gives
 * the unregularized coefficients G⁻¹·M·c, so that both sums are quadratic forms of one matrix,
 * Q = Mᵀ·G⁻¹·M: Σ C·L̃ = cᵀ·Q·coef and Σ L̃² = coefᵀ·Q·coef. They need only linear sums of
 * the images, so lptm can be projected on a JPEG stack's coefficients (the measured
 * luminance's Σ C·S ÷ Σ S², which needs each pixel's own products, cannot). On the six realrti
 * items (`npx tsx bench/lrgb-albedo.ts`, display values) this albedo's held-out PSNR is the
 * measured one's or better: +0.04 dB on average with a ridge of 10⁻³ (−0.00 … +0.16), +0.05
 * with 0.1 (0.00 … +0.26), where the albedo against the ridge fit itself, L̂ (Q = M here
 * replaced by G, Σ C·L̂ ÷ Σ L̂²), swung −1.6 … +1.2 dB with the larger ridge.
 */
export interface LrgbTransform {
  terms: number;
  /** Q = Mᵀ·G⁻¹·M (T × T, symmetric, zero outside the kept terms). */
  q: Float64Array;
}

/**
 * The LrgbTransform of a luminance projection P (T × N, row k: term k's weights over the
 * lights), or null where Bᵀ is not M·P on P's kept terms to within 1e-6 of its size (a fit
 * of a centred design, say: then lptm is projected from pixels).
 */
export function lrgbTransform(projection: ArrayLike<number>, lights: readonly Vec3[], terms: number): LrgbTransform | null {
  const n = lights.length;
  const b = designMatrix(lights, 'ptm', terms);
  const kept: number[] = [];
  for (let k = 0; k < terms; k++) {
    let any = false;
    for (let i = 0; i < n && !any; i++) any = projection[k * n + i] !== 0;
    if (any) kept.push(k);
  }
  const q = kept.length;
  if (q === 0) return null;
  // P and B on the kept terms (q × n, n × q)
  const pk = Float64Array.from({ length: q * n }, (_, j) => projection[kept[Math.floor(j / n)] * n + (j % n)]);
  const bk = Float64Array.from({ length: n * q }, (_, j) => b[Math.floor(j / q) * terms + kept[j % q]]);
  const square = (): Float64Array => new Float64Array(q * q);
  let mt: Float64Array;
  let gm: Float64Array;
  try {
    // Mᵀ solves (P Pᵀ) X = P B
    mt = solveRidge(multiply(square(), pk, transpose(pk, q, n), q, n, q), q, multiply(square(), pk, bk, q, n, q), q, 0);
    // G⁻¹·M, G the kept terms' Gram matrix
    gm = solveRidge(gram(bk, n, q), q, transpose(mt, q, q), q, 0);
  } catch {
    return null;
  }
  // Bᵀ against M·P, on the kept terms
  const mp = multiply(new Float64Array(q * n), transpose(mt, q, q), pk, q, q, n);
  let residual = 0;
  let size = 0;
  for (let r = 0; r < q; r++)
    for (let i = 0; i < n; i++) {
      const bt = bk[i * q + r];
      residual += (bt - mp[r * n + i]) ** 2;
      size += bt * bt;
    }
  if (!(residual <= 1e-12 * size)) return null;
  // Q = Mᵀ·G⁻¹·M, made exactly symmetric, on the kept terms of T × T
  const qk = multiply(square(), mt, gm, q, q, q);
  const out = new Float64Array(terms * terms);
  for (let r = 0; r < q; r++) for (let c = 0; c < q; c++) out[kept[r] * terms + kept[c]] = (qk[r * q + c] + qk[c * q + r]) / 2;
  if (!out.every(Number.isFinite)) return null;
  return { terms, q: out };
}
