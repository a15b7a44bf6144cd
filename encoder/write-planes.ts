/**
 * Plane quantization and JPEG writing, built for speed (at 4096² the first versions'
 * single-threaded loops and one-at-a-time JPEG encodes took longer than decoding the
 * whole stack; docs/encode-speed.md).
 *
 * - quantile ranges by selection, among the values beyond thresholds from a pilot sample (core/quantize.ts);
 * - quantization without a division (a multiply–add, truncated by the byte store), fused
 *   with the RGB interleave: each file's three planes go straight into its RGB buffer, by a
 *   WebAssembly SIMD kernel (quantize-wasm.ts; the same bytes as the scalar loop);
 * - the JPEG files by core's encodeJpeg (WebAssembly): the bytes sharp writes with optimal
 *   Huffman tables, in one pass, from a plane file's bytes or straight from its 16-bit codes;
 *   for large images on two worker threads (PlaneEncoders), three files in flight;
 * - the fit check reads the written JPEGs from memory as each is encoded, and keeps only
 *   the texels of the pixels it checks (no second pass over the files, no decoded files held).
 */
import { promises as fs } from 'node:fs';
import path from 'node:path';
import { Worker } from 'node:worker_threads';
import { sharp } from './sharp.ts';
import type { RtiInfo } from '../core/format.ts';
import { quantileRange, quantizedRanges, rangeToScaleBias, type CodedFiles, type PlaneRange } from '../core/quantize.ts';
import { quantizeRgbWasm } from './quantize-wasm.ts';
import { inOrder } from './in-order.ts';
import { optimizeHuffman, quantizeCodesRgb } from '../core/jpeg-dct.ts';
import { encodeJpeg, jpegTemplate, type EncodedJpeg, type JpegSource, type JpegTemplate, type MosaicRequest } from '../core/jpeg-encode.ts';
import { endWorker } from './end-worker.ts';
import type { SpilledPlanes } from './spill.ts';
import type { PlaneEncodedReply, PlaneEncodeMessage } from './plane-encode.ts';

/** Per-plane scale and bias (FORMAT.md), as info.materials[0] stores them. */
export interface PlaneQuantization {
  scale: number[];
  bias: number[];
}

/**
 * Scale and bias of every plane, filling info.materials[0].scale/bias.
 * With `shared`, every plane gets the same step (the widest plane's quantile range),
 * centred on its own range: equal error per plane, so low-variance planes become
 * low-contrast images that JPEG stores almost for free. lrgb albedo planes keep
 * scale 1, bias 0 (FORMAT.md).
 */
export function planeQuantization(planeData: readonly Float32Array[], info: RtiInfo, shared: boolean, quantileSamples = 1 << 20, known: readonly PlaneRange[] = []): PlaneQuantization {
  const fixed = (p: number): boolean => info.colorspace === 'lrgb' && p < 3;
  // (known: the ranges of planes taken before they were spilled, planeData's first entries being placeholders, or of planes held as codes)
  const ranges = planeData.map((plane, p) => (fixed(p) ? { min: 0, max: 1 } : p < known.length ? known[p] : quantileRange(plane, undefined, quantileSamples)));
  const scale: number[] = [];
  const bias: number[] = [];
  for (const range of quantizedRanges(ranges, shared, fixed)) {
    const sb = rangeToScaleBias(range);
    scale.push(sb.scale);
    bias.push(sb.bias);
  }
  info.materials[0].scale = scale.slice();
  info.materials[0].bias = bias.slice();
  return { scale, bias };
}

/**
 * Bytes of one plane into channel `channel` of an interleaved buffer of `channels` channels:
 * b = clamp(round((c / scale + bias) · 255), 0, 255) (quantizeValue), computed as
 * trunc(c · 255/scale + (255·bias + 0.5)) after clamping to 0…255 (the byte store
 * truncates). Both round half up; they can differ only where the value lies within a
 * few ulps of a half-integer (then by one level), which float planes practically never hit.
 * NaN gives 0, as before.
 */
function quantizePlaneInto(out: Uint8Array, channel: number, channels: number, plane: Float32Array, scale: number, bias: number): void {
  const { k, c0 } = byteMap(scale, bias);
  const n = plane.length;
  for (let i = 0, o = channel; i < n; i++, o += channels) {
    const v = plane[i] * k + c0;
    out[o] = v < 0 ? 0 : v > 255 ? 255 : v;
  }
}

