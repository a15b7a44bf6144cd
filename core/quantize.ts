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

/** Quantile range of a strided sample of values (a histogram would do for huge planes; a sort of ≤ 1M samples is fast enough). */
export function quantileRange(values: ArrayLike<number>, quantile = DEFAULT_QUANTILE, maxSamples = 1 << 20): PlaneRange {
  const n = values.length;
  const step = Math.max(1, Math.floor(n / maxSamples));
  const sample = new Float64Array(Math.ceil(n / step));
  let k = 0;
  for (let i = 0; i < n; i += step) sample[k++] = values[i];
  const sorted = sample.subarray(0, k).sort();
  const lo = sorted[Math.min(k - 1, Math.floor(quantile * (k - 1)))];
  const hi = sorted[Math.max(0, Math.ceil((1 - quantile) * (k - 1)))];
  return widenRange(lo, hi);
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
