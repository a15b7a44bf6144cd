/**
 * Fitting math shared by the encoder, the bench and the automatic model choice.
 * Every fit is a linear map from a pixel's N samples (one per capture light) to its
 * coefficients, computed once per dataset; the per-pixel work is a matrix product.
 *
 * - ptm / hsh: ridge least squares, P = (AᵀA + λ·(tr AᵀA / T)·I)⁻¹ Aᵀ (T × N).
 * - pca (RELIGHT "bilinear"): each pixel's samples are resampled onto the octahedral
 *   grid by kernel regression — a low-order HSH trend fitted by least squares plus a
 *   Gaussian-kernel ridge interpolation of the residual (a Gaussian-RBF prior, so
 *   nodes far from every light fall back to the smooth trend instead of exploding):
 *     W = T_g·P_t + K_g·(K + λI)⁻¹·(I − A_t·P_t)              (D × N)
 *   σ and λ are chosen per dataset by leave-one-out error on a sample of pixels,
 *   using the hat matrix of the whole pipeline (resample, then bilinear lookup).
 *   The PCA basis is computed on the resampled grid vectors of a pixel sample.
 */
import { gram, rowGram, solveRidge, symmetricEigen, transpose, multiply } from './linalg.ts';
import { rowGramWasm } from './gram-wasm.ts';
import type { Vec3 } from './lights.ts';
import { ptmWeights } from './basis/ptm.ts';
import { hshWeights } from './basis/hsh.ts';
import { octahedralNodes, octahedralWeights } from './basis/octahedral.ts';

export type TermBasis = 'ptm' | 'hsh';

/** Design matrix A (N × T): row i holds the basis weights of light i. */
export function designMatrix(lights: readonly Vec3[], basis: TermBasis, terms: number): Float64Array {
  const a = new Float64Array(lights.length * terms);
  const row = new Float64Array(terms);
  lights.forEach((l, i) => {
    if (basis === 'ptm') ptmWeights(row, l);
    else hshWeights(row, l, terms);
    a.set(row, i * terms);
  });
  return a;
}

/** Ridge least-squares projection P (T × N) for design matrix A (N × T); λ is relative to the mean diagonal of AᵀA. */
export function ridgeProjection(a: Float64Array, n: number, t: number, lambda: number): Float64Array {
  const ata = gram(a, n, t);
  let trace = 0;
  for (let i = 0; i < t; i++) trace += ata[i * t + i];
  return solveRidge(ata, t, transpose(a, n, t), n, (lambda * trace) / t);
}

function gaussianKernel(a: Readonly<Vec3>, b: Readonly<Vec3>, sigma: number): number {
  const dx = a[0] - b[0];
  const dy = a[1] - b[1];
  const dz = a[2] - b[2];
  return Math.exp(-(dx * dx + dy * dy + dz * dz) / (sigma * sigma));
}

export interface KernelParameters {
  /** Gaussian kernel width over unit light vectors. */
  sigma: number;
  /** Ridge weight of the kernel system (relative to the kernel's unit diagonal). */
  lambda: number;
  /** HSH terms of the trend (1, 4 or 9). */
  trendTerms: number;
}

/** Linear operator (Q × N) mapping the samples at `lights` to values at `queries`. */
export function kernelResampling(lights: readonly Vec3[], queries: readonly Vec3[], p: KernelParameters): Float64Array {
  const n = lights.length;
  const q = queries.length;
  const t = Math.min(p.trendTerms, n);
  const at = designMatrix(lights, 'hsh', t);
  const pt = ridgeProjection(at, n, t, 1e-6); // t × n
  // residual operator R = I − A_t·P_t (n × n)
  const r = new Float64Array(n * n);
  multiply(r, at, pt, n, t, n);
  for (let i = 0; i < n * n; i++) r[i] = -r[i];
  for (let i = 0; i < n; i++) r[i * n + i] += 1;
  const k = new Float64Array(n * n);
  for (let i = 0; i < n; i++) for (let j = 0; j < n; j++) k[i * n + j] = gaussianKernel(lights[i], lights[j], p.sigma);
  const alpha = solveRidge(k, n, r, n, p.lambda); // (K + λI)⁻¹ R, n × n
  const kq = new Float64Array(q * n);
  for (let i = 0; i < q; i++) for (let j = 0; j < n; j++) kq[i * n + j] = gaussianKernel(queries[i], lights[j], p.sigma);
  const tq = designMatrix(queries, 'hsh', t);
  const out = new Float64Array(q * n);
  multiply(out, tq, pt, q, t, n);
  const tmp = new Float64Array(q * n);
  multiply(tmp, kq, alpha, q, n, n);
  for (let i = 0; i < q * n; i++) out[i] += tmp[i];
  return out;
}

