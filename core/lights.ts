/**
 * Light vectors and light files (.lp).
 *
 * Frame: unit vectors in the camera frame, x to the right of the image, y up
 * (towards row 0), z towards the camera (FORMAT.md). An .lp file has the image
 * count on its first line, then `filename x y z` per image.
 */
import { LightFileError, RtiError } from './errors.ts';

export type Vec3 = [number, number, number];

export interface LightEntry {
  /** File name as written in the .lp (relative to the .lp's folder). */
  file: string;
  /** Unit light vector. */
  light: Vec3;
  /** Length of the vector as written (handheld captures are not unit). */
  writtenLength: number;
  /** 1-based line number in the .lp. */
  line: number;
}

export interface LightFile {
  entries: LightEntry[];
  /** The count on the first line (may disagree with the rows). */
  declaredCount: number;
  warnings: string[];
}

/** Lights with z below this (after normalization) are rejected as below the horizon. */
export const HORIZON_TOLERANCE = 0.05;
/** Two lights closer than this (chord length between unit vectors) count as duplicates. */
export const DUPLICATE_DISTANCE = 1e-4;

function parseNumber(token: string): number {
  // Decimal commas ("0,5") appear in files written with some locales.
  const t = token.replace(',', '.');
  if (!/^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$/.test(t)) return Number.NaN;
  return Number(t);
}

/**
 * Parse an .lp file. Accepts CRLF, trailing spaces, decimal commas, blank lines,
 * file names with spaces, and non-unit vectors (normalized, with the written length kept).
 * A count that disagrees with the rows is a warning: the rows are used.
 * Backslashes in file names are folder separators (light files written on Windows).
 * Throws LightFileError naming the line for malformed numbers, zero/NaN vectors,
 * lights below the horizon, duplicates, and file names that leave the folder.
 * With `namesOnly`, each row's file is reduced to its name (its last path part,
 * whatever folders precede it): the caller looks the names up in a folder of its own,
 * as for RTIBuilder's light files, which list absolute paths.
 *
 * @example
 * const { entries, warnings } = parseLightFile(text, 'capture/dirs.lp');
 * const rtiBuilder = parseLightFile(text, 'project/assembly-files/project.lp', { namesOnly: true });
 */
export function parseLightFile(text: string, fileName: string, options: { namesOnly?: boolean } = {}): LightFile {
  const lines = text.replace(/^\uFEFF/, '').split(/\r\n|\r|\n/);
  let first = 0;
  while (first < lines.length && lines[first].trim() === '') first++;
  if (first >= lines.length) throw new LightFileError(fileName, 0, 'the file is empty; expected the image count on the first line');
  const countText = lines[first].trim();
  const declaredCount = Number(countText);
  if (!/^\d+$/.test(countText)) throw new LightFileError(fileName, first + 1, `expected the number of images on the first line but found "${countText.slice(0, 40)}"`);
  const entries: LightEntry[] = [];
  const warnings: string[] = [];
  for (let i = first + 1; i < lines.length; i++) {
    const raw = lines[i].trim();
    if (raw === '' || raw.startsWith('#')) continue;
    const lineNo = i + 1;
    const tokens = raw.split(/[\s;]+/);
    if (tokens.length < 4) throw new LightFileError(fileName, lineNo, `expected "filename x y z" but found "${raw.slice(0, 60)}"`);
    const nums = tokens.slice(-3).map(parseNumber);
    const asWritten = tokens.slice(0, -3).join(' ');
    const written = asWritten.replace(/\\/g, '/');
    for (let k = 0; k < 3; k++) {
      if (!Number.isFinite(nums[k]))
        throw new LightFileError(fileName, lineNo, `expected a number for ${'xyz'[k]} but found "${tokens[tokens.length - 3 + k]}"`);
    }
    const file = options.namesOnly ? (written.split('/').pop() ?? '') : written;
    if (options.namesOnly && (file === '' || file === '.' || file === '..'))
      throw new LightFileError(fileName, lineNo, `expected an image file name but "${asWritten}" ends in a folder`);
    if (!options.namesOnly) checkRelativePath(file, asWritten, fileName, lineNo);
    const len = Math.hypot(nums[0], nums[1], nums[2]);
    if (!(len > 1e-6)) throw new LightFileError(fileName, lineNo, `light vector of ${file} has zero length`);
    const light: Vec3 = [nums[0] / len, nums[1] / len, nums[2] / len];
    if (light[2] < -HORIZON_TOLERANCE)
      throw new LightFileError(fileName, lineNo, `light of ${file} is below the horizon (z = ${light[2].toFixed(3)} after normalizing; expected z ≥ 0)`);
    if (light[2] < 0) light[2] = 0; // on the horizon within tolerance: treat as grazing
    entries.push({ file, light, writtenLength: len, line: lineNo });
  }
  if (entries.length === 0) throw new LightFileError(fileName, first + 1, 'no light rows after the count');
  if (declaredCount !== entries.length)
    warnings.push(`${fileName}: the first line says ${declaredCount} images but ${entries.length} rows follow; using the ${entries.length} rows`);
  checkDuplicates(entries, fileName);
  const lengths = entries.map((e) => e.writtenLength);
  const minLen = Math.min(...lengths);
  const maxLen = Math.max(...lengths);
  if (maxLen - minLen > 0.02)
    warnings.push(`${fileName}: light vectors are not unit length (${minLen.toFixed(2)}–${maxLen.toFixed(2)}); normalized`);
  return { entries, declaredCount, warnings };
}

