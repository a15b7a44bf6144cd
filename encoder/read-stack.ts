/**
 * Reading a capture: find the .lp, parse it, check the images, decode them with sharp,
 * gather the samples of chosen pixels.
 */
import { promises as fs } from 'node:fs';
import path from 'node:path';
import { sharp } from './sharp.ts';
import { RtiError } from '../core/errors.ts';
import { parseLightFile, type LightEntry, type Vec3 } from '../core/lights.ts';
import { iccProfileName, isSrgbProfile } from '../core/color.ts';
import { inOrder } from './in-order.ts';
import type { SampleMatrix } from '../core/fit.ts';

export class InputError extends RtiError {}

export interface CaptureImage {
  file: string;
  absolutePath: string;
  light: Vec3;
  line: number;
  /** The image carries a colour profile other than sRGB (converted to sRGB as it is decoded). */
  foreignProfile?: boolean;
}

export interface Capture {
  lpPath: string;
  images: CaptureImage[];
  width: number;
  height: number;
  /** 8 or 16 bits per sample. */
  depth: 8 | 16;
  warnings: string[];
}

export interface ReadCaptureOptions {
  /** Drop rows whose image file is missing (with a warning) instead of failing. */
  skipMissing?: boolean;
  /** 0-based row indices (after missing rows are dropped) to leave out, e.g. held-out lights. */
  exclude?: readonly number[];
  /**
   * The folder that holds the images, each row's looked up there by its file name alone
   * (whatever path the light file gives it: RTIBuilder's list absolute Windows paths).
   * Default: the light file's folder, with names relative to it.
   */
  images?: string;
}

/** Resolve `input` (an .lp file or a folder holding exactly one) to the .lp path. */
export async function findLightFile(input: string): Promise<string> {
  let stat;
  try {
    stat = await fs.stat(input);
  } catch {
    throw new InputError(`${input}: no such file or folder; expected an .lp light file or a folder holding one`);
  }
  if (stat.isFile()) return input;
  const lps = (await fs.readdir(input)).filter((f) => f.toLowerCase().endsWith('.lp'));
  if (lps.length === 0) throw new InputError(`${input}: the folder holds no .lp light file`);
  if (lps.length > 1) throw new InputError(`${input}: the folder holds several .lp files (${lps.join(', ')}); name one`);
  return path.join(input, lps[0]);
}

/**
 * Parse the light file and check every image: it exists, sharp can read its header,
 * and all have the same size. Does not decode pixels.
 */
