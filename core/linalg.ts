/**
 * Small dense linear algebra on row-major Float64Arrays: enough for the fits
 * (a few hundred unknowns at most). Kernels take their output first where they
 * write one (gl-matrix style); decompositions are computed once and reused.
 */
import { RtiError } from './errors.ts';

/** C (n×m) = A (n×k) · B (k×m). */
export function multiply(out: Float64Array, a: Float64Array, b: Float64Array | Float32Array, n: number, k: number, m: number): Float64Array {
  out.fill(0, 0, n * m);
  for (let i = 0; i < n; i++) {
    for (let p = 0; p < k; p++) {
      const aip = a[i * k + p];
      if (aip === 0) continue;
      const bo = p * m;
      const oo = i * m;
      for (let j = 0; j < m; j++) out[oo + j] += aip * b[bo + j];
    }
  }
  return out;
}

/** Transpose of an n×m matrix. */
export function transpose(a: Float64Array, n: number, m: number): Float64Array {
  const out = new Float64Array(n * m);
  for (let i = 0; i < n; i++) for (let j = 0; j < m; j++) out[j * n + i] = a[i * m + j];
  return out;
}

/**
 * X·Xᵀ (m×m) of an m×s matrix whose rows are long (s ≫ m): dot products of row pairs,
 * two by two (four sums in registers per pair of row pairs), over column chunks that
 * stay in cache. About 3× faster than `gram` on the transposed layout.
 */
export function rowGram(x: Float64Array, m: number, s: number): Float64Array {
  const out = new Float64Array(m * m);
  const chunk = 2048;
  for (let c0 = 0; c0 < s; c0 += chunk) {
    const c1 = Math.min(s, c0 + chunk);
    for (let i = 0; i < m; i += 2) {
      const i1 = Math.min(i + 1, m - 1);
      const oi0 = i * s;
      const oi1 = i1 * s;
      for (let j = i; j < m; j += 2) {
        const j1 = Math.min(j + 1, m - 1);
        const oj0 = j * s;
        const oj1 = j1 * s;
        let s00 = 0;
        let s01 = 0;
        let s10 = 0;
        let s11 = 0;
        for (let c = c0; c < c1; c++) {
          const x0 = x[oi0 + c];
          const x1 = x[oi1 + c];
          const y0 = x[oj0 + c];
          const y1 = x[oj1 + c];
          s00 += x0 * y0;
          s01 += x0 * y1;
          s10 += x1 * y0;
          s11 += x1 * y1;
        }
        addPairBlock(out, m, i, j, s00, s01, s10, s11);
      }
    }
  }
  mirrorUpper(out, m);
  return out;
}

/**
 * Add the dot products of rows i, i+1 against rows j, j+1 (j ≥ i, even; an index past the
 * last row clamped to it) into the upper triangle of the m × m matrix out: s00 = i·j,
 * s01 = i·(j+1), s10 = (i+1)·j, s11 = (i+1)·(j+1). A clamped index repeats a row already
 * counted, so its sums are dropped.
 */
export function addPairBlock(out: Float64Array, m: number, i: number, j: number, s00: number, s01: number, s10: number, s11: number): void {
  const i1 = Math.min(i + 1, m - 1);
  const j1 = Math.min(j + 1, m - 1);
  out[i * m + j] += s00;
  if (j1 !== j) out[i * m + j1] += s01;
  if (i1 !== i) {
    if (j > i) out[i1 * m + j] += s10;
    if (j1 !== j) out[i1 * m + j1] += s11;
  }
}

/** Copy the upper triangle of an m × m matrix into its lower one. */
export function mirrorUpper(out: Float64Array, m: number): void {
  for (let i = 0; i < m; i++) for (let j = 0; j < i; j++) out[i * m + j] = out[j * m + i];
}

/** AᵀA (m×m) of an n×m matrix. */
export function gram(a: Float64Array, n: number, m: number): Float64Array {
  const out = new Float64Array(m * m);
  for (let r = 0; r < n; r++) {
    const ro = r * m;
    for (let i = 0; i < m; i++) {
      const ai = a[ro + i];
      if (ai === 0) continue;
      for (let j = i; j < m; j++) out[i * m + j] += ai * a[ro + j];
    }
  }
  for (let i = 0; i < m; i++) for (let j = 0; j < i; j++) out[i * m + j] = out[j * m + i];
  return out;
}

