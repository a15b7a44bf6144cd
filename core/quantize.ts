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

/**
 * Quantile range of a strided sample of at most `maxSamples` values, by selection
 * (quickselect) rather than a full sort: the same order statistics, in linear time.
 */
export function quantileRange(values: ArrayLike<number>, quantile = DEFAULT_QUANTILE, maxSamples = 1 << 20): PlaneRange {
  const n = values.length;
  const step = Math.max(1, Math.floor(n / maxSamples));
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