/** The byte of c before clamping and truncation is c·k + c0 (see quantizePlaneInto). */
function byteMap(scale: number, bias: number): { k: number; c0: number } {
  return { k: 255 / scale, c0: 255 * bias + 0.5 };
}

/** Quantize float coefficient planes to bytes, filling info.materials[0].scale/bias (see planeQuantization). */
export function quantizePlanes(planeData: Float32Array[], info: RtiInfo, shared: boolean, quantileSamples = 1 << 20): { bytes: Uint8Array[] } {
  const { scale, bias } = planeQuantization(planeData, info, shared, quantileSamples);
  const bytes = planeData.map((plane, p) => {
    const out = new Uint8Array(plane.length);
    quantizePlaneInto(out, 0, 1, plane, scale[p], bias[p]);
    return out;
  });
  return { bytes };
}

/**
 * Plane file j's RGB bytes (planes 3j, 3j + 1, 3j + 2; past the last plane, 0s as
 * encodePlaneFiles leaves them): the WebAssembly SIMD kernel, or the scalar loop (the same
 * bytes). With `coded`, from the file's codes (planeData unread: quantizeCodedFile).
 */
export function quantizeFile(planeData: readonly Float32Array[], scale: number[], bias: number[], j: number, pixels: number, simd = true, rgb: Uint8Array = new Uint8Array(pixels * 3), coded?: CodedFiles): Uint8Array {
  if (coded) return quantizeCodedFile(coded, scale, bias, j, pixels, simd, rgb);
  const planes = [0, 1, 2].map((c) => planeData[3 * j + c] as Float32Array | undefined);
  const maps = planes.map((_, c) => byteMap(scale[3 * j + c], bias[3 * j + c]));
  if (simd && quantizeRgbWasm(rgb, planes, maps.map((m) => m.k), maps.map((m) => m.c0))) return rgb;
  planes.forEach((plane, c) => plane && quantizePlaneInto(rgb, c, 3, plane, scale[3 * j + c], bias[3 * j + c]));
  return rgb;
}

/**
 * quantizeFile for a file held as codes: a code's value is lo + code · step, so its byte is
 * clamp(trunc(code · k·step + (k·lo + c0))) (byteMap's k, c0), in float32 (codes are whole
 * numbers under 2^16; float32 moves a byte by a few thousandths of a level at most); in
 * WebAssembly SIMD (core's quantizeCodesRgb) or, with `simd` false, the scalar loop (the
 * same bytes). `rgb` may be a view of the file's own memory from its start.
 */
function quantizeCodedFile(coded: CodedFiles, scale: number[], bias: number[], j: number, pixels: number, simd: boolean, rgb: Uint8Array): Uint8Array {
  const file = coded.files[j];
  const { k, c0 } = codedByteMaps(coded, scale, bias, j);
  if (simd) {
    quantizeCodesRgb(file, pixels, k, c0, rgb);
    return rgb;
  }
  for (let i = 0; i < 3 * pixels; i++) {
    const c = i % 3;
    const v = Math.fround(Math.fround(file[i] * k[c]) + c0[c]);
    rgb[i] = v < 0 ? 0 : v > 255 ? 255 : v;
  }
  return rgb;
}

/** Per channel of coded file j, the float32 k and c0 of its bytes: byte = clamp(trunc(code · k + c0)) (quantizeCodedFile). */
function codedByteMaps(coded: CodedFiles, scale: number[], bias: number[], j: number): { k: number[]; c0: number[] } {
  const k: number[] = [];
  const c0: number[] = [];
  for (let c = 0; c < 3; c++) {
    const p = 3 * j + c;
    const m = byteMap(scale[p], bias[p]);
    k.push(Math.fround(m.k * coded.codes.step[p]));
    c0.push(Math.fround(m.k * coded.codes.lo[p] + m.c0));
  }
  return { k, c0 };
}

/**
 * mozjpeg's quantization table set 3 (sharp's `quantisationTable`; the set mozjpeg mode
 * uses anyway), which quantizes Cb and Cr with the same table as Y.
 */
export const SAME_CHROMA_TABLE = 3;

/**
 * The quantization table set of plane file j where it is not JPEG's standard one (Annex K):
 * lrgb's luminance files (plane_1, plane_2) hold three different PTM terms as R, G, B.
 * JPEG's colour transform mixes them into Y, Cb and Cr, and the standard chroma table
 * quantizes Cb and Cr about half again as coarsely as Y, as if they were colour detail
 * the eye does not see; the error comes back amplified in the terms (R = Y + 1.40 Cr,
 * B = Y + 1.77 Cb). Measured on realrti with every fifth light held out (lptm, q60–95),
 * the same table for all three channels needs 0.65–0.96 of the bytes for the same
 * held-out PSNR (item1 at q60: 1.02), and the quadratic-term file alone cost 0.7 dB at q90 with the standard
 * tables (the albedo file costs nothing; rgb files hold one term in R, G, B, which
 * the colour transform suits). README "Defaults, and why".
 */
