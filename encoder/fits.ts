/**
 * Building a model from samples: the fit (projection matrices) for each basis, the
 * dataset's info.json skeleton, the quantization of coefficient planes and their JPEG
 * files. Shared by the encoder (whole image) and the estimator (tiles, held-out folds).
 */
import sharp from 'sharp';
import type { RtiInfo } from '../core/format.ts';
import { flattenLights, type Vec3 } from '../core/lights.ts';
import { SRGB_TO_LINEAR_8BIT, srgbToLinear } from '../core/color.ts';
import {
  alignComponentsToJpeg,
  chooseKernel,
  designMatrix,
  gridPrincipalComponents,
  gridResampling,
  pcaProjection,
  quantizeBasis,
  ridgeProjection,
  type KernelChoice,
} from '../core/fit.ts';
import { quantileRange, quantizeValue, rangeToScaleBias } from '../core/quantize.ts';
import { createRandom } from '../core/synthetic.ts';
import type { Fit } from './pipeline.ts';
import type { BasisName } from './options.ts';

const SAMPLE_PIXELS_KERNEL = 4000;
const RIDGE = 1e-6;

/** Sample value → fitting units. */
export function makeLut(depth: 8 | 16, profile: 'sRGB' | 'RGB'): Float32Array {
  if (depth === 8) {
    if (profile === 'RGB') return SRGB_TO_LINEAR_8BIT.slice();
    const t = new Float32Array(256);
    for (let i = 0; i < 256; i++) t[i] = i / 255;
    return t;
  }
  const t = new Float32Array(65536);
  for (let i = 0; i < 65536; i++) t[i] = profile === 'RGB' ? srgbToLinear(i / 65535) : i / 65535;
  return t;
}

export interface PcaFit extends Fit {
  basisBytes: Uint8Array;
  range: number[];
  kernel: KernelChoice;
}

/** Deterministic sample of pixel indices. */
export function samplePixels(pixels: number, count: number, seed = 7): Int32Array {
  const n = Math.min(pixels, count);
  const out = new Int32Array(n);
  if (n === pixels) {
    for (let i = 0; i < n; i++) out[i] = i;
    return out;
  }
  const random = createRandom(seed);
  const step = pixels / n;
  for (let i = 0; i < n; i++) out[i] = Math.min(pixels - 1, Math.floor((i + random()) * step));
  return out;
}

export function buildTermFit(basis: BasisName, planes: number, lights: Vec3[]): Fit {
  const n = lights.length;
  const terms = basis === 'hsh' ? planes / 3 : 6;
  const a = designMatrix(lights, basis === 'hsh' ? 'hsh' : 'ptm', terms);
  const p = ridgeProjection(a, n, terms, RIDGE);
  return { mode: basis === 'lptm' ? 'lrgb' : 'separable', projection: Float32Array.from(p), offset: new Float32Array(0), outputs: terms, planes };
}

/** Every `step`-th column pixel of an N × 3S sample matrix. */
function subsampleColumns(y: Float64Array, n: number, s: number, count: number): { y: Float64Array; s: number } {
  const step = Math.max(1, Math.floor(s / count));
  const k = Math.ceil(s / step);
  const out = new Float64Array(n * 3 * k);
  for (let i = 0; i < n; i++)
    for (let j = 0; j < k; j++) for (let c = 0; c < 3; c++) out[i * 3 * k + 3 * j + c] = y[i * 3 * s + 3 * j * step + c];
  return { y: out, s: k };
}

export function buildPcaFit(planes: number, resolution: number, lights: Vec3[], y: Float64Array, s: number): PcaFit {
  const n = lights.length;
  const sub = subsampleColumns(y, n, s, SAMPLE_PIXELS_KERNEL);
  const kernel = chooseKernel(lights, resolution, sub.y, 3 * sub.s);
  const w = gridResampling(lights, resolution, kernel); // D × N
  const d = resolution * resolution;
  const pca = gridPrincipalComponents(w, d, n, y, s, planes);
  const quantized = quantizeBasis(alignComponentsToJpeg(pca, 3 * d), 3 * d);
  const { projection, offset } = pcaProjection(quantized, w, d, n);
  return {
    mode: 'joint',
    projection: Float32Array.from(projection),
    offset: Float32Array.from(offset),
    outputs: planes,
    planes,
    basisBytes: quantized.bytes,
    range: quantized.range.map(round),
    kernel,
  };
}

