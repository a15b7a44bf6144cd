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
 *
 * All three run as WebAssembly SIMD (core/project-wasm.ts) where the runtime has it,
 * about 10× the plain JavaScript loops, which remain as `projectBandJs` (the fallback,
 * and the reference the tests hold the kernels to). separable and joint round to float32
 * after every product and sum, in the same order as the loops; lrgb's loop sums in float64.
 */
import { MAX_CHUNK, createWasmKernels, macColumns, wasmKernels, type WasmKernels } from './project-wasm.ts';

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
  /**
   * Add to the planes instead of overwriting them: projecting the images in groups,
   * each with its columns of P, sums to the projection of all. The joint offset is then
   * not added (add it with the first group only); lrgb adds to the sums of a partial
   * job (see `partial`).
   */
  accumulate?: boolean;
  /** Joint mode with accumulate: add the offset too (the first group). */
  addOffset?: boolean;
  /**
   * lrgb over groups of images: write the group's sums (planes 0–2: Σ y_c·S, planes 3…:
   * the luminance terms, `sumSquares`: Σ S²) instead of the albedo, for a later group to
   * accumulate; the last group (not partial) divides.
   */
  partial?: boolean;
  /** lrgb with partial or accumulate: Σ S² per pixel. */
  sumSquares?: Float32Array;
  /**
   * Joint and separable modes on 8-bit values by a linear map take the integer kernel
   * (byte pairs, int16 coefficients: 1.8× the float one's speed) unless this is false.
   */
  integer?: boolean;
  /**
   * 8-bit values through the table even where it is a linear map (true): the sums the same
   * values give as 16-bit ones (a 16-bit job of the same values, the table's at k·257).
   */
  viaTable?: boolean;
  /** For a group of a larger projection's images: its integerSteps (else the job's own). */
  integerSteps?: Float64Array;
}

const BLOCK = 256;

/**
 * The columns of P for images `first … first + count − 1` of `n`, for a job that projects
 * that group alone (separable and lrgb: T × N; joint: K × 3N, three columns per image).
 */
export function groupColumns(mode: ProjectionMode, projection: Float32Array, outputs: number, n: number, first: number, count: number): Float32Array {
  const per = mode === 'joint' ? 3 : 1;
  const cols = per * count;
  const out = new Float32Array(outputs * cols);
  for (let k = 0; k < outputs; k++) out.set(projection.subarray(k * per * n + per * first, k * per * n + per * first + cols), k * cols);
  return out;
}

/** Run a projection job over its band of rows, writing into job.planes. */
export function projectBand(job: ProjectionJob): void {
  const kernels = job.images.length === 0 ? null : wasmKernels();
  if (kernels && job.mode === 'lrgb') projectLrgbWasm(job, kernels);
  else if (kernels) projectBandWasm(job, kernels);
  else projectBandJs(job);
}

/** The plain JavaScript kernels (every mode). */
export function projectBandJs(job: ProjectionJob): void {
  const start = job.rowStart * job.width;
  const end = job.rowEnd * job.width;
  if ((job.accumulate || job.partial) && job.mode === 'lrgb' && !job.sumSquares) throw new Error('lrgb projection over groups of images needs sumSquares');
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
        if (job.accumulate) for (let k = 0; k < t; k++) planes[3 * k + c][p0 + px] += acc[o + k];
        else for (let k = 0; k < t; k++) planes[3 * k + c][p0 + px] = acc[o + k];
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
    if (job.accumulate) for (let px = 0; px < len; px++) for (let q = 0; q < k; q++) acc[px * k + q] = planes[q][p0 + px] + (job.addOffset ? offset[q] : 0);
    else for (let px = 0; px < len; px++) for (let q = 0; q < k; q++) acc[px * k + q] = offset[q];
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

/** lrgb's albedo of one channel from its sums Σ y_c·S and Σ S²: grey (a third) where the pixel is black under every light. */
function albedo(sum: number, sumSquares: number): number {
  return sumSquares > 1e-9 ? sum / sumSquares : 1 / 3;
}

function projectLrgb(job: ProjectionJob, start: number, end: number): void {
  const { images, lut, projection, outputs: t, planes, sumSquares } = job;
  const n = images.length;
  const stride = t + 4; // T luminance terms, 3 Σ y_c·S, Σ S²
  const acc = new Float64Array(BLOCK * stride);
  const col = new Float64Array(t);
  for (let p0 = start; p0 < end; p0 += BLOCK) {
    const len = Math.min(BLOCK, end - p0);
    if (job.accumulate)
      for (let px = 0; px < len; px++) {
        const o = px * stride;
        for (let k = 0; k < t; k++) acc[o + k] = planes[3 + k][p0 + px];
        for (let c = 0; c < 3; c++) acc[o + t + c] = planes[c][p0 + px];
        acc[o + t + 3] = sumSquares![p0 + px];
      }
    else acc.fill(0);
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
      if (job.partial) {
        for (let c = 0; c < 3; c++) planes[c][p0 + px] = acc[o + t + c];
        sumSquares![p0 + px] = ss;
      } else for (let c = 0; c < 3; c++) planes[c][p0 + px] = albedo(acc[o + t + c], ss);
      for (let k = 0; k < t; k++) planes[3 + k][p0 + px] = acc[o + k];
    }
  }
}

