/**
 * Octahedral light grid, as RELIGHT's "bilinear" type uses it (FORMAT.md).
 * Node (i, j), i, j in 0…res−1: u = 2i/(res−1) − 1, v = 2j/(res−1) − 1,
 * x = (u − v)/2, y = (u + v)/2, z = 1 − |x| − |y| (≥ 0), normalized. Node index d = i + j·res.
 * A light maps to (u, v) = ((lx + ly)/s, (ly − lx)/s), s = |lx| + |ly| + |lz|,
 * and takes bilinear weights over the 4 surrounding nodes.
 */
import type { Vec3 } from '../lights.ts';

/** Unit direction of grid node (i, j). */
export function octahedralNode(i: number, j: number, resolution: number): Vec3 {
  const u = (2 * i) / (resolution - 1) - 1;
  const v = (2 * j) / (resolution - 1) - 1;
  const x = (u - v) / 2;
  const y = (u + v) / 2;
  const z = Math.max(0, 1 - Math.abs(x) - Math.abs(y));
  const len = Math.hypot(x, y, z);
  return [x / len, y / len, z / len];
}

/** All node directions, index d = i + j·res. */
export function octahedralNodes(resolution: number): Vec3[] {
  const out: Vec3[] = [];
  for (let j = 0; j < resolution; j++) for (let i = 0; i < resolution; i++) out.push(octahedralNode(i, j, resolution));
  return out;
}

export interface GridWeights {
  /** Node indices (4). */
  index: Int32Array;
  /** Bilinear weights (4), summing to 1. */
  weight: Float64Array;
}

/** Bilinear weights of light `l` over the 4 grid nodes around it. */
export function octahedralWeights(l: Readonly<Vec3>, resolution: number, out?: GridWeights): GridWeights {
  const result = out ?? { index: new Int32Array(4), weight: new Float64Array(4) };
  const lz = Math.max(0, l[2]);
  const s = Math.abs(l[0]) + Math.abs(l[1]) + lz || 1;
  const u = (l[0] + l[1]) / s;
  const v = (l[1] - l[0]) / s;
  const n = resolution - 1;
  const fu = Math.min(n, Math.max(0, ((u + 1) / 2) * n));
  const fv = Math.min(n, Math.max(0, ((v + 1) / 2) * n));
  const i0 = Math.min(n - 1, Math.floor(fu));
  const j0 = Math.min(n - 1, Math.floor(fv));
  const a = fu - i0;
  const b = fv - j0;
  result.index[0] = i0 + j0 * resolution;
  result.index[1] = i0 + 1 + j0 * resolution;
  result.index[2] = i0 + (j0 + 1) * resolution;
  result.index[3] = i0 + 1 + (j0 + 1) * resolution;
  result.weight[0] = (1 - a) * (1 - b);
  result.weight[1] = a * (1 - b);
  result.weight[2] = (1 - a) * b;
  result.weight[3] = a * b;
  return result;
}
