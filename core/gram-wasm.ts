/**
 * X·Xᵀ of a matrix with long rows (the PCA's covariance of 3N light samples over tens of
 * thousands of pixels) with a WebAssembly SIMD kernel in float64: pairs of rows against
 * pairs of rows, two lanes at a time, over column chunks that stay in cache. The same
 * sums as linalg.rowGram (in another order), 3–4× faster; null where WebAssembly SIMD
 * is unavailable.
 */
import { Code, I32, lazyKernel, V128, type FunctionDef } from './project-wasm.ts';
import { addPairBlock, mirrorUpper } from './linalg.ts';
import type { SampleMatrix } from './fit.ts';

const F64X2_ADD = 0xf0;
const F64X2_MUL = 0xf2;
const F64X2_EXTRACT_LANE = 0x21;

/**
 * dot2x2(a0, a1, b0, b1, steps, out): the four dot products a_p·b_q over `steps` pairs of
 * float64 (byte addresses), written to out[0..3] = a0·b0, a0·b1, a1·b0, a1·b1.
 */
function dot2x2(): FunctionDef {
  const [a0, a1, b0, b1, steps, out] = [0, 1, 2, 3, 4, 5];
  const acc = [6, 7, 8, 9];
  const [va0, va1, vb0, vb1] = [10, 11, 12, 13];
  const c = new Code();
  c.loop();
  c.get(a0).vload(0).set(va0).get(a1).vload(0).set(va1).get(b0).vload(0).set(vb0).get(b1).vload(0).set(vb1);
  const pairs: [number, number][] = [
    [va0, vb0],
    [va0, vb1],
    [va1, vb0],
    [va1, vb1],
  ];
  pairs.forEach(([x, y], k) => {
    c.get(acc[k]).get(x).get(y).simd(F64X2_MUL).simd(F64X2_ADD).set(acc[k]);
  });
  c.inc(a0, 16).inc(a1, 16).inc(b0, 16).inc(b1, 16);
  c.get(steps).i32(1).sub().tee(steps).brIf(0);
  c.end();
  acc.forEach((v, k) => {
    c.get(out);
    c.get(v).simd(F64X2_EXTRACT_LANE, 0).get(v).simd(F64X2_EXTRACT_LANE, 1).op(0xa0); // f64.add
    c.op(0x39, 3, 8 * k); // f64.store align=8 offset
  });
  return { name: 'dot2x2', params: [I32, I32, I32, I32, I32, I32], locals: [V128, V128, V128, V128, V128, V128, V128, V128], body: c };
}

type Dot = (a0: number, a1: number, b0: number, b1: number, steps: number, out: number) => void;

const gramKernel = lazyKernel<Dot>(dot2x2, 16);

/** Columns per chunk: m rows × CHUNK float64 stay in cache while every row pair is summed. */
const CHUNK = 2048;

/** X·Xᵀ (m×m) of an m×s row-major matrix, or null without WebAssembly SIMD. */
export function rowGramWasm(x: Float64Array, m: number, s: number): Float64Array | null {
  return chunkedGram(m, s, (mem, stride, c0, len) => {
    for (let i = 0; i < m; i++) mem.set(x.subarray(i * s + c0, i * s + c0 + len), i * stride);
  });
}

/**
 * Y·Yᵀ (N × N) of the N × C sample matrix Y (fit.ts sampleGram: the same sums in another
 * order), or null without WebAssembly SIMD.
 */
export function sampleGramWasm(y: SampleMatrix, n: number, columns: number): Float64Array | null {
  return chunkedGram(n, columns, (mem, stride, c0, len) => {
    for (let i = 0; i < n; i++) mem.set(y.subarray(i * columns + c0, i * columns + c0 + len), i * stride);
  });
}

/**
 * sampleGramWasm of every `step`-th column of Y (each value mapped by `curve` when given),
 * read straight into the kernel's memory: the same sums as on the columns copied out first
 * (fits.ts termSampleGram at 4096²: 2.1 M values, whose 17 MB copy took longer than the sums).
 */
