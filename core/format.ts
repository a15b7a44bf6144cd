/**
 * The RELIGHT / OpenLIME web format: types, parsing and validation of info.json.
 * See ../shared/FORMAT.md. Field names and meanings are RELIGHT's; fields we add
 * are new names (`rti` block), never new meanings for theirs.
 */
import { FormatError, describeValue } from './errors.ts';

export type RtiType = 'ptm' | 'hsh' | 'rbf' | 'bilinear';
export type RtiColorspace = 'rgb' | 'lrgb' | 'mrgb' | 'mycc';
export type ColorProfile = 'sRGB' | 'RGB' | 'P3';

export interface RtiMaterial {
  scale: number[];
  bias: number[];
  range?: number[];
}

/** What our encoder adds; RELIGHT and OpenLIME ignore it. */
export interface RtiExtension {
  encoder?: string;
  /** Held-out PSNR (dB) measured or estimated at encode time. */
  fitPsnr?: number;
  estimatedPsnr?: number;
  /** HSH: highest polar angle (radians) the viewer evaluates; lights beyond are clamped. */
  maxTheta?: number;
  /** Free-form notes (warnings the encoder emitted). */
  warnings?: string[];
  /** How the plane files are stored (absent: one image each). */
  layout?: PlaneLayout;
  [key: string]: unknown;
}

/** How plane files are stored: one image each (plane_k.jpg), or Deep Zoom pyramids (plane_k.dzi + plane_k_files/: core/deepzoom.ts). */
export type PlaneLayout = 'image' | 'deepzoom';
export const PLANE_LAYOUTS: readonly PlaneLayout[] = ['image', 'deepzoom'];

export interface RtiInfo {
  width: number;
  height: number;
  format: string;
  type: RtiType;
  colorspace: RtiColorspace;
  nplanes: number;
  yccplanes?: [number, number, number];
  resolution?: number;
  sigma?: number;
  lights?: number[];
  quality?: number;
  colorprofile?: ColorProfile;
  /** PCA basis bytes (0–255). Absent for ptm/hsh; for old RELIGHT folders it comes from materials.bin. */
  basis?: number[];
  materials: RtiMaterial[];
  rti?: RtiExtension;
}

const TYPES: readonly RtiType[] = ['ptm', 'hsh', 'rbf', 'bilinear'];
const COLORSPACES: readonly RtiColorspace[] = ['rgb', 'lrgb', 'mrgb', 'mycc'];
const PROFILES: readonly ColorProfile[] = ['sRGB', 'RGB', 'P3'];

/** Number of coefficient planes per term layout; returns an error message or null. */
export function expectedPlanes(type: RtiType, colorspace: RtiColorspace, nplanes: number): string | null {
  if (type === 'ptm' && colorspace === 'rgb' && nplanes !== 18) return 'ptm/rgb needs 18 planes';
  if (type === 'ptm' && colorspace === 'lrgb' && nplanes !== 9) return 'ptm/lrgb needs 9 planes';
  if (type === 'hsh' && colorspace === 'rgb' && ![3, 12, 27, 48].includes(nplanes)) return 'hsh/rgb needs 3, 12, 27 or 48 planes';
  if (type === 'hsh' && colorspace === 'lrgb' && ![7, 12].includes(nplanes)) return 'hsh/lrgb needs 7 or 12 planes';
  return null;
}

/** Number of JPEG files a dataset has: one per 3 coefficient planes. */
export function planeFileCount(nplanes: number): number {
  return Math.ceil(nplanes / 3);
}

function isRecord(v: unknown): v is Record<string, unknown> {
  return typeof v === 'object' && v !== null && !Array.isArray(v);
}