/** Pixels per wasm block: a multiple of 16 (convert8) and of every macColumns (48). */
const WASM_BLOCK = 768;
/**
 * Blocks staged at a time: each image's pixels are copied into the kernels' memory a run of
 * this many blocks at once (about 18 KB an image for 8-bit RGB, so that 20 images' runs stay
 * in a core's L2), not block by block: at 4096² × 60 the block-by-block copies (a subarray and
 * a set per image and block) took 0.55 s of the main thread, and a copy per run about a third.
 */
const STAGE_BLOCKS = 8;
const linearScales = new WeakMap<Float32Array, number>();

/** The scale s with lut[v] = v·s to float32 rounding (8-bit display values), or NaN. */
function linearScale(lut: Float32Array): number {
  let s = linearScales.get(lut);
  if (s !== undefined) return s;
  const last = lut.length - 1;
  s = Math.fround(lut[last] / last);
  if (lut.length !== 256 || lut[0] !== 0) s = NaN;
  else
    for (let v = 1; v <= last; v++)
      if (Math.abs(lut[v] - Math.fround(v * s)) > 2 ** -22 * Math.abs(lut[v])) {
        s = NaN;
        break;
      }
  linearScales.set(lut, s);
  return s;
}

const chunksOf = new Map<number, readonly (readonly [number, number])[]>();

/**
 * Output chunks of at most MAX_CHUNK, as equal as possible (equal chunks hide latency better
 * than a full one and a remainder); made once per output count (the kernels ask per block).
 */
function outputChunks(outputs: number): readonly (readonly [number, number])[] {
  const known = chunksOf.get(outputs);
  if (known) return known;
  const count = Math.ceil(outputs / MAX_CHUNK);
  const chunks: [number, number][] = [];
  for (let j = 0, k0 = 0; j < count; j++) {
    const kc = Math.ceil((outputs - k0) / (count - j));
    chunks.push([k0, kc]);
    k0 += kc;
  }
  chunksOf.set(outputs, chunks);
  return chunks;
}

const align = (v: number): number => (v + 15) & ~15;

/** Where everything lives in a kernel instance's memory, for n images and `outputs` outputs. */
interface Layout {
  n: number;
  bps: 1 | 2;
  joint: boolean;
  /** 8-bit values by a linear map: byte pairs and int16 coefficients (macDot). */
  dot: boolean;
  rows: number;
  /** dot: pair rows, one per pair of images (joint: three), the last image paired with a zero image when n is odd. */
  pairs: number;
  lutOff: number;
  stageOff: number;
  stageStride: number;
  xOff: number;
  coefOff: number;
  initOff: number;
  scaleOff: number;
  outOff: number;
  tmpOff: number;
  end: number;
}

function layout(mode: 'separable' | 'joint', n: number, bps: 1 | 2, lutLength: number, outputs: number, dot: boolean): Layout {
  const b = WASM_BLOCK;
  const joint = mode === 'joint';
  const rows = joint ? 3 * n : n;
  const pairs = dot ? (joint ? 3 : 1) * Math.ceil(n / 2) : 0;
  const lutOff = 0;
  const stageOff = align(lutLength * 4);
  const stageStride = align(3 * STAGE_BLOCKS * b * bps + 48);
  // (dot: one more image slot, all zeros, the partner of the last image when n is odd)
  const xOff = stageOff + (dot ? n + 1 : n) * stageStride;
  // dot: pair rows of 2B bytes (joint, planar) or 6B (separable, interleaved)
  const coefOff = xOff + (dot ? pairs * (joint ? 2 : 6) * b : n * 3 * b * 4);
  const initOff = coefOff + (dot ? pairs : rows) * outputs * 16;
  const scaleOff = initOff + outputs * 16;
  const outOff = scaleOff + (dot ? outputs * 16 : 0);
  // joint: planar out, K × B; separable: interleaved out, T × 3B, then planar tmp, 3T × B
  const tmpOff = outOff + (joint ? outputs : 3 * outputs) * b * 4;
  const end = tmpOff + (joint ? 0 : 3 * outputs * b * 4);
  return { n, bps, joint, dot, rows, pairs, lutOff, stageOff, stageStride, xOff, coefOff, initOff, scaleOff, outOff, tmpOff, end };
}

/** Per output, the int16 step of n images' projection (see dotCoefficients). */
function stepsOf(projection: ArrayLike<number>, outputs: number, n: number, scale: number, joint: boolean): Float64Array {
  const rows = joint ? 3 * n : n;
  const qmax = Math.min(32767, Math.floor((2 ** 31 - 1) / (2 * 255 * (joint ? 3 : 1) * Math.ceil(n / 2))));
  const steps = new Float64Array(outputs);
  for (let k = 0; k < outputs; k++) {
    let big = 0;
    for (let r = 0; r < rows; r++) big = Math.max(big, Math.abs(projection[k * rows + r] * scale));
    steps[k] = big > 0 ? big / qmax : 1;
  }
  return steps;
}

/**
 * The integer kernel's steps for a whole projection (joint K × 3N, separable T × N) of
 * 8-bit images: jobs that project groups of its images (groupColumns, PlaneAccumulator)
 * take them, so that every group rounds each coefficient the same way, as one job of all
 * the images would. Undefined where the kernel does not apply (lrgb, or a LUT that is
 * not a linear map).
 */