export async function readCapture(input: string, options: ReadCaptureOptions = {}): Promise<Capture> {
  const lpPath = await findLightFile(input);
  let text: string;
  try {
    text = await fs.readFile(lpPath, 'utf8');
  } catch (e) {
    throw new InputError(`${lpPath}: cannot read the light file (${(e as NodeJS.ErrnoException).code ?? (e as Error).message})`);
  }
  const parsed = parseLightFile(text, lpPath, { namesOnly: options.images !== undefined });
  const warnings = [...parsed.warnings];
  const folder = options.images ?? path.dirname(lpPath);
  if (options.images !== undefined && !(await fs.stat(folder).then((s) => s.isDirectory(), () => false)))
    throw new InputError(`${folder}: no such folder; expected the folder that holds the images (--images)`);
  let entries: LightEntry[] = [];
  const missing: LightEntry[] = [];
  // names that match a file only ignoring case (a light file written on Windows or macOS, read on Linux)
  const recased: { from: string; to: string }[] = [];
  const listings = new Map<string, Promise<string[]>>();
  const listing = (dir: string): Promise<string[]> => {
    if (!listings.has(dir)) listings.set(dir, fs.readdir(dir).catch(() => []));
    return listings.get(dir) as Promise<string[]>;
  };
  for (const e of parsed.entries) {
    const abs = path.join(folder, e.file);
    try {
      await fs.access(abs);
      entries.push(e);
      continue;
    } catch {
      // looked for below, ignoring case
    }
    const name = path.basename(e.file).toLowerCase();
    const matches = (await listing(path.dirname(abs))).filter((f) => f.toLowerCase() === name);
    if (matches.length !== 1) {
      missing.push(e);
      continue;
    }
    const file = path.join(path.dirname(e.file), matches[0]);
    recased.push({ from: e.file, to: file });
    entries.push({ ...e, file });
  }
  if (recased.length) {
    const seen = new Map<string, LightEntry>();
    for (const e of entries) {
      const other = seen.get(e.file);
      if (other) throw new InputError(`${lpPath}:${e.line}: image ${e.file} is listed twice, ignoring case (also on line ${other.line})`);
      seen.set(e.file, e);
    }
    warnings.push(
      `${lpPath}: ${recased.length} image names match their files only ignoring case (${recased.slice(0, 2).map((r) => `${r.from} is ${r.to}`).join(', ')}${recased.length > 2 ? ', …' : ''}); using those files`,
    );
  }
  if (missing.length > 0) {
    const list = missing.slice(0, 3).map((m) => `${m.file} (line ${m.line})`).join(', ') + (missing.length > 3 ? `, and ${missing.length - 3} more` : '');
    if (!options.skipMissing)
      throw new InputError(`${lpPath}:${missing[0].line}: image ${path.join(folder, missing[0].file)} is missing (${missing.length} missing: ${list}); restore it or pass --skip-missing to drop such rows`);
    warnings.push(`${lpPath}: dropped ${missing.length} rows whose image is missing: ${list}`);
  }
  if (options.exclude && options.exclude.length > 0) {
    const ex = new Set(options.exclude);
    entries = entries.filter((_, i) => !ex.has(i));
  }
  let width = 0;
  let height = 0;
  let depth: 8 | 16 = 8;
  const images: CaptureImage[] = [];
  // images whose embedded colour profile is not sRGB, and images tagged to be shown rotated
  const profiled: { file: string; name: string }[] = [];
  const rotated: { file: string; orientation: number }[] = [];
  for (const e of entries) {
    const abs = path.join(folder, e.file);
    let meta;
    try {
      meta = await sharp(abs).metadata();
    } catch (err) {
      throw new InputError(`${abs}: cannot read the image (${(err as Error).message.split('\n')[0]}); expected a JPEG, PNG or TIFF (listed on line ${e.line} of ${lpPath})`);
    }
    if (!meta.width || !meta.height) throw new InputError(`${abs}: the image has no size`);
    const d: 8 | 16 = meta.depth === 'ushort' || meta.depth === 'short' ? 16 : 8;
    if (images.length === 0) {
      width = meta.width;
      height = meta.height;
      depth = d;
    } else if (meta.width !== width || meta.height !== height) {
      throw new InputError(`${abs}: the image is ${meta.width}×${meta.height} but ${images[0].file} is ${width}×${height}; all images of a capture must have the same size`);
    } else if (d !== depth) {
      warnings.push(`${abs}: ${d}-bit image in a ${depth}-bit stack; read as ${depth}-bit`);
    }
    const foreignProfile = meta.icc !== undefined && !isSrgbProfile(meta.icc);
    if (foreignProfile) profiled.push({ file: e.file, name: iccProfileName(meta.icc as Uint8Array) ?? 'unnamed' });
    if (meta.orientation !== undefined && meta.orientation > 1) rotated.push({ file: e.file, orientation: meta.orientation });
    images.push({ file: e.file, absolutePath: abs, light: e.light, line: e.line, ...(foreignProfile ? { foreignProfile } : {}) });
  }
  if (profiled.length)
    warnings.push(
      `${profiled.length} of the ${images.length} images (${profiled[0].file} first) carry the colour profile "${profiled[0].name}"; their colours are converted to sRGB as they are read (the planes hold sRGB values)`,
    );
  if (rotated.length)
    warnings.push(
      `${rotated.length} of the ${images.length} images (${rotated[0].file} first) are tagged to be shown rotated or mirrored (EXIF orientation ${rotated[0].orientation}); the dataset keeps the pixels as stored, unrotated`,
    );
  return { lpPath, images, width, height, depth, warnings };
}

