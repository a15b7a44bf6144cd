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
import { Code, F64, I32, lazyKernel, V128, type FunctionDef } from '../core/project-wasm.ts';

const CHUNK = 16384;
/** Byte offsets in the module memory: three input blocks of CHUNK floats, then the RGB output. */
const IN = [0, CHUNK * 4, CHUNK * 8];
const OUT = CHUNK * 12;
const PAGES = Math.ceil((OUT + CHUNK * 3) / 65536);


/** SIMD opcodes used (0xfd prefix) beyond Code's own. */
const SIMD = {
  f64x2Splat: 0x14,
  f64x2PromoteLow: 0x5f,
  i8x16NarrowU: 0x66,
  i16x8NarrowS: 0x85,
  f64x2Add: 0xf0,
  f64x2Mul: 0xf2,
  i32x4TruncSatF64x2SZero: 0xfc,
};

/** q3(blocks, k0, c0, k1, c1, k2, c2): `blocks` runs of 16 pixels from the input blocks to OUT. */
function q3(): FunctionDef {
  const [blocks, p, o] = [0, 7, 8];
  const K = [9, 11, 13];
  const C = [10, 12, 14];
  const [x, R] = [15, 16]; // R, G, B: 16, 17, 18
  const c = new Code();
  for (let ch = 0; ch < 3; ch++) {
    c.get(1 + 2 * ch).simd(SIMD.f64x2Splat).set(K[ch]);
    c.get(2 + 2 * ch).simd(SIMD.f64x2Splat).set(C[ch]);
  }
  // p = 0 (locals start at 0); o = OUT
  c.i32(OUT).set(o);
  c.loop();
  const swapHalves = [8, 9, 10, 11, 12, 13, 14, 15, 0, 1, 2, 3, 4, 5, 6, 7];
  const lowPairs = [0, 1, 2, 3, 4, 5, 6, 7, 16, 17, 18, 19, 20, 21, 22, 23];
  for (let ch = 0; ch < 3; ch++) {
    // the two low lanes promoted to float64, scaled, offset and truncated
    const scaleLowPair = (): void => {
      c.simd(SIMD.f64x2PromoteLow).get(K[ch]).simd(SIMD.f64x2Mul).get(C[ch]).simd(SIMD.f64x2Add).simd(SIMD.i32x4TruncSatF64x2SZero);
    };
    for (let q = 0; q < 4; q++) {
      c.get(p).vload(IN[ch] + 16 * q).tee(x);
      scaleLowPair();
      c.get(x).get(x).shuffle(swapHalves);
      scaleLowPair();
      c.shuffle(lowPairs);
      if (q % 2 === 1) c.simd(SIMD.i16x8NarrowS);
    }
    c.simd(SIMD.i8x16NarrowU).set(R + ch);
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
    c.get(o).get(R).get(R + 1).shuffle(first).get(R + 2).shuffle(second).vstore(16 * v);
  }
  // p += 64; o += 48; loop while --blocks
  c.inc(p, 64).inc(o, 48);
  c.get(blocks).i32(1).sub().tee(blocks).brIf(0);
  c.end();
  return { name: 'q3', params: [I32, F64, F64, F64, F64, F64, F64], locals: [I32, I32, ...Array(10).fill(V128)], body: c };
}

type Q3 = (blocks: number, k0: number, c0: number, k1: number, c1: number, k2: number, c2: number) => void;
/** null without WebAssembly SIMD: the caller uses the scalar loop. */
const instance = lazyKernel<Q3>(q3, PAGES);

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
  // (the memory never grows: views of it stay valid)
  const f32 = new Float32Array(w.memory.buffer);
  const u8 = new Uint8Array(w.memory.buffer);
  const n = out.length / 3;
  const kk = [0, 1, 2].map((c) => (planes[c] ? k[c] : 0));
  const cc = [0, 1, 2].map((c) => (planes[c] ? c0[c] : 0));
  for (let start = 0; start < n; start += CHUNK) {
    const count = Math.min(CHUNK, n - start);
    const blocks = count >> 4;
    for (let c = 0; c < 3; c++) {
      const p = planes[c];
      if (p) f32.set(p.subarray(start, start + count), IN[c] / 4);
    }
    if (blocks) {
      w.run(blocks, kk[0], cc[0], kk[1], cc[1], kk[2], cc[2]);
      out.set(u8.subarray(OUT, OUT + blocks * 48), 3 * start);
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
