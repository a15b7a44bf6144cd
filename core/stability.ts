/**
 * Where a capture's lights leave a model without support, and what to do about it.
 * Pure functions shared by the encoder (warnings, the order/ridge choice of ptm/hsh
 * fits) and both renderers (the extrapolation guard in model.ts). Measured in
 * docs/stability/ (`npm run bench:stability`).
 *
 * - `lightRange` / `guardLight`: a light outside the captured range is moved back to
 *   its edge before any basis is evaluated — its elevation is raised to the lowest
 *   capture elevation, and a light farther than `radius` (chord length) from every
 *   capture light is pulled along the great circle towards the nearest one until it
 *   is `radius` away. Polynomial bases (PTM, HSH, and the HSH trend of the PCA grid)
 *   grow without bound outside their support; the guarded render is the nearest image
 *   the capture can vouch for. Any light (NaN, zero length, below the horizon) gives
 *   a finite one.
 * - `coverageGaps`: hemisphere cells (4 quadrants × 2 elevation bands) with no light.
 * - `isRing` / `isBand` / `twoRings`: lights at one elevation, within a band of
 *   elevations, or at two elevations, where the basis guard has layout rules.
 * - `chooseTermFit`: nested order (prefix of the basis terms) and ridge λ of a
 *   least-squares fit chosen by exact leave-one-out over lights on sample pixels.
 */
import { elevationDegrees, elevationSpread, GUARD_MIN_RADIUS, GUARD_SPACING_FACTOR, medianSpacing, RING_SPREAD_DEGREES, type Vec3 } from './lights.ts';
import { gram, conditionNumber } from './linalg.ts';
import { designMatrix, meanPsnrOfErrors, ridgeLeaveOneOut, ridgeProjection, sampleGram, solveRelativeRidge, centreColumns, remapCentring, uncentreProjection, zonalCentring, type Centring, type SampleMatrix } from './fit.ts';

// the leave-one-out core and the guard geometry live in fit.ts and lights.ts (fit.ts's kernel choice uses them too)
export { ridgeLeaveOneOut, sampleGram } from './fit.ts';
export { elevationDegrees, elevationSpread, GUARD_MIN_RADIUS, GUARD_SPACING_FACTOR, isRing, neighbourBlocks, RING_SPREAD_DEGREES } from './lights.ts';
export { zonalCentring } from './fit.ts';

/** The captured range of light directions a renderer trusts. */
export interface LightRange {
  /** Capture lights, flat xyz (unit). */
  lights: Float64Array;
  /** Lowest capture light z (= sin of the lowest elevation). */
  minZ: number;
  /** Farthest a rendered light may be from its nearest capture light (chord length). */
  radius: number;
}

/** A unit light on the upper hemisphere from anything: NaN, zero length or z < 0 give the nearest sane light ([0, 0, 1] if none). */
export function sanitizeLight(l: Readonly<ArrayLike<number>>): Vec3 {
  let x = Number.isFinite(l[0]) ? l[0] : 0;
  let y = Number.isFinite(l[1]) ? l[1] : 0;
  let z = Number.isFinite(l[2]) ? Math.max(0, l[2]) : 0;
  const len = Math.hypot(x, y, z);
  if (!(len > 1e-9) || !Number.isFinite(len)) return [0, 0, 1];
  x /= len;
  y /= len;
  z /= len;
  return [x, y, z];
}

function chord(a: ArrayLike<number>, o: number, b: Readonly<Vec3>): number {
  return Math.hypot(a[o] - b[0], a[o + 1] - b[1], a[o + 2] - b[2]);
}

/** The range of a capture's lights (flat xyz or vectors), or null when there are none. */
export function lightRange(lights: readonly number[] | readonly Readonly<Vec3>[] | undefined): LightRange | null {
  if (!lights || lights.length === 0) return null;
  const vectors: Vec3[] =
    typeof lights[0] === 'number'
      ? Array.from({ length: Math.floor(lights.length / 3) }, (_, i) => sanitizeLight((lights as number[]).slice(3 * i, 3 * i + 3)))
      : (lights as Vec3[]).map((l) => sanitizeLight(l));
  if (vectors.length === 0) return null;
  const flat = new Float64Array(vectors.length * 3);
  vectors.forEach((v, i) => flat.set(v, 3 * i));
  const minZ = Math.min(...vectors.map((v) => v[2]));
  const radius = Math.max(GUARD_MIN_RADIUS, GUARD_SPACING_FACTOR * medianSpacing(vectors));
  return { lights: flat, minZ, radius };
}

