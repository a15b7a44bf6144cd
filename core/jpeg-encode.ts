/**
 * Baseline JPEG files (4:4:4, one interleaved scan) of RGB bytes, or of a plane file's
 * interleaved 16-bit codes, encoded in WebAssembly (wasm/jpeg-dct/src/encode.rs) as sharp
 * encodes them with optimal Huffman tables: the same colour transform, integer DCT and
 * quantization as its libjpeg-turbo code (mozjpeg with libvips' settings), so the same file
 * byte for byte as `sharp(...).jpeg({ chromaSubsampling: '4:4:4', optimiseCoding: true })`
 * (tests/jpeg-encode.test.ts). What it takes from sharp is a template: a small file sharp
 * wrote with the same options, for its headers (JFIF, quantization tables, frame and scan
 * headers; the frame's size is patched).
 *
 * One pass over the pixels, 8 rows at a time: each block's symbols are counted and
 * recorded (4 bytes each), then coded with the tables built from the counts. sharp needs
 * two encodes' worth of work for the same file (libjpeg's optimize_coding keeps every
 * block's coefficients and codes them twice; the project's earlier way, standard tables
 * then optimizeHuffman, entropy codes the scan twice and decodes it once).
 */
import { instantiate, ZIGZAG, type Exports } from './jpeg-dct.ts';

export interface JpegTemplate {
  /** SOI and every segment before the scan header except the Huffman tables, the frame header's size at `sizeAt` (height, then width). */
  head: Uint8Array;
  sizeAt: number;
  /** The scan header (SOS segment, marker included). */
  sos: Uint8Array;
  /** Per component (Y, Cb, Cr), its quantization table in natural order (3 × 64). */
  quant: Uint16Array;
  /** Per component, (DC table << 4) | AC table. */
  tables: Uint8Array;
}

/**
 * What encodeJpeg needs of a file written with the options to reproduce, or why it cannot
 * reproduce them (a string): it must be baseline, 8-bit, three components at 4:4:4 in one
 * scan of all 64 coefficients, without restart markers, with 8-bit quantization tables.
 */
export function jpegTemplate(jpeg: Uint8Array): JpegTemplate | string {
  const n = jpeg.length;
  if (n < 4 || jpeg[0] !== 0xff || jpeg[1] !== 0xd8) return 'not a JPEG file';
  const head: number[] = [0xff, 0xd8];
  const quantById: (Uint16Array | undefined)[] = [];
  let sizeAt = -1;
  let comps: { id: number; tq: number }[] = [];
  let p = 2;
  while (p + 4 <= n) {
    if (jpeg[p] !== 0xff) return `no marker at byte ${p}`;
    const m = jpeg[p + 1];
    const len = (jpeg[p + 2] << 8) | jpeg[p + 3];
    const end = p + 2 + len;
    if (len < 2 || end > n) return `segment 0xff${m.toString(16)} runs past the end`;
    const seg = jpeg.subarray(p, end);
    const s = p + 4;
    if (m === 0xda) {
      const count = jpeg[s];
      if (count !== 3 || len !== 6 + 2 * count) return 'a scan of other than three components';
      if (jpeg[s + 7] !== 0 || jpeg[s + 8] !== 63 || jpeg[s + 9] !== 0) return 'not a sequential scan of all coefficients';
      const tables = new Uint8Array(3);
      const quant = new Uint16Array(3 * 64);
      for (let c = 0; c < 3; c++) {
        if (jpeg[s + 1 + 2 * c] !== comps[c]?.id) return 'scan components out of frame order';
        tables[c] = jpeg[s + 2 + 2 * c];
        if (tables[c] >> 4 > 1 || (tables[c] & 15) > 1) return 'Huffman table numbers past 1';
        const q = quantById[comps[c].tq];
        if (!q) return `no quantization table ${comps[c].tq}`;
        for (let k = 0; k < 64; k++) quant[64 * c + ZIGZAG[k]] = q[k];
      }
      if (sizeAt < 0) return 'no frame header';
      return { head: Uint8Array.from(head), sizeAt, sos: seg.slice(), quant, tables };
    }
    if (m === 0xc4) {
      // (the tables encodeJpeg builds go here)
    } else if (m === 0xdd) {
      if (((jpeg[s] << 8) | jpeg[s + 1]) !== 0) return 'restart markers';
      head.push(...seg);
    } else if (m === 0xdb) {
      for (let t = s; t < end; t += 65) {
        if (jpeg[t] >> 4 !== 0 || t + 65 > end) return '16-bit quantization tables';
        quantById[jpeg[t] & 15] = Uint16Array.from(jpeg.subarray(t + 1, t + 65));
      }
      head.push(...seg);
    } else if (m === 0xc0) {
      if (jpeg[s] !== 8 || jpeg[s + 5] !== 3) return 'not 8-bit with three components';
      comps = [0, 1, 2].map((c) => ({ id: jpeg[s + 6 + 3 * c], hv: jpeg[s + 7 + 3 * c], tq: jpeg[s + 8 + 3 * c] })).map(({ id, hv, tq }) => (hv === 0x11 ? { id, tq } : { id: -1, tq }));
      if (comps.some((c) => c.id < 0)) return 'chroma subsampled (not 4:4:4)';
      sizeAt = head.length + 5;
      head.push(...seg);
    } else if (m >= 0xc1 && m <= 0xcf && m !== 0xc8) {
      return 'not baseline';
    } else {
      head.push(...seg);
    }
    p = end;
  }
  return 'no scan';
}