export function fileTable(colorspace: string | undefined, j: number): number | undefined {
  return colorspace === 'lrgb' && j > 0 ? SAME_CHROMA_TABLE : undefined;
}

/**
 * Whether plane files are encoded by core's encodeJpeg (the default) or, with
 * RTI_WRITE=sharp, as before stop 29: sharp with JPEG's standard tables, then
 * optimizeHuffman (the same files; for comparisons).
 */
function fusedWrite(): boolean {
  return process.env.RTI_WRITE !== 'sharp';
}

const templates = new Map<string, Promise<JpegTemplate | null>>();

/**
 * The headers and quantization tables sharp writes at `quality` with table set `table` (from
 * an 8×8 file it encodes), for encodeJpeg; null where encodeJpeg cannot reproduce them.
 */
export function jpegTemplateFor(quality: number, table?: number): Promise<JpegTemplate | null> {
  const key = `${quality}/${table ?? 0}`;
  let t = templates.get(key);
  if (!t) {
    t = sharp(new Uint8Array(8 * 8 * 3), { raw: { width: 8, height: 8, channels: 3 } })
      .jpeg({ quality, chromaSubsampling: '4:4:4', optimiseCoding: false, ...(table === undefined ? {} : { quantisationTable: table }) })
      .toBuffer()
      .then((b) => {
        const parsed = jpegTemplate(new Uint8Array(b));
        return typeof parsed === 'string' ? null : parsed;
      })
      .catch(() => null);
    templates.set(key, t);
  }
  return t;
}

/**
 * A plane file's JPEG with optimal Huffman tables (11–14 % fewer bytes than JPEG's standard
 * tables on the bench's planes), by core's encodeJpeg on this thread: the file sharp writes
 * with `optimiseCoding: true`, byte for byte (tests/jpeg-encode.test.ts), in a fraction of its
 * time (libjpeg's optimizing mode keeps every block's coefficients and codes them twice).
 * Where encodeJpeg declines, and with RTI_WRITE=sharp, sharp encodes with the standard tables
 * and core's optimizeHuffman codes the scan again with the tables libjpeg would have built
 * (the same file again). With `optimal` false the standard tables are kept: for a file only
 * decoded again. (mozjpeg's own mode keeps sharp's encoder as it is.)
 */
async function jpegOf(rgb: Uint8Array, width: number, height: number, quality: number, mozjpeg: boolean, table?: number, optimal = true): Promise<Buffer> {
  const encode = (optimiseCoding: boolean): Promise<Buffer> =>
    sharp(rgb, { raw: { width, height, channels: 3 } })
      .jpeg({ quality, chromaSubsampling: '4:4:4', mozjpeg, optimiseCoding, ...(table === undefined ? {} : { quantisationTable: table }) })
      .toBuffer();
  if (mozjpeg) return encode(true);
  if (optimal && fusedWrite()) {
    const template = await jpegTemplateFor(quality, table);
    const out = template && encodeJpeg(template, width, height, { rgb });
    if (out) return asBuffer(out.jpeg);
  }
  const plain = await encode(false);
  if (!optimal) return plain;
  const optimized = optimizeHuffman(plain);
  // (a file it does not take is left to libjpeg)
  return optimized ? asBuffer(optimized) : encode(true);
}

function asBuffer(bytes: Uint8Array): Buffer {
  return Buffer.from(bytes.buffer, bytes.byteOffset, bytes.length);
}

/** Files from this many pixels are encoded on worker threads (PlaneEncoders). */
const ENCODE_WORKER_PIXELS = 4_000_000;
/** Worker threads that encode plane files: one per core here. */
const ENCODE_WORKERS = 2;
/** encodeJpeg calls of a small image a worker makes as it starts (PlaneEncoders.warm). */
const WARM_CALLS = 2;

/** A file for a worker (its source's arrays in shared memory: the worker reads them where they are). */
type EncodeJob = Extract<PlaneEncodeMessage, { type: 'plane-encode' }>;