/**
 * The light a renderer evaluates for a requested light (see the file comment).
 * Continuous in the requested light except where its nearest capture light changes
 * while it is beyond the radius (far outside the capture anyway).
 *
 * @example
 * const range = lightRange(info.lights);
 * const l = range ? guardLight(range, [1, 0, 0]) : sanitizeLight([1, 0, 0]);
 */
export function guardLight(range: LightRange, light: Readonly<ArrayLike<number>>): Vec3 {
  let [x, y, z] = sanitizeLight(light);
  if (z < range.minZ) {
    const rxy = Math.hypot(x, y);
    const target = Math.sqrt(Math.max(0, 1 - range.minZ * range.minZ));
    if (rxy > 1e-12) {
      x *= target / rxy;
      y *= target / rxy;
    }
    z = range.minZ;
  }
  const count = range.lights.length / 3;
  let nearest = 0;
  let best = Infinity;
  const l: Vec3 = [x, y, z];
  for (let i = 0; i < count; i++) {
    const d = chord(range.lights, 3 * i, l);
    if (d < best) {
      best = d;
      nearest = i;
    }
  }
  if (best <= range.radius) return l;
  // Along the great circle from the nearest capture light n towards l, stop at chord = radius.
  const n: Vec3 = [range.lights[3 * nearest], range.lights[3 * nearest + 1], range.lights[3 * nearest + 2]];
  const total = 2 * Math.asin(Math.min(1, best / 2));
  const keep = 2 * Math.asin(Math.min(1, range.radius / 2));
  const sinTotal = Math.sin(total);
  if (!(sinTotal > 1e-9)) return n; // opposite (impossible on the upper hemisphere) or coincident
  const a = Math.sin(total - keep) / sinTotal;
  const b = Math.sin(keep) / sinTotal;
  return sanitizeLight([a * n[0] + b * x, a * n[1] + b * y, a * n[2] + b * z]);
}

/**
 * Brightness factor for a light below the lowest capture light: the image rendered at
 * the raised light is dimmed by the cosine falloff a roughly camera-facing surface
 * would see, z / z_min — in linear units, or (z / z_min)^(1/2.2) on display values —
 * so a light sinking to the horizon fades towards dark instead of holding the lowest
 * capture's brightness (or blowing up, as the unguarded polynomial does). 1 inside.
 * Measured in docs/stability: 4–8 dB closer to the truth than either at grazing lights.
 */
export function extrapolationDamping(range: LightRange, light: Readonly<ArrayLike<number>>, linear: boolean): number {
  const z = sanitizeLight(light)[2];
  if (z >= range.minZ || !(range.minZ > 0)) return 1;
  const f = z / range.minZ;
  return linear ? f : Math.pow(f, 1 / 2.2);
}

export interface CoverageGap {
  quadrant: 'upper-right' | 'upper-left' | 'lower-left' | 'lower-right';
  /** 'low' below `splitDegrees`, 'high' at or above. */
  band: 'low' | 'high' | 'all';
  message: string;
}

const QUADRANTS = ['upper-right', 'upper-left', 'lower-left', 'lower-right'] as const;

/** Image quadrant of a light's azimuth (x right, y up = towards row 0). Lights near the pole belong to none. */
function quadrantOf(l: Readonly<Vec3>): number {
  if (Math.hypot(l[0], l[1]) < 0.05) return -1;
  return l[0] >= 0 ? (l[1] >= 0 ? 0 : 3) : l[1] >= 0 ? 1 : 2;
}

/**
 * Hemisphere cells without any light: each image quadrant of azimuth, split at
 * `splitDegrees` of elevation. A quadrant empty in both bands is one gap ('all').
 *
 * @example
 * coverageGaps(lights).map((g) => g.message); // ["no light in the lower-left quadrant below 40° elevation"]
 */
export function coverageGaps(lights: readonly Readonly<Vec3>[], splitDegrees = 40): CoverageGap[] {
  const seen = QUADRANTS.map(() => ({ low: false, high: false }));
  for (const l of lights) {
    const q = quadrantOf(l);
    if (q < 0) continue;
    if (elevationDegrees(l) < splitDegrees) seen[q].low = true;
    else seen[q].high = true;
  }
  const gaps: CoverageGap[] = [];
  seen.forEach((s, q) => {
    const quadrant = QUADRANTS[q];
    if (!s.low && !s.high) gaps.push({ quadrant, band: 'all', message: `no light in the ${quadrant} quadrant at any elevation` });
    else if (!s.low) gaps.push({ quadrant, band: 'low', message: `no light in the ${quadrant} quadrant below ${splitDegrees}° elevation` });
    else if (!s.high) gaps.push({ quadrant, band: 'high', message: `no light in the ${quadrant} quadrant at or above ${splitDegrees}° elevation` });
  });
  return gaps;
}