/** Rejects a file name (backslashes already made slashes) that leaves the light file's folder. */
function checkRelativePath(file: string, asWritten: string, fileName: string, line: number): void {
  if (file.startsWith('/') || /^[a-zA-Z]:/.test(file) || file.split('/').includes('..'))
    throw new LightFileError(
      fileName,
      line,
      `image "${asWritten}" points outside the folder of the light file; expected a name relative to it (or name the folder that holds the images, with the encoder's --images, to look each row up by its file name alone)`,
    );
}

function checkDuplicates(entries: LightEntry[], fileName: string): void {
  for (let i = 0; i < entries.length; i++) {
    for (let j = 0; j < i; j++) {
      const a = entries[i].light;
      const b = entries[j].light;
      const d = Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
      if (d < DUPLICATE_DISTANCE)
        throw new LightFileError(fileName, entries[i].line, `light of ${entries[i].file} duplicates line ${entries[j].line} (${entries[j].file}); remove one of them`);
      if (entries[i].file === entries[j].file)
        throw new LightFileError(fileName, entries[i].line, `image ${entries[i].file} is listed twice (also on line ${entries[j].line})`);
    }
  }
}

/** Normalize a vector; throws for zero/NaN. */
export function normalizeLight(x: number, y: number, z: number): Vec3 {
  const len = Math.hypot(x, y, z);
  if (!(len > 1e-12) || !Number.isFinite(len)) throw new RtiError(`Expected a non-zero finite light vector but received (${x}, ${y}, ${z})`);
  return [x / len, y / len, z / len];
}

/** Map a point in the unit disk (pointer position, y up) to a light on the upper hemisphere. */
export function lightFromDisk(x: number, y: number): Vec3 {
  const r = Math.hypot(x, y);
  if (r >= 1) return [x / r, y / r, 0];
  return [x, y, Math.sqrt(1 - r * r)];
}

/** Flatten lights into RELIGHT's `lights` array. */
export function flattenLights(lights: readonly Vec3[]): number[] {
  const out: number[] = [];
  for (const l of lights) out.push(l[0], l[1], l[2]);
  return out;
}

/** Split RELIGHT's flat `lights` array into vectors. */
export function unflattenLights(flat: readonly number[]): Vec3[] {
  const out: Vec3[] = [];
  for (let i = 0; i + 2 < flat.length; i += 3) out.push([flat[i], flat[i + 1], flat[i + 2]]);
  return out;
}

/** Lights evenly spread over the upper hemisphere (Fibonacci spiral), down to a minimum elevation. */
export function domeLights(count: number, minElevationDeg = 10, seedRotation = 0): Vec3[] {
  const out: Vec3[] = [];
  const zMin = Math.sin((minElevationDeg * Math.PI) / 180);
  const golden = Math.PI * (3 - Math.sqrt(5));
  for (let i = 0; i < count; i++) {
    const z = 1 - ((i + 0.5) / count) * (1 - zMin);
    const r = Math.sqrt(Math.max(0, 1 - z * z));
    const phi = i * golden + seedRotation;
    out.push([r * Math.cos(phi), r * Math.sin(phi), z]);
  }
  return out;
}

/** Median distance (chord length) from each light to its nearest neighbour. */
export function medianSpacing(lights: readonly Readonly<Vec3>[]): number {
  if (lights.length < 2) return 0;
  const d = lights.map((a, i) => {
    let best = Infinity;
    lights.forEach((b, j) => {
      if (i !== j) best = Math.min(best, Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]));
    });
    return best;
  });
  d.sort((p, q) => p - q);
  return d[Math.floor(d.length / 2)];
}