/** Whether a view's memory is shared (a SharedArrayBuffer, or shared WebAssembly memory), so that a worker can read it without a copy. */
function shared(view: ArrayBufferView): boolean {
  return typeof SharedArrayBuffer !== 'undefined' && view.buffer instanceof SharedArrayBuffer;
}

/**
 * Plane files encoded by encodeJpeg on worker threads (plane-encode.ts), each taking the
 * next file once it is done with its last (end() when done): threads of their own, or
 * threads lent to them (PlaneEncoders.on: the JPEG stack's workers, whose owner ends them).
 * The sources are read in shared memory. Where a worker fails, what it had and everything
 * after is encoded on the caller's thread instead (encode() resolves undefined for the
 * caller to do it).
 */
export class PlaneEncoders {
  private readonly workers: Worker[] = [];
  private readonly idle: Worker[] = [];
  private readonly queue: { job: EncodeJob; resolve: (out: EncodedJpeg | null | undefined) => void }[] = [];
  private readonly waiting = new Map<number, (out: EncodedJpeg | null | undefined) => void>();
  private readonly detach: (() => void)[] = [];
  private next = 0;
  private failed = false;

  /** `entry`: the workers' script (tests give one that fails); `lent`: threads to use instead of starting any (not ended by end()). */
  constructor(count = ENCODE_WORKERS, entry: URL = new URL('./plane-encoder-worker-entry.mjs', import.meta.url), private readonly lent?: readonly Worker[]) {
    for (const worker of lent ?? Array.from({ length: count }, () => new Worker(entry))) {
      const onMessage = (m: PlaneEncodedReply | { type?: string }): void => {
        if (m?.type !== 'plane-encoded') return;
        const { id, out } = m as PlaneEncodedReply;
        this.waiting.get(id)?.(out);
        this.waiting.delete(id);
        this.idle.push(worker);
        this.pump();
      };
      const onFailure = (): void => this.fail();
      worker.on('message', onMessage);
      worker.on('error', onFailure);
      worker.on('exit', onFailure);
      this.detach.push(() => {
        worker.off('message', onMessage);
        worker.off('error', onFailure);
        worker.off('exit', onFailure);
      });
      this.workers.push(worker);
      this.idle.push(worker);
    }
  }

  /** Encoders on threads already running (each handles plane-encode.ts's messages), which stay their owner's to end. */
  static on(workers: readonly Worker[]): PlaneEncoders {
    return new PlaneEncoders(workers.length, undefined, workers);
  }

  private fail(): void {
    this.failed = true;
    // (what was in flight or waiting is done on the caller's thread instead)
    for (const resolve of this.waiting.values()) resolve(undefined);
    this.waiting.clear();
    for (const { resolve } of this.queue.splice(0)) resolve(undefined);
  }

  private pump(): void {
    while (!this.failed && this.idle.length && this.queue.length) {
      const worker = this.idle.shift()!;
      const { job, resolve } = this.queue.shift()!;
      this.waiting.set(job.id, resolve);
      worker.postMessage(job);
    }
  }

  /** The file of `source` (its arrays shared), and the mosaic asked for, as encodeJpeg makes them: null where it declines, undefined where the workers failed (encode it here). */
  encode(template: JpegTemplate, width: number, height: number, source: JpegSource, mosaic?: MosaicRequest): Promise<EncodedJpeg | null | undefined> {
    if (this.failed) return Promise.resolve(undefined);
    return new Promise((resolve) => {
      this.queue.push({ job: { type: 'plane-encode', id: this.next++, template, width, height, source, ...(mosaic ? { mosaic } : {}) }, resolve });
      this.pump();
    });
  }

  /**
   * Each worker encodes a small image of noise a few times as it starts: WebAssembly starts
   * in V8's baseline compiler and moves a function to the optimizing one only for its later
   * calls, so a cold worker's first file was coded in slower code.
   */
  warm(template: JpegTemplate): void {
    for (const worker of this.workers) worker.postMessage({ type: 'plane-warm', template, repeat: WARM_CALLS } satisfies PlaneEncodeMessage);
  }

  /** Ends the threads of its own; lent ones are only let go (their owner ends them). */
  async end(): Promise<void> {
    this.detach.forEach((d) => d());
    if (this.lent) return;
    // (a thread of its own that failed may still report it: heard, not thrown)
    for (const worker of this.workers) worker.on('error', () => undefined);
    await Promise.all(this.workers.map((worker) => endWorker(worker)));
  }
}

