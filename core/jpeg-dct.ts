/**
 * Projection on JPEG coefficients: the planes of a linear fit computed from the images'
 * DCT coefficients, without decoding any image to pixels.
 *
 * A projection is linear in the pixels (plane = Σ_i w_i · pixel_i), and so are a baseline
 * JPEG decoder's dequantization, inverse DCT, chroma upsampling and YCbCr → RGB
 * conversion, up to its final rounding and clamping to 0…255. So the sum can be formed on
 * the coefficients: each decoded coefficient of image i adds w_i · q · c to an accumulator
 * per output, and one inverse DCT per output replaces one per image. The entropy decoding
 * (WebAssembly, wasm/jpeg-dct/src/lib.rs) is then most of the work: at 4096² × 60 it takes
 * about a third of the time libjpeg-turbo takes to decode the images.
 *
 * The planes differ from the projection of decoded pixels by what the decoder's rounding
 * and clamping would have changed (rounding: ±0.5 level per image, averaging out; clamping:
 * only where ringing overshoots 0 or 255 near hard edges), and by float inverse DCT and
 * colour conversion against libjpeg-turbo's fixed-point ones. Chroma is upsampled as
 * libjpeg's default ("fancy") upsampling does, edges replicated.
 *
 * Handles what cameras and RTI tools write: baseline (sequential Huffman) 8-bit YCbCr,
 * one interleaved scan, chroma subsampling 4:4:4, 4:2:2 or 4:2:0, restart markers; and
 * greyscale (one component), read as YCbCr 4:4:4 whose chroma is neutral (`gray`: its
 * chroma blocks are never decoded, and their sums stay zero), which is how a decoder turns
 * it into RGB (R = G = B = Y). Anything else (progressive, arithmetic, 12-bit, CMYK, RGB
 * JPEG, several scans) is reported by `parseJpeg` as unsupported, for the caller to decode
 * with a full decoder instead.
 *
 * The samples of chosen pixels (for the fit and its checks) come from the same
 * coefficients: the MCUs around them are kept while decoding and reconstructed to 8-bit
 * values here, as a decoder would (rounded, clamped).
 *
 * A pass can also keep every coefficient it decodes, compactly (`keep`: about 3 bytes
 * each, a count byte per block), for a later projection of the same files to add up from
 * memory (`replay`) instead of entropy decoding them again: the same sums in the same order.
 */
import { JPEG_DCT_WASM } from './jpeg-dct-wasm.ts';
import { iccProfileName, isSrgbProfile } from './color.ts';
import type { PlaneCodes } from './quantize.ts';

export interface JpegComponent {
  id: number;
  h: number;
  v: number;
  /** Quantization table, DC and AC Huffman tables. */
  tq: number;
  td: number;
  ta: number;
}

export interface JpegLayout {
  width: number;
  height: number;
  /** In frame (and scan) order: Y, Cb, Cr (a greyscale file's chroma: neutral, see `gray`). */
  components: JpegComponent[];
  /**
   * A greyscale file: its one component is Y (taken as 1 × 1: a scan of one component has
   * MCUs of one block, whatever its sampling factors), and Cb and Cr are components of the
   * same table ids that the file does not hold, which decode to nothing (neutral chroma).
   */
  gray?: boolean;
  /** Quantization tables by id, in zigzag order. */
  quant: (Uint16Array | undefined)[];
  /** Huffman tables by id as in the DHT segment (16 counts, then the symbols). */
  dc: (Uint8Array | undefined)[];
  ac: (Uint8Array | undefined)[];
  /** Restart interval in MCUs (0: none). */
  restart: number;
  /** Offset of the entropy-coded data. */
  scanStart: number;
}

/** Natural (row-major) index of the k-th coefficient in zigzag order. */
export const ZIGZAG = Uint8Array.from([
  0, 1, 8, 16, 9, 2, 3, 10, 17, 24, 32, 25, 18, 11, 4, 5, 12, 19, 26, 33, 40, 48, 41, 34, 27, 20, 13, 6, 7, 14, 21, 28, 35, 42, 49, 56, 57, 50, 43, 36, 29, 22, 15, 23,
  30, 37, 44, 51, 58, 59, 52, 45, 38, 31, 39, 46, 53, 60, 61, 54, 47, 55, 62, 63,
]);

/** Bytes read from the start of a file to find its layout (the headers before the scan: parseJpeg takes a file cut there). */
export const JPEG_HEADER_BYTES = 1 << 18;

/**
 * The layout of a JPEG file's single baseline scan, or why it cannot be projected on its
 * coefficients (a string: the caller falls back to a full decoder).
 */
