/**
 * Coefficient quantization (FORMAT.md): a byte b of plane p stands for
 * c = (b/255 − bias) · scale, with scale = max − min and bias = −min / (max − min);
 * the range is taken per plane from quantiles, and outliers are clamped.
 */

/** Default quantile pair: RELIGHT's 0.25 % – 99.75 %. */
export const DEFAULT_QUANTILE = 0.0025;
const MIN_RANGE = 1e-3;

export interface PlaneRange {
  min: number;
  max: number;
}

/**
 * Planes held as 16-bit codes (half the memory of float32): plane k's value v as
 * round((v − lo[k]) / step[k]), clamped to 0…65535, so v ≈ lo[k] + code · step[k].
 */
export interface PlaneCodes {
  lo: ArrayLike<number>;
  step: ArrayLike<number>;
}

/** Plane files held as 16-bit codes: file j's array holds planes 3j … 3j + 2, interleaved (3 codes a pixel, a file's RGB). */
export interface CodedFiles {
  files: Uint16Array[];
  codes: PlaneCodes;
}

/** k-th smallest of a (reordered in place), Floyd–Rivest-free Hoare quickselect. */
function select(a: Float64Array, k: number, lo = 0, hi = a.length - 1): number {
  while (hi > lo) {
    const pivot = a[(lo + hi) >> 1];
    let i = lo;
    let j = hi;
    while (i <= j) {
      while (a[i] < pivot) i++;
      while (a[j] > pivot) j--;
      if (i <= j) {
        const t = a[i];
        a[i] = a[j];
        a[j] = t;
        i++;
        j--;
      }
    }
    if (k <= j) hi = j;
    else if (k >= i) lo = i;
    else return a[k];
  }
  return a[k];
}

/** Most values a plane's quantile range is taken from (quantileRange). */
export const QUANTILE_SAMPLES = 1 << 20;

/**
 * The stride of quantileRange's sample of n values: values[0], values[step], … (so the
 * same range comes from that sample gathered elsewhere, with maxSamples = its length).
 */
export function quantileStep(n: number, maxSamples = QUANTILE_SAMPLES): number {
  return Math.max(1, Math.floor(n / maxSamples));
}

/**
 * Quantile range of a strided sample of at most `maxSamples` values, by selection
 * (quickselect) rather than a full sort: the same order statistics, in linear time.
 */
export function quantileRange(values: ArrayLike<number>, quantile = DEFAULT_QUANTILE, maxSamples = QUANTILE_SAMPLES): PlaneRange {
  const n = values.length;
  const step = quantileStep(n, maxSamples);
  const count = Math.ceil(n / step);
  if (count >= TAIL_MIN_SAMPLES) {
    const tails = tailQuantiles(values, step, count, Math.min(count - 1, Math.floor(quantile * (count - 1))), Math.max(0, Math.ceil((1 - quantile) * (count - 1))));
    if (tails) return widenRange(tails[0], tails[1]);
  }
  const sample = new Float64Array(Math.ceil(n / step));
  let k = 0;
  for (let i = 0; i < n; i += step) sample[k++] = values[i];
  const s = sample.subarray(0, k);
  // NaN sorts last in TypedArray sort; selection would misplace it, so fall back
  for (let i = 0; i < k; i++) if (s[i] !== s[i]) return widenRange(...sortedPair(s, quantile));
  const lo = select(s, Math.min(k - 1, Math.floor(quantile * (k - 1))));
  const hi = select(s, Math.max(0, Math.ceil((1 - quantile) * (k - 1))));
  return widenRange(lo, hi);
}

/** Below this many samples the plain selection is as fast. */
const TAIL_MIN_SAMPLES = 1 << 14;
/** Every PILOT-th sample estimates the thresholds (odd, so that it does not fall on the same image columns). */
const PILOT = 37;

/**
 * The lo-th and hi-th smallest (0-based) of the strided sample values[0], values[step], …
 * (`count` of them) without copying it: thresholds from a pilot subsample, one pass
 * keeping the values beyond them (and counting those at them), selection among those.
 * The same order statistics as selecting on the whole sample (about 3× faster at 16.7 MP:
 * the pass is bound by reading the plane); null (use the plain path) where the
 * thresholds miss or a NaN is seen.
 */