export function integerSteps(mode: ProjectionMode, projection: ArrayLike<number>, outputs: number, n: number, lut: Float32Array): Float64Array | undefined {
  const scale = linearScale(lut);
  return mode === 'lrgb' || Number.isNaN(scale) ? undefined : stepsOf(projection, outputs, n, scale, mode === 'joint');
}

/**
 * macDot's int16 coefficients for pair row (m, c), images 2m and 2m + 1 (R = 3i + c in P):
 * each output's coefficients × `scale` (the byte → value map) in units of s_k, with
 * |q| ≤ qmax so that no int32 sum can overflow (pairs · 2 · 255 · qmax < 2³¹). The planes
 * then differ from float32 arithmetic by the coefficients' rounding, at most 1/(2·qmax)
 * of the largest (qmax = 32767 up to 84 lights): a few millionths of the sum of the
 * absolute terms, far below the planes' 8-bit storage step.
 */
function dotCoefficients(f32: Float32Array, i16: Int16Array, l: Layout, projection: ArrayLike<number>, outputs: number, scale: number, given?: Float64Array): void {
  const steps = given ?? stepsOf(projection, outputs, l.n, scale, l.joint);
  for (let k = 0; k < outputs; k++) {
    const v = Math.fround(steps[k]);
    const o = l.scaleOff / 4 + 4 * k;
    f32[o] = f32[o + 1] = f32[o + 2] = f32[o + 3] = v;
  }
  // joint: pair row 3m + c is channel c of images 2m, 2m + 1; separable: pair row m is images 2m, 2m + 1
  const per = l.joint ? 3 : 1;
  const q = (k: number, i: number, c: number): number => (i < l.n ? Math.round((projection[k * l.rows + per * i + c] * scale) / steps[k]) : 0);
  for (const [k0, kc] of outputChunks(outputs)) {
    let o = (l.coefOff + 16 * l.pairs * k0) / 2;
    for (let m = 0; m < l.pairs / per; m++)
      for (let c = 0; c < per; c++)
        for (let k = k0; k < k0 + kc; k++) {
          const a = q(k, 2 * m, c);
          const b = q(k, 2 * m + 1, c);
          for (let j = 0; j < 4; j++, o += 2) {
            i16[o] = a;
            i16[o + 1] = b;
          }
        }
  }
}

/** Kernel state of one instance: which LUT its memory holds. */
const lutHeld = new WeakMap<WasmKernels, Float32Array>();

function ensureMemory(w: WasmKernels, bytes: number): void {
  const have = w.memory.buffer.byteLength;
  if (have < bytes) {
    w.memory.grow(Math.ceil((bytes - have) / 65536));
    lutHeld.delete(w);
  }
}

/** Write the LUT (when needed), splatted coefficients (scaled by `scale` for byte input) and init. */
function prepare(w: WasmKernels, l: Layout, lut: Float32Array, projection: ArrayLike<number>, offset: ArrayLike<number>, outputs: number, useLut: boolean, scale: number, steps?: Float64Array): void {
  const f32 = new Float32Array(w.memory.buffer);
  if (useLut && lutHeld.get(w) !== lut) {
    f32.set(lut, l.lutOff / 4);
    lutHeld.set(w, lut);
  }
  if (l.dot) {
    dotCoefficients(f32, new Int16Array(w.memory.buffer), l, projection, outputs, scale, steps);
    // the zero image that pairs with the last one
    new Uint8Array(w.memory.buffer).fill(0, l.stageOff + l.n * l.stageStride, l.stageOff + (l.n + 1) * l.stageStride);
  } else
    for (const [k0, kc] of outputChunks(outputs)) {
      let o = (l.coefOff + 16 * l.rows * k0) / 4;
      for (let r = 0; r < l.rows; r++)
        for (let k = k0; k < k0 + kc; k++) {
          const v = Math.fround(projection[k * l.rows + r] * scale);
          f32[o] = f32[o + 1] = f32[o + 2] = f32[o + 3] = v;
          o += 4;
        }
    }
  for (let k = 0; k < outputs; k++) {
    const v = l.joint ? offset[k] : 0;
    const o = l.initOff / 4 + 4 * k;
    f32[o] = f32[o + 1] = f32[o + 2] = f32[o + 3] = v;
  }
}

/** Copy the samples of pixels [p0, p0 + len) (at most STAGE_BLOCKS blocks) of every image into the staging area. */
function stage(w: WasmKernels, l: Layout, images: ArrayLike<number>[], p0: number, len: number): void {
  if (l.bps === 1) {
    const u8 = new Uint8Array(w.memory.buffer);
    for (let i = 0; i < l.n; i++) u8.set((images[i] as Uint8Array).subarray(3 * p0, 3 * (p0 + len)), l.stageOff + i * l.stageStride);
  } else {
    const u16 = new Uint16Array(w.memory.buffer);
    for (let i = 0; i < l.n; i++) u16.set((images[i] as Uint16Array).subarray(3 * p0, 3 * (p0 + len)), (l.stageOff + i * l.stageStride) / 2);
  }
}