export function parseJpeg(bytes: Uint8Array): JpegLayout | string {
  const n = bytes.length;
  if (n < 4 || bytes[0] !== 0xff || bytes[1] !== 0xd8) return 'not a JPEG file';
  const quant: (Uint16Array | undefined)[] = [];
  const dc: (Uint8Array | undefined)[] = [];
  const ac: (Uint8Array | undefined)[] = [];
  let restart = 0;
  let frame: { width: number; height: number; components: JpegComponent[]; gray?: boolean } | null = null;
  let adobeTransform = -1;
  let jfif = false;
  // the chunks of an embedded ICC profile (APP2 "ICC_PROFILE", in sequence order)
  const icc: Uint8Array[] = [];
  let p = 2;
  while (p + 4 <= n) {
    if (bytes[p] !== 0xff) return `no marker at byte ${p}`;
    const m = bytes[p + 1];
    if (m === 0xff) {
      p++;
      continue;
    }
    p += 2;
    if (m === 0xd8 || m === 0x01 || (m >= 0xd0 && m <= 0xd7)) continue;
    if (m === 0xd9) return 'no scan before the end of the image';
    const len = (bytes[p] << 8) | bytes[p + 1];
    const end = p + len;
    if (len < 2 || end > n) return `segment 0xff${m.toString(16)} runs past the end of the file`;
    let s = p + 2;
    if (m === 0xdb) {
      while (s < end) {
        const pq = bytes[s] >> 4;
        const tq = bytes[s] & 15;
        s++;
        if (tq > 3 || s + 64 * (pq ? 2 : 1) > end) return 'malformed quantization table';
        const t = new Uint16Array(64);
        for (let i = 0; i < 64; i++) {
          t[i] = pq ? (bytes[s] << 8) | bytes[s + 1] : bytes[s];
          s += pq ? 2 : 1;
        }
        quant[tq] = t;
      }
    } else if (m === 0xc4) {
      while (s < end) {
        const tc = bytes[s] >> 4;
        const th = bytes[s] & 15;
        if (tc > 1 || th > 3 || s + 17 > end) return 'malformed Huffman table';
        let count = 0;
        for (let i = 0; i < 16; i++) count += bytes[s + 1 + i];
        if (count > 256 || s + 17 + count > end) return 'malformed Huffman table';
        (tc ? ac : dc)[th] = bytes.slice(s + 1, s + 17 + count);
        s += 17 + count;
      }
    } else if (m === 0xc0 || m === 0xc1) {
      if (bytes[s] !== 8) return `${bytes[s]}-bit samples`;
      const height = (bytes[s + 1] << 8) | bytes[s + 2];
      const width = (bytes[s + 3] << 8) | bytes[s + 4];
      const count = bytes[s + 5];
      if (count !== 3 && count !== 1) return `${count} components (only YCbCr and greyscale are projected on coefficients)`;
      const components: JpegComponent[] = [];
      for (let i = 0; i < count; i++) {
        const o = s + 6 + 3 * i;
        components.push({ id: bytes[o], h: count === 1 ? 1 : bytes[o + 1] >> 4, v: count === 1 ? 1 : bytes[o + 1] & 15, tq: bytes[o + 2], td: 0, ta: 0 });
      }
      if (!width || !height) return 'no size in the frame header';
      frame = { width, height, components, ...(count === 1 ? { gray: true } : {}) };
    } else if ((m >= 0xc2 && m <= 0xcf && m !== 0xc4 && m !== 0xc8 && m !== 0xcc) || m === 0xde) {
      return m === 0xc2 || m === 0xc6 || m === 0xca ? 'progressive JPEG' : `JPEG process 0xff${m.toString(16)} (only baseline Huffman is projected on coefficients)`;
    } else if (m === 0xdd) {
      restart = (bytes[s] << 8) | bytes[s + 1];
    } else if (m === 0xe0 && len >= 7 && String.fromCharCode(...bytes.subarray(s, s + 4)) === 'JFIF') {
      jfif = true;
    } else if (m === 0xe2 && len >= 16 && String.fromCharCode(...bytes.subarray(s, s + 11)) === 'ICC_PROFILE' && bytes[s + 11] === 0) {
      icc[bytes[s + 12]] = bytes.subarray(s + 14, end);
    } else if (m === 0xee && len >= 14 && String.fromCharCode(...bytes.subarray(s, s + 5)) === 'Adobe') {
      adobeTransform = bytes[s + 11];
    } else if (m === 0xda) {
      if (!frame) return 'a scan before the frame header';
      const count = bytes[s];
      if (count !== frame.components.length) return 'several scans (non-interleaved)';
      for (let i = 0; i < count; i++) {
        const c = frame.components[i];
        if (bytes[s + 1 + 2 * i] !== c.id) return 'scan components out of frame order';
        c.td = bytes[s + 2 + 2 * i] >> 4;
        c.ta = bytes[s + 2 + 2 * i] & 15;
      }
      // (greyscale: neutral chroma of the luma's tables, never decoded)
      if (frame.gray) frame.components.push({ ...frame.components[0], id: -1 }, { ...frame.components[0], id: -2 });
      const [y, cb, cr] = frame.components;
      if (cb.h !== 1 || cb.v !== 1 || cr.h !== 1 || cr.v !== 1 || y.h > 2 || y.v > y.h) return `chroma sampling ${frame.components.map((c) => `${c.h}×${c.v}`).join(', ')}`;
      // what libjpeg reads as RGB rather than YCbCr
      if (!frame.gray && (adobeTransform === 0 || (!jfif && adobeTransform < 0 && y.id === 0x52 && cb.id === 0x47 && cr.id === 0x42))) return 'RGB (not YCbCr) JPEG';
      // sharp converts an embedded profile's colours to sRGB as it decodes; the coefficients are the file's own
      if (icc.length) {
        const chunks = icc.filter((c) => c !== undefined);
        const profile = new Uint8Array(chunks.reduce((n, c) => n + c.length, 0));
        chunks.reduce((at, c) => (profile.set(c, at), at + c.length), 0);
        if (!isSrgbProfile(profile)) return `an embedded colour profile other than sRGB (${iccProfileName(profile) ?? 'unnamed'})`;
      }
      for (const c of frame.components) {
        if (!quant[c.tq]) return `quantization table ${c.tq} is missing`;
        if (!dc[c.td] || !ac[c.ta]) return `Huffman table ${c.td}/${c.ta} is missing`;
      }
      return { ...frame, quant: quant.slice(), dc: dc.slice(), ac: ac.slice(), restart, scanStart: end };
    }
    p = end;
  }
  return 'no scan in the file';
}

/** MCU geometry of a layout. */
export function mcuGeometry(l: Pick<JpegLayout, 'width' | 'height' | 'components'>): { hmax: number; vmax: number; mcux: number; mcuy: number; blocksPerMcu: number } {
  const hmax = l.components[0].h;
  const vmax = l.components[0].v;
  return {
    hmax,
    vmax,
    mcux: Math.ceil(l.width / (8 * hmax)),
    mcuy: Math.ceil(l.height / (8 * vmax)),
    blocksPerMcu: l.components.reduce((s, c) => s + c.h * c.v, 0),
  };
}

/**
 * Floats of one row of MCUs of the sums that projections sharing a stack's rows hand each
 * other (JpegProjection.publishRingRow): per MCU, its blocks' 64 coefficients of each output
 * (padded to a multiple of 4), as the accumulator lays them out. The same for either mode.
 */
export function ringRowFloats(l: Pick<JpegLayout, 'width' | 'height' | 'components'>, outputs: number): number {
  const g = mcuGeometry(l);
  return g.mcux * g.blocksPerMcu * 64 * align(outputs, 4);
}

/** Whether every layout has the same size and sampling (one projection takes them all). */
export function sameGeometry(layouts: JpegLayout[]): boolean {
  const a = layouts[0];
  return layouts.every((b) => b.width === a.width && b.height === a.height && !b.gray === !a.gray && b.components.every((c, i) => c.h === a.components[i].h && c.v === a.components[i].v));
}

/** IJG's AAN scale factors, folded into the weights for the module's float inverse DCT. */
const AAN = [1.0, 1.387039845, 1.306562965, 1.175875602, 1.0, 0.785694958, 0.5411961, 0.275899379];

/** 8×8 inverse DCT basis: M[x][u] = C(u)/2 · cos((2x + 1)uπ/16). */
const IDCT_MATRIX = (() => {
  const m = new Float64Array(64);
  for (let x = 0; x < 8; x++) for (let u = 0; u < 8; u++) m[x * 8 + u] = ((u === 0 ? Math.SQRT1_2 : 1) / 2) * Math.cos(((2 * x + 1) * u * Math.PI) / 16);
  return m;
})();

/** Inverse DCT of one block (zigzag coefficients × quantization table), 64 values, no level shift. */
export function idctBlock(coefficients: ArrayLike<number>, quant: ArrayLike<number>, out = new Float64Array(64)): Float64Array {
  const f = new Float64Array(64);
  for (let k = 0; k < 64; k++) f[ZIGZAG[k]] = coefficients[k] * quant[k];
  const t = new Float64Array(64);
  // rows of f (v fixed) along u, then columns
  for (let v = 0; v < 8; v++)
    for (let x = 0; x < 8; x++) {
      let s = 0;
      for (let u = 0; u < 8; u++) s += IDCT_MATRIX[x * 8 + u] * f[v * 8 + u];
      t[v * 8 + x] = s;
    }
  for (let y = 0; y < 8; y++)
    for (let x = 0; x < 8; x++) {
      let s = 0;
      for (let v = 0; v < 8; v++) s += IDCT_MATRIX[y * 8 + v] * t[v * 8 + x];
      out[y * 8 + x] = s;
    }
  return out;
}