export function round(v: number): number {
  return Number(v.toPrecision(4));
}

export interface DatasetDescription {
  width: number;
  height: number;
  basis: BasisName;
  planes: number;
  quality: number;
  resolution: number;
  colorProfile: 'sRGB' | 'RGB';
  lights: Vec3[];
  pca?: PcaFit;
}

/** info.json of a dataset before its planes are quantized (scale/bias filled by quantizePlanes). */
export function datasetInfo(d: DatasetDescription): RtiInfo {
  const info: RtiInfo = {
    width: d.width,
    height: d.height,
    format: 'jpg',
    type: d.basis === 'pca' ? 'bilinear' : d.basis === 'lptm' ? 'ptm' : d.basis,
    colorspace: d.basis === 'pca' ? 'mrgb' : d.basis === 'lptm' ? 'lrgb' : 'rgb',
    nplanes: d.planes,
    quality: d.quality,
    colorprofile: d.colorProfile,
    lights: flattenLights(d.lights).map((v) => Number(v.toFixed(6))),
    materials: [{ scale: [], bias: [] }],
  };
  if (d.basis === 'pca') {
    if (!d.pca) throw new Error('datasetInfo: a pca dataset needs its fit');
    info.resolution = d.resolution;
    info.basis = Array.from(d.pca.basisBytes);
    info.materials[0].range = d.pca.range;
  }
  return info;
}

/**
 * Quantize float coefficient planes to bytes, filling info.materials[0].scale/bias.
 * With `shared`, every plane gets the same step (the widest plane's quantile range),
 * centred on its own range: equal error per plane, so low-variance planes become
 * low-contrast images that JPEG stores almost for free. lrgb albedo planes keep
 * scale 1, bias 0 (FORMAT.md).
 */
export function quantizePlanes(planeData: Float32Array[], info: RtiInfo, shared: boolean): { bytes: Uint8Array[] } {
  const fixed = (p: number): boolean => info.colorspace === 'lrgb' && p < 3;
  const ranges = planeData.map((plane, p) => (fixed(p) ? { min: 0, max: 1 } : quantileRange(plane)));
  const step = Math.max(...ranges.map((r, p) => (fixed(p) ? 0 : r.max - r.min)));
  info.materials[0].scale = [];
  info.materials[0].bias = [];
  const bytes = planeData.map((plane, p) => {
    let range = ranges[p];
    if (shared && !fixed(p)) {
      const mid = (range.min + range.max) / 2;
      range = { min: mid - step / 2, max: mid + step / 2 };
    }
    const { scale, bias } = rangeToScaleBias(range);
    info.materials[0].scale.push(scale);
    info.materials[0].bias.push(bias);
    const out = new Uint8Array(plane.length);
    for (let i = 0; i < plane.length; i++) out[i] = quantizeValue(plane[i], scale, bias);
    return out;
  });
  return { bytes };
}

/** JPEG files (4:4:4) of byte planes, three planes per file as R, G, B. */
export async function encodePlaneFiles(bytes: Uint8Array[], width: number, height: number, quality: number, mozjpeg: boolean): Promise<Buffer[]> {
  const pixels = width * height;
  const files = Math.ceil(bytes.length / 3);
  const out: Buffer[] = [];
  for (let j = 0; j < files; j++) {
    const rgb = new Uint8Array(pixels * 3);
    for (let c = 0; c < 3; c++) {
      const src = bytes[3 * j + c];
      if (!src) continue;
      for (let i = 0; i < pixels; i++) rgb[3 * i + c] = src[i];
    }
    out.push(await sharp(rgb, { raw: { width, height, channels: 3 } }).jpeg({ quality, chromaSubsampling: '4:4:4', mozjpeg }).toBuffer());
  }
  return out;
}