function tailQuantiles(values: ArrayLike<number>, step: number, count: number, lo: number, hi: number): [number, number] | null {
  const fromTop = count - 1 - hi;
  if (lo > hi || 8 * (lo + fromTop + 2) > count) return null;
  const pilotStep = step * PILOT;
  const pilot = new Float64Array(Math.ceil(values.length / pilotStep));
  let m = 0;
  for (let i = 0; i < values.length; i += pilotStep) {
    const v = values[i];
    if (v !== v) return null;
    pilot[m++] = v;
  }
  // pilot ranks expecting about three times the needed values beyond each threshold (and a margin)
  const rLo = Math.min(m - 1, Math.floor((3 * (lo + 1) * m) / count) + 8);
  const rHi = Math.max(0, m - 1 - Math.floor((3 * (fromTop + 1) * m) / count) - 8);
  if (rLo >= rHi) return null;
  const tLo = select(pilot, rLo);
  const tHi = select(pilot, rHi);
  if (!(tLo < tHi)) return null;
  const capLo = 8 * (lo + 1) + 4096;
  const capHi = 8 * (fromTop + 1) + 4096;
  const below = new Float64Array(capLo);
  const above = new Float64Array(capHi);
  // values strictly beyond the thresholds are kept, values at them only counted (planes have ties)
  let nb = 0;
  let na = 0;
  let atLo = 0;
  let atHi = 0;
  // four values at a time: most lie strictly between the thresholds, and one test of all
  // four skips them (1.5–2× faster warm than five tests a value); a group with any other
  // value, and the last values, are tallied one by one (inline: a closure for them made the
  // first call, the one an encode's workers make, slower than before)
  const length = values.length;
  const group = 4 * step;
  const groups = length - 3 * step;
  for (let i = 0; i < length; i += group) {
    if (i < groups) {
      const v0 = values[i];
      const v1 = values[i + step];
      const v2 = values[i + 2 * step];
      const v3 = values[i + 3 * step];
      if (v0 > tLo && v0 < tHi && v1 > tLo && v1 < tHi && v2 > tLo && v2 < tHi && v3 > tLo && v3 < tHi) continue;
    }
    for (let k = i, end = Math.min(length, i + group); k < end; k += step) {
      const v = values[k];
      if (v > tLo && v < tHi) continue;
      if (v < tLo) {
        if (nb === capLo) return null;
        below[nb++] = v;
      } else if (v > tHi) {
        if (na === capHi) return null;
        above[na++] = v;
      } else if (v === tLo) atLo++;
      else if (v === tHi) atHi++;
      else return null; // NaN
    }
  }
  // every value ≤ tLo was seen: the lo-th smallest is among them if there are more than lo
  let a: number;
  if (nb > lo) a = select(below.subarray(0, nb), lo);
  else if (nb + atLo > lo) a = tLo;
  else return null;
  let b: number;
  if (na > fromTop) b = select(above.subarray(0, na), na - 1 - fromTop);
  else if (na + atHi > fromTop) b = tHi;
  else return null;
  return [a, b];
}

function sortedPair(s: Float64Array, quantile: number): [number, number] {
  const k = s.length;
  const sorted = s.sort();
  return [sorted[Math.min(k - 1, Math.floor(quantile * (k - 1)))], sorted[Math.max(0, Math.ceil((1 - quantile) * (k - 1)))]];
}

/** Make sure a range is finite and not degenerate. */
export function widenRange(min: number, max: number): PlaneRange {
  let lo = Number.isFinite(min) ? min : 0;
  let hi = Number.isFinite(max) ? max : 0;
  if (hi - lo < MIN_RANGE) {
    const mid = (hi + lo) / 2;
    lo = mid - MIN_RANGE / 2;
    hi = mid + MIN_RANGE / 2;
  }
  return { min: lo, max: hi };
}

/**
 * The ranges planes are quantized over: each plane's own, or with `shared` every plane the
 * widest's width, centred on its own range (equal error per plane). Planes `fixed` (lrgb's
 * albedo) keep theirs and do not count toward the widest.
 */
export function quantizedRanges(ranges: readonly PlaneRange[], shared: boolean, fixed: (p: number) => boolean = () => false): PlaneRange[] {
  const step = Math.max(...ranges.map((r, p) => (fixed(p) ? 0 : r.max - r.min)));
  return ranges.map((range, p) => {
    if (!shared || fixed(p)) return range;
    const mid = (range.min + range.max) / 2;
    return { min: mid - step / 2, max: mid + step / 2 };
  });
}

/** scale and bias as info.json stores them. */
export function rangeToScaleBias(range: PlaneRange): { scale: number; bias: number } {
  const scale = range.max - range.min;
  return { scale, bias: -range.min / scale };
}

/** Byte for a coefficient, clamped to 0…255. */
export function quantizeValue(c: number, scale: number, bias: number): number {
  const b = Math.round((c / scale + bias) * 255);
  return b < 0 ? 0 : b > 255 ? 255 : b;
}

/** Coefficient for a byte. */
export function dequantizeValue(b: number, scale: number, bias: number): number {
  return (b / 255 - bias) * scale;
}