/**
 * Lights whose elevations span less than this (and more than a ring's RING_SPREAD_DEGREES)
 * form a band: ptm/lptm and hsh 12 planes are then weighed by how they extrapolate in
 * elevation (core/stability.ts elevationBlocks: the lowest and the highest third of the
 * lights left out in turn), not by leave-one-out, and ptm is switched at the usual
 * SWITCH_MARGIN_DB (the score sees the extrapolation that GAP_SWITCH_MARGIN_DB makes up
 * for). On 24 bands cut from the six real captures (the lights within 10° and 15° of the
 * median elevation, the lowest and the highest 40 %; spreads of 15°–48°), scored on
 * their held-out photos at every elevation (bench/elevation-bands.ts,
 * docs/stability/bands.md), swapping on leave-one-out lost 16.6 dB over the 24 against
 * the better of the two (8.8 at worst), on the elevation cross-validation at a 1 dB
 * margin 2.9 (1.5 at worst). On synthetic bands at 10°–35° neither score saw that hsh 12
 * was 2 dB better above the band. The full domes here span 58°–85°.
 */
export const BAND_SPREAD_DEGREES = 50;

/** Whether the lights form a band of elevations (BAND_SPREAD_DEGREES), where ptm/lptm are weighed against hsh 12, and hsh 27/48 against its first 4 terms, by how they extrapolate in elevation. */
export function isBand(lights: readonly Readonly<Vec3>[]): boolean {
  return elevationSpread(lights) < BAND_SPREAD_DEGREES;
}

/**
 * Lights at two elevations (two rings): their elevations fall in two groups, each within
 * RING_SPREAD_DEGREES, with a gap of at least this between them. There PTM's dependence on
 * elevation (its constant and lu² + lv²) is set by the two elevations alone, and leave-one-
 * out and the cross-validation over elevation, which predict one ring's lights from lights
 * on both, do not see it run away above and below them, where the viewer's guard lets the
 * light go (2.5× the lights' median spacing: over 50° here). ptm and lptm are written as hsh
 * 12 planes there. In the stability study (32 lights at 10° and 30°, the synthetic scene,
 * held out over 12°–85°), ptm and lptm were 2.7 and 3.2 dB under hsh 12 planes, whose first
 * order extrapolates less; on synthrti's Dome/ lights at 10° and 30° (bench/elevation-bands.ts,
 * scored on Test/ at 20°–80°), ptm was 3.9–11.9 dB under them on all five sets, and the
 * cross-validation put it ahead. No real capture's lights here lie at two elevations.
 */
export const TWO_RINGS_GAP_DEGREES = 10;

/** The mean elevations of the two rings the lights lie on (TWO_RINGS_GAP_DEGREES), or null. */
export function twoRings(lights: readonly Readonly<Vec3>[]): [number, number] | null {
  const e = lights.map((l) => elevationDegrees(l)).sort((a, b) => a - b);
  if (e.length < 2) return null;
  // (split at the widest gap between consecutive elevations)
  let cut = 1;
  for (let i = 2; i < e.length; i++) if (e[i] - e[i - 1] > e[cut] - e[cut - 1]) cut = i;
  const low = e.slice(0, cut);
  const high = e.slice(cut);
  const ring = (g: number[]): boolean => g.length >= 3 && g[g.length - 1] - g[0] < RING_SPREAD_DEGREES;
  if (!ring(low) || !ring(high) || high[0] - low[low.length - 1] < TWO_RINGS_GAP_DEGREES) return null;
  const mean = (g: number[]): number => g.reduce((x, y) => x + y, 0) / g.length;
  return [mean(low), mean(high)];
}

/** Condition number of AᵀA for a design matrix A (N × T). */
export function designCondition(a: Float64Array, n: number, t: number): number {
  return conditionNumber(gram(a, n, t), t);
}

/** Columns 0…k−1 of an N × T matrix. */
export function leadingColumns(a: Float64Array, n: number, t: number, k: number): Float64Array {
  if (k === t) return a;
  const out = new Float64Array(n * k);
  for (let i = 0; i < n; i++) for (let j = 0; j < k; j++) out[i * k + j] = a[i * t + j];
  return out;
}

export interface TermFitChoice {
  /** Terms actually fitted (a prefix of the basis's fit order, fitColumns); the rest get zero coefficients. */
  terms: number;
  /** Relative ridge weight (see ridgeProjection). */
  lambda: number;
  /** Leave-one-out PSNR (dB, mean over lights) of the choice and of the plain full-order fit. */
  looPsnr: number;
  defaultLooPsnr: number;
  /** Condition number of AᵀA at the requested order. */
  condition: number;
  /** The highest order the choice was allowed (termOrderCap); below the requested order, the lights were too few for it. */
  maxTerms: number;
  tried: { terms: number; lambda: number; looPsnr: number }[];
}

