/**
 * WebAssembly SIMD kernel for writing plane files: three float planes → interleaved RGB
 * bytes, b = clamp(trunc(c · k + c0), 0, 255) per channel (write-planes.ts
 * quantizePlaneInto), emitted as binary at load time like core/project-wasm.ts.
 *
 * The arithmetic is float64 (each float32 value promoted, then one multiply and one add,
 * as JavaScript computes `plane[i] * k + c0`), truncated with saturation and narrowed
 * with unsigned saturation, which is exactly the JavaScript clamp and byte store
 * (NaN → 0 included): the bytes are identical to the scalar loop's.
 *
 * The planes are copied in chunks of CHUNK pixels into the module's own memory (the
 * copies stay in cache), so any Float32Array can be used, including views into another
 * module's memory.
 */
import { I32, name, section, sleb, uleb, V128, vec } from '../core/project-wasm.ts';

const CHUNK = 16384;
/** Byte offsets in the module memory: three input blocks of CHUNK floats, then the RGB output. */
const IN = [0, CHUNK * 4, CHUNK * 8];
const OUT = CHUNK * 12;
const PAGES = Math.ceil((OUT + CHUNK * 3) / 65536);

const F64 = 0x7c;

/** SIMD opcodes used (0xfd prefix). */
const SIMD = {
  load: 0x00,
  store: 0x0b,
  shuffle: 0x0d,
  f64x2Splat: 0x14,
  f64x2PromoteLow: 0x5f,
  i8x16NarrowU: 0x66,
  i16x8NarrowS: 0x85,
  f64x2Add: 0xf0,
  f64x2Mul: 0xf2,
  i32x4TruncSatF64x2SZero: 0xfc,
};

/** q3(blocks, k0, c0, k1, c1, k2, c2): `blocks` runs of 16 pixels from the input blocks to OUT. */
function q3Body(): number[] {
  const [blocks, p, o] = [0, 7, 8];
  const K = [9, 11, 13];
  const C = [10, 12, 14];
  const [x, R] = [15, 16]; // R, G, B: 16, 17, 18
  const b: number[] = [];
  const get = (l: number): void => void b.push(0x20, ...uleb(l));
  const set = (l: number): void => void b.push(0x21, ...uleb(l));
  const tee = (l: number): void => void b.push(0x22, ...uleb(l));
  const i32 = (v: number): void => void b.push(0x41, ...sleb(v));
  const simd = (op: number, ...imm: number[]): void => void b.push(0xfd, ...uleb(op), ...imm);
  const memarg = (offset: number): number[] => [4, ...uleb(offset)];
  for (let c = 0; c < 3; c++) {
    get(1 + 2 * c);
    simd(SIMD.f64x2Splat);
    set(K[c]);
    get(2 + 2 * c);
    simd(SIMD.f64x2Splat);
    set(C[c]);
  }
  // p = 0 (locals start at 0); o = OUT
  b.push(0x41, ...sleb(OUT));
  set(o);
  b.push(0x03, 0x40); // loop
  const swapHalves = [8, 9, 10, 11, 12, 13, 14, 15, 0, 1, 2, 3, 4, 5, 6, 7];
  const lowPairs = [0, 1, 2, 3, 4, 5, 6, 7, 16, 17, 18, 19, 20, 21, 22, 23];
  for (let c = 0; c < 3; c++) {
    for (let q = 0; q < 4; q++) {
      // the two low lanes promoted to float64, scaled, offset and truncated
      const scaleLowPair = (): void => {
        simd(SIMD.f64x2PromoteLow);
        get(K[c]);
        simd(SIMD.f64x2Mul);
        get(C[c]);
        simd(SIMD.f64x2Add);
        simd(SIMD.i32x4TruncSatF64x2SZero);
      };
      get(p);
      simd(SIMD.load, ...memarg(IN[c] + 16 * q));
      tee(x);
      scaleLowPair();
      get(x);
      get(x);
      simd(SIMD.shuffle, ...swapHalves);
      scaleLowPair();
      simd(SIMD.shuffle, ...lowPairs);
      if (q % 2 === 1) simd(SIMD.i16x8NarrowS);
    }
    simd(SIMD.i8x16NarrowU);
    set(R + c);
  }
  // interleave R, G, B (16 bytes each) into 48 bytes
  for (let v = 0; v < 3; v++) {
    const first: number[] = [];
    const second: number[] = [];
    for (let l = 0; l < 16; l++) {
      const pos = 16 * v + l;
      const m = Math.floor(pos / 3);
      const ch = pos % 3;
      first.push(ch === 0 ? m : ch === 1 ? 16 + m : 0);
      second.push(ch === 2 ? 16 + m : l);
    }
    get(o);
    get(R);
    get(R + 1);
    simd(SIMD.shuffle, ...first);
    get(R + 2);
    simd(SIMD.shuffle, ...second);
    simd(SIMD.store, ...memarg(16 * v));
  }
  // p += 64; o += 48; loop while --blocks
  get(p);
  b.push(0x41, ...sleb(64), 0x6a);
  set(p);
  get(o);
  b.push(0x41, ...sleb(48), 0x6a);
  set(o);
  get(blocks);
  i32(1);
  b.push(0x6b); // i32.sub
  tee(blocks);
  b.push(0x0d, 0); // br_if 0
  b.push(0x0b); // end loop
  b.push(0x0b); // end function
  const locals = vec([
    [2, I32],
    [10, V128],
  ]);
  return [...locals, ...b];
}