export interface Exports {
  memory: WebAssembly.Memory;
  __heap_base: WebAssembly.Global;
  huff_size(): number;
  state_size(): number;
  build_huff(dst: number, src: number): number;
  init_state(st: number, data: number, start: number, end: number, restart: number, ncomp: number): void;
  set_comp(st: number, c: number, h: number, v: number, dc: number, ac: number, wq: number, firstBlock: number): void;
  state_pos(st: number): number;
  state_error(st: number): number;
  decode_mcus(st: number, count: number, acc: number, opad: number, bpm: number, ring: number, mcux: number, keep: number): number;
  mark_ring_mcus(pix: number, count: number, geom: number, mcux: number, keep: number): void;
  set_store(st: number, at: number, end: number): void;
  store_pos(st: number): number;
  replay_mcus(st: number, count: number, acc: number, opad: number, bpm: number): void;
  idct_mcus(acc: number, count: number, opad: number, bpm: number, ncomp: number, dest: number): void;
  sample_pixels(ring: number, mcux: number, bpm: number, geom: number, quant: number, basis: number, chromaBasis: number, pix: number, count: number, out: number): void;
  combine_rgb(y: number, yrows: number, cb: number, cr: number, crows: number, r: number, g: number, b: number, width: number, cs: number, cw: number, ch: number, sx: number, sy: number, row0: number, row1: number, a: number, bias: number, tmp: number, x0: number, x1: number): void;
  combine_sum(y: number, yrows: number, c: number, crows: number, out: number, width: number, cs: number, cw: number, ch: number, sx: number, sy: number, row0: number, row1: number, a: number, bias: number, tmp: number, x0: number, x1: number): void;
  add_cols(dst: number, dstStride: number, src: number, srcStride: number, rows: number, cols: number): void;
  add_f32(dst: number, src: number, len: number): void;
  to_u16_rgb(r: number, g: number, b: number, n: number, lo: number, inv: number, dst: number): number;
  quantize_u16_rgb(src: number, n: number, k: number, c0: number, out: number): void;
  lrgb_codes(src: number, n: number, t: number, params: number): void;
  optimize_huffman(src: number, len: number, dst: number, cap: number, rec: number, recCap: number): number;
  enc_size(): number;
  enc_planes_len(width: number): number;
  enc_init(enc: number, width: number, quant: number, tables: number, planes: number, rec: number, recCap: number): number;
  enc_mosaic(enc: number, blocks: number, count: number, dst: number, across: number): void;
  enc_records(enc: number): number;
  enc_room(enc: number, recCap: number): void;
  enc_strip_records(enc: number): number;
  enc_rows_rgb(enc: number, src: number, rows: number): number;
  enc_rows_codes(enc: number, src: number, rows: number, k: number, c0: number, rgb: number): number;
  enc_bound(enc: number, stuffing: number): number;
  enc_finish(enc: number, head: number, headLen: number, sos: number, sosLen: number, dst: number, cap: number): number;
}

let compiled: WebAssembly.Module | null = null;

function decodeBase64(text: string): Uint8Array<ArrayBuffer> {
  const bin = atob(text);
  const out = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
  return out;
}

/** A fresh instance of the module (its own memory). */
export function instantiate(): Exports {
  compiled ??= new WebAssembly.Module(decodeBase64(JPEG_DCT_WASM));
  return new WebAssembly.Instance(compiled, {}).exports as unknown as Exports;
}

/** The instance optimizeHuffman works in (one per thread, its memory kept between calls). */
let huffmanInstance: Exports | null = null;

/**
 * A baseline JPEG file with optimal Huffman tables, losslessly (as `jpegtran -optimize`):
 * the same coefficients, the scan entropy coded again with the tables libjpeg builds for
 * them (jchuff.c's algorithm), so the file libjpeg itself writes with optimize_coding,
 * byte for byte, where the input came from libjpeg. Null where the file is not a baseline
 * sequential JPEG of one scan without restart markers (or is corrupt): keep the input then.
 * Much faster than libjpeg's own optimize_coding at 4096² (sharp: about 0.1 s to encode
 * without it plus this, against 0.4–0.6 s with it; write-planes.ts).
 */
export function optimizeHuffman(jpeg: Uint8Array): Uint8Array | null {
  const ex = (huffmanInstance ??= instantiate());
  const base = (ex.__heap_base.value as number + 15) & ~15;
  // room for the output: optimal tables code the scan in fewer bits than any others, the
  // tables themselves may take a few hundred bytes more
  const cap = jpeg.length + 4096;
  // and for the scan's symbols, 4 bytes each, so that it is decoded once: room for four a
  // byte, the most a scan can hold (its shortest codes take 2 bits: standard tables give
  // chroma's DC of size 0 and its end of block two each). With room for two, six of the
  // nine plane files of hsh 27 at 4096² (the flatter ones) were decoded twice: their
  // re-coding took a quarter to a half longer, 575 ms for the nine against 483 (one run each)
  const out = base + jpeg.length;
  const records = (out + cap + 3) & ~3;
  const recordCap = 4 * jpeg.length;
  const need = records + 4 * recordCap;
  let written = 0;
  try {
    const have = ex.memory.buffer.byteLength;
    if (need > have) ex.memory.grow(Math.ceil((need - have) / 65536));
    new Uint8Array(ex.memory.buffer, base, jpeg.length).set(jpeg);
    written = ex.optimize_huffman(base, jpeg.length, out, cap, records, recordCap);
  } catch {
    // (no memory for it, or a trap in the module on data it was not written for: the
    // instance's stack may be left unwound, so the next call makes a fresh one)
    huffmanInstance = null;
    return null;
  }
  return written > 0 ? new Uint8Array(ex.memory.buffer, out, written).slice() : null;
}

export interface JpegProjectionJob {
  mode: 'separable' | 'joint';
  /** The files' bytes and layouts (parseJpeg), all of one geometry (sameGeometry). */
  jpegs: Uint8Array[];
  layouts: JpegLayout[];
  /**
   * The files' lengths, where their bytes are not in `jpegs` (empty arrays): the caller
   * reads each file's entropy-coded data straight into fileRegion(i) before the first step.
   */
  fileBytes?: number[];
  /** Row-major projection: T × N (separable) or K × 3N (joint, column 3i + c). */
  projection: Float32Array;
  /** Joint: offset per output. */
  offset: Float32Array;
  outputs: number;
  /** The fitting units of an 8-bit value v: scale · v + shift (a linear LUT). */
  scale: number;
  shift: number;
  /**
   * Pixels whose 8-bit values are gathered, through `sampleLut`, into `samples` (N × 3S,
   * column 3s + c); only those in this projection's rows.
   */
  samplePixels?: Int32Array;
  samples?: Float32Array;
  sampleLut?: Float32Array;
  /** The rows of MCUs to project, [start, end) (default: all; not with onRingRow). */
  mcuRows?: [number, number];
  /**
   * Where the planes go (full image size each; only the projected rows are written); default:
   * new arrays. With `codes`, one Uint16Array per output instead: its three planes' codes
   * interleaved, 3 a pixel (a plane file's RGB).
   */
  planes?: (Float32Array | Uint16Array)[];
  /** Separable only: plane k held as codes round((v − lo[k]) / step[k]), clamped to 0…65535 (PlaneCodes), in `planes` as above. */
  codes?: PlaneCodes;
  /** With `codes`: set to 1 for a plane where a value fell outside its codes' range (clamped). */
  clamped?: Int32Array;
  /** Where projections share a stack's images (`columns`): the weights of all of them (as `projection`, for every image), for the outputs' constants. */
  stackProjection?: Float32Array;
  /**
   * The pixel columns [x0, x1) whose values this projection forms (default: all): where
   * several projections share a stack's images, each forms its own columns from the sums
   * of all, their partial coefficient sums added to its own by `onRingRow` (addRingRow)
   * before the inverse DCT, which each then runs for its own MCUs only (ringColumns).
   */
  columns?: [number, number];
  /**
   * Called once row of MCUs `row` is decoded (its coefficient sums in their slot: this
   * projection's partial sums, publishRingRow), to hand them on and add the others' (to this
   * row or earlier ones, addRingRow). Returns how many rows,
   * from the first, hold their whole sums now: at least row + 1 − ringSlack, and with `last`
   * (the last row decoded) all of them. An output row is formed once the rows around it are whole.
   */
  onRingRow?: (row: number, last: boolean) => number;
  /**
   * With onRingRow: how many rows past the last whole one this projection may decode ahead
   * (it holds the sums of that many more rows), so that a projection that shares its rows with others
   * waits for them only when it is that far ahead (default 0: every row's sums are whole before the next row is decoded).
   */
  ringSlack?: number;
  /**
   * Plane k's values at every `step`-th pixel (row-major index i = 0, step, 2·step, …) into
   * values[k][i / step], for the pixels this projection forms: quantileRange's sample of
   * the planes, gathered as they are formed.
   */
  strided?: { step: number; values: Float32Array[] };
  /** Called before this projection writes MCU row `row` to its planes. */
  beforeStore?: (row: number) => void;
  /**
   * Keep every decoded coefficient (compactly: about 3 bytes each) for a later projection
   * of the same files (`replay`): see JpegProjection.kept. Needs every row (no mcuRows).
   */
  keep?: boolean;
  /**
   * Project the coefficients an earlier projection of the same files kept, instead of
   * decoding the files again (their bytes are not read: `jpegs` may be empty arrays). No
   * samples; every row.
   */
  replay?: KeptCoefficients;
  /**
   * The instance of an earlier projection on this thread (JpegProjection.instance), whose
   * memory this one works in, cleared, instead of a fresh instance's: the earlier memory
   * would otherwise stay allocated until it is garbage collected, beside this one's (a
   * second projection of hsh 48's codes at 5 MP peaked 350 MB higher than the first).
   * Not with `replay`.
   */
  reuse?: unknown;
}