/** Relative ridge weights tried; the first is the encoder's historical fixed ridge. */
export const RIDGE_CANDIDATES = [1e-6, 1e-4, 1e-3, 1e-2, 3e-2, 0.1, 0.3];
/** A choice other than (full order, 1e-6) must beat it by this much in leave-one-out PSNR. */
export const TERM_FIT_MARGIN_DB = 0.1;

/**
 * Choose the order (among `orders`, nested prefixes of A's columns) and ridge λ of a
 * least-squares fit by exact leave-one-out over lights on sample pixels (G = Y·Yᵀ).
 * Well-spread lights keep the full order and the tiny ridge unless another candidate
 * wins by TERM_FIT_MARGIN_DB. Orders above `maxTerms` (orderCap) are scored, for the
 * report, but not chosen: the highest order allowed with the tiny ridge takes the full
 * order's place.
 */
export function chooseTermFit(
  a: Float64Array,
  n: number,
  t: number,
  orders: readonly number[],
  g: Float64Array,
  columns: number,
  storage?: { y: SampleMatrix; columns: number },
  maxTerms = t,
): TermFitChoice {
  const condition = designCondition(a, n, t);
  const tried: TermFitChoice['tried'] = [];
  const eligible = orders.filter((o) => o <= t);
  const top = Math.max(...eligible.filter((o) => o <= maxTerms), Math.min(...eligible));
  let best = { terms: top, lambda: RIDGE_CANDIDATES[0], looPsnr: -Infinity };
  let fallback = { ...best };
  let defaultLooPsnr = -Infinity;
  // (AᵀY on the storage columns once, for every order's and ridge's coefficient ranges)
  const products = storage && storageProducts(a, n, t, storage);
  for (const k of eligible) {
    const ak = leadingColumns(a, n, t, k);
    for (const lambda of RIDGE_CANDIDATES) {
      const looPsnr = scoredLeaveOneOut(ak, n, k, lambda, g, columns, products);
      tried.push({ terms: k, lambda, looPsnr });
      if (k === t && lambda === RIDGE_CANDIDATES[0]) defaultLooPsnr = looPsnr;
      if (k === top && lambda === RIDGE_CANDIDATES[0]) fallback = { terms: k, lambda, looPsnr };
      if (k <= top && looPsnr > best.looPsnr) best = { terms: k, lambda, looPsnr };
    }
  }
  if (!(best.looPsnr > fallback.looPsnr + TERM_FIT_MARGIN_DB)) best = fallback;
  return { ...best, defaultLooPsnr, condition, maxTerms: top, tried };
}

/**
 * The highest nested order a fit may use with `n` lights: the full order from
 * FRAGILE_LIGHTS_PER_TERM lights per term, otherwise the highest lower order that has
 * them (the lowest order at worst). With fewer than 1.5 lights per term leave-one-out
 * still chose the full order in some of the stability study's encodes and lost up to
 * 1 dB on held-out lights to the next lower order (hsh 9 on item11 with 11 lights).
 */
export function orderCap(orders: readonly number[], terms: number, n: number): number {
  const eligible = orders.filter((o) => o <= terms);
  const allowed = eligible.filter((o) => n >= FRAGILE_LIGHTS_PER_TERM * o);
  return allowed.length ? Math.max(...allowed) : Math.min(...eligible);
}

/**
 * The highest order a ptm/hsh fit may use with `n` lights: hsh 9/16 terms keep
 * FRAGILE_LIGHTS_PER_TERM lights per term (orderCap), but never go under 4 terms (1 term,
 * a constant image, lost 3–11 dB against 4 terms with 5 lights on the real captures);
 * ptm keeps its 6 terms down to 6 lights. Its lower orders (3 terms: constant and linear
 * in lu, lv) held unseen lights worse than the full ptm in the stability study (item11
 * with 6 lights: 0.88 dB under hsh 12 planes, against 0.35 dB), and hsh 12 planes, which
 * the encoder's basis guard weighs against it, is the better fallback there.
 */
export function termOrderCap(family: 'ptm' | 'hsh', terms: number, n: number): number {
  return family === 'hsh' ? Math.max(Math.min(terms, 4), orderCap(nestedOrders('hsh', terms), terms, n)) : terms;
}

/** Bytes of coefficient range per quantization step (planes are stored as 8-bit JPEG). */
const STORAGE_LEVELS = 255;
/** Noise variance of a stored plane in quantization steps² (rounding 1/12 plus JPEG at usual qualities). */
const STORAGE_NOISE_STEPS2 = 0.25;