/**
 * JPEG quality of plane file j: a number for every file, or a per-file list whose last
 * entry applies to the remaining files ([90, 80]: plane_0.jpg at 90, the rest at 80).
 */
export type FileQualities = number | readonly number[];

function fileQuality(quality: FileQualities, j: number): number {
  return typeof quality === 'number' ? quality : quality[Math.min(j, quality.length - 1)];
}

/** The quality of each of `files` plane files. */
export function expandFileQualities(quality: FileQualities, files: number): number[] {
  return Array.from({ length: files }, (_, j) => fileQuality(quality, j));
}

export interface PlaneFileOptions {
  /** JPEG quality of every file, or per file (FileQualities: the last entry applies to the rest). */
  quality: FileQualities;
  /** sharp's mozjpeg mode (default off: libjpeg-turbo's encoder). */
  mozjpeg?: boolean;
  /** info.json's colorspace: it picks the files' quantization tables (fileTable). */
  colorspace?: string;
  /** Files in flight (default 2; writePlaneFiles: WRITE_IN_FLIGHT). */
  concurrency?: number;
}

/** JPEG files (4:4:4) of byte planes, three planes per file as R, G, B. */
export async function encodePlaneFiles(bytes: Uint8Array[], width: number, height: number, options: PlaneFileOptions): Promise<Buffer[]> {
  const { quality, mozjpeg = false, colorspace, concurrency = 2 } = options;
  const out: Buffer[] = new Array(Math.ceil(bytes.length / 3));
  await inOrder(out.length, concurrency, async (j) => {
    out[j] = await encodePlaneFile(bytes, j, width, height, fileQuality(quality, j), { mozjpeg, colorspace });
  });
  return out;
}

/** The interleaved RGB of plane file j of byte planes (planes 3j, 3j + 1, 3j + 2 as R, G, B; 0s past the last plane). */
export function planeFileRgb(bytes: Uint8Array[], j: number, pixels: number): Uint8Array {
  const rgb = new Uint8Array(pixels * 3);
  for (let c = 0; c < 3; c++) {
    const src = bytes[3 * j + c];
    if (!src) continue;
    for (let i = 0, o = c; i < pixels; i++, o += 3) rgb[o] = src[i];
  }
  return rgb;
}

/** Plane file j of byte planes at one quality. */
export function encodePlaneFile(bytes: Uint8Array[], j: number, width: number, height: number, quality: number, options: Pick<PlaneFileOptions, 'mozjpeg' | 'colorspace'> = {}): Promise<Buffer> {
  return encodePlaneRgb(planeFileRgb(bytes, j, width * height), j, width, height, quality, options);
}

/** Plane file j from its planeFileRgb at one quality (for a file encoded at several: the estimator). */
export function encodePlaneRgb(rgb: Uint8Array, j: number, width: number, height: number, quality: number, options: Pick<PlaneFileOptions, 'mozjpeg' | 'colorspace'> = {}): Promise<Buffer> {
  return jpegOf(rgb, width, height, quality, options.mozjpeg ?? false, fileTable(options.colorspace, j));
}

/** Decoded RGB of a JPEG at the given pixels (3 bytes each). */
async function texelsOf(jpeg: Buffer, pixels: Int32Array): Promise<Uint8Array> {
  if (!pixels.length) return new Uint8Array(0);
  return pickTexels(await sharp(jpeg).raw().toBuffer(), pixels);
}

/** The RGB of decoded (interleaved RGB) at the given pixels, 3 bytes each. */
function pickTexels(decoded: Uint8Array, pixels: Int32Array): Uint8Array {
  const t = new Uint8Array(pixels.length * 3);
  for (let m = 0; m < pixels.length; m++) {
    const s = pixels[m] * 3;
    t[3 * m] = decoded[s];
    t[3 * m + 1] = decoded[s + 1];
    t[3 * m + 2] = decoded[s + 2];
  }
  return t;
}

/** Blocks per row of a check mosaic (checkMosaic). */
const MOSAIC_BLOCKS_PER_ROW = 128;

/** Where the fit check's pixels lie in a mosaic of the JPEG blocks that hold them. */
export interface CheckMosaic {
  width: number;
  height: number;
  /** The blocks (row-major index over the image's 8×8 blocks), in mosaic order. */
  blocks: Int32Array;
  /** For each check pixel, its index in the mosaic. */
  at: Int32Array;
}

