/** sRGB transfer functions (IEC 61966-2-1), on values in 0…1. */

function srgbToLinearFormula(v: number): number {
  return v <= 0.04045 ? v / 12.92 : ((v + 0.055) / 1.055) ** 2.4;
}

/**
 * srgbToLinear at k / 65535 (k = 0…65535): every 8-bit (i / 255 = 257·i / 65535) and
 * 16-bit value, exact (`exact`) and rounded to float32 (`single`: the encoder's sample
 * values come from Float32 lookup tables).
 */
let exact: Float64Array | undefined;
let single: Float64Array | undefined;

export function srgbToLinear(v: number): number {
  // sample values are multiples of 1/65535: look them up (the same numbers, no pow)
  const r = Math.round(v * 65535);
  if (r >= 0 && r <= 65535) {
    if (r / 65535 === v) {
      exact ??= Float64Array.from({ length: 65536 }, (_, i) => srgbToLinearFormula(i / 65535));
      return exact[r];
    }
    if (Math.fround(r / 65535) === v) {
      single ??= Float64Array.from({ length: 65536 }, (_, i) => srgbToLinearFormula(Math.fround(i / 65535)));
      return single[r];
    }
  }
  return srgbToLinearFormula(v);
}

/** srgbToLinear of every value, as float64 (a loop: TypedArray.from with a map function boxes every value on the way, 2 s and 400 MB on a 14 MB stack's samples). */
export function srgbToLinearAll(values: ArrayLike<number>): Float64Array {
  const out = new Float64Array(values.length);
  for (let i = 0; i < values.length; i++) out[i] = srgbToLinear(values[i]);
  return out;
}

export function linearToSrgb(v: number): number {
  if (!(v > 0)) return 0;
  if (v >= 1) return 1;
  return v <= 0.0031308 ? v * 12.92 : 1.055 * v ** (1 / 2.4) - 0.055;
}

/** Lookup table from an 8-bit sRGB byte to linear 0…1. */
export const SRGB_TO_LINEAR_8BIT: Float32Array = (() => {
  const t = new Float32Array(256);
  for (let i = 0; i < 256; i++) t[i] = srgbToLinearFormula(i / 255); // the same values as srgbToLinear, without building its table at import
  return t;
})();