/**
 * What the storage noise of chooseTermFit's candidates is measured on: AᵀY (`rows` × C,
 * row q = Σ_i a_iq·y_i, held column by column: ay[j·rows + q]) of a design A (N × rows) on
 * the storage columns of the samples.
 * A candidate of order k ≤ rows and ridge μ has coefficients V = (A_kᵀA_k + μI)⁻¹·(AᵀY)_k
 * (its first k rows: nested orders are A's leading columns), k² multiply–adds a column
 * instead of k·N for P·Y. Made once for all of a design's candidates.
 */
export interface StorageProducts {
  ay: Float64Array;
  rows: number;
  columns: number;
}

/** StorageProducts of design A (N × T) on the storage samples (N × C). */
export function storageProducts(a: Float64Array, n: number, t: number, storage: { y: SampleMatrix; columns: number }): StorageProducts {
  const c = storage.columns;
  const y = storage.y;
  const rows = new Float64Array(t * c);
  // row by row of Y (contiguous reads), every coefficient's sum from one read of each row
  for (let i = 0; i < n; i++) {
    const row = i * c;
    for (let q = 0; q < t; q++) {
      const w = a[i * t + q];
      if (w === 0) continue;
      const o = q * c;
      for (let j = 0; j < c; j++) rows[o + j] += w * y[row + j];
    }
  }
  // kept column by column (a column's T sums together), as addStorageNoise reads them
  const ay = new Float64Array(c * t);
  for (let q = 0; q < t; q++) for (let j = 0; j < c; j++) ay[j * t + q] = rows[q * c + j];
  return { ay, rows: t, columns: c };
}

/**
 * Add to per-light errors what 8-bit storage will cost: every plane shares one
 * quantization step (the widest plane's range / 255, encoder/fits.ts quantizePlanes),
 * and plane noise reaches light i as Σ_k w_ik²·noise. An ill-conditioned fit has huge
 * coefficient ranges, so this is where it fails, not in the float fit. The fit's
 * coefficients at the storage columns come from `products` (of a design whose leading
 * columns are A's).
 */
function addStorageNoise(errors: Float64Array, a: Float64Array, n: number, t: number, lambda: number, products: StorageProducts): void {
  const { ay, columns: c } = products;
  // (A_kᵀA_k + μI)⁻¹ as ridgeProjection regularizes it (the same matrix and ridge)
  const identity = new Float64Array(t * t);
  for (let q = 0; q < t; q++) identity[q * t + q] = 1;
  const m = solveRelativeRidge(gram(a, n, t), t, identity, t, lambda);
  // column by column: each coefficient's value there, summed over r in order as a row of M
  // times the column's products, and its running range
  const stride = products.rows;
  const lo = new Float64Array(t).fill(Infinity);
  const hi = new Float64Array(t).fill(-Infinity);
  for (let j = 0; j < c; j++) {
    const o = j * stride;
    for (let q = 0; q < t; q++) {
      const mq = q * t;
      let v = 0;
      for (let r = 0; r < t; r++) v += m[mq + r] * ay[o + r];
      if (v < lo[q]) lo[q] = v;
      if (v > hi[q]) hi[q] = v;
    }
  }
  let widest = 0;
  for (let q = 0; q < t; q++) widest = Math.max(widest, hi[q] - lo[q]);
  const noise = (widest / STORAGE_LEVELS) ** 2 * STORAGE_NOISE_STEPS2;
  for (let i = 0; i < n; i++) {
    let w2 = 0;
    for (let q = 0; q < t; q++) w2 += a[i * t + q] * a[i * t + q];
    errors[i] += noise * w2;
  }
}

/**
 * The leave-one-out PSNR of chooseTermFit for one order and ridge (storage noise
 * included when `storage` is given), each light left out with its `blocks` neighbours.
 */
export function blockedLeaveOneOutPsnr(
  a: Float64Array,
  n: number,
  t: number,
  choice: { terms: number; lambda: number },
  g: Float64Array,
  columns: number,
  blocks: readonly (readonly number[])[],
  storage?: { y: SampleMatrix; columns: number },
  scored?: readonly number[],
): number {
  const ak = leadingColumns(a, n, t, choice.terms);
  return scoredLeaveOneOut(ak, n, choice.terms, choice.lambda, g, columns, storage && storageProducts(ak, n, choice.terms, storage), blocks, scored);
}

/** Lights left out together, and the lights scored, of a cross-validation other than plain leave-one-out. */
export interface HoldOutBlocks {
  /** blocks[i]: the lights left out with light i. */
  blocks: number[][];
  /** The lights whose errors are averaged (all when absent). */
  scored?: number[];
}