/** Cholesky factor L (lower) of a symmetric positive definite n×n matrix, or null if it is not. */
export function cholesky(a: Float64Array, n: number): Float64Array | null {
  const l = new Float64Array(n * n);
  for (let j = 0; j < n; j++) {
    let s = a[j * n + j];
    for (let k = 0; k < j; k++) s -= l[j * n + k] * l[j * n + k];
    if (!(s > 0)) return null;
    const d = Math.sqrt(s);
    l[j * n + j] = d;
    for (let i = j + 1; i < n; i++) {
      let t = a[i * n + j];
      for (let k = 0; k < j; k++) t -= l[i * n + k] * l[j * n + k];
      l[i * n + j] = t / d;
    }
  }
  return l;
}

/** Solves A X = B for symmetric positive definite A (n×n), B (n×m); B is overwritten with X. */
export function solveWithCholesky(l: Float64Array, n: number, b: Float64Array, m: number): Float64Array {
  for (let c = 0; c < m; c++) {
    for (let i = 0; i < n; i++) {
      let t = b[i * m + c];
      for (let k = 0; k < i; k++) t -= l[i * n + k] * b[k * m + c];
      b[i * m + c] = t / l[i * n + i];
    }
    for (let i = n - 1; i >= 0; i--) {
      let t = b[i * m + c];
      for (let k = i + 1; k < n; k++) t -= l[k * n + i] * b[k * m + c];
      b[i * m + c] = t / l[i * n + i];
    }
  }
  return b;
}

/** Solves (A + λ·I) X = B for symmetric positive semi-definite A; raises λ slightly if needed. */
export function solveRidge(a: Float64Array, n: number, b: Float64Array, m: number, lambda: number): Float64Array {
  let jitter = lambda;
  let trace = 0;
  for (let i = 0; i < n; i++) trace += a[i * n + i];
  const floor = Math.max(1e-300, (trace / n) * 1e-12);
  for (let attempt = 0; attempt < 8; attempt++) {
    const reg = a.slice();
    for (let i = 0; i < n; i++) reg[i * n + i] += jitter;
    const l = cholesky(reg, n);
    if (l) return solveWithCholesky(l, n, b.slice(), m);
    jitter = Math.max(floor, jitter * 100);
  }
  throw new RtiError('the least-squares system could not be solved even with regularization');
}

export interface Eigen {
  /** Eigenvalues, largest first. */
  values: Float64Array;
  /** Eigenvectors as rows (row q is the eigenvector of values[q]), each of length n. */
  vectors: Float64Array;
}

/**
 * Eigen-decomposition of a symmetric n×n matrix: Householder tridiagonalization and
 * the implicit QL algorithm (the EISPACK tred2/tql2 pair, as in JAMA).
 */
export function symmetricEigen(a: Float64Array, n: number): Eigen {
  const v = a.slice();
  const d = new Float64Array(n);
  const e = new Float64Array(n);
  tridiagonalize(v, d, e, n);
  diagonalize(v, d, e, n);
  const order = Array.from({ length: n }, (_, i) => i).sort((x, y) => d[y] - d[x]);
  const values = new Float64Array(n);
  const vectors = new Float64Array(n * n);
  order.forEach((src, q) => {
    values[q] = d[src];
    for (let k = 0; k < n; k++) vectors[q * n + k] = v[k * n + src];
  });
  return { values, vectors };
}