/**
 * The coefficients a projection kept (JpegProjectionJob.keep): one region per image in the
 * memory of its WebAssembly instance, which a replaying projection then works in, after them.
 */
export interface KeptCoefficients {
  readonly regions: readonly { at: number; bytes: number }[];
  /** Total bytes kept. */
  readonly bytes: number;
  /** (the instance, and where its memory is free after the regions) */
  readonly instance: unknown;
  readonly end: number;
}

/**
 * Room kept per image: this many bytes per byte of its entropy-coded data, plus one per
 * block (the bench's q90 files kept 3.16 bytes per byte). Where a
 * file needs more, nothing of the job is kept (kept() is null) and it is decoded again.
 */
const KEEP_PER_BYTE = 5;

/** The room a projection keeping a file's coefficients sets aside for them (JpegProjectionJob.keep). */
export function keepRoom(layout: JpegLayout, fileBytes: number): number {
  const g = mcuGeometry(layout);
  return KEEP_PER_BYTE * (fileBytes - layout.scanStart) + g.mcux * g.mcuy * g.blocksPerMcu + 256;
}

/** A file whose compressed data is cut short or invalid (`image`: its index in the job). */
export class JpegDataError extends Error {
  constructor(
    readonly image: number,
    message: string,
  ) {
    super(message);
  }
}

/** MCUs decoded per image before the next image's turn: the accumulator stays in a core's L2 cache. */
const RUN_MCUS = 32;

const align = (x: number, a: number): number => Math.ceil(x / a) * a;

/** For each pixel of a block (row-major), its 64 inverse-DCT weights in zigzag order (IDCT_MATRIX: M[x][u]). */
const PIXEL_BASIS = (() => {
  const b = new Float32Array(64 * 64);
  for (let y = 0; y < 8; y++)
    for (let x = 0; x < 8; x++)
      for (let k = 0; k < 64; k++) {
        const nat = ZIGZAG[k];
        b[(y * 8 + x) * 64 + k] = IDCT_MATRIX[y * 8 + (nat >> 3)] * IDCT_MATRIX[x * 8 + (nat & 7)];
      }
  return b;
})();

/** For pixels whose chroma taps are all in one block: the taps' weighted bases (see sample_pixels). */
function chromaBasis(sx: number, sy: number): Float32Array {
  const wx = sx === 2 ? 0.75 : 1;
  const wy = sy === 2 ? 0.75 : 1;
  const out = new Float32Array(9 * 64 * 64);
  for (let dj = -1; dj <= 1; dj++)
    for (let dr = -1; dr <= 1; dr++)
      for (let v = 0; v < 8; v++)
        for (let u = 0; u < 8; u++) {
          const at = (((dj + 1) * 3 + dr + 1) * 64 + v * 8 + u) * 64;
          const taps: [number, number, number][] = [
            [u, v, wx * wy],
            [u + dj, v, (1 - wx) * wy],
            [u, v + dr, wx * (1 - wy)],
            [u + dj, v + dr, (1 - wx) * (1 - wy)],
          ];
          for (const [tu, tv, w] of taps) {
            if (w === 0 || tu < 0 || tu > 7 || tv < 0 || tv > 7) continue;
            for (let k = 0; k < 64; k++) out[at + k] += w * PIXEL_BASIS[(tv * 8 + tu) * 64 + k];
          }
        }
  return out;
}

/**
 * One projection on coefficients, run step by step (each step one MCU row of every
 * image, so that a caller can look at its event loop in between).
 *
 * @example
 * const p = new JpegProjection(job);
 * while (p.step()) await nextTurn();
 * const { planes } = p.finish();
 */
export class JpegProjection {
  private readonly ex: Exports;
  private readonly job: JpegProjectionJob;
  private readonly n: number;
  private readonly width: number;
  private readonly geometry: ReturnType<typeof mcuGeometry>;
  private readonly opad: number;
  /** MCU rows projected, and those accumulated (one more each side, for the chroma upsampling). */
  private readonly start: number;
  private readonly end: number;
  private readonly a0: number;
  private readonly a1: number;
  private readonly states: number[];
  private readonly rings: number[];
  /** Where the rings are kept: one byte per MCU of the image, 1 for those the samples read (the module's mark_ring_mcus). */
  private readonly ringKeep: number;
  private readonly quants: number[];
  private readonly acc: number;
  private readonly dest: number;
  /** Per output: the Y ring (3 MCU rows of pixels), the chroma rings (3 MCU rows of chroma each: separable Cb, Cr; joint one). */
  private readonly yRings: number[];
  private readonly chromaRings: number[];
  /** One MCU row of one output's planes (separable: R, G, B; joint: one), combined, before it is copied out. */
  private readonly outRows: number[];
  /** With job.onRingRow: one MCU row of one plane (Y or chroma), for addRingRow. */
  private readonly scratch: number;
  private readonly columns: [number, number];
  /** Per file, where its entropy-coded data is in memory (0: a replay's). */
  private readonly fileAt: number[];
  private readonly biases: Float64Array;
  private readonly planes: (Float32Array | Uint16Array)[];
  private readonly codeParams: number;
  private readonly codeRow: number;
  private readonly chroma: { w: number; h: number; stride: number };
  private readonly tmp: number;
  private readonly basis: number;
  private readonly chromaBasis: number;
  private readonly geom: number;
  /** Per MCU row: sample indices, their (x, y) pairs' offset in memory, and the output bytes. */
  private readonly sampleRows: Map<number, { index: Int32Array; pix: number; out: number }>;
  private row = 0;
  /** Rows whose sums are whole (all of them from the first), and rows formed so far (combineRow). */
  private whole = 0;
  private formed = 0;
  /** MCU rows the pixel rings hold: a row and its neighbours. */
  private readonly ringRows = 3;
  /**
   * Where projections share a stack's rows (job.onRingRow): the coefficient sums of the MCU
   * rows not yet whole (3 + job.ringSlack rows of ringRowFloats, row r in slot r mod coefRows),
   * each transformed once whole, for this projection's MCUs only (`mcus`); 0 otherwise.
   */
  private readonly coef: number = 0;
  private readonly coefRows: number = 0;
  /** Floats of one MCU's sums (its blocks × 64 × opad). */
  private readonly mcuFloats: number;
  /** The MCUs [m0, m1) whose sums this projection transforms: its columns' and those their chroma upsampling reads. */
  private readonly mcus: [number, number];
  /** Rows whose sums are whole and transformed to the pixel rings (shared rows). */
  private transformed = 0;
  /** With job.keep: each image's region for its coefficients, and where the regions end. */
  private readonly keepAt: number[] = [];
  private readonly keepEnd: number = 0;