/** Decoded pixels of one image: interleaved RGB, 8 or 16 bit. */
export type ImageData = Uint8Array | Uint16Array;

/**
 * Decode one image to RGB (alpha dropped, grey expanded), at the capture's bit depth:
 * a view of sharp's own buffer (16-bit: copied where sharp's buffer is not 2-aligned).
 */
export async function decodeImage(image: CaptureImage, capture: Pick<Capture, 'width' | 'height' | 'depth'>): Promise<ImageData> {
  const n = capture.width * capture.height * 3;
  try {
    if (capture.depth === 16) {
      // (sharp converts a profile to sRGB on its own only for 8-bit output)
      const read = sharp(image.absolutePath).removeAlpha();
      const { data, info } = await (image.foreignProfile ? read.withIccProfile('srgb') : read).toColourspace('rgb16').raw({ depth: 'ushort' }).toBuffer({ resolveWithObject: true });
      checkDecoded(info.width, info.height, info.channels, capture, image);
      if (data.byteOffset % 2 === 0) return new Uint16Array(data.buffer, data.byteOffset, n);
      return new Uint16Array(data.buffer.slice(data.byteOffset, data.byteOffset + n * 2));
    }
    const { data, info } = await sharp(image.absolutePath).removeAlpha().toColourspace('srgb').raw().toBuffer({ resolveWithObject: true });
    checkDecoded(info.width, info.height, info.channels, capture, image);
    return new Uint8Array(data.buffer, data.byteOffset, n);
  } catch (err) {
    if (err instanceof RtiError) throw err;
    throw new InputError(`${image.absolutePath}: cannot decode the image (${(err as Error).message.split('\n')[0]})`);
  }
}

/** Gather image i's samples (the values `lut` gives the bytes of the pixels `pixelsIdx`) into row i of an N × 3S matrix, column 3s + c. */
export function gatherImageSamples(y: SampleMatrix, i: number, s: number, img: ArrayLike<number>, lut: Float32Array, pixelsIdx: Int32Array): void {
  const row = i * 3 * s;
  for (let k = 0; k < s; k++) {
    const o = pixelsIdx[k] * 3;
    y[row + 3 * k] = lut[img[o]];
    y[row + 3 * k + 1] = lut[img[o + 1]];
    y[row + 3 * k + 2] = lut[img[o + 2]];
  }
}

function checkDecoded(w: number, h: number, channels: number, capture: Pick<Capture, 'width' | 'height'>, image: CaptureImage): void {
  if (w !== capture.width || h !== capture.height || channels !== 3)
    throw new InputError(`${image.absolutePath}: decoded to ${w}×${h}×${channels}, expected ${capture.width}×${capture.height}×3`);
}

/** Decode every image, two at a time (both cores), reporting progress. */
export async function decodeCapture(capture: Capture, onImage?: (done: number) => void, concurrency = 2): Promise<ImageData[]> {
  const out: ImageData[] = new Array(capture.images.length);
  let done = 0;
  await decodeImages(capture, concurrency, (i, data) => {
    out[i] = data;
    onImage?.(++done);
  });
  return out;
}

/**
 * Decode the images in order of start, `concurrency` at a time, handing each over as it
 * arrives. `proceed` is asked before each start (it may wait, e.g. for memory); false
 * stops. Returns how many were started (all of them, unless `proceed` stopped it).
 */
export async function decodeImages(
  capture: Capture,
  concurrency: number,
  onImage: (index: number, data: ImageData) => void | Promise<void>,
  proceed: () => boolean | Promise<boolean> = () => true,
): Promise<number> {
  return inOrder(capture.images.length, concurrency, async (i) => onImage(i, await decodeImage(capture.images[i], capture)), proceed);
}