/** The pull radius is this many times the median spacing of the capture lights (the viewer pulls a rendered light to within this of its nearest capture light, core/stability.ts guardLight)… */
export const GUARD_SPACING_FACTOR = 2.5;
/** …and at least this (chord length; about 29°). */
export const GUARD_MIN_RADIUS = 0.5;

/**
 * For each light, the other lights within `radius` (chord) of it, nearest first, at most
 * as many as leave `minKept` lights to fit: the blocks of a neighbour-block
 * cross-validation, which makes each prediction an extrapolation over about `radius`.
 */
export function neighbourBlocks(lights: readonly Readonly<Vec3>[], radius: number, minKept: number): number[][] {
  const n = lights.length;
  const cap = Math.max(0, n - 1 - minKept);
  return lights.map((l, i) =>
    lights
      .map((m, j) => ({ j, d: Math.hypot(l[0] - m[0], l[1] - m[1], l[2] - m[2]) }))
      .filter((e) => e.j !== i && e.d < radius)
      .sort((x, y) => x.d - y.d)
      .slice(0, cap)
      .map((e) => e.j),
  );
}

/** Elevation in degrees of a unit light. */
export function elevationDegrees(l: Readonly<Vec3>): number {
  return (Math.asin(Math.max(-1, Math.min(1, l[2]))) * 180) / Math.PI;
}

/**
 * Degrees of elevation between a capture's lowest and highest light. A ring of lights
 * at one elevation (spread near 0) says nothing about how a pixel changes with the
 * light's elevation.
 */
export function elevationSpread(lights: readonly Readonly<Vec3>[]): number {
  if (lights.length === 0) return 0;
  const e = lights.map(elevationDegrees);
  return Math.max(...e) - Math.min(...e);
}

/**
 * Lights within this many degrees of elevation of each other form a ring: hsh 27/48 is
 * written as ptm 18 there, and ptm/lptm are never swapped for hsh 12 planes (whose third
 * term varies with elevation only: on the synthetic 20° ring leave-one-out preferred it to
 * lptm by 0.4 dB, and it was 4.0 dB worse on held-out lights; on the 45° ring the swap lost
 * 0.68 dB for ptm and 0.18 for lptm; since both fit the change with elevation a ring leaves
 * undetermined as none (core/fit.ts zonalCentring), hsh 12 was 1.0 dB under ptm on the 20°
 * ring, and on bench/rings.ts's 99 rings ptm never more than 0.31 dB under it, against
 * 0.51 before; since ptm fits it as a matte surface's brightening (zonalCentring's lift),
 * hsh 12 is 4.8–4.9 dB under ptm on the 20° rings of 16 lights, and ptm at most 0.34 under
 * hsh 12 on the 99). HSH's terms beyond the first vary with the light's elevation,
 * which a ring does not sample: ridge settles them, and leave-one-out, which only sees
 * lights on the ring, cannot tell what that does at other elevations. PTM's six terms
 * are functions of (lu, lv), which vary around the ring (all but lu² + lv², constant
 * there). In the stability study's synthetic rings of 16 lights at 20° and 45°, hsh 9
 * and 16 terms were 1.0–4.8 dB under the best lower-order basis on held-out lights at
 * 12–85° (docs/stability, before this rule); written as ptm they are at or above it. Its
 * real-capture rings (±10° of elevation) are bands (BAND_SPREAD_DEGREES).
 *
 * lptm on a ring is written as ptm 18: hsh 12 cannot stand in for it there, and on 99
 * synthetic rings (bench/rings.ts, docs/stability/rings.md: three scenes, 8, 16 and 32
 * lights at 20°–80°) ptm did 0.18–0.58 dB better than lptm on held-out lights over the
 * hemisphere in every one, while lptm was more than 0.5 dB under hsh 12 in 24 of them (at
 * 30°–40° and 70°–75°), and ptm in one (0.51); with zonalCentring, ptm 0.19–0.60 better,
 * lptm 15 times more than 0.5 under hsh 12, ptm none; with its lift, ptm 0.19–0.66 better,
 * lptm 13 times, ptm none. Leave-one-out around the ring, which compares
 * the two fairly (the same six functions of (lu, lv)), saw lptm's colour cost only near the
 * pole with 16 lights or more (0.9–3.8 dB from 70°; 0–0.3 dB below 60° and with 8 lights),
 * so it is not asked. ptm takes about 1.5–2× lptm's bytes.
 */
export const RING_SPREAD_DEGREES = 10;

/** Whether the lights form a ring (RING_SPREAD_DEGREES). */
export function isRing(lights: readonly Readonly<Vec3>[]): boolean {
  return elevationSpread(lights) < RING_SPREAD_DEGREES;
}