  constructor(job: JpegProjectionJob) {
    this.job = job;
    const first = job.layouts[0];
    const n = (this.n = job.jpegs.length);
    if (job.layouts.length !== n || !sameGeometry(job.layouts)) throw new Error('JpegProjection: the files differ in size or sampling');
    const width = (this.width = first.width);
    const height = first.height;
    const g = (this.geometry = mcuGeometry(first));
    const [start, end] = job.mcuRows ?? [0, g.mcuy];
    this.start = start;
    this.end = end;
    this.a0 = Math.max(0, start - 1);
    this.a1 = Math.min(g.mcuy, end + 1);
    const t = job.outputs;
    const opad = (this.opad = align(t, 4));
    const planeCount = job.mode === 'separable' ? 3 * t : t;
    const chromaPlanes = job.mode === 'separable' ? 2 * t : t;
    const mcuHeight = 8 * g.vmax;
    const chromaStride = g.mcux * 8;
    this.chroma = { w: Math.ceil(width / g.hmax), h: Math.ceil(height / g.vmax), stride: chromaStride };
    if (job.codes && job.mode !== 'separable') throw new Error('JpegProjection: codes are for separable fits');
    this.planes = job.planes ?? (job.codes ? Array.from({ length: t }, () => new Uint16Array(3 * width * height)) : Array.from({ length: t > 0 ? planeCount : 0 }, () => new Float32Array(width * height)));
    // samples by MCU row, those of the rows projected
    const byRow = new Map<number, number[]>();
    const pixels = job.samplePixels ?? new Int32Array(0);
    for (let k = 0; k < pixels.length; k++) {
      const x = pixels[k] % width;
      const y = (pixels[k] - x) / width;
      const r = Math.floor(y / (8 * g.vmax));
      if (r < start || r >= end) continue;
      let list = byRow.get(r);
      if (!list) byRow.set(r, (list = []));
      list.push(k);
    }
    const replay = job.replay;
    if ((job.keep || replay) && job.mcuRows) throw new Error('JpegProjection: kept coefficients cover every row');
    // (projections that share their rows count them from the first: see onRingRow)
    if (job.onRingRow && job.mcuRows) throw new Error('JpegProjection: rows shared with other projections cover every row');
    if (replay && (byRow.size > 0 || replay.regions.length !== n || job.outputs === 0)) throw new Error('JpegProjection: a replay takes no samples, projects, and has the images kept');
    const ex = (this.ex = replay ? (replay.instance as Exports) : ((job.reuse as Exports | undefined) ?? instantiate()));
    const huff = ex.huff_size();
    const state = align(ex.state_size(), 16);
    let at = replay ? replay.end : align(ex.__heap_base.value as number, 16);
    const take = (bytes: number, a = 16): number => {
      const p = align(at, a);
      at = p + bytes;
      return p;
    };
    if (job.keep) {
      this.keepAt = job.jpegs.map((_, i) => take(keepRoom(job.layouts[i], this.fileLength(i))));
      this.keepEnd = at;
    }
    const tables = take(n * 8 * huff);
    const states = take(n * state);
    const weights = take(n * 3 * 64 * opad * 4);
    // (the rings only where samples are taken)
    // (per block 64 coefficients of 2 bytes, then its mask of 8)
    const ringBytes = byRow.size > 0 ? 3 * g.mcux * g.blocksPerMcu * (64 * 2 + 8) : 0;
    this.rings = job.jpegs.map(() => (ringBytes ? take(ringBytes) : 0));
    this.ringKeep = ringBytes ? take(g.mcux * g.mcuy, 1) : 0;
    this.quants = job.jpegs.map(() => take(3 * 64 * 4));
    this.basis = take(64 * 64 * 4);
    this.chromaBasis = take(9 * 64 * 64 * 4);
    this.geom = take(16);
    const scratch = take(1024);
    const rows: [number, number[], number, number][] = [...byRow].map(([r, list]) => [r, list, take(8 * list.length), take(3 * list.length)]);
    const files = (this.fileAt = job.jpegs.map((_, i) => (replay ? 0 : take(this.fileLength(i) - job.layouts[i].scanStart, 1))));
    this.mcuFloats = g.blocksPerMcu * 64 * opad;
    this.acc = job.onRingRow ? 0 : take(RUN_MCUS * this.mcuFloats * 4);
    if (job.onRingRow) {
      this.coefRows = 3 + Math.max(0, Math.floor(job.ringSlack ?? 0));
      this.coef = take(this.coefRows * g.mcux * this.mcuFloats * 4);
    }
    this.dest = take(3 * 9 * 4 + 3 * opad * 4);
    this.tmp = take(2 * (width + chromaStride) * 4);
    const ringRows = this.ringRows;
    this.yRings = Array.from({ length: t }, () => take(ringRows * mcuHeight * width * 4));
    this.chromaRings = Array.from({ length: chromaPlanes }, () => take(ringRows * 8 * chromaStride * 4));
    // (one output's rows at a time: combineRow forms, gathers and stores each output before the next)
    this.outRows = Array.from({ length: job.mode === 'separable' ? 3 : 1 }, () => take(mcuHeight * width * 4));
    this.scratch = job.onRingRow ? take(g.mcux * this.mcuFloats * 4) : 0;
    // (codes: each plane's lo and 1 / step, and a row of a file's interleaved codes)
    this.codeParams = job.codes ? take(2 * planeCount * 4) : 0;
    this.codeRow = job.codes ? take(3 * width * 2) : 0;
    this.columns = job.columns ?? [0, width];
    const own = this.ringColumns(...this.columns);
    this.mcus = own.m;
    const have = ex.memory.buffer.byteLength;
    if (at > have) ex.memory.grow(Math.ceil((at - have) / 65536));
    const u8 = new Uint8Array(ex.memory.buffer);
    // (a replay works in memory that the projection which kept the coefficients has used: cleared, as a fresh instance's is)
    if (replay) u8.fill(0, replay.end, at);
    else if (job.reuse) u8.fill(0, align(ex.__heap_base.value as number, 16), at);
    const u32 = new Uint32Array(ex.memory.buffer);
    const f32 = new Float32Array(ex.memory.buffer);
    if (job.codes)
      for (let k = 0; k < planeCount; k++) {
        f32[this.codeParams / 4 + k] = job.codes.lo[k];
        f32[this.codeParams / 4 + planeCount + k] = 1 / job.codes.step[k];
      }
    f32.set(PIXEL_BASIS, this.basis / 4);
    f32.set(chromaBasis(g.hmax, g.vmax), this.chromaBasis / 4);
    u32.set([g.hmax, g.vmax, Math.ceil(width / g.hmax), Math.ceil(height / g.vmax)], this.geom / 4);
    this.sampleRows = new Map(
      rows.map(([r, list, pix, out]) => {
        list.forEach((k, j) => {
          const x = pixels[k] % width;
          u32[pix / 4 + 2 * j] = x;
          u32[pix / 4 + 2 * j + 1] = (pixels[k] - x) / width;
        });
        // (the MCUs these samples read: the rings keep only those)
        ex.mark_ring_mcus(pix, list.length, this.geom, g.mcux, this.ringKeep);
        return [r, { index: Int32Array.from(list), pix, out }];
      }),
    );
    this.states = [];
    const tableAt = new Map<string, number>();
    for (let i = 0; i < n; i++) {
      const l = job.layouts[i];
      const file = job.jpegs[i];
      if (!replay && !job.fileBytes) u8.set(file.subarray(l.scanStart), files[i]);
      const st = states + i * state;
      this.states.push(st);
      // (greyscale: only Y is in the scan; its chroma blocks are left as they are, zero)
      const scanned = l.gray ? 1 : 3;
      if (replay) ex.init_state(st, replay.regions[i].at, 0, replay.regions[i].bytes, 0, scanned);
      else ex.init_state(st, files[i], 0, this.fileLength(i) - l.scanStart, l.restart, scanned);
      if (job.keep) ex.set_store(st, this.keepAt[i], this.keepAt[i + 1] ?? this.keepEnd);
      // (files of one camera share their tables: one copy of each stays in cache)
      const slot = (kind: 0 | 1, id: number): number => {
        const src = (kind ? l.ac : l.dc)[id] as Uint8Array;
        const key = `${kind}:${src.join(',')}`;
        const built = tableAt.get(key);
        if (built !== undefined) return built;
        const dst = tables + tableAt.size * huff;
        u8.set(src, scratch);
        if (ex.build_huff(dst, scratch) !== 0) throw new Error(`JpegProjection: image ${i}: bad Huffman table`);
        tableAt.set(key, dst);
        return dst;
      };
      let firstBlock = 0;
      l.components.forEach((c, ci) => {
        const wq = weights + (i * 3 + ci) * 64 * opad * 4;
        const w = this.componentWeights(i, ci);
        const q = l.quant[c.tq] as Uint16Array;
        f32.set(q, this.quants[i] / 4 + ci * 64);
        for (let k = 0; k < 64; k++) {
          const nat = ZIGZAG[k];
          // (the 1/8 of the 2-D transform and IJG's AAN factors, for the module's inverse DCT)
          const s = (q[k] * AAN[nat >> 3] * AAN[nat & 7]) / 8;
          for (let o = 0; o < opad; o++) f32[wq / 4 + k * opad + o] = o < t ? w[o] * s : 0;
        }
        ex.set_comp(st, ci, c.h, c.v, replay ? 0 : slot(0, c.td), replay ? 0 : slot(1, c.ta), wq, firstBlock);
        firstBlock += c.h * c.v;
      });
    }
    // destinations: Y → the output's Y ring; chroma → its chroma rings (joint: Cb and Cr summed)
    const tablesAt = dest0(this.dest);
    for (let ci = 0; ci < 3; ci++) {
      const c = first.components[ci];
      const ptrs = u32.subarray(tablesAt / 4 + ci * opad, tablesAt / 4 + (ci + 1) * opad);
      for (let o = 0; o < t; o++) ptrs[o] = ci === 0 ? this.yRings[o] : this.chromaRings[job.mode === 'separable' ? 2 * o + ci - 1 : o];
      const stride = ci === 0 ? width : chromaStride;
      u32.set([c.h, c.v, stride, stride, ringRows * 8 * c.v, 0, 0, tablesAt + ci * opad * 4, job.mode === 'joint' && ci === 2 ? 1 : 0], this.dest / 4 + ci * 9);
    }
    // the constant of each output: the level shift's 128 · Σ w (Y: the sum of an image's three
    // weights, joint) and the LUT's shift · Σ w, in fitting units (joint: plus the offset), of
    // every image of the stack where projections share its images (job.stackProjection)
    const stackWeights = job.stackProjection ?? job.projection;
    this.biases = new Float64Array(t);
    for (let o = 0; o < t; o++) {
      const row = stackWeights.length / t;
      let w = 0;
      for (let i = 0; i < row; i++) w += stackWeights[o * row + i];
      this.biases[o] = job.scale * 128 * w + job.shift * w + (job.mode === 'joint' ? job.offset[o] : 0);
    }
  }