/**
 * The blocks of pixels [start, stop), each image's pixels staged a run of STAGE_BLOCKS blocks
 * at a time: `block(p0, len, src)` for each, src the byte offset of its first image's
 * samples in the staging area (the next image's l.stageStride further on).
 */
function forEachStagedBlock(w: WasmKernels, l: Layout, images: ArrayLike<number>[], start: number, stop: number, block: (p0: number, len: number, src: number) => void): void {
  const b = WASM_BLOCK;
  const run = STAGE_BLOCKS * b;
  for (let r0 = start; r0 < stop; r0 += run) {
    const runEnd = Math.min(stop, r0 + run);
    stage(w, l, images, r0, runEnd - r0);
    for (let p0 = r0; p0 < runEnd; p0 += b) block(p0, Math.min(b, runEnd - p0), l.stageOff + (p0 - r0) * 3 * l.bps);
  }
}

/** Separable: interleaved sums of one block (staged at src) into l.outOff (T rows of 3B floats). */
function separableBlock(w: WasmKernels, l: Layout, outputs: number, useLut: boolean, len: number, src: number): void {
  const b = WASM_BLOCK;
  if (l.dot) {
    w.pairRows8(src, l.stageStride, l.xOff, 6 * b, l.pairs, Math.ceil((3 * len) / 16), 0, 0);
    for (const [k0, kc] of outputChunks(outputs))
      w.mac[kc - 1].dot(l.xOff, 6 * b, l.pairs, Math.ceil((3 * len) / macColumns(kc)), l.coefOff + 16 * l.pairs * k0, l.initOff + 16 * k0, l.outOff + k0 * 3 * b * 4, 3 * b * 4, l.scaleOff + 16 * k0);
    return;
  }
  let x = src;
  let rowStride = l.stageStride;
  if (useLut) {
    (l.bps === 1 ? w.convertLutInterleaved8 : w.convertLutInterleaved16)(src, l.stageStride, l.xOff, 3 * b * 4, l.n, 3 * len, 0, l.lutOff);
    x = l.xOff;
    rowStride = 3 * b * 4;
  }
  for (const [k0, kc] of outputChunks(outputs)) {
    const mac = useLut ? w.mac[kc - 1].set : w.mac[kc - 1].u8;
    mac(x, rowStride, l.n, Math.ceil((3 * len) / macColumns(kc)), l.coefOff + 16 * l.rows * k0, l.initOff + 16 * k0, l.outOff + k0 * 3 * b * 4, 3 * b * 4);
  }
}

function projectBandWasm(job: ProjectionJob, w: WasmKernels, resident?: PlanesAt): void {
  const { images, lut, projection, offset, planes, outputs } = job;
  const b = WASM_BLOCK;
  const bps = (images[0] as Uint8Array | Uint16Array).BYTES_PER_ELEMENT as 1 | 2;
  const scale = bps === 1 && job.viaTable !== true ? linearScale(lut) : NaN;
  const useLut = Number.isNaN(scale);
  // 8-bit values by a linear map: byte pairs × int16 coefficients (the map folded into them)
  const dot = !useLut && bps === 1 && job.integer !== false;
  const l = layout(job.mode as 'separable' | 'joint', images.length, bps, lut.length, outputs, dot);
  ensureMemory(w, l.end);
  // joint otherwise converts to planar floats (the byte→value map is applied there)
  prepare(w, l, lut, projection, offset, outputs, useLut, dot || !(l.joint || useLut) ? scale : 1, job.integerSteps);
  const f32 = new Float32Array(w.memory.buffer);
  const start = job.rowStart * job.width;
  const stop = job.rowEnd * job.width;
  const accumulate = job.accumulate ?? false;
  const outPlanes = l.joint ? outputs : 3 * outputs;
  const dest = l.joint ? l.outOff / 4 : l.tmpOff / 4;
  forEachStagedBlock(w, l, images, start, stop, (p0, len, src) => {
    // joint: each output's sums set or added where its plane lives (planes in this memory, whole SIMD column groups), else in the kernels' rows, copied
    const direct = resident !== undefined && l.joint && !job.addOffset && len % RESIDENT_COLUMNS === 0;
    const outAt = direct ? resident.base + p0 * 4 : l.outOff;
    const outStride = direct ? resident.pixels * 4 : b * 4;
    if (accumulate && !direct)
      for (let j = 0; j < outPlanes; j++) {
        f32.set(planes[j].subarray(p0, p0 + len), dest + j * b);
        if (l.joint && job.addOffset) for (let q = dest + j * b, e = q + len; q < e; q++) f32[q] += offset[j];
      }
    if (l.joint && l.dot) {
      w.pairs8(src, l.stageStride, l.xOff, 2 * b, l.pairs / 3, Math.ceil(len / 16), 0, 0);
      for (const [k0, kc] of outputChunks(outputs)) {
        const mac = accumulate ? w.mac[kc - 1].dotAcc : w.mac[kc - 1].dot;
        mac(l.xOff, 2 * b, l.pairs, Math.ceil(len / macColumns(kc)), l.coefOff + 16 * l.pairs * k0, l.initOff + 16 * k0, outAt + k0 * outStride, outStride, l.scaleOff + 16 * k0);
      }
    } else if (l.joint) {
      if (!useLut) w.convert8(src, l.stageStride, l.xOff, 3 * b * 4, l.n, Math.ceil(len / 16), b * 4, scale);
      else (bps === 1 ? w.convertLut8 : w.convertLut16)(src, l.stageStride, l.xOff, 3 * b * 4, l.n, len, b * 4, l.lutOff);
      for (const [k0, kc] of outputChunks(outputs)) {
        const mac = accumulate ? w.mac[kc - 1].acc : w.mac[kc - 1].set;
        mac(l.xOff, b * 4, l.rows, Math.ceil(len / macColumns(kc)), l.coefOff + 16 * l.rows * k0, l.initOff + 16 * k0, outAt + k0 * outStride, outStride);
      }
    } else {
      separableBlock(w, l, outputs, useLut, len, src);
      if (!accumulate) f32.fill(0, dest, dest + outPlanes * b);
      w.deinterleaveAdd(l.outOff, 3 * b * 4, l.tmpOff, b * 4, outputs, Math.ceil(len / 4));
    }
    if (!direct) for (let j = 0; j < outPlanes; j++) planes[j].set(f32.subarray(dest + j * b, dest + j * b + len), p0);
  });
}