export function stridedSampleGramWasm(y: SampleMatrix, n: number, columns: number, step: number, curve?: (v: number) => number): Float64Array | null {
  return chunkedGram(n, Math.ceil(columns / step), (mem, stride, c0, len) => {
    for (let i = 0; i < n; i++) {
      const row = i * columns + c0 * step;
      const o = i * stride;
      if (curve) for (let j = 0; j < len; j++) mem[o + j] = curve(y[row + j * step]);
      else for (let j = 0; j < len; j++) mem[o + j] = y[row + j * step];
    }
  });
}

/**
 * Mean and second moment about it (X·Xᵀ/S of the centred rows) of the N × 3S sample
 * matrix y (column 3s + c), rows ordered (light, channel), without forming the 3N × S
 * centred matrix (each column chunk is centred as it is copied into the kernel's memory).
 * Each value is mapped by `curve` when given; where `keep` is given, only those of y's s
 * pixels are read (S = keep.length). The same sums as on those values copied out and
 * mapped first, without the copy. Null without WebAssembly SIMD.
 */
export function sampleCovariance(y: SampleMatrix, n: number, s: number, curve?: (v: number) => number, keep?: ArrayLike<number>): { mean: Float64Array; cov: Float64Array } | null {
  const m = 3 * n;
  const count = keep ? keep.length : s;
  // (pixel j of a row at 3·j, or at 3·keep[j]: separate loops, the first as fast as before keep)
  const value = curve ?? ((v: number) => v);
  const mean = new Float64Array(m);
  for (let i = 0; i < n; i++) {
    const row = i * 3 * s;
    if (keep) for (let j = 0; j < count; j++) for (let c = 0; c < 3; c++) mean[3 * i + c] += value(y[row + 3 * keep[j] + c]);
    else if (curve) for (let j = 0; j < count; j++) for (let c = 0; c < 3; c++) mean[3 * i + c] += curve(y[row + 3 * j + c]);
    else for (let j = 0; j < count; j++) for (let c = 0; c < 3; c++) mean[3 * i + c] += y[row + 3 * j + c];
  }
  for (let a = 0; a < m; a++) mean[a] /= count;
  const gram = chunkedGram(m, count, (mem, stride, c0, len) => {
    for (let i = 0; i < n; i++)
      for (let c = 0; c < 3; c++) {
        const src = i * 3 * s + c;
        const dst = (3 * i + c) * stride;
        const mu = mean[3 * i + c];
        if (keep) for (let j = 0; j < len; j++) mem[dst + j] = value(y[src + 3 * keep[c0 + j]]) - mu;
        else if (curve) for (let j = 0; j < len; j++) mem[dst + j] = curve(y[src + 3 * (c0 + j)]) - mu;
        else for (let j = 0; j < len; j++) mem[dst + j] = y[src + 3 * (c0 + j)] - mu;
      }
  });
  if (!gram) return null;
  for (let i = 0; i < m * m; i++) gram[i] /= count;
  return { mean, cov: gram };
}

/** X·Xᵀ over column chunks that `fill` writes (rows `stride` float64 apart, odd lengths zero-padded). */
function chunkedGram(m: number, s: number, fill: (mem: Float64Array, stride: number, c0: number, len: number) => void): Float64Array | null {
  const k = gramKernel();
  if (!k) return null;
  const out = new Float64Array(m * m);
  const stride = Math.min(CHUNK, s + (s & 1)); // float64 per row in wasm memory (even)
  const need = m * stride * 8 + 64;
  k.reserve(need);
  const resultAt = m * stride * 8;
  for (let c0 = 0; c0 < s; c0 += CHUNK) {
    const len = Math.min(CHUNK, s - c0);
    const padded = len + (len & 1);
    const mem = new Float64Array(k.memory.buffer);
    fill(mem, stride, c0, len);
    if (padded > len) for (let i = 0; i < m; i++) mem[i * stride + len] = 0;
    const result = new Float64Array(k.memory.buffer, resultAt, 4);
    for (let i = 0; i < m; i += 2) {
      const i1 = Math.min(i + 1, m - 1);
      for (let j = i; j < m; j += 2) {
        const j1 = Math.min(j + 1, m - 1);
        k.run(i * stride * 8, i1 * stride * 8, j * stride * 8, j1 * stride * 8, padded / 2, resultAt);
        addPairBlock(out, m, i, j, result[0], result[1], result[2], result[3]);
      }
    }
  }
  mirrorUpper(out, m);
  return out;
}