/** A file's pixels: interleaved RGB bytes, or interleaved 16-bit codes with each channel's byte map (quantizeCodesRgb's k, c0). */
export type JpegSource = { rgb: Uint8Array } | { codes: Uint16Array; k: readonly number[]; c0: readonly number[] };

/**
 * Blocks to copy out of the image as it is encoded, into a mosaic (`width` × `height` pixels,
 * width / 8 blocks across): block k of `blocks` (row-major indices over the image's 8×8
 * blocks, ascending) at mosaic row k / (width / 8), column k % (width / 8), edge blocks
 * padded with the last column and row. The fit check's pixels (encoder/write-planes.ts).
 */
export interface MosaicRequest {
  blocks: Int32Array;
  width: number;
  height: number;
}

export interface EncodedJpeg {
  jpeg: Uint8Array;
  /** The mosaic's RGB bytes, where one was asked for. */
  mosaic?: Uint8Array;
}

/** Records a fresh instance starts with room for; doubled as needed. */
const FIRST_RECORDS = 1 << 18;

/** The instance encodeJpeg works in (one per thread; its memory kept between calls). */
let encoder: Exports | null = null;

/**
 * The JPEG file of `width` × `height` pixels from `source`, with `template`'s headers and
 * quantization, and optimal Huffman tables. Null where the module cannot (no memory for it,
 * a coefficient out of baseline's range): the caller encodes another way.
 */
export function encodeJpeg(template: JpegTemplate, width: number, height: number, source: JpegSource, mosaic?: MosaicRequest): EncodedJpeg | null {
  return encodeJpegWithRoom(template, width, height, source, mosaic, ROOM_FOR_STUFFING);
}

/** enc_bound's room for byte stuffing on the first try: 1/64 of the scan (then, if that ran out, the scan again). */
const ROOM_FOR_STUFFING = 1;

/**
 * encodeJpeg with the first try's room for byte stuffing given (enc_bound: 0 none, 1 1/64
 * of the scan): with none, any file whose scan holds a 0xff byte takes the second try (for tests).
 */
export function encodeJpegWithRoom(template: JpegTemplate, width: number, height: number, source: JpegSource, mosaic: MosaicRequest | undefined, firstRoom: number): EncodedJpeg | null {
  if (width < 1 || height < 1 || width > 65535 || height > 65535) return null;
  const ex = (encoder ??= instantiate());
  try {
    return encodeWith(ex, template, width, height, source, mosaic, firstRoom);
  } catch {
    // (a trap or no memory: the instance may be left in any state, so the next call makes a fresh one)
    encoder = null;
    return null;
  }
}

