/**
 * Per-pixel projection kernels: coefficients = P · samples + offset, for a band of
 * rows. Image-major input (one interleaved RGB array per light), so the kernel streams
 * through each image once per block of pixels; allocates only its accumulator.
 *
 * Modes:
 * - separable (ptm, hsh rgb): P is T × N, applied to each channel; plane 3k + c = term k of channel c.
 * - joint (pca): P is K × 3N over (light, channel) pairs, plus an offset; plane q = component q.
 * - lrgb (ptm lrgb): luminance S = R + G + B is fitted with P (T × N) into planes 3…3+T−1;
 *   planes 0–2 hold the albedo a_c = Σ y_c S / Σ S², so that colour ≈ a · S.
 */

export type ProjectionMode = 'separable' | 'joint' | 'lrgb';

export interface ProjectionJob {
  mode: ProjectionMode;
  /** Decoded images, RGB interleaved (8 or 16 bit). */
  images: ArrayLike<number>[];
  /** Value of each stored sample in fitting units (display or linear 0…1). */
  lut: Float32Array;
  width: number;
  rowStart: number;
  rowEnd: number;
  /** Row-major projection matrix. */
  projection: Float32Array;
  /** Offset per output (joint mode), else empty. */
  offset: Float32Array;
  /** Output rows of P: T (separable, lrgb) or K (joint). */
  outputs: number;
  /** Output planes, full image size each. */
  planes: Float32Array[];
}

const BLOCK = 256;

/** Run a projection job over its band of rows, writing into job.planes. */
export function projectBand(job: ProjectionJob): void {
  const start = job.rowStart * job.width;
  const end = job.rowEnd * job.width;
  if (job.mode === 'separable') projectSeparable(job, start, end);
  else if (job.mode === 'joint') projectJoint(job, start, end);
  else projectLrgb(job, start, end);
}

function projectSeparable(job: ProjectionJob, start: number, end: number): void {
  const { images, lut, projection, outputs: t, planes } = job;
  const n = images.length;
  const acc = new Float32Array(BLOCK * 3 * t);
  const col = new Float32Array(t);
  for (let p0 = start; p0 < end; p0 += BLOCK) {
    const len = Math.min(BLOCK, end - p0);
    acc.fill(0);
    for (let i = 0; i < n; i++) {
      const img = images[i];
      for (let k = 0; k < t; k++) col[k] = projection[k * n + i];
      const base = p0 * 3;
      for (let q = 0; q < len * 3; q++) {
        const v = lut[img[base + q]];
        const o = q * t;
        for (let k = 0; k < t; k++) acc[o + k] += col[k] * v;
      }
    }
    for (let px = 0; px < len; px++) {
      for (let c = 0; c < 3; c++) {
        const o = (px * 3 + c) * t;
        for (let k = 0; k < t; k++) planes[3 * k + c][p0 + px] = acc[o + k];
      }
    }
  }
}

function projectJoint(job: ProjectionJob, start: number, end: number): void {
  const { images, lut, projection, offset, outputs: k, planes } = job;
  const n = images.length;
  const acc = new Float32Array(BLOCK * k);
  const c0 = new Float32Array(k);
  const c1 = new Float32Array(k);
  const c2 = new Float32Array(k);
  for (let p0 = start; p0 < end; p0 += BLOCK) {
    const len = Math.min(BLOCK, end - p0);
    for (let px = 0; px < len; px++) for (let q = 0; q < k; q++) acc[px * k + q] = offset[q];
    for (let i = 0; i < n; i++) {
      const img = images[i];
      for (let q = 0; q < k; q++) {
        c0[q] = projection[q * 3 * n + 3 * i];
        c1[q] = projection[q * 3 * n + 3 * i + 1];
        c2[q] = projection[q * 3 * n + 3 * i + 2];
      }
      let s = p0 * 3;
      for (let px = 0; px < len; px++, s += 3) {
        const v0 = lut[img[s]];
        const v1 = lut[img[s + 1]];
        const v2 = lut[img[s + 2]];
        const o = px * k;
        for (let q = 0; q < k; q++) acc[o + q] += c0[q] * v0 + c1[q] * v1 + c2[q] * v2;
      }
    }
    for (let px = 0; px < len; px++) for (let q = 0; q < k; q++) planes[q][p0 + px] = acc[px * k + q];
  }
}

function projectLrgb(job: ProjectionJob, start: number, end: number): void {
  const { images, lut, projection, outputs: t, planes } = job;
  const n = images.length;
  const stride = t + 4; // T luminance terms, 3 Σ y_c·S, Σ S²
  const acc = new Float64Array(BLOCK * stride);
  const col = new Float64Array(t);
  for (let p0 = start; p0 < end; p0 += BLOCK) {
    const len = Math.min(BLOCK, end - p0);
    acc.fill(0);
    for (let i = 0; i < n; i++) {
      const img = images[i];
      for (let k = 0; k < t; k++) col[k] = projection[k * n + i];
      let s = p0 * 3;
      for (let px = 0; px < len; px++, s += 3) {
        const r = lut[img[s]];
        const g = lut[img[s + 1]];
        const b = lut[img[s + 2]];
        const lum = r + g + b;
        const o = px * stride;
        for (let k = 0; k < t; k++) acc[o + k] += col[k] * lum;
        acc[o + t] += r * lum;
        acc[o + t + 1] += g * lum;
        acc[o + t + 2] += b * lum;
        acc[o + t + 3] += lum * lum;
      }
    }
    for (let px = 0; px < len; px++) {
      const o = px * stride;
      const ss = acc[o + t + 3];
      for (let c = 0; c < 3; c++) planes[c][p0 + px] = ss > 1e-9 ? acc[o + t + c] / ss : 1 / 3;
      for (let k = 0; k < t; k++) planes[3 + k][p0 + px] = acc[o + k];
    }
  }
}