/**
 * lrgb in WebAssembly: the images' values as planar floats (as the joint path converts
 * them); lrgbSums adds the albedo's sums Σ y_c·S and Σ S² and writes each image's
 * luminance S = R + G + B, which the joint kernel projects with P (T × N). Float32 sums (projectLrgb's are float64: the planes agree to float32
 * rounding, tests/project.test.ts); about 10× the JavaScript loop.
 */
function projectLrgbWasm(job: ProjectionJob, w: WasmKernels, resident?: PlanesAt): void {
  const { images, lut, projection, planes, outputs: t, sumSquares } = job;
  if ((job.accumulate || job.partial) && !sumSquares) throw new Error('lrgb projection over groups of images needs sumSquares');
  const n = images.length;
  const b = WASM_BLOCK;
  const bps = (images[0] as Uint8Array | Uint16Array).BYTES_PER_ELEMENT as 1 | 2;
  const scale = bps === 1 && job.viaTable !== true ? linearScale(lut) : NaN;
  const useLut = Number.isNaN(scale);
  // the joint path's layout for the planar floats; its coefficients are P's, over the N rows of S
  const l = { ...layout('joint', n, bps, lut.length, t, false), rows: n };
  // after it: the four rows of lrgbSums, then each image's S
  const sumsOff = l.end;
  const lumOff = sumsOff + 4 * b * 4;
  ensureMemory(w, lumOff + n * b * 4);
  prepare(w, l, lut, projection, new Float32Array(t), t, useLut, 1);
  const f32 = new Float32Array(w.memory.buffer);
  const start = job.rowStart * job.width;
  const stop = job.rowEnd * job.width;
  const accumulate = job.accumulate ?? false;
  const out = l.outOff / 4;
  const sums = sumsOff / 4;
  forEachStagedBlock(w, l, images, start, stop, (p0, len, src) => {
    if (!useLut) w.convert8(src, l.stageStride, l.xOff, 3 * b * 4, n, Math.ceil(len / 16), b * 4, scale);
    else (bps === 1 ? w.convertLut8 : w.convertLut16)(src, l.stageStride, l.xOff, 3 * b * 4, n, len, b * 4, l.lutOff);
    // the sums and terms added where they live (planes in this memory, whole SIMD column groups), else in the kernels' rows, copied
    const direct = resident !== undefined && job.partial === true && len % RESIDENT_COLUMNS === 0;
    const rowStride = direct ? resident.pixels * 4 : b * 4;
    const sumsAt = direct ? resident.base + p0 * 4 : sumsOff;
    const termsAt = direct ? sumsAt + 4 * rowStride : l.outOff;
    if (direct) {
      if (!accumulate) for (let r = 0; r < 4; r++) f32.fill(0, sumsAt / 4 + r * resident.pixels, sumsAt / 4 + r * resident.pixels + len);
    } else if (accumulate) {
      for (let k = 0; k < t; k++) f32.set(planes[3 + k].subarray(p0, p0 + len), out + k * b);
      for (let c = 0; c < 3; c++) f32.set(planes[c].subarray(p0, p0 + len), sums + c * b);
      f32.set(sumSquares!.subarray(p0, p0 + len), sums + 3 * b);
    } else f32.fill(0, sums, sums + 4 * b);
    w.lrgbSums(l.xOff, 3 * b * 4, b * 4, n, Math.ceil(len / 4), sumsAt, rowStride, lumOff);
    for (const [k0, kc] of outputChunks(t)) {
      const mac = accumulate ? w.mac[kc - 1].acc : w.mac[kc - 1].set;
      mac(lumOff, b * 4, n, Math.ceil(len / macColumns(kc)), l.coefOff + 16 * n * k0, l.initOff + 16 * k0, termsAt + k0 * rowStride, rowStride);
    }
    if (direct) return;
    for (let k = 0; k < t; k++) planes[3 + k].set(f32.subarray(out + k * b, out + k * b + len), p0);
    if (job.partial) {
      for (let c = 0; c < 3; c++) planes[c].set(f32.subarray(sums + c * b, sums + c * b + len), p0);
      sumSquares!.set(f32.subarray(sums + 3 * b, sums + 3 * b + len), p0);
    } else
      for (let px = 0; px < len; px++) {
        const ss = f32[sums + 3 * b + px];
        for (let c = 0; c < 3; c++) planes[c][p0 + px] = albedo(f32[sums + c * b + px], ss);
      }
  });
}