  /** File i's length in bytes. */
  private fileLength(i: number): number {
    return this.job.fileBytes?.[i] ?? this.job.jpegs[i].length;
  }

  /** Where file i's entropy-coded data goes in this projection's memory (job.fileBytes: the caller fills it). */
  fileRegion(i: number): Uint8Array {
    return new Uint8Array(this.ex.memory.buffer, this.fileAt[i], this.fileLength(i) - this.job.layouts[i].scanStart);
  }

  /** Image i's weight per output on component ci (Y, Cb, Cr), before the LUT's scale. */
  private componentWeights(i: number, ci: number): Float64Array {
    const { projection: p, outputs: t, mode } = this.job;
    const n = this.n;
    const w = new Float64Array(t);
    for (let o = 0; o < t; o++) {
      if (mode === 'separable') w[o] = p[o * n + i];
      else {
        const r = p[o * 3 * n + 3 * i];
        const g = p[o * 3 * n + 3 * i + 1];
        const b = p[o * 3 * n + 3 * i + 2];
        w[o] = ci === 0 ? r + g + b : ci === 1 ? -0.344136286 * g + 1.772 * b : 1.402 * r - 0.714136286 * g;
      }
    }
    return w;
  }

  /**
   * After finish(), with job.keep: the coefficients kept, for a replaying projection of the
   * same files (which then works in this one's memory: this projection is done with); null
   * where a file needed more room than was set aside.
   */
  kept(): KeptCoefficients | null {
    if (!this.job.keep || this.row < this.a1) return null;
    const regions: { at: number; bytes: number }[] = [];
    for (let i = 0; i < this.n; i++) {
      const end = this.ex.store_pos(this.states[i]);
      if (end === 0) return null;
      regions.push({ at: this.keepAt[i], bytes: end - this.keepAt[i] });
    }
    return { regions, bytes: regions.reduce((t, r) => t + r.bytes, 0), instance: this.ex, end: this.keepEnd };
  }

  /** The WebAssembly instance this projection works in, for a later one to reuse (JpegProjectionJob.reuse) once this one is done with. */
  get instance(): unknown {
    return this.ex;
  }

  /** MCU rows decoded so far, of those to decode. */
  get progress(): { done: number; rows: number } {
    return { done: this.row, rows: this.a1 };
  }