class Checker {
  constructor(private readonly source: string | undefined) {}
  fail(path: string, message: string): never {
    throw new FormatError(path, message, this.source);
  }
  integer(obj: Record<string, unknown>, key: string, min: number, max = Number.MAX_SAFE_INTEGER): number {
    const v = obj[key];
    if (typeof v !== 'number' || !Number.isInteger(v) || v < min || v > max)
      this.fail(key, `expected an integer from ${min} to ${max === Number.MAX_SAFE_INTEGER ? '∞' : max} but found ${describeValue(v)}`);
    return v;
  }
  positive(obj: Record<string, unknown>, key: string): number {
    const v = obj[key];
    if (typeof v !== 'number' || !Number.isFinite(v) || v <= 0) this.fail(key, `expected a positive number but found ${describeValue(v)}`);
    return v;
  }
  oneOf<T extends string>(obj: Record<string, unknown>, key: string, allowed: readonly T[]): T {
    const v = obj[key];
    if (typeof v !== 'string' || !allowed.includes(v as T))
      this.fail(key, `expected one of ${allowed.map((a) => `"${a}"`).join(', ')} but found ${describeValue(v)}`);
    return v as T;
  }
  numbers(v: unknown, path: string, length?: number, min = -Infinity, max = Infinity): number[] {
    if (!Array.isArray(v)) this.fail(path, `expected an array of numbers but found ${describeValue(v)}`);
    if (length !== undefined && v.length !== length) this.fail(path, `expected ${length} numbers but found ${v.length}`);
    for (let i = 0; i < v.length; i++) {
      const x = v[i];
      if (typeof x !== 'number' || !Number.isFinite(x) || x < min || x > max)
        this.fail(`${path}[${i}]`, `expected a finite number${min > -Infinity ? ` from ${min} to ${max}` : ''} but found ${describeValue(x)}`);
    }
    return v as number[];
  }
}

/**
 * Parse and validate an info.json object (already JSON-parsed, or a string).
 * Throws FormatError naming the JSON path of the first bad field.
 *
 * @example
 * const info = parseInfo(await (await fetch('coin/info.json')).text(), 'coin/info.json');
 */
export function parseInfo(input: unknown, source?: string): RtiInfo {
  const c = new Checker(source);
  let json = input;
  if (typeof input === 'string') {
    try {
      json = JSON.parse(input);
    } catch (e) {
      throw new FormatError('(root)', `not valid JSON (${(e as Error).message})`, source);
    }
  }
  if (!isRecord(json)) c.fail('(root)', `expected a JSON object but found ${describeValue(json)}`);
  const j = json as Record<string, unknown>;
  const width = c.integer(j, 'width', 1, 1 << 20);
  const height = c.integer(j, 'height', 1, 1 << 20);
  const format = j.format === undefined ? 'jpg' : j.format;
  if (typeof format !== 'string' || !['jpg', 'jpeg', 'png'].includes(format)) c.fail('format', `expected "jpg" or "png" but found ${describeValue(format)}`);
  const type = c.oneOf(j, 'type', TYPES);
  const colorspace = c.oneOf(j, 'colorspace', COLORSPACES);
  let nplanes: number;
  let yccplanes: [number, number, number] | undefined;
  if (colorspace === 'mycc') {
    const y = c.numbers(j.yccplanes, 'yccplanes', 3, 0, 1000);
    if (!y.every(Number.isInteger)) c.fail('yccplanes', 'expected three integers');
    yccplanes = [y[0], y[1], y[2]];
    nplanes = y[0] + y[1] + y[2];
  } else {
    nplanes = c.integer(j, 'nplanes', 1, 300);
  }
  const planeError = expectedPlanes(type, colorspace, nplanes);
  if (planeError) c.fail('nplanes', `${planeError} but found ${nplanes}`);
  if ((type === 'rbf' || type === 'bilinear') && colorspace !== 'mrgb' && colorspace !== 'mycc')
    c.fail('colorspace', `type "${type}" needs colorspace "mrgb" or "mycc" but found "${colorspace}"`);
  if ((type === 'ptm' || type === 'hsh') && colorspace !== 'rgb' && colorspace !== 'lrgb')
    c.fail('colorspace', `type "${type}" needs colorspace "rgb" or "lrgb" but found "${colorspace}"`);

  const info: RtiInfo = { width, height, format: format as string, type, colorspace, nplanes, materials: [] };
  if (yccplanes) info.yccplanes = yccplanes;
  if (j.quality !== undefined) info.quality = c.integer(j, 'quality', 0, 100);
  if (j.colorprofile !== undefined) info.colorprofile = c.oneOf(j, 'colorprofile', PROFILES);
  if (j.sigma !== undefined) info.sigma = c.positive(j, 'sigma');
  if (j.lights !== undefined) {
    const lights = c.numbers(j.lights, 'lights');
    if (lights.length % 3 !== 0) c.fail('lights', `expected a multiple of 3 numbers (x, y, z per light) but found ${lights.length}`);
    info.lights = lights;
  }
  if (type === 'bilinear') info.resolution = c.integer(j, 'resolution', 2, 64);
  else if (j.resolution !== undefined && typeof j.resolution === 'number') info.resolution = j.resolution;
  if (type === 'rbf') {
    if (!info.lights || info.lights.length === 0) c.fail('lights', 'type "rbf" needs the capture lights');
    if (info.sigma === undefined) c.fail('sigma', 'type "rbf" needs a positive sigma');
  }

  if (!Array.isArray(j.materials) || j.materials.length < 1)
    c.fail('materials', `expected an array with one object but found ${describeValue(j.materials)}`);
  const m0 = (j.materials as unknown[])[0];
  if (!isRecord(m0)) c.fail('materials[0]', `expected an object but found ${describeValue(m0)}`);
  const m = m0 as Record<string, unknown>;
  const material: RtiMaterial = {
    scale: c.numbers(m.scale, 'materials[0].scale', nplanes),
    bias: c.numbers(m.bias, 'materials[0].bias', nplanes),
  };
  if (m.range !== undefined) material.range = c.numbers(m.range, 'materials[0].range', nplanes);
  if ((type === 'rbf' || type === 'bilinear') && !material.range) c.fail('materials[0].range', `type "${type}" needs range[${nplanes}]`);
  info.materials = [material];

  if (j.basis !== undefined) {
    info.basis = c.numbers(j.basis, 'basis', undefined, 0, 255);
    checkBasisLength(info, info.basis.length, c);
  }
  if (isRecord(j.rti)) info.rti = j.rti as RtiExtension;
  return info;
}