/**
 * Planes that live in the kernels' own memory, from byte `base`, `pixels` floats each: a
 * joint projection's outputs (JointPlaneAccumulator), or lrgb's three albedo sums, Σ S², then
 * its luminance terms (LrgbAccumulator).
 */
interface PlanesAt {
  base: number;
  pixels: number;
}
/**
 * Blocks of a multiple of this many pixels are summed where the planes live (LrgbAccumulator,
 * JointPlaneAccumulator, and PlaneAccumulator through a LUT): every kernel then writes whole SIMD column groups
 * (lrgbSums 4 pixels, the MAC up to 16), none past the block into the next band's pixels. A
 * band's last, shorter block goes through the kernels' own rows, as before.
 */
const RESIDENT_COLUMNS = 48;

/**
 * Where planes living in a kernel instance's memory may start: after the largest layout its
 * projections of up to `images` images take (either kernel, the sample depths given), and
 * `extra` bytes more (lrgb's sums and luminance rows).
 */
function residentBase(mode: 'separable' | 'joint', images: number, depths: readonly (1 | 2)[], lutLength: number, outputs: number, extra = 0): number {
  return align(Math.max(...depths.flatMap((bps) => [false, true].map((dot) => layout(mode, images, bps, lutLength, outputs, dot).end))) + extra);
}

/** Views of planes `indices` (each `pixels` floats, from byte `base`) of `w`'s memory. */
function residentPlanes(w: WasmKernels, base: number, pixels: number, indices: readonly number[]): Float32Array[] {
  return indices.map((j) => new Float32Array(w.memory.buffer, base + j * pixels * 4, pixels));
}

/**
 * lrgb's counterpart of PlaneAccumulator, for streaming lptm: each group's luminance terms
 * and albedo sums (projectBand's partial lrgb sums, in WebAssembly) are added into planes
 * that live in the kernels' own memory (no copy in or out per group; in ordinary memory
 * where that cannot be made); `finish` divides the albedo sums by Σ S² once the last group
 * is in, leaving planes 0–2 the albedo and 3… the luminance terms, as projectBand writes.
 */
export class LrgbAccumulator {
  readonly planes: Float32Array[];
  private sumSquares: Float32Array;
  /** Rows some group has added to (the next group accumulates there). */
  private readonly written: Uint8Array;

  private constructor(
    readonly width: number,
    readonly height: number,
    readonly terms: number,
    readonly maxImages: number,
    readonly lut: Float32Array,
    planes: Float32Array[],
    sumSquares: Float32Array,
    private kernels: WasmKernels | null = null,
    private readonly residence?: PlanesAt,
  ) {
    this.planes = planes;
    this.sumSquares = sumSquares;
    this.written = new Uint8Array(height);
  }

  /** Planes of width × height for `terms` luminance terms, groups of at most `maxImages` images. */
  static create(width: number, height: number, terms: number, maxImages: number, lut: Float32Array): LrgbAccumulator {
    const pixels = width * height;
    const base = residentBase('joint', maxImages, [1, 2], lut.length, terms, 4 * WASM_BLOCK * 4 + maxImages * WASM_BLOCK * 4);
    const bytes = base + (4 + terms) * pixels * 4;
    const w = bytes <= 65535 * 65536 ? createWasmKernels(Math.ceil(bytes / 65536)) : null;
    if (w) return LrgbAccumulator.resident(width, height, terms, maxImages, lut, w, base);
    return new LrgbAccumulator(width, height, terms, maxImages, lut, Array.from({ length: 3 + terms }, () => new Float32Array(pixels)), new Float32Array(pixels));
  }

  private static resident(width: number, height: number, terms: number, maxImages: number, lut: Float32Array, w: WasmKernels, base: number): LrgbAccumulator {
    const pixels = width * height;
    const planes = residentPlanes(w, base, pixels, [0, 1, 2, ...Array.from({ length: terms }, (_, k) => 4 + k)]);
    return new LrgbAccumulator(width, height, terms, maxImages, lut, planes, residentPlanes(w, base, pixels, [3])[0], w, { base, pixels });
  }

  /** A fresh accumulator on this one's memory (its planes are overwritten; it is not to be used again), or null where they do not fit. */
  reuse(terms: number, lut: Float32Array): LrgbAccumulator | null {
    if (terms > this.terms) return null;
    if (this.kernels && this.residence && lut.length === this.lut.length) return LrgbAccumulator.resident(this.width, this.height, terms, this.maxImages, lut, this.kernels, this.residence.base);
    if (this.kernels) return LrgbAccumulator.create(this.width, this.height, terms, this.maxImages, lut);
    return new LrgbAccumulator(this.width, this.height, terms, this.maxImages, lut, this.planes.slice(0, 3 + terms), this.sumSquares);
  }