  /** Decode the next MCU row of every image (into the planes, where it is one they hold); false once all are done. */
  step(): boolean {
    const { ex, geometry: g, opad } = this;
    if (this.row >= this.a1) return false;
    const row = this.row;
    const accumulate = row >= this.a0 && this.opad > 0;
    // (shared rows: the sums go to the row's slot, transformed once the others' are added; else each run's straight away)
    const shared = accumulate && this.job.onRingRow !== undefined;
    const mcuBytes = 4 * this.mcuFloats;
    const u8 = new Uint8Array(ex.memory.buffer);
    for (let mx = 0; mx < g.mcux; mx += RUN_MCUS) {
      const count = Math.min(RUN_MCUS, g.mcux - mx);
      const acc = shared ? this.coefSlot(row) + mx * mcuBytes : this.acc;
      // (a slot's sums of this projection's MCUs were zeroed by their inverse DCT; the others' are zeroed here, or start zero)
      if (shared && this.row >= this.coefRows) {
        const [m0, m1] = this.mcus;
        const slot = this.coefSlot(row);
        if (mx < m0) u8.fill(0, acc, slot + Math.min(m0, mx + count) * mcuBytes);
        if (mx + count > m1) u8.fill(0, slot + Math.max(m1, mx) * mcuBytes, acc + count * mcuBytes);
      }
      if (this.job.replay) for (let i = 0; i < this.n; i++) ex.replay_mcus(this.states[i], count, acc, opad, g.blocksPerMcu);
      else for (let i = 0; i < this.n; i++) ex.decode_mcus(this.states[i], count, accumulate ? acc : 0, opad, g.blocksPerMcu, this.rings[i], g.mcux, this.ringKeep);
      if (accumulate && !shared) this.transform(acc, mx, count, row);
    }
    const last = row + 1 === this.a1;
    // (the samples read this image's own coefficients: the row above has its neighbours now)
    this.sampleRow(row - 1);
    if (last) this.sampleRow(row);
    if (shared) {
      this.whole = (this.job.onRingRow as NonNullable<JpegProjectionJob['onRingRow']>)(row, last);
      // each row once whole, then every row whose neighbours are (a row's pixels are in the rings until the row three on)
      const [m0, m1] = this.mcus;
      while (this.transformed < this.whole) {
        const r = this.transformed++;
        this.transform(this.coefSlot(r) + m0 * mcuBytes, m0, m1 - m0, r);
        while (this.formed < this.transformed - 1) this.combineRow(this.formed++);
      }
    } else this.whole = row + 1;
    // every row whose neighbours' sums are whole (all, after the last)
    const upTo = last ? this.whole : this.whole - 1;
    while (this.formed < upTo) this.combineRow(this.formed++);
    this.row++;
    return this.row < this.a1;
  }

  /** Where row `row`'s coefficient sums are (shared rows). */
  private coefSlot(row: number): number {
    return this.coef + (row % this.coefRows) * this.geometry.mcux * this.mcuFloats * 4;
  }

  /** The inverse DCT of `count` MCUs' sums at `acc` (MCU column mx on, of MCU row `row`) into the pixel rings; zeroes the sums. */
  private transform(acc: number, mx: number, count: number, row: number): void {
    const { ex } = this;
    const u32 = new Uint32Array(ex.memory.buffer);
    this.job.layouts[0].components.forEach((c, ci) => {
      const d = this.dest / 4 + ci * 9;
      u32[d + 5] = mx * c.h * 8;
      u32[d + 6] = (row % this.ringRows) * c.v * 8;
    });
    if (count > 0) ex.idct_mcus(acc, count, this.opad, this.geometry.blocksPerMcu, 3, this.dest);
  }

  private sampleRow(row: number): void {
    const s = this.sampleRows.get(row);
    const { samples, sampleLut: lut } = this.job;
    if (!s || !samples || !lut) return;
    const { ex, geometry: g } = this;
    const total = (this.job.samplePixels as Int32Array).length;
    for (let i = 0; i < this.n; i++) {
      ex.sample_pixels(this.rings[i], g.mcux, g.blocksPerMcu, this.geom, this.quants[i], this.basis, this.chromaBasis, s.pix, s.index.length, s.out);
      const bytes = new Uint8Array(ex.memory.buffer, s.out, 3 * s.index.length);
      const base = i * 3 * total;
      for (let j = 0; j < s.index.length; j++) {
        const o = base + 3 * s.index[j];
        samples[o] = lut[bytes[3 * j]];
        samples[o + 1] = lut[bytes[3 * j + 1]];
        samples[o + 2] = lut[bytes[3 * j + 2]];
      }
    }
  }

  /** Combine MCU row `row` of every output (its rings hold the rows around it) and copy it to the planes. */
  private combineRow(row: number): void {
    const { ex, job, width, geometry: g } = this;
    if (row < this.start || row >= this.end || job.outputs === 0) return;
    const height = job.layouts[0].height;
    const mcuHeight = 8 * g.vmax;
    const row0 = row * mcuHeight;
    const row1 = Math.min(height, row0 + mcuHeight);
    const { stride, w: cw, h: ch } = this.chroma;
    const combine = (o: number): void => {
      if (job.mode === 'separable')
        ex.combine_rgb(this.yRings[o], this.ringRows * mcuHeight, this.chromaRings[2 * o], this.chromaRings[2 * o + 1], 8 * this.ringRows, this.outRows[0], this.outRows[1], this.outRows[2], width, stride, cw, ch, g.hmax, g.vmax, row0, row1, job.scale, this.biases[o], this.tmp, ...this.columns);
      else ex.combine_sum(this.yRings[o], this.ringRows * mcuHeight, this.chromaRings[o], 8 * this.ringRows, this.outRows[0], width, stride, cw, ch, g.hmax, g.vmax, row0, row1, job.scale, this.biases[o], this.tmp, ...this.columns);
    };
    const mem = ex.memory.buffer;
    const [x0, x1] = this.columns;
    /** Plane k's values of pixel row y (its row in `r`, from the MCU row's first) at the strided pixels into job.strided. */
    const gather = (k: number, r: Float32Array, y: number): void => {
      const { step, values } = job.strided!;
      const out = values[k];
      const base = row0 * width;
      const end = y * width + x1;
      let i = Math.ceil((y * width + x0) / step) * step;
      for (let o = i / step; i < end; i += step, o++) out[o] = r[i - base];
    };
    if (job.codes) {
      // each output formed, then its three rows of the formed columns gathered and stored as interleaved codes, a pixel
      // row at a time, into its file, while they are still in cache
      const cols = x1 - x0;
      // (each plane's lo, then each plane's 1 / step: see the constructor)
      const lo = this.codeParams;
      const inv = lo + 4 * 3 * job.outputs;
      const codeRow = new Uint16Array(mem, this.codeRow, 3 * cols);
      job.beforeStore?.(row);
      for (let o = 0; o < job.outputs; o++) {
        combine(o);
        const [r, gr, b] = this.outRows;
        const rows = job.strided ? [r, gr, b].map((p) => new Float32Array(mem, p, (row1 - row0) * width)) : undefined;
        let clamped = 0;
        for (let dy = 0; dy < row1 - row0; dy++) {
          if (rows) for (let c = 0; c < 3; c++) gather(3 * o + c, rows[c], row0 + dy);
          const at = 4 * (dy * width + x0);
          clamped |= ex.to_u16_rgb(r + at, gr + at, b + at, cols, lo + 12 * o, inv + 12 * o, this.codeRow);
          this.planes[o].set(codeRow, 3 * ((row0 + dy) * width + x0));
        }
        if (clamped && job.clamped) for (let c = 0; c < 3; c++) job.clamped[3 * o + c] = 1;
      }
      return;
    }
    // each output formed, then its rows gathered and stored (as above)
    job.beforeStore?.(row);
    const perOutput = job.mode === 'separable' ? 3 : 1;
    for (let o = 0; o < job.outputs; o++) {
      combine(o);
      for (let k = perOutput * o; k < perOutput * (o + 1); k++) {
        const r = new Float32Array(mem, this.outRows[k - perOutput * o], (row1 - row0) * width);
        if (job.strided) for (let y = row0; y < row1; y++) gather(k, r, y);
        if (x0 === 0 && x1 === width) this.planes[k].set(r, row0 * width);
        else for (let y = row0; y < row1; y++) this.planes[k].set(r.subarray((y - row0) * width + x0, (y - row0) * width + x1), y * width + x0);
      }
    }
  }

