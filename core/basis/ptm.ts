/**
 * Polynomial Texture Maps. Malzbender, Gelb, Wolters, "Polynomial Texture Maps", SIGGRAPH 2001.
 *
 * Frame: camera frame (x right, y up, z towards the camera); only lx, ly are used.
 * Normalization: none (raw monomials). Coefficient order as RELIGHT/OpenLIME write
 * info.json: 1, lx, ly, lx², lx·ly, ly² (the legacy .ptm file order differs).
 */
import type { Vec3 } from '../lights.ts';

export const PTM_TERMS = 6;

/** Writes the 6 PTM weights of light `l` into `out` (allocates nothing). */
export function ptmWeights(out: Float64Array | Float32Array | number[], l: Readonly<Vec3>): void {
  const x = l[0];
  const y = l[1];
  out[0] = 1;
  out[1] = x;
  out[2] = y;
  out[3] = x * x;
  out[4] = x * y;
  out[5] = y * y;
}