  /** Let go of the planes (their memory goes with the last reference). */
  release(): void {
    this.planes.length = 0;
    this.sumSquares = new Float32Array(0);
    this.kernels = null;
  }

  /** Add the projection of `images` (P's columns for them: T × images.length) over rows [rowStart, rowEnd); (no integer kernel: `_steps` is PlaneAccumulator.add's). */
  add(images: ArrayLike<number>[], projection: Float32Array, rowStart: number, rowEnd: number, _steps?: Float64Array): void {
    if (images.length === 0) return;
    const accumulate = this.written[rowStart] === 1;
    const job: ProjectionJob = { mode: 'lrgb', images, lut: this.lut, projection, offset: new Float32Array(0), outputs: this.terms, planes: this.planes, width: this.width, rowStart, rowEnd, partial: true, accumulate, sumSquares: this.sumSquares };
    if (this.kernels && this.residence) projectLrgbWasm(job, this.kernels, this.residence);
    else projectBand(job);
    this.written.fill(1, rowStart, rowEnd);
  }

  /** The albedo from its sums, once every group is added. */
  finish(): void {
    const ss = this.sumSquares;
    for (let c = 0; c < 3; c++) {
      const plane = this.planes[c];
      for (let p = 0; p < plane.length; p++) plane[p] = albedo(plane[p], ss[p]);
    }
  }
}

/**
 * Joint projection (pca) accumulated over groups of images into planes, for streaming: a
 * pca fit on linear values, which cannot be projected on the files' coefficients, streams
 * its images instead of holding the decoded stack (at 3840² × 49 that peaked at 2.93–3.24
 * GB, against a memory bar of 3.12). The planes live in the kernels' own memory, a shared
 * one (the plane files' encoders read them in place): no copy of every plane in and out per
 * group and block. Where that cannot be made (no WebAssembly SIMD or shared memory, or
 * planes past its 4 GiB), in shared planes of `plane`'s, projected by projectBand. The
 * offset comes with the first group to reach a band of rows (its sums are set, later ones added).
 */
export class JointPlaneAccumulator {
  readonly planes: Float32Array[];
  /** Rows whose first group's sums are in (the rest are memory never touched). */
  private readonly written: Uint8Array;

  private constructor(
    private readonly resident: { w: WasmKernels; at: PlanesAt } | null,
    planes: Float32Array[],
    readonly width: number,
    readonly height: number,
    readonly outputs: number,
    readonly maxImages: number,
    readonly lut: Float32Array,
    private readonly offset: Float32Array,
  ) {
    this.planes = planes;
    this.written = new Uint8Array(height);
  }

  /** `planeCount` planes (at least `outputs`) of width × height, groups of at most `maxImages` images. */
  static create(width: number, height: number, outputs: number, planeCount: number, maxImages: number, lut: Float32Array, offset: Float32Array, plane = (pixels: number): Float32Array => new Float32Array(new SharedArrayBuffer(4 * pixels))): JointPlaneAccumulator {
    const pixels = width * height;
    const count = Math.max(planeCount, outputs);
    const base = residentBase('joint', maxImages, [1, 2], lut.length, outputs);
    const bytes = base + count * pixels * 4;
    const w = bytes <= 65535 * 65536 ? createWasmKernels(Math.ceil(bytes / 65536), true) : null;
    const planes = w ? residentPlanes(w, base, pixels, Array.from({ length: count }, (_, j) => j)) : Array.from({ length: count }, () => plane(pixels));
    return new JointPlaneAccumulator(w ? { w, at: { base, pixels } } : null, planes.slice(0, planeCount), width, height, outputs, maxImages, lut, offset);
  }

  /** Add the projection of `images` (P's columns for them: K × 3·images.length) over rows [rowStart, rowEnd), `steps` the whole projection's integerSteps. */
  add(images: ArrayLike<number>[], projection: Float32Array, rowStart: number, rowEnd: number, steps?: Float64Array): void {
    if (images.length === 0) return;
    if (images.length > this.maxImages) throw new Error(`JointPlaneAccumulator: ${images.length} images in one group, more than the ${this.maxImages} it was made for`);
    const first = this.written[rowStart] === 0;
    const job: ProjectionJob = { mode: 'joint', images, lut: this.lut, width: this.width, rowStart, rowEnd, projection, offset: this.offset, outputs: this.outputs, planes: this.planes, accumulate: !first, ...(steps ? { integerSteps: steps } : {}) };
    if (this.resident) projectBandWasm(job, this.resident.w, this.resident.at);
    else projectBand(job);
    this.written.fill(1, rowStart, rowEnd);
  }
}

/**
 * Separable projection accumulated over groups of images into planes that live in the
 * kernels' own memory (no copy in or out per group): for streaming, where each image
 * is added as soon as it is decoded and then dropped. Float32 planes; null from
 * `create` where WebAssembly SIMD is unavailable or the planes do not fit its 4 GiB.
 *
 * @example
 * const acc = PlaneAccumulator.create(width, height, 6, 60, lut)!;
 * acc.add(images.slice(0, 10), columnsOfP, 0, height); // P's columns for those images, T × 10
 * const planes = acc.planes; // 3T planes, plane 3k + c = term k of channel c
 */
export class PlaneAccumulator {
  readonly planes: Float32Array[];
  private readonly w: WasmKernels;
  private readonly base: number;