/**
 * Elevation extrapolation as a cross-validation: the lowest third of the lights (by
 * elevation) is left out and predicted from the rest, then the highest third; only those
 * two thirds are scored. Unseen lights above and below a band of captured elevations are
 * extrapolations in elevation, which plain leave-one-out (each light has neighbours in
 * the band) does not see. Null when a third would leave fewer than `minKept` lights.
 *
 * @example
 * elevationBlocks(lights, 7)?.scored; // indices of the 2·⌊N/3⌋ outermost lights
 */
export function elevationBlocks(lights: readonly Readonly<Vec3>[], minKept: number): HoldOutBlocks | null {
  const n = lights.length;
  const k = Math.floor(n / 3);
  if (k < 2 || n - k < minKept) return null;
  const order = lights.map((l, i) => ({ i, e: elevationDegrees(l) })).sort((x, y) => x.e - y.e || x.i - y.i);
  const low = order.slice(0, k).map((o) => o.i);
  const high = order.slice(n - k).map((o) => o.i);
  const blocks: number[][] = lights.map(() => []);
  for (const third of [low, high]) for (const i of third) blocks[i] = third.filter((j) => j !== i);
  return { blocks, scored: [...low, ...high] };
}

/** Mean leave-one-out PSNR of one candidate fit (design A, N × T), with what 8-bit storage adds when `products` (of A or a design it leads) are given. */
function scoredLeaveOneOut(
  a: Float64Array,
  n: number,
  t: number,
  lambda: number,
  g: Float64Array,
  columns: number,
  products?: StorageProducts,
  blocks?: readonly (readonly number[])[],
  scored?: readonly number[],
): number {
  const errors = ridgeLeaveOneOut(a, n, t, lambda, g, columns, blocks);
  if (products) addStorageNoise(errors, a, n, t, lambda, products);
  return meanPsnrOfErrors(scoredErrors(errors, scored));
}

/** The errors of the scored lights (all when `scored` is absent). */
function scoredErrors(errors: Float64Array, scored?: readonly number[]): Float64Array {
  return scored ? Float64Array.from(scored, (i) => errors[i]) : errors;
}

/**
 * Leave-one-out PSNR (dB, mean over lights) of the ptm lrgb model, and of the rgb model
 * with the same fit on the same pixels, (core/project.ts: the
 * luminance S = R + G + B fitted with design A, colour = a · S with a per-pixel albedo
 * a_c = Σ y_c·S / Σ S²) on samples Y (N × 3P, RGB interleaved per pixel), with the order
 * and ridge of `choice`. Colour y_c = a_c·S + r_c: the left-out error is a_c times the
 * luminance's left-out error plus the part of the colour the albedo cannot follow, r_c
 * (coloured highlights; taken at the full fit, as the albedo barely moves with one light).
 */
export function lrgbLeaveOneOutPsnr(
  a: Float64Array,
  n: number,
  t: number,
  choice: { terms: number; lambda: number },
  y: SampleMatrix,
  columns: number,
  blocks?: readonly (readonly number[])[],
  scored?: readonly number[],
): { lrgb: number; rgb: number } {
  const pixels = Math.floor(columns / 3);
  const weighted = new Float64Array(n * pixels);
  const chroma = new Float64Array(n);
  const lum = new Float64Array(n);
  for (let p = 0; p < pixels; p++) {
    let ss = 0;
    for (let i = 0; i < n; i++) {
      const o = i * columns + 3 * p;
      lum[i] = y[o] + y[o + 1] + y[o + 2];
      ss += lum[i] * lum[i];
    }
    if (!(ss > 0)) continue;
    let w2 = 0;
    for (let c = 0; c < 3; c++) {
      let sy = 0;
      for (let i = 0; i < n; i++) sy += y[i * columns + 3 * p + c] * lum[i];
      const albedo = sy / ss;
      w2 += albedo * albedo;
      for (let i = 0; i < n; i++) chroma[i] += (y[i * columns + 3 * p + c] - albedo * lum[i]) ** 2;
    }
    const w = Math.sqrt(w2);
    for (let i = 0; i < n; i++) weighted[i * pixels + p] = w * lum[i];
  }
  const ak = leadingColumns(a, n, t, choice.terms);
  const errors = ridgeLeaveOneOut(ak, n, choice.terms, choice.lambda, sampleGram(weighted, n, pixels), 3 * pixels, blocks);
  for (let i = 0; i < n; i++) errors[i] += chroma[i] / (3 * pixels);
  // the same fit per channel on the same pixels, for the difference the colour model makes
  const rgb = ridgeLeaveOneOut(ak, n, choice.terms, choice.lambda, sampleGram(y, n, 3 * pixels), 3 * pixels, blocks);
  return { lrgb: meanPsnrOfErrors(scoredErrors(errors, scored)), rgb: meanPsnrOfErrors(scoredErrors(rgb, scored)) };
}