function encodeWith(ex: Exports, t: JpegTemplate, width: number, height: number, source: JpegSource, mosaic: MosaicRequest | undefined, firstRoom: number): EncodedJpeg | null {
  const align = (x: number): number => (x + 15) & ~15;
  const codes = 'codes' in source;
  const enc = align(ex.__heap_base.value as number);
  const planes = align(enc + ex.enc_size());
  const quant = align(planes + 2 * ex.enc_planes_len(width));
  const tables = quant + 2 * 3 * 64;
  const params = align(tables + 3);
  const rgb = align(params + 6 * 4);
  const strip = align(rgb + 8 * 3 * width);
  const head = align(strip + 8 * 3 * width * (codes ? 2 : 1));
  const sos = head + t.head.length;
  const blocks = align(sos + t.sos.length);
  const mosaicBytes = mosaic ? 3 * mosaic.width * mosaic.height : 0;
  const mosaicAt = align(blocks + 4 * (mosaic?.blocks.length ?? 0));
  const records = align(mosaicAt + mosaicBytes);
  let room = FIRST_RECORDS;
  const grow = (need: number): void => {
    const have = ex.memory.buffer.byteLength;
    if (need > have) ex.memory.grow(Math.ceil((need - have) / 65536));
  };
  grow(records + 4 * room);
  let mem = new Uint8Array(ex.memory.buffer);
  new Uint16Array(ex.memory.buffer, quant, 3 * 64).set(t.quant);
  mem.set(t.tables, tables);
  mem.set(t.head, head);
  mem[head + t.sizeAt] = height >> 8;
  mem[head + t.sizeAt + 1] = height & 255;
  mem[head + t.sizeAt + 2] = width >> 8;
  mem[head + t.sizeAt + 3] = width & 255;
  mem.set(t.sos, sos);
  if ('codes' in source) new Float32Array(ex.memory.buffer, params, 6).set([...source.k.slice(0, 3), ...source.c0.slice(0, 3)]);
  if (ex.enc_init(enc, width, quant, tables, planes, records, room) !== 0) return null;
  if (mosaic) {
    new Int32Array(ex.memory.buffer, blocks, mosaic.blocks.length).set(mosaic.blocks);
    // (the slots past the last block stay 0s)
    new Uint8Array(ex.memory.buffer, mosaicAt, mosaicBytes).fill(0);
    ex.enc_mosaic(enc, blocks, mosaic.blocks.length, mosaicAt, mosaic.width / 8);
  }
  const perStrip = ex.enc_strip_records(enc);
  const rowValues = 3 * width;
  for (let y = 0; y < height; y += 8) {
    const rows = Math.min(8, height - y);
    if (ex.enc_records(enc) + perStrip > room) {
      while (ex.enc_records(enc) + perStrip > room) room *= 2;
      grow(records + 4 * room);
      ex.enc_room(enc, room);
    }
    let error: number;
    if ('codes' in source) {
      new Uint16Array(ex.memory.buffer, strip, rows * rowValues).set(source.codes.subarray(y * rowValues, (y + rows) * rowValues));
      error = ex.enc_rows_codes(enc, strip, rows, params, params + 12, rgb);
    } else {
      new Uint8Array(ex.memory.buffer, strip, rows * rowValues).set(source.rgb.subarray(y * rowValues, (y + rows) * rowValues));
      error = ex.enc_rows_rgb(enc, strip, rows);
    }
    if (error !== 0) return null;
  }
  const out = align(records + 4 * ex.enc_records(enc));
  // (room for the bytes the counts give and 1/64 more for the stuffing, which is about
  // 1/256 of them; past that, once more with room for every byte stuffed)
  let written = 0;
  for (const stuffing of [firstRoom, 2]) {
    const cap = ex.enc_bound(enc, stuffing) + t.head.length + t.sos.length;
    if (cap === t.head.length + t.sos.length) return null;
    grow(out + cap);
    written = ex.enc_finish(enc, head, t.head.length, sos, t.sos.length, out, cap);
    if (written > 0) break;
  }
  mem = new Uint8Array(ex.memory.buffer);
  if (written === 0) return null;
  return { jpeg: mem.slice(out, out + written), ...(mosaic ? { mosaic: mem.slice(mosaicAt, mosaicAt + mosaicBytes) } : {}) };
}