/**
 * The fit check reads the written files at a few thousand pixels. With 4:4:4 chroma,
 * libjpeg-turbo transforms, quantizes and decodes each 8×8 block on its own (mozjpeg's
 * trellis quantization looks across blocks, so not there), and it pads a partial edge
 * block by repeating the image's last column and row: a small image of just the blocks
 * that hold check pixels, edge blocks padded the same way, encoded with the same settings,
 * decodes to the same texels as the whole file, for a fraction of the decode (at 4096²
 * about a thirtieth; tests/write-planes.test.ts checks the texels are equal). null where
 * the mosaic would not be much smaller than the image (small images: decode the file).
 */
export function checkMosaic(width: number, height: number, pixels: Int32Array): CheckMosaic | null {
  if (!pixels.length) return null;
  const across = Math.ceil(width / 8);
  const blockOf = (p: number): number => Math.floor(Math.floor(p / width) / 8) * across + Math.floor((p % width) / 8);
  const blocks = Int32Array.from(new Set(Array.from(pixels, blockOf))).sort();
  if (blocks.length * 64 * 4 > width * height) return null;
  const slot = new Map<number, number>();
  blocks.forEach((b, k) => slot.set(b, k));
  const perRow = Math.min(MOSAIC_BLOCKS_PER_ROW, blocks.length);
  const mosaicWidth = 8 * perRow;
  const at = Int32Array.from(pixels, (p) => {
    const k = slot.get(blockOf(p))!;
    const x = p % width;
    const y = Math.floor(p / width);
    return (Math.floor(k / perRow) * 8 + (y % 8)) * mosaicWidth + (k % perRow) * 8 + (x % 8);
  });
  return { width: mosaicWidth, height: 8 * Math.ceil(blocks.length / perRow), blocks, at };
}

/** The mosaic's RGB from a file's RGB (width × height × 3), edge blocks padded by the last column and row. */
function mosaicRgb(rgb: Uint8Array, width: number, height: number, m: CheckMosaic): Uint8Array {
  const out = new Uint8Array(m.width * m.height * 3);
  const across = Math.ceil(width / 8);
  const perRow = m.width / 8;
  m.blocks.forEach((b, k) => {
    const x0 = (b % across) * 8;
    const y0 = Math.floor(b / across) * 8;
    const mx = (k % perRow) * 8;
    const my = Math.floor(k / perRow) * 8;
    for (let dy = 0; dy < 8; dy++) {
      const sy = Math.min(height - 1, y0 + dy);
      for (let dx = 0; dx < 8; dx++) {
        const s = (sy * width + Math.min(width - 1, x0 + dx)) * 3;
        const d = ((my + dy) * m.width + mx + dx) * 3;
        out[d] = rgb[s];
        out[d + 1] = rgb[s + 1];
        out[d + 2] = rgb[s + 2];
      }
    }
  });
  return out;
}

/** Decoded RGB at the check pixels of a file, by way of its block mosaic's RGB (mosaicRgb; 3 bytes each). */
async function mosaicTexels(mosaicPixels: Uint8Array, m: CheckMosaic, quality: number, table?: number): Promise<Uint8Array> {
  // (its Huffman tables do not change what it decodes to: the standard ones)
  const jpeg = await jpegOf(mosaicPixels, m.width, m.height, quality, false, table, false);
  return pickTexels(await sharp(jpeg).raw().toBuffer(), m.at);
}

export interface WritePlanesOptions extends PlaneFileOptions {
  /** Folder the plane_j.jpg files go into. */
  folder: string;
  /** The planes (with `coded`, placeholders: one a plane). */
  planeData: Float32Array[];
  /** The plane files as interleaved 16-bit codes, in place of planeData's floats. */
  coded?: CodedFiles;
  quantization: PlaneQuantization;
  width: number;
  height: number;
  /** Pixel indices whose decoded texels (from the written JPEGs) are returned for the fit check. */
  checkPixels?: Int32Array;
  /** Read the check pixels' texels by decoding each whole file, not through checkMosaic (tests compare the two). */
  checkByDecode?: boolean;
  /** At the start (0) and after each file is written: files written so far, and of how many. */
  onFile?: (done: number, total: number) => void;
  /** Images of at least this many pixels are encoded on worker threads (default ENCODE_WORKER_PIXELS; tests give less). */
  encodeWorkersFrom?: number;
  /** Threads to encode on (the JPEG stack's, lent with the planes: PipelineResult.lent) instead of starting PlaneEncoders' own. */
  encodeThreads?: readonly Worker[];
  /** Write only these files (indices of plane_j.jpg; default all): the planes of the others are not read. */
  files?: readonly number[];
  /**
   * The planes are not read after: each file's bytes may take the memory of its first plane
   * (inPlace), rather than 3 bytes a pixel more per file in flight (150 MB at 4096²).
   */
  consumePlanes?: boolean;
}