/** Bilinear lookup matrix B (N × D): row i holds the grid weights of light i. */
export function gridLookup(lights: readonly Vec3[], resolution: number): Float64Array {
  const d = resolution * resolution;
  const b = new Float64Array(lights.length * d);
  lights.forEach((l, i) => {
    const w = octahedralWeights(l, resolution);
    for (let k = 0; k < 4; k++) b[i * d + w.index[k]] += w.weight[k];
  });
  return b;
}

/** Grid resampling operator W (D × N) for a resolution and kernel parameters. */
export function gridResampling(lights: readonly Vec3[], resolution: number, p: KernelParameters): Float64Array {
  return kernelResampling(lights, octahedralNodes(resolution), p);
}

/**
 * Leave-one-out mean squared error of each light for a linear smoother with hat matrix H
 * (N × N) on samples Y (N × S): e_i = (y_i − ŷ_i)/(1 − H_ii). Exact for ridge least squares
 * and kernel ridge; a close approximation for the resample-then-bilinear pipeline.
 */
export function leaveOneOutPerLight(h: Float64Array, y: Float64Array, n: number, s: number): Float64Array {
  const fitted = new Float64Array(n * s);
  multiply(fitted, h, y, n, n, s);
  const out = new Float64Array(n);
  for (let i = 0; i < n; i++) {
    const denom = Math.max(0.05, 1 - h[i * n + i]);
    let total = 0;
    for (let j = 0; j < s; j++) {
      const e = (y[i * s + j] - fitted[i * s + j]) / denom;
      total += e * e;
    }
    out[i] = total / s;
  }
  return out;
}

/**
 * The same per-light leave-one-out errors from G = Y·Yᵀ (N × N, computed once for many
 * candidate smoothers): Σ_j e_ij² = (G_ii − 2·H_i·G_i + H_i·G·H_iᵀ) / (1 − H_ii)², divided by S.
 */
export function leaveOneOutFromGram(h: Float64Array, g: Float64Array, n: number, s: number): Float64Array {
  const hg = new Float64Array(n * n);
  multiply(hg, h, g, n, n, n);
  const out = new Float64Array(n);
  for (let i = 0; i < n; i++) {
    let quad = 0;
    for (let k = 0; k < n; k++) quad += hg[i * n + k] * h[i * n + k];
    const denom = Math.max(0.05, 1 - h[i * n + i]);
    out[i] = Math.max(0, g[i * n + i] - 2 * hg[i * n + i] + quad) / (denom * denom * s);
  }
  return out;
}

/** Mean over lights of per-light PSNR (dB, 8-bit display scale) from per-light MSEs in 0…1 units. */
export function meanPsnrOfErrors(per: Float64Array): number {
  let total = 0;
  for (let i = 0; i < per.length; i++) total += per[i] > 1e-12 ? -10 * Math.log10(per[i]) : 100;
  return total / per.length;
}


/** Hat matrix of the grid pipeline at the training lights: B·W (N × N). */
export function gridHatMatrix(lights: readonly Vec3[], resolution: number, w: Float64Array): Float64Array {
  const n = lights.length;
  const d = resolution * resolution;
  const h = new Float64Array(n * n);
  multiply(h, gridLookup(lights, resolution), w, n, d, n);
  return h;
}