  private constructor(
    w: WasmKernels,
    base: number,
    readonly width: number,
    readonly height: number,
    readonly terms: number,
    readonly maxImages: number,
    readonly lut: Float32Array,
  ) {
    this.w = w;
    this.base = base;
    const pixels = width * height;
    this.planes = residentPlanes(w, base, pixels, Array.from({ length: 3 * terms }, (_, j) => j));
    this.written = new Uint8Array(height);
  }

  /** Rows the planes hold sums for (the rest are memory never touched, read as 0). */
  private readonly written: Uint8Array;

  /** Planes of width × height for `terms` terms, groups of at most `maxImages` images of `depth` bits. */
  static create(width: number, height: number, terms: number, maxImages: number, lut: Float32Array, depth: 8 | 16 = 8): PlaneAccumulator | null {
    // room for either kernel's layout (8-bit input by a linear map takes the integer one)
    const bps = depth === 8 ? 1 : 2;
    const base = residentBase('separable', maxImages, [bps], lut.length, terms);
    const bytes = base + 3 * terms * width * height * 4;
    if (bytes > 65535 * 65536) return null;
    const w = createWasmKernels(Math.ceil(bytes / 65536));
    return w ? new PlaneAccumulator(w, base, width, height, terms, maxImages, lut) : null;
  }

  /**
   * Planes for `terms` terms (at most this one's) mapped through `lut` (of the same
   * length), on this one's memory, with no rows written: this one's planes are
   * overwritten, and it is not to be used again. null where they do not fit.
   */
  reuse(terms: number, lut: Float32Array): PlaneAccumulator | null {
    if (terms > this.terms || lut.length !== this.lut.length) return null;
    return new PlaneAccumulator(this.w, this.base, this.width, this.height, terms, this.maxImages, lut);
  }

  /**
   * Add the projection of `images` (P's columns for them: T × images.length, row-major) over
   * rows [rowStart, rowEnd). `steps`: the whole projection's integerSteps, which every group
   * must share (8-bit images by a linear map take the integer kernel).
   */
  add(images: ArrayLike<number>[], projection: ArrayLike<number>, rowStart: number, rowEnd: number, steps?: Float64Array): void {
    const n = images.length;
    if (n === 0) return;
    if (n > this.maxImages) throw new Error(`PlaneAccumulator: ${n} images in one group, more than the ${this.maxImages} it was made for`);
    const b = WASM_BLOCK;
    const w = this.w;
    const bps = (images[0] as Uint8Array | Uint16Array).BYTES_PER_ELEMENT as 1 | 2;
    const scale = bps === 1 ? linearScale(this.lut) : NaN;
    const useLut = Number.isNaN(scale);
    const l = layout('separable', n, bps, this.lut.length, this.terms, !useLut && bps === 1);
    prepare(w, l, this.lut, projection, [], this.terms, useLut, useLut ? 1 : scale, steps);
    const f32 = new Float32Array(w.memory.buffer);
    const pixels = this.width * this.height;
    const t = this.terms;
    const stop = rowEnd * this.width;
    // the first sums of a band are stored, not added to the planes' untouched memory (see deinterleaveSet)
    const band = this.written.subarray(rowStart, rowEnd);
    const fresh = band.every((r) => r === 0);
    if (!fresh) for (let r = rowStart; r < rowEnd; r++) if (!this.written[r]) for (const plane of this.planes) plane.fill(0, r * this.width, (r + 1) * this.width);
    band.fill(1);
    const deinterleave = fresh ? w.deinterleaveSet : w.deinterleaveAdd;
    forEachStagedBlock(w, l, images, rowStart * this.width, stop, (p0, len, src) => {
      if (useLut && len % RESIDENT_COLUMNS === 0) {
        // values through the LUT as planar R, G, B rows, each channel's sums added where its planes live (no deinterleaving)
        (bps === 1 ? w.convertLut8 : w.convertLut16)(src, l.stageStride, l.xOff, 3 * b * 4, l.n, len, b * 4, l.lutOff);
        for (let c = 0; c < 3; c++)
          for (const [k0, kc] of outputChunks(t)) {
            const mac = fresh ? w.mac[kc - 1].set : w.mac[kc - 1].acc;
            mac(l.xOff + c * b * 4, 3 * b * 4, l.n, len / macColumns(kc), l.coefOff + 16 * l.rows * k0, l.initOff + 16 * k0, this.base + ((3 * k0 + c) * pixels + p0) * 4, 3 * pixels * 4);
          }
        return;
      }
      separableBlock(w, l, t, useLut, len, src);
      const groups = len >> 2;
      if (groups > 0) deinterleave(l.outOff, 3 * b * 4, this.base + p0 * 4, pixels * 4, t, groups);
      // the last pixels of a block that is not a multiple of 4 (SIMD would spill into the next band)
      for (let p = groups * 4; p < len; p++)
        for (let k = 0; k < t; k++)
          for (let c = 0; c < 3; c++) {
            const o = this.base / 4 + (3 * k + c) * pixels + p0 + p;
            const v = f32[l.outOff / 4 + k * 3 * b + 3 * p + c];
            f32[o] = fresh ? v : f32[o] + v;
          }
    });
  }
}
