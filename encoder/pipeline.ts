/**
 * From decoded images to float coefficient planes. The encoder asks for the planes
 * through `computePlanes`, handing it a fit builder; this module decides how images
 * are decoded, kept and projected (bands, workers, memory). Every run also gathers the
 * samples of a fixed set of pixels (for model choice, PCA and the fit check), so no
 * caller needs the decoded stack itself.
 */
import type { ProjectionMode } from '../core/project.ts';
import { decodeCapture, type Capture, type ImageData } from './read-stack.ts';
import { runProjection } from './parallel.ts';

export interface Fit {
  mode: ProjectionMode;
  projection: Float32Array;
  offset: Float32Array;
  outputs: number;
  /** Number of planes the fit writes. */
  planes: number;
  /** Sample value → fitting units for the projection, when it differs from the sampling LUT (e.g. linear fitting chosen after sampling). */
  lut?: Float32Array;
}

export interface PipelineOptions {
  capture: Capture;
  lut: Float32Array;
  threads: number;
  /** Pixel indices whose samples are gathered (N × 3S, column 3s + c). */
  samplePixels: Int32Array;
  onDecode?: (done: number, total: number) => void;
  onProject?: (rows: number, total: number) => void;
}

export interface PipelineResult {
  planes: Float32Array[];
  samples: Float64Array;
  fit: Fit;
}

/** Samples of the given pixels: N × (3·S) matrix, column 3s + c. */
export function gatherSamples(images: ArrayLike<number>[], lut: Float32Array, pixelsIdx: Int32Array): Float64Array {
  const n = images.length;
  const s = pixelsIdx.length;
  const y = new Float64Array(n * 3 * s);
  for (let i = 0; i < n; i++) gatherImageSamples(y, i, s, images[i], lut, pixelsIdx);
  return y;
}

function gatherImageSamples(y: Float64Array, i: number, s: number, img: ArrayLike<number>, lut: Float32Array, pixelsIdx: Int32Array): void {
  const row = i * 3 * s;
  for (let k = 0; k < s; k++) {
    const o = pixelsIdx[k] * 3;
    y[row + 3 * k] = lut[img[o]];
    y[row + 3 * k + 1] = lut[img[o + 1]];
    y[row + 3 * k + 2] = lut[img[o + 2]];
  }
}

/**
 * Decode, fit and project. `buildFit` receives the gathered samples (it may ignore
 * them: ptm/hsh fits depend on the lights only).
 */
export async function computePlanes(options: PipelineOptions, buildFit: (samples: Float64Array) => Fit | Promise<Fit>): Promise<PipelineResult> {
  const { capture, lut } = options;
  const n = capture.images.length;
  const images: ImageData[] = await decodeCapture(capture, (done) => options.onDecode?.(done, n));
  const samples = gatherSamples(images, lut, options.samplePixels);
  const fit = await buildFit(samples);
  const pixels = capture.width * capture.height;
  const planes = Array.from({ length: fit.planes }, () => new Float32Array(new SharedArrayBuffer(pixels * 4)));
  await runProjection(
    { mode: fit.mode, images, lut: fit.lut ?? lut, width: capture.width, projection: fit.projection, offset: fit.offset, outputs: fit.outputs, planes },
    capture.height,
    options.threads,
    (rows) => options.onProject?.(rows, capture.height),
  );
  return { planes, samples, fit };
}