export interface KernelChoice extends KernelParameters {
  /** Estimated leave-one-out PSNR (dB), averaged over lights. */
  looPsnr: number;
  /** Every candidate tried, for reports. */
  tried: { sigma: number; lambda: number; trendTerms: number; looPsnr: number }[];
}

/** Typical angular spacing (chord length) between a light and its nearest neighbour. */
export function medianNearestDistance(lights: readonly Vec3[]): number {
  const d = lights.map((a, i) => {
    let best = Infinity;
    lights.forEach((b, j) => {
      if (i !== j) best = Math.min(best, Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]));
    });
    return best;
  });
  d.sort((x, y) => x - y);
  return d[Math.floor(d.length / 2)] || 0.3;
}

/**
 * Choose σ and λ of the grid resampling by leave-one-out error of the whole pipeline
 * on sample pixels Y (N × S). Candidates scale with the light spacing, so the choice
 * adapts to dense domes and sparse handheld captures alike.
 */
export function chooseKernel(lights: readonly Vec3[], resolution: number, y: Float64Array, s: number, trendTerms = 4): KernelChoice {
  const n = lights.length;
  const spacing = medianNearestDistance(lights);
  const sigmas = [0.6, 0.85, 1.2, 1.7, 2.4, 3.4].map((f) => f * spacing);
  const lambdas = [1e-2, 1e-1, 1, 10];
  const trends = [1, 4, 9].filter((t) => t <= Math.max(trendTerms, 9) && t < n / 2);
  const tried: KernelChoice['tried'] = [];
  let best: KernelChoice | null = null;
  const g = new Float64Array(n * n); // Y·Yᵀ, shared by every candidate's LOO error
  for (let i = 0; i < n; i++)
    for (let j = i; j < n; j++) {
      let v = 0;
      for (let k = 0; k < s; k++) v += y[i * s + k] * y[j * s + k];
      g[i * n + j] = g[j * n + i] = v;
    }
  for (const trend of trends)
  for (const sigma of sigmas) {
    for (const lambda of lambdas) {
      const p = { sigma, lambda, trendTerms: trend };
      const w = gridResampling(lights, resolution, p);
      const h = gridHatMatrix(lights, resolution, w);
      const looPsnr = meanPsnrOfErrors(leaveOneOutFromGram(h, g, n, s));
      tried.push({ sigma, lambda, trendTerms: trend, looPsnr });
      if (!best || looPsnr > best.looPsnr) best = { ...p, looPsnr, tried };
    }
  }
  return best!;
}

export interface PcaResult {
  /** Mean vector (M). */
  mean: Float64Array;
  /** Components as rows (k × M), unit length, by decreasing variance. */
  components: Float64Array;
  /** Variance of each component (k). */
  variance: Float64Array;
  /** Total variance (sum of all eigenvalues). */
  totalVariance: number;
}

/**
 * PCA of grid vectors g = (W ⊗ I₃)·y without forming them: the covariance of g is
 * (W ⊗ I₃)·Cov(y)·(W ⊗ I₃)ᵀ, and Cov(y) is only 3N × 3N. `y` is N × 3S (column 3s + c).
 */