function buildModule(): Uint8Array<ArrayBuffer> {
  const body = q3Body();
  return Uint8Array.from([
    0x00, 0x61, 0x73, 0x6d, 0x01, 0x00, 0x00, 0x00,
    ...section(1, vec([[0x60, ...vec([[I32], [F64], [F64], [F64], [F64], [F64], [F64]]), 0]])),
    ...section(3, vec([[0]])),
    ...section(5, vec([[0x00, ...uleb(PAGES)]])),
    ...section(7, vec([
      [...name('q3'), 0x00, 0],
      [...name('memory'), 0x02, 0],
    ])),
    ...section(10, vec([[...uleb(body.length), ...body]])),
  ]);
}

type Q3 = (blocks: number, k0: number, c0: number, k1: number, c1: number, k2: number, c2: number) => void;
let kernel: { q3: Q3; f32: Float32Array; u8: Uint8Array } | null | undefined;

function instance(): typeof kernel {
  if (kernel !== undefined) return kernel;
  try {
    const e = new WebAssembly.Instance(new WebAssembly.Module(buildModule())).exports as { q3: Q3; memory: WebAssembly.Memory };
    kernel = { q3: e.q3, f32: new Float32Array(e.memory.buffer), u8: new Uint8Array(e.memory.buffer) };
  } catch {
    kernel = null; // no WebAssembly SIMD: the caller uses the scalar loop
  }
  return kernel;
}

/** Whether the SIMD kernel is available. */
export function hasQuantizeKernel(): boolean {
  return instance() !== null;
}

/**
 * Interleaved RGB bytes of up to three planes (a missing plane gives 0s), channel c =
 * clamp(trunc(plane_c · k[c] + c0[c]), 0, 255); false (nothing written) where WebAssembly SIMD is unavailable.
 */
export function quantizeRgbWasm(out: Uint8Array, planes: (Float32Array | undefined)[], k: number[], c0: number[]): boolean {
  const w = instance();
  if (!w) return false;
  const n = out.length / 3;
  const kk = [0, 1, 2].map((c) => (planes[c] ? k[c] : 0));
  const cc = [0, 1, 2].map((c) => (planes[c] ? c0[c] : 0));
  for (let start = 0; start < n; start += CHUNK) {
    const count = Math.min(CHUNK, n - start);
    const blocks = count >> 4;
    for (let c = 0; c < 3; c++) {
      const p = planes[c];
      if (p) w.f32.set(p.subarray(start, start + count), IN[c] / 4);
    }
    if (blocks) {
      w.q3(blocks, kk[0], cc[0], kk[1], cc[1], kk[2], cc[2]);
      out.set(w.u8.subarray(OUT, OUT + blocks * 48), 3 * start);
    }
    // the last < 16 pixels, scalar (the same expression)
    for (let i = start + blocks * 16; i < start + count; i++) {
      for (let c = 0; c < 3; c++) {
        const p = planes[c];
        if (!p) continue;
        const v = p[i] * kk[c] + cc[c];
        out[3 * i + c] = v < 0 ? 0 : v > 255 ? 255 : v;
      }
    }
  }
  return true;
}