/** Number of light samples (grid nodes or capture lights) a PCA basis is defined on. */
export function basisSampleCount(info: RtiInfo): number {
  if (info.type === 'bilinear') return (info.resolution ?? 8) ** 2;
  if (info.type === 'rbf') return (info.lights?.length ?? 0) / 3;
  return 0;
}

/** Expected number of bytes of a PCA basis (info.basis or materials.bin). */
export function expectedBasisLength(info: RtiInfo): number {
  const d = basisSampleCount(info);
  if (info.colorspace === 'mycc') {
    // mycc: every Y/Co/Cg component is an RGB-free scalar per sample? RELIGHT stores (nplanes+1)·D·3 bytes either way.
    return (info.nplanes + 1) * d * 3;
  }
  return (info.nplanes + 1) * d * 3;
}

function checkBasisLength(info: RtiInfo, length: number, c: Checker): void {
  if (info.type !== 'rbf' && info.type !== 'bilinear') return;
  const expected = expectedBasisLength(info);
  if (length !== expected) c.fail('basis', `expected ${expected} bytes ((nplanes + 1) × ${basisSampleCount(info)} samples × 3) but found ${length}`);
}

/** Attach a basis read from an old RELIGHT `materials.bin` file, validating its size. */
export function attachBasis(info: RtiInfo, bytes: Uint8Array, source = 'materials.bin'): RtiInfo {
  const expected = expectedBasisLength(info);
  if (bytes.length !== expected) throw new FormatError('basis', `expected ${expected} bytes but found ${bytes.length}`, source);
  return { ...info, basis: Array.from(bytes) };
}

/** True when the dataset needs a PCA basis (from info.basis or materials.bin). */
export function needsBasis(info: RtiInfo): boolean {
  return info.type === 'rbf' || info.type === 'bilinear';
}

/** Serialize info.json the way RELIGHT lays it out (our extension last). */
export function stringifyInfo(info: RtiInfo): string {
  const ordered: Record<string, unknown> = {
    width: info.width,
    height: info.height,
    format: info.format,
    type: info.type,
    colorspace: info.colorspace,
    nplanes: info.nplanes,
  };
  for (const key of ['yccplanes', 'resolution', 'sigma', 'quality', 'colorprofile', 'lights', 'basis', 'materials', 'rti'] as const) {
    if (info[key] !== undefined) ordered[key] = info[key];
  }
  // One field per line, arrays on one line: the basis alone is thousands of numbers, and
  // one number per line would double the file.
  const compact = (v: unknown): string =>
    JSON.stringify(v, (_k, x) => (typeof x === 'number' && !Number.isInteger(x) ? Number(x.toPrecision(7)) : x));
  const lines = Object.entries(ordered).map(([k, v]) => `  ${JSON.stringify(k)}: ${compact(v)}`);
  return `{\n${lines.join(',\n')}\n}\n`;
}