function tridiagonalize(v: Float64Array, d: Float64Array, e: Float64Array, n: number): void {
  for (let j = 0; j < n; j++) d[j] = v[(n - 1) * n + j];
  for (let i = n - 1; i > 0; i--) {
    let scale = 0;
    let h = 0;
    for (let k = 0; k < i; k++) scale += Math.abs(d[k]);
    if (scale === 0) {
      e[i] = d[i - 1];
      for (let j = 0; j < i; j++) {
        d[j] = v[(i - 1) * n + j];
        v[i * n + j] = 0;
        v[j * n + i] = 0;
      }
    } else {
      for (let k = 0; k < i; k++) {
        d[k] /= scale;
        h += d[k] * d[k];
      }
      let f = d[i - 1];
      let g = Math.sqrt(h);
      if (f > 0) g = -g;
      e[i] = scale * g;
      h -= f * g;
      d[i - 1] = f - g;
      for (let j = 0; j < i; j++) e[j] = 0;
      for (let j = 0; j < i; j++) {
        f = d[j];
        v[j * n + i] = f;
        g = e[j] + v[j * n + j] * f;
        for (let k = j + 1; k <= i - 1; k++) {
          g += v[k * n + j] * d[k];
          e[k] += v[k * n + j] * f;
        }
        e[j] = g;
      }
      f = 0;
      for (let j = 0; j < i; j++) {
        e[j] /= h;
        f += e[j] * d[j];
      }
      const hh = f / (h + h);
      for (let j = 0; j < i; j++) e[j] -= hh * d[j];
      for (let j = 0; j < i; j++) {
        f = d[j];
        g = e[j];
        for (let k = j; k <= i - 1; k++) v[k * n + j] -= f * e[k] + g * d[k];
        d[j] = v[(i - 1) * n + j];
        v[i * n + j] = 0;
      }
    }
    d[i] = h;
  }
  for (let i = 0; i < n - 1; i++) {
    v[(n - 1) * n + i] = v[i * n + i];
    v[i * n + i] = 1;
    const h = d[i + 1];
    if (h !== 0) {
      for (let k = 0; k <= i; k++) d[k] = v[k * n + i + 1] / h;
      for (let j = 0; j <= i; j++) {
        let g = 0;
        for (let k = 0; k <= i; k++) g += v[k * n + i + 1] * v[k * n + j];
        for (let k = 0; k <= i; k++) v[k * n + j] -= g * d[k];
      }
    }
    for (let k = 0; k <= i; k++) v[k * n + i + 1] = 0;
  }
  for (let j = 0; j < n; j++) {
    d[j] = v[(n - 1) * n + j];
    v[(n - 1) * n + j] = 0;
  }
  v[(n - 1) * n + n - 1] = 1;
  e[0] = 0;
}

function diagonalize(v: Float64Array, d: Float64Array, e: Float64Array, n: number): void {
  for (let i = 1; i < n; i++) e[i - 1] = e[i];
  e[n - 1] = 0;
  let f = 0;
  let tst1 = 0;
  const eps = 2 ** -52;
  for (let l = 0; l < n; l++) {
    tst1 = Math.max(tst1, Math.abs(d[l]) + Math.abs(e[l]));
    let m = l;
    while (m < n) {
      if (Math.abs(e[m]) <= eps * tst1) break;
      m++;
    }
    if (m > l) {
      let iter = 0;
      do {
        if (++iter > 60) throw new RtiError('eigen-decomposition did not converge');
        let g = d[l];
        let p = (d[l + 1] - g) / (2 * e[l]);
        let r = Math.hypot(p, 1);
        if (p < 0) r = -r;
        d[l] = e[l] / (p + r);
        d[l + 1] = e[l] * (p + r);
        const dl1 = d[l + 1];
        let h = g - d[l];
        for (let i = l + 2; i < n; i++) d[i] -= h;
        f += h;
        p = d[m];
        let c = 1;
        let c2 = c;
        let c3 = c;
        const el1 = e[l + 1];
        let s = 0;
        let s2 = 0;
        for (let i = m - 1; i >= l; i--) {
          c3 = c2;
          c2 = c;
          s2 = s;
          g = c * e[i];
          h = c * p;
          r = Math.hypot(p, e[i]);
          e[i + 1] = s * r;
          s = e[i] / r;
          c = p / r;
          p = c * d[i] - s * g;
          d[i + 1] = h + s * (c * g + s * d[i]);
          for (let k = 0; k < n; k++) {
            h = v[k * n + i + 1];
            v[k * n + i + 1] = s * v[k * n + i] + c * h;
            v[k * n + i] = c * v[k * n + i] - s * h;
          }
        }
        p = (-s * s2 * c3 * el1 * e[l]) / dl1;
        e[l] = s * p;
        d[l] = c * p;
      } while (Math.abs(e[l]) > eps * tst1);
    }
    d[l] += f;
    e[l] = 0;
  }
}

/** Condition number (largest / smallest eigenvalue) of a symmetric PSD matrix. */
export function conditionNumber(a: Float64Array, n: number): number {
  const { values } = symmetricEigen(a, n);
  const min = values[n - 1];
  return min > 0 ? values[0] / min : Infinity;
}