export interface WrittenPlanes {
  /** Bytes of the plane files. */
  bytes: number;
  /** Per file, the decoded RGB texels of the check pixels (3 bytes each, in checkPixels order). */
  texels: Uint8Array[];
}

/**
 * Where file j's bytes can go into the memory of its first plane: a view of it, else
 * undefined. The quantization reads each pixel's floats before it writes its 3 bytes, which
 * never reach a float not yet read (3i + 2 < 4i for i > 2; quantizeRgbWasm copies each chunk
 * in first); the file needs its three planes (missing ones would leave floats as bytes), and
 * the first plane no other (a plane shared by two files, e.g. one of zeros, is read twice).
 */
function inPlace(planeData: readonly Float32Array[], j: number, pixels: number, coded?: CodedFiles): Uint8Array | undefined {
  // (a coded file's 6 bytes a pixel: its bytes go over its codes, never past those still to read)
  if (coded) return new Uint8Array(coded.files[j].buffer, coded.files[j].byteOffset, 3 * pixels);
  const first = planeData[3 * j];
  if (3 * j + 2 >= planeData.length || first.length < pixels) return undefined;
  const start = first.byteOffset;
  const end = start + 4 * pixels;
  const shared = planeData.some((p, k) => k !== 3 * j && p.buffer === first.buffer && p.byteOffset < end && p.byteOffset + p.byteLength > start);
  return shared ? undefined : new Uint8Array(first.buffer, start, 3 * pixels);
}

/**
 * Plane files encoded at once (libuv's threads; one core each): three, so that pca's three
 * files take one round on two cores, not two. At 4096² the write took 0.91 and 1.02 s for
 * pca 9, against 1.09 and 1.19 s with two; ptm 18's six files 1.99 and 1.76 s, against
 * 2.12 and 1.80 s (one more file's 50 MB of bytes held).
 */
const WRITE_IN_FLIGHT = 3;

/**
 * Quantize, encode and write plane_0.jpg … (three planes per file, 4:4:4), pipelined:
 * each file is quantized (into its RGB, or, held as codes, as it is encoded) and encoded
 * while the previous files are written and decoded again (from memory) for the texels of
 * `checkPixels`. The same files as quantizePlanes + encodePlaneFiles.
 */
export async function writePlaneFiles(o: WritePlanesOptions): Promise<WrittenPlanes> {
  const { planeData, width, height, quality, mozjpeg = false } = o;
  const { scale, bias } = o.quantization;
  const pixels = width * height;
  const which = o.files ?? Array.from({ length: Math.ceil(planeData.length / 3) }, (_, j) => j);
  const check = o.checkPixels ?? new Int32Array(0);
  const mosaic = mozjpeg || o.checkByDecode ? null : checkMosaic(width, height, check);
  const texels: Uint8Array[] = new Array(Math.ceil(planeData.length / 3));
  const fused = !mozjpeg && fusedWrite();
  let bytes = 0;
  let done = 0;
  o.onFile?.(0, which.length);
  const pool = fused && pixels >= (o.encodeWorkersFrom ?? ENCODE_WORKER_PIXELS) && which.length > 1 ? (o.encodeThreads?.length ? PlaneEncoders.on(o.encodeThreads) : new PlaneEncoders()) : null;
  if (pool) {
    // (while the first file is quantized; a failure only leaves the workers cold)
    const first = await jpegTemplateFor(fileQuality(quality, which[0]), fileTable(o.colorspace, which[0]));
    if (first) pool.warm(first);
  }
  try {
    await inOrder(which.length, o.concurrency ?? WRITE_IN_FLIGHT, async (k) => {
      const j = which[k];
      const q = fileQuality(quality, j);
      const table = fileTable(o.colorspace, j);
      const template = fused ? await jpegTemplateFor(q, table) : null;
      let source: JpegSource;
      if (template && o.coded) {
        // (coded straight from the codes: no RGB of the whole file is made)
        source = { codes: o.coded.files[j], ...codedByteMaps(o.coded, scale, bias, j) };
      } else {
        // (a worker reads the bytes in shared memory: the file's own, or fresh)
        const own = o.consumePlanes ? inPlace(planeData, j, pixels, o.coded) : undefined;
        const into = own ?? (pool ? new Uint8Array(new SharedArrayBuffer(3 * pixels)) : undefined);
        source = { rgb: quantizeFile(planeData, scale, bias, j, pixels, true, into, o.coded) };
      }
      const { jpeg, mosaicPixels } = await planeJpeg(source, template, pool, width, height, q, mozjpeg, table, mosaic, o, j);
      const [, t] = await Promise.all([fs.writeFile(path.join(o.folder, `plane_${j}.jpg`), jpeg), mosaic && mosaicPixels ? mosaicTexels(mosaicPixels, mosaic, q, table) : texelsOf(jpeg, check)]);
      texels[j] = t;
      bytes += jpeg.length;
      o.onFile?.(++done, which.length);
    });
  } finally {
    await pool?.end();
  }
  return { bytes, texels };
}

