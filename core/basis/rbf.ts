/**
 * Normalized Gaussian radial basis interpolation over the capture lights, as
 * RELIGHT's "rbf" type defines it (FORMAT.md): w_i ∝ exp(−|l − l_i|² / σ²),
 * weights below 0.001 dropped, the rest renormalized. (OpenLIME uses its own
 * adaptive kernel, so rbf renders differ between viewers.)
 */
import type { Vec3 } from '../lights.ts';

export const RBF_MIN_WEIGHT = 0.001;

/** Returns the (index, weight) pairs of the lights that contribute at `l`. */
export function rbfWeights(l: Readonly<Vec3>, lights: readonly number[], sigma: number): { index: number[]; weight: number[] } {
  const count = lights.length / 3;
  const raw = new Float64Array(count);
  let total = 0;
  let nearest = 0;
  let nearestDistance = Infinity;
  for (let i = 0; i < count; i++) {
    const dx = l[0] - lights[3 * i];
    const dy = l[1] - lights[3 * i + 1];
    const dz = l[2] - lights[3 * i + 2];
    const d2 = dx * dx + dy * dy + dz * dz;
    if (d2 < nearestDistance) {
      nearestDistance = d2;
      nearest = i;
    }
    raw[i] = Math.exp(-d2 / (sigma * sigma));
    total += raw[i];
  }
  const index: number[] = [];
  const weight: number[] = [];
  if (!(total > 0)) return { index: [nearest], weight: [1] }; // far from every light: nearest neighbour
  let kept = 0;
  for (let i = 0; i < count; i++) {
    const w = raw[i] / total;
    if (w >= RBF_MIN_WEIGHT) {
      index.push(i);
      weight.push(w);
      kept += w;
    }
  }
  for (let k = 0; k < weight.length; k++) weight[k] /= kept;
  return { index, weight };
}