  /**
   * The MCUs whose sums pixel columns [x0, x1) are formed from: those columns' own and those
   * holding the chroma samples their upsampling reads (one more each side), as m: [start, end).
   */
  ringColumns(x0: number, x1: number): { m: [number, number] } {
    const { geometry: g } = this;
    if (x1 <= x0) return { m: [0, 0] };
    const c0 = Math.floor(x0 / g.hmax) - 1;
    const c1 = Math.floor((x1 - 1) / g.hmax) + 1;
    return { m: [Math.max(0, Math.floor(c0 / 8)), Math.min(g.mcux, Math.floor(c1 / 8) + 1)] };
  }

  /** Copy the sums of MCU row `row` over the MCUs `cols` (ringColumns) into `out` from `at` (shared rows); the floats written. */
  publishRingRow(row: number, out: Float32Array, at: number, cols: { m: [number, number] }): number {
    const [m0, m1] = cols.m;
    if (m1 <= m0) return 0;
    const sums = new Float32Array(this.ex.memory.buffer, this.coefSlot(row) + 4 * m0 * this.mcuFloats, (m1 - m0) * this.mcuFloats);
    out.set(sums, at);
    return sums.length;
  }

  /**
   * Add another projection's sums of MCU row `row`, published by publishRingRow for the MCUs
   * `sent` (from the start of `partial`), to this one's over the MCUs `mine` (within `sent`),
   * in float32.
   */
  addRingRow(row: number, partial: Float32Array, sent: { m: [number, number] }, mine: { m: [number, number] }): void {
    const { ex, scratch, mcuFloats } = this;
    if (!scratch) throw new Error('JpegProjection.addRingRow: only for a job with onRingRow');
    const [m0, m1] = mine.m;
    if (m1 <= m0) return;
    if (m0 < sent.m[0] || m1 > sent.m[1]) throw new Error('JpegProjection.addRingRow: the columns asked for were not sent');
    const from = (m0 - sent.m[0]) * mcuFloats;
    const len = (m1 - m0) * mcuFloats;
    new Float32Array(ex.memory.buffer, scratch, len).set(partial.subarray(from, from + len));
    ex.add_f32(this.coefSlot(row) + 4 * m0 * mcuFloats, scratch, len);
  }

  /**
   * After the last step: the planes (separable plane 3k + c, joint plane q; with `codes`
   * output k's file of interleaved codes; the rows of this projection's MCU rows written),
   * the samples of those rows gathered. Throws where a file's data was cut short or invalid.
   */
  finish(): (Float32Array | Uint16Array)[] {
    const { ex } = this;
    while (this.step());
    this.states.forEach((st, i) => {
      const error = ex.state_error(st);
      if (error) throw new JpegDataError(i, error & 4 ? 'the compressed data ends early' : 'invalid compressed data');
    });
    return this.planes;
  }
}

/** Pixels quantizeCodesRgb hands the module at a time. */
const CODES_CHUNK = 32768;
let codesInstance: Exports | null = null;

/**
 * The interleaved RGB bytes of a plane file held as interleaved 16-bit codes (3 a pixel:
 * JpegProjectionJob.codes), byte = clamp(trunc(code · k[c] + c0[c]), 0, 255) with k, c0,
 * the product and the sum rounded to float32 (as `Math.fround(Math.fround(code * fround(k))
 * + fround(c0))`), in WebAssembly SIMD. `out` may be a view of the codes' own memory from
 * its start: each chunk is read before its bytes, which never pass the codes still to read, are written.
 */
export function quantizeCodesRgb(file: Uint16Array, pixels: number, k: readonly number[], c0: readonly number[], out: Uint8Array): void {
  const ex = (codesInstance ??= instantiate());
  const base = ((ex.__heap_base.value as number) + 15) & ~15;
  const params = base + 3 * CODES_CHUNK * 2;
  const dst = params + 6 * 4;
  const need = dst + 3 * CODES_CHUNK;
  if (need > ex.memory.buffer.byteLength) ex.memory.grow(Math.ceil((need - ex.memory.buffer.byteLength) / 65536));
  const mem = ex.memory.buffer;
  new Float32Array(mem, params, 6).set([...k.slice(0, 3), ...c0.slice(0, 3)]);
  const src = new Uint16Array(mem, base, 3 * CODES_CHUNK);
  const bytes = new Uint8Array(mem, dst, 3 * CODES_CHUNK);
  for (let at = 0; at < pixels; at += CODES_CHUNK) {
    const count = Math.min(CODES_CHUNK, pixels - at);
    src.set(file.subarray(3 * at, 3 * (at + count)));
    ex.quantize_u16_rgb(base, count, params, params + 12, dst);
    out.set(bytes.subarray(0, 3 * count), 3 * at);
  }
}

/** Pixels lrgbCodes hands the module at a time. */
const LRGB_CHUNK = 16384;

/**
 * lptm's planes as 16-bit codes, made in place from a separable PTM fit's (`files`: its T = 6
 * plane files of `pixels` pixels, term k of R, G, B interleaved in file k, value = lo + code ·
 * step): files 0–2 become lptm's (the albedo, then the luminance terms three a file; the
 * others are left as they were), code = round((v − lo′) · inv′) clamped to 0…65535. The
 * luminance terms are the channels' sums and the albedo the least-squares one against the
 * luminance's least-squares fit, by `transform` (core/fit.ts lrgbTransform). Pixels start … end − 1 only.
 */
export function lrgbCodes(files: readonly Uint16Array[], start: number, end: number, codes: PlaneCodes, transform: { terms: number; q: ArrayLike<number> }, lo: readonly number[], inv: readonly number[]): void {
  const t = transform.terms;
  if (t !== 6 || files.length < t) throw new Error(`lrgbCodes: 6 plane files of the separable fit expected, got ${files.length} (${t} terms)`);
  const ex = (codesInstance ??= instantiate());
  const base = ((ex.__heap_base.value as number) + 15) & ~15;
  const params = base + t * 3 * LRGB_CHUNK * 2;
  const count = 6 * t + t * t + 2 * (3 + t);
  const need = params + 4 * count;
  if (need > ex.memory.buffer.byteLength) ex.memory.grow(Math.ceil((need - ex.memory.buffer.byteLength) / 65536));
  const mem = ex.memory.buffer;
  const p = new Float32Array(mem, params, count);
  p.set(Array.from(codes.lo).slice(0, 3 * t), 0);
  p.set(Array.from(codes.step).slice(0, 3 * t), 3 * t);
  p.set(Array.from(transform.q), 6 * t);
  p.set(lo.slice(0, 3 + t), 6 * t + t * t);
  p.set(inv.slice(0, 3 + t), 6 * t + t * t + 3 + t);
  const chunk = new Uint16Array(mem, base, t * 3 * LRGB_CHUNK);
  for (let at = start; at < end; at += LRGB_CHUNK) {
    const n = Math.min(LRGB_CHUNK, end - at);
    // (the kernel takes four pixels at a time: a last chunk is padded with zero codes, its padding not copied back)
    const padded = Math.ceil(n / 4) * 4;
    for (let k = 0; k < t; k++) {
      chunk.set(files[k].subarray(3 * at, 3 * (at + n)), 3 * padded * k);
      chunk.fill(0, 3 * (padded * k + n), 3 * padded * (k + 1));
    }
    ex.lrgb_codes(base, padded, t, params);
    for (let j = 0; j < 3; j++) files[j].set(chunk.subarray(3 * padded * j, 3 * (padded * j + n)), 3 * at);
  }
}

/** Where the plane-pointer tables start in the destination block (after 3 × 9 words). */
const dest0 = (dest: number): number => dest + 3 * 9 * 4;