/**
 * Plane file j's JPEG from its source, and the RGB of the check's mosaic: by encodeJpeg, on
 * the pool's workers where the source is in shared memory, else on this thread; where
 * encodeJpeg declines (or there is no template), by sharp from the file's RGB (jpegOf).
 */
async function planeJpeg(source: JpegSource, template: JpegTemplate | null, pool: PlaneEncoders | null, width: number, height: number, quality: number, mozjpeg: boolean, table: number | undefined, mosaic: CheckMosaic | null, o: WritePlanesOptions, j: number): Promise<{ jpeg: Buffer; mosaicPixels?: Uint8Array }> {
  const request = mosaic ? { blocks: mosaic.blocks, width: mosaic.width, height: mosaic.height } : undefined;
  if (template) {
    const arrays = 'codes' in source ? source.codes : source.rgb;
    let out = pool && shared(arrays) ? await pool.encode(template, width, height, source, request) : undefined;
    if (out === undefined) out = encodeJpeg(template, width, height, source, request);
    if (out) return { jpeg: asBuffer(out.jpeg), mosaicPixels: out.mosaic };
  }
  const rgb = 'rgb' in source ? source.rgb : quantizeFile(o.planeData, o.quantization.scale, o.quantization.bias, j, width * height, true, undefined, o.coded);
  return { jpeg: await jpegOf(rgb, width, height, quality, mozjpeg, table), mosaicPixels: mosaic ? mosaicRgb(rgb, width, height, mosaic) : undefined };
}

/**
 * writePlaneFiles for planes made in passes (pipeline.ts termShares; `spilled`: those of
 * every pass but the last, o.planeData's first entries being placeholders): those of the last
 * pass from memory, then the spilled ones, read back into the last pass's planes (their
 * memory is free once its files are written), as many files at a time as those hold.
 */
export async function writeSpilledPlaneFiles(o: WritePlanesOptions, spilled: Pick<SpilledPlanes, 'count' | 'read'>): Promise<WrittenPlanes> {
  const files = Math.ceil(o.planeData.length / 3);
  const firstInMemory = spilled.count / 3;
  let done = 0;
  const report = (): void => o.onFile?.(done, files);
  const written: WrittenPlanes = { bytes: 0, texels: new Array(files) };
  const add = (w: WrittenPlanes, which: number[]): void => {
    written.bytes += w.bytes;
    for (const j of which) written.texels[j] = w.texels[j];
  };
  const range = (a: number, b: number): number[] => Array.from({ length: b - a }, (_, k) => a + k);
  // (planes made in passes are floats: codes are never spilled)
  if (o.coded) throw new Error('writeSpilledPlaneFiles: spilled planes are floats');
  const last = range(firstInMemory, files);
  report();
  add(await writePlaneFiles({ ...o, files: last, onFile: (d) => d > 0 && (done++, report()) }), last);
  const buffers = o.planeData.slice(spilled.count);
  const perChunk = Math.floor(buffers.length / 3);
  for (let f = 0; f < firstInMemory; f += perChunk) {
    const chunk = range(f, Math.min(firstInMemory, f + perChunk));
    // (a fresh plane list: each buffer appears once in it, so that every file is quantized in place)
    const planeData: Float32Array[] = Array.from({ length: o.planeData.length }, () => new Float32Array(0));
    for (const [c, j] of chunk.entries())
      for (let ch = 0; ch < 3; ch++) {
        planeData[3 * j + ch] = buffers[3 * c + ch];
        await spilled.read(3 * j + ch, buffers[3 * c + ch]);
      }
    add(await writePlaneFiles({ ...o, planeData, files: chunk, onFile: (d) => d > 0 && (done++, report()) }), chunk);
  }
  return written;
}