/**
 * Projection (T × N) of a choice: ridge fit on the first `terms` columns of `a` (a design
 * in fit order: fitDesign), zero rows after; with `columns` (fitColumns of that design),
 * its rows in the basis's own term order, as the planes are written; with `centring`
 * (zonalCentring of that design), the constant's row takes back what the centred columns
 * took from it.
 */
export function choiceProjection(a: Float64Array, n: number, t: number, terms: number, lambda: number, columns?: readonly number[], centring?: Centring | null): Float64Array {
  const fitted = ridgeProjection(leadingColumns(a, n, t, terms), n, terms, lambda);
  // a design with centred columns (zonalCentring, by term: here in fit order); with a lift,
  // the constant's column holds terms past the first `terms` too, whose rows it then sets
  let p = fitted;
  if (centring?.lift && terms < t) {
    p = new Float64Array(t * n);
    p.set(fitted);
  }
  const rows = p.length / n;
  if (centring) uncentreProjection(p, n, rows, columns ? remapCentring(centring, columns, rows) : centring);
  if (rows === t && !columns) return p;
  const out = new Float64Array(t * n);
  for (let r = 0; r < rows; r++) out.set(p.subarray(r * n, (r + 1) * n), (columns ? columns[r] : r) * n);
  return out;
}

/** Nested orders a basis can fall back to: prefixes of its terms in fit order (fitColumns). */
export function nestedOrders(basis: 'ptm' | 'hsh', terms: number): number[] {
  return (basis === 'ptm' ? [1, 3, 6] : [1, 4, 9, 16]).filter((k) => k <= terms);
}

/**
 * The orders a fit of `n` lights chooses among: nestedOrders, except for hsh of 9 terms or
 * more on a band of elevations (`band`) with the lights for 9 terms (termOrderCap), which
 * goes no lower than 6 in fit order (fitColumns: its first 4 terms and the two sectoral
 * ones of order 2): 6, 9 and 16. With fewer lights, the cap holds it at 4 terms as on a
 * dome: in the stability study, 6 terms on bands of 10 and 11 lights (every fourth light
 * of realrti item5 and item11, spanning 48°–50°) were 2.8 and 0.2 dB under 4.
 *
 * Leave-one-out among a band's own lights cannot see how a fit extrapolates to lights
 * above and below it, and it often chose the first 4 terms there, which hold no more
 * than a linear change of the image around the band. On the 23 bands of 9 lights or more
 * cut from the six real captures (bench/elevation-bands.ts, docs/stability/bands.md),
 * scored on their held-out photos at every elevation, hsh 27 as written gained 16.4 dB
 * in all over stop 32's nested orders (up to 3.1 on one band, at worst −0.13), and was
 * more than 0.5 dB under the better of ptm and hsh 12 planes on none (4 before: up to
 * 2.4 dB). On synthrti's Dome/ lights cut the same way and scored on Test/ (lights at
 * discrete elevations: 10°, 30°, 50°, 70°, 90°), nothing changed but two elevations
 * (UNDETERMINED_CONDITION).
 */
export function termOrders(basis: 'ptm' | 'hsh', terms: number, n: number, band: boolean, a: Float64Array): number[] {
  if (!(basis === 'hsh' && band && terms >= 9 && termOrderCap(basis, terms, n) >= 9)) return nestedOrders(basis, terms);
  return [6, 9, 16].filter((k) => k <= terms && (k === 6 || designCondition(leadingColumns(a, n, terms, k), n, k) <= UNDETERMINED_CONDITION));
}

/**
 * Above this condition number of AᵀA a term fit has directions that its lights do not set
 * at all: the smallest ridge candidate (1e-6 of AᵀA's mean diagonal, about 1e-7 of its
 * largest eigenvalue over 9 terms) outweighs them, so the ridge, not the photos, decides
 * them. On a band, termOrders takes no such order above 6: lights at two elevations
 * (synthrti's Dome/ lights at 10° and 30°: 2.9e10 for hsh's 9 terms, 11 for its 6 in
 * fit order) cannot separate its three terms of order m = 0, and 9 terms held Test/'s
 * lights at 20°–80° 10–18 dB under 6 (bench/elevation-bands.ts). The real captures' bands
 * reach 8.3e6 (realrti item9's 11 lights within 10° of the median elevation; 3.9e5 and
 * below on the bands of 14 lights or more, where 9 terms may be taken).
 */
export const UNDETERMINED_CONDITION = 1e8;

