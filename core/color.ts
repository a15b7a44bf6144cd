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

/**
 * The description of an ICC profile (its `desc` tag: ICC v2 ASCII text or v4 `mluc`, the
 * first record), or null where the profile has none that can be read.
 *
 * @example
 * iccProfileName(meta.icc) // "Adobe RGB (1998)", "sRGB IEC61966-2.1", "sRGB"
 */
export function iccProfileName(profile: Uint8Array): string | null {
  const u32 = (at: number): number => (at + 4 <= profile.length ? ((profile[at] << 24) | (profile[at + 1] << 16) | (profile[at + 2] << 8) | profile[at + 3]) >>> 0 : -1);
  const text = (at: number, n: number): string => String.fromCharCode(...profile.subarray(at, at + n));
  const tags = u32(128);
  if (tags < 0 || tags > 1000) return null;
  for (let i = 0; i < tags; i++) {
    const entry = 132 + 12 * i;
    if (text(entry, 4) !== 'desc') continue;
    const at = u32(entry + 4);
    if (at < 0 || at + 12 > profile.length) return null;
    const type = text(at, 4);
    if (type === 'desc') {
      const n = u32(at + 8);
      if (n <= 0 || at + 12 + n > profile.length) return null;
      return text(at + 12, n).replace(/\0+$/, '').trim() || null;
    }
    if (type === 'mluc') {
      if (u32(at + 8) < 1) return null;
      const length = u32(at + 20);
      const start = at + u32(at + 24);
      if (length <= 0 || start + length > profile.length) return null;
      let s = '';
      for (let k = 0; k + 1 < length; k += 2) s += String.fromCharCode((profile[start + k] << 8) | profile[start + k + 1]);
      return s.replace(/\0+$/, '').trim() || null;
    }
    return null;
  }
  return null;
}

/** Whether an ICC profile's description names sRGB (the colour space the format's planes are in). */
export function isSrgbProfile(profile: Uint8Array): boolean {
  return /srgb/i.test(iccProfileName(profile) ?? '');
}