export function gridPrincipalComponents(w: Float64Array, d: number, n: number, y: Float64Array, s: number, k: number): PcaResult {
  const m3 = 3 * n;
  // centred samples as 3N long rows, one per (light, channel): Cov(y) = X·Xᵀ / S
  const meanY = new Float64Array(m3);
  const x = new Float64Array(m3 * s);
  for (let i = 0; i < n; i++)
    for (let c = 0; c < 3; c++) {
      const src = i * 3 * s + c;
      const dst = (3 * i + c) * s;
      let sum = 0;
      for (let j = 0; j < s; j++) sum += x[dst + j] = y[src + 3 * j];
      const mu = sum / s;
      meanY[3 * i + c] = mu;
      for (let j = 0; j < s; j++) x[dst + j] -= mu;
    }
  const covY = rowGramWasm(x, m3, s) ?? rowGram(x, m3, s);
  for (let i = 0; i < m3 * m3; i++) covY[i] /= s;
  const m = 3 * d;
  // Wk (m × 3N) = W ⊗ I₃ maps a pixel's samples to its grid vector.
  const wk = new Float64Array(m * m3);
  for (let g = 0; g < d; g++) for (let i = 0; i < n; i++) for (let c = 0; c < 3; c++) wk[(3 * g + c) * m3 + 3 * i + c] = w[g * n + i];
  const trueMean = new Float64Array(m);
  multiply(trueMean, wk, meanY, m, m3, 1);
  // The format stores the mean as bytes in 0…255, so extrapolated grid nodes whose mean
  // is negative or above 1 would be clamped — a bias the components could not undo
  // (3–4 dB of held-out PSNR on real captures). Centre the PCA on the storable mean
  // instead: the second moment about it, Cov + δδᵀ, lets the components absorb δ.
  const mean = new Float64Array(m);
  const delta = new Float64Array(m);
  for (let j = 0; j < m; j++) {
    mean[j] = Math.min(255, Math.max(0, Math.round(trueMean[j] * 255))) / 255;
    delta[j] = trueMean[j] - mean[j];
  }
  // Cov' = A·C·Aᵀ with A = [Wk | δ] (m × a) and C = diag(Cov(y), 1) (a × a), a = 3N + 1.
  // Its nonzero eigenpairs come from the small a × a matrix C^½·AᵀA·C^½: if v is an
  // eigenvector there with eigenvalue λ, e = A·C^½·v / √λ is a unit eigenvector of Cov'.
  // So the decomposition costs O(a³) instead of O(m³) (m = 768 at grid 16).
  const a = m3 + 1;
  const big = new Float64Array(m * a);
  for (let r = 0; r < m; r++) {
    big.set(wk.subarray(r * m3, (r + 1) * m3), r * a);
    big[r * a + m3] = delta[r];
  }
  const c = new Float64Array(a * a);
  for (let i = 0; i < m3; i++) for (let j = 0; j < m3; j++) c[i * a + j] = covY[i * m3 + j];
  c[a * a - 1] = 1;
  const ce = symmetricEigen(c, a);
  const root = new Float64Array(a * a); // C^½ = V·diag(√λ)·Vᵀ
  for (let q = 0; q < a; q++) {
    const sq = Math.sqrt(Math.max(0, ce.values[q]));
    if (sq === 0) continue;
    for (let i = 0; i < a; i++) {
      const vi = ce.vectors[q * a + i] * sq;
      for (let j = 0; j < a; j++) root[i * a + j] += vi * ce.vectors[q * a + j];
    }
  }
  const aRoot = new Float64Array(m * a);
  multiply(aRoot, big, root, m, a, a); // A·C^½
  const small = gram(aRoot, m, a); // C^½·AᵀA·C^½
  const eig = symmetricEigen(small, a);
  const kk = Math.min(k, a, m);
  const components = new Float64Array(kk * m);
  for (let q = 0; q < kk; q++) {
    const lambda = eig.values[q];
    if (!(lambda > 1e-18)) continue; // a null direction: leave the component zero
    const inv = 1 / Math.sqrt(lambda);
    for (let r = 0; r < m; r++) {
      let v = 0;
      for (let j = 0; j < a; j++) v += aRoot[r * a + j] * eig.vectors[q * a + j];
      components[q * m + r] = v * inv;
    }
  }
  let total = 0;
  for (let i = 0; i < a; i++) total += Math.max(0, eig.values[i]);
  return { mean, components, variance: eig.values.slice(0, kk), totalVariance: total };
}

/** JFIF RGB → YCbCr (without offsets), rows Y, Cb, Cr. */
const RGB_TO_YCBCR = [
  [0.299, 0.587, 0.114],
  [-0.168736, -0.331264, 0.5],
  [0.5, -0.418688, -0.081312],
];