/**
 * The order in which nested fits take a basis's terms (designMatrix's columns). ptm's, and
 * hsh's up to 4 terms, as they are. hsh from 9 terms takes the two sectoral terms of order 2
 * (H₂^±2, columns 4 and 8: cos 2φ and sin 2φ, times a function of elevation that
 * vanishes at the pole and the horizon) before the other three (H₂^0
 * and H₂^±1): on a band of elevations those three are nearly multiples of order 1's, set
 * by how the band's few elevations happen to lie, while the sectoral ones hold how the
 * image changes around the band, as PTM's quadratic terms do (termOrders). On realrti
 * item1's band of 14 lights (46° ± 10°) in the stability study, hsh 27 as its first 4
 * terms held the held-out lights at 32.9 dB, ptm at 34.2 and these 6 terms at 34.3.
 */
export function fitColumns(basis: 'ptm' | 'hsh', terms: number): number[] {
  const columns = Array.from({ length: terms }, (_, i) => i);
  if (basis === 'hsh' && terms >= 9) columns.splice(5, 4, 8, 5, 6, 7);
  return columns;
}

/**
 * Design matrix A (N × T) of a term fit with its columns in fit order (fitColumns): the
 * design nested orders and chooseTermFit take. On a ring whose lights leave the terms'
 * change with elevation to the ridge (zonalCentring), the columns that change with
 * elevation alone are centred on the constant term.
 */
export function fitDesign(lights: readonly Vec3[], basis: 'ptm' | 'hsh', terms: number, linear = false, centring: Centring | null = zonalCentring(lights, basis, terms, linear)): Float64Array {
  const plain = designMatrix(lights, basis, terms);
  const a = centring ? centreColumns(plain, lights.length, terms, centring) : plain;
  const columns = fitColumns(basis, terms);
  if (columns.every((c, i) => c === i)) return a;
  const out = new Float64Array(a.length);
  for (let i = 0; i < lights.length; i++) for (let j = 0; j < terms; j++) out[i * terms + j] = a[i * terms + columns[j]];
  return out;
}

/**
 * The projection (T × N, the basis's own term order) of a ptm/hsh fit of the first `k` terms
 * in fit order with relative ridge `lambda` on these lights: choiceProjection of their
 * fitDesign (given as `a` where the caller has it), with its fitColumns and zonalCentring.
 */
export function termProjection(lights: readonly Vec3[], basis: 'ptm' | 'hsh', terms: number, k: number, lambda: number, linear = false, a?: Float64Array): Float64Array {
  const centring = zonalCentring(lights, basis, terms, linear);
  return choiceProjection(a ?? fitDesign(lights, basis, terms, linear, centring), lights.length, terms, k, lambda, fitColumns(basis, terms), centring);
}

/** Lights per term below which a fit gets the fragile-fit warning. */
export const FRAGILE_LIGHTS_PER_TERM = 1.5;

/**
 * Below this elevation of a capture's highest light, lightWarnings says that lights nearer
 * the pole are extrapolated (the full domes of the real captures reach 81°–85°; a band of
 * elevations, such as the stability study's rings of ±10°, stops near 55°).
 */
export const HIGHEST_LIGHT_WARNING_DEGREES = 65;

/**
 * Warnings about a capture's lights for a model needing `terms` unknowns per channel:
 * unsampled hemisphere cells, a high lowest elevation (the viewer clamps below it), a low
 * highest elevation, and a light count between the terms and 1.5× the terms.
 */
export function lightWarnings(lights: readonly Readonly<Vec3>[], label: string, terms: number): string[] {
  const out: string[] = [];
  const gaps = coverageGaps(lights);
  if (gaps.length) out.push(`lights leave parts of the hemisphere unsampled: ${gaps.map((g) => g.message).join('; ')}; relighting there is extrapolated (the viewer holds lights at the edge of the captured range)`);
  const lowest = Math.min(...lights.map((l) => elevationDegrees(l)));
  if (lowest > 25) out.push(`the lowest light is at ${lowest.toFixed(0)}° elevation; lower lights are extrapolated, and the viewer clamps them to ${lowest.toFixed(0)}°`);
  const highest = Math.max(...lights.map((l) => elevationDegrees(l)));
  if (highest < HIGHEST_LIGHT_WARNING_DEGREES)
    out.push(`the highest light is at ${highest.toFixed(0)}° elevation; lights nearer the camera's axis are extrapolated (the viewer holds lights within reach of the captured ones)`);
  if (lights.length < FRAGILE_LIGHTS_PER_TERM * terms)
    out.push(`${lights.length} lights for ${label} (${terms} unknowns per channel, fewer than ${FRAGILE_LIGHTS_PER_TERM}× as many lights): the fit is fragile (the encoder chooses its order and ridge, or the PCA kernel, by leave-one-out over lights)`);
  return out;
}
