/**
 * Hemispherical harmonics. Gautron, Křivánek, Pattanaik, Bouatouch,
 * "A Novel Hemispherical Basis for Accurate and Efficient Rendering", EGSR 2004.
 *
 * Frame: θ = acos(lz) from the camera axis, φ = atan2(ly, lx) in 0…2π.
 * Normalization: orthonormal over the hemisphere. Functions 0–8 (orders 0–2) are
 * exactly those RELIGHT and OpenLIME evaluate, in their order and with their signs,
 * so RELIGHT's hsh datasets render the same. Functions 9–15 (order 3, our extension)
 * follow the general formula H_l^m = K_l^m P_l^|m|(2cosθ − 1)·trig(|m|φ), index l(l+1)+m,
 * cos for m < 0 and sin for m > 0, with the sign pattern of orders 1–2 ((−1)^(|m|+1)).
 *
 * Horizon: θ is clamped to π/2 − HSH_HORIZON_MARGIN (RELIGHT's C++ uses 0.01,
 * OpenLIME 0.15). We use 0.01 — the basis is finite at the horizon and our encoder
 * fits lights up to the horizon — and the viewer's extrapolation guard handles
 * lights outside the captured range separately.
 */
import type { Vec3 } from '../lights.ts';

export const HSH_HORIZON_MARGIN = 0.01;
export const HSH_TERM_COUNTS = [1, 4, 9, 16] as const;

function factorial(n: number): number {
  let f = 1;
  for (let i = 2; i <= n; i++) f *= i;
  return f;
}

/** Associated Legendre P_l^m(x) without the Condon–Shortley phase. */
export function associatedLegendre(l: number, m: number, x: number): number {
  let pmm = 1;
  const somx2 = Math.sqrt(Math.max(0, (1 - x) * (1 + x)));
  let fact = 1;
  for (let i = 1; i <= m; i++) {
    pmm *= fact * somx2;
    fact += 2;
  }
  if (l === m) return pmm;
  let pmmp1 = x * (2 * m + 1) * pmm;
  if (l === m + 1) return pmmp1;
  let pll = 0;
  for (let ll = m + 2; ll <= l; ll++) {
    pll = ((2 * ll - 1) * x * pmmp1 - (ll + m - 1) * pmm) / (ll - m);
    pmm = pmmp1;
    pmmp1 = pll;
  }
  return pll;
}

/** Polar and azimuth angles as the HSH basis uses them (θ clamped near the horizon). */
export function hshAngles(l: Readonly<Vec3>): { theta: number; phi: number } {
  let phi = Math.atan2(l[1], l[0]);
  if (phi < 0) phi += 2 * Math.PI;
  const theta = Math.min(Math.acos(Math.max(-1, Math.min(1, l[2]))), Math.PI / 2 - HSH_HORIZON_MARGIN);
  return { theta, phi };
}

/** Writes `terms` (1, 4, 9 or 16) HSH weights of light `l` into `out`. */
export function hshWeights(out: Float64Array | Float32Array | number[], l: Readonly<Vec3>, terms: number): void {
  const { theta, phi } = hshAngles(l);
  const cosT = Math.cos(theta);
  const x = 2 * cosT - 1;
  const order = Math.round(Math.sqrt(terms)) - 1;
  for (let deg = 0; deg <= order; deg++) {
    for (let m = -deg; m <= deg; m++) {
      const am = Math.abs(m);
      const k = Math.sqrt(((2 * deg + 1) / (2 * Math.PI)) * (factorial(deg - am) / factorial(deg + am)));
      const p = associatedLegendre(deg, am, x);
      let v: number;
      if (m === 0) v = k * p;
      else {
        const sign = am % 2 === 1 ? 1 : -1;
        v = sign * Math.SQRT2 * k * p * (m < 0 ? Math.cos(am * phi) : Math.sin(am * phi));
      }
      out[deg * (deg + 1) + m] = v;
    }
  }
}