/**
 * Re-express each group of three components so that JPEG's own colour transform
 * decorrelates them back: the plane file's R, G, B hold M⁻¹·(c₁, c₂, c₃), so its luma
 * channel carries the strongest component c₁ (fine quantization table) and the chroma
 * channels the weaker c₂, c₃. The rendered image is unchanged — the basis vectors of
 * the planes become ẽ_p = Σ_q M_qp e_q — but JPEG errors land where they cost least.
 * A trailing group of fewer than three components is left as it is.
 */
export function alignComponentsToJpeg(pca: PcaResult, m: number): PcaResult {
  const k = pca.components.length / m;
  const components = pca.components.slice();
  for (let g = 0; g + 3 <= k; g += 3) {
    for (let p = 0; p < 3; p++) {
      for (let j = 0; j < m; j++) {
        let v = 0;
        for (let q = 0; q < 3; q++) v += RGB_TO_YCBCR[q][p] * pca.components[(g + q) * m + j];
        components[(g + p) * m + j] = v;
      }
    }
  }
  return { ...pca, components };
}

export interface QuantizedBasis {
  /** RELIGHT basis bytes: (k + 1) × M. */
  bytes: Uint8Array;
  /** range[q] = 127 / max|e_q| (info.json materials[0].range). */
  range: number[];
  /** The basis exactly as a viewer decodes it: mean (M) then k components (k × M). */
  mean: Float64Array;
  components: Float64Array;
}

/** Quantize a PCA basis the way RELIGHT stores it (FORMAT.md, "PCA basis array"). */
export function quantizeBasis(pca: PcaResult, m: number): QuantizedBasis {
  const k = pca.components.length / m;
  const bytes = new Uint8Array((k + 1) * m);
  const mean = new Float64Array(m);
  for (let j = 0; j < m; j++) {
    const b = Math.min(255, Math.max(0, Math.round(pca.mean[j] * 255)));
    bytes[j] = b;
    mean[j] = b / 255;
  }
  const range: number[] = [];
  const components = new Float64Array(k * m);
  for (let q = 0; q < k; q++) {
    let maxAbs = 0;
    for (let j = 0; j < m; j++) maxAbs = Math.max(maxAbs, Math.abs(pca.components[q * m + j]));
    const r = 127 / (maxAbs || 1);
    range.push(r);
    for (let j = 0; j < m; j++) {
      const b = Math.min(255, Math.max(0, Math.round(127 + r * pca.components[q * m + j])));
      bytes[(q + 1) * m + j] = b;
      components[q * m + j] = (b - 127) / r;
    }
  }
  return { bytes, range, mean, components };
}

/**
 * Projection of a pixel's samples (3N, ordered light-major then RGB) onto a quantized
 * PCA basis over the grid: c = pinv(E)·((W ⊗ I₃)·y − μ). Returns P (k × 3N) and offset (k).
 */
export function pcaProjection(basis: QuantizedBasis, w: Float64Array, d: number, n: number): { projection: Float64Array; offset: Float64Array } {
  const m = 3 * d;
  const k = basis.components.length / m;
  // pinv(E) = (E Eᵀ)⁻¹ E, E is k × m (rows nearly orthonormal)
  const eet = new Float64Array(k * k);
  for (let a = 0; a < k; a++)
    for (let b = 0; b < k; b++) {
      let s = 0;
      for (let j = 0; j < m; j++) s += basis.components[a * m + j] * basis.components[b * m + j];
      eet[a * k + b] = s;
    }
  const pinv = solveRidge(eet, k, basis.components.slice(), m, 1e-12);
  const projection = new Float64Array(k * 3 * n);
  for (let q = 0; q < k; q++) {
    for (let i = 0; i < n; i++) {
      for (let c = 0; c < 3; c++) {
        let s = 0;
        for (let g = 0; g < d; g++) s += pinv[q * m + g * 3 + c] * w[g * n + i];
        projection[q * 3 * n + i * 3 + c] = s;
      }
    }
  }
  const offset = new Float64Array(k);
  for (let q = 0; q < k; q++) {
    let s = 0;
    for (let j = 0; j < m; j++) s += pinv[q * m + j] * basis.mean[j];
    offset[q] = -s;
  }
  return { projection, offset };
}
