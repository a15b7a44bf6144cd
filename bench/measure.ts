/**
 * One benchmark run: decode floor, encode (time and peak memory), held-out score.
 * Peak memory is the process's resident-set high-water mark (Linux VmHWM) over the
 * encode alone: it is reset through /proc/self/clear_refs right before the encode and
 * read right after, so it includes the bench's own baseline and the encoder's worker
 * threads (same process). Where /proc is not writable, the lifetime peak
 * process.resourceUsage().maxRSS is reported instead (memorySource says which).
 */
import { readFileSync, writeFileSync } from 'node:fs';
import path from 'node:path';
import sharp from 'sharp';
import v8 from 'node:v8';
import vm from 'node:vm';
import { encodeStack, type EncodeResult } from '../encoder/encode.ts';
import { loadDataset, readPhoto, scoreDataset, type LoadedDataset, type Score } from '../encoder/evaluate.ts';
import { decodeCapture, readCapture } from '../encoder/read-stack.ts';
import { estimateCapture } from '../encoder/estimate.ts';
import { renderImage, toBytes } from '../core/render.ts';
import type { BenchConfig } from './grid.ts';
import type { BenchDataset } from './datasets.ts';

v8.setFlagsFromString('--expose-gc');
const collectGarbage = vm.runInNewContext('gc') as () => void;

export type MemorySource = 'VmHWM' | 'maxRSS';

function resetPeakMemory(): MemorySource {
  try {
    writeFileSync('/proc/self/clear_refs', '5');
    return 'VmHWM';
  } catch {
    return 'maxRSS';
  }
}

function peakMemoryMb(source: MemorySource): number {
  if (source === 'VmHWM') {
    const m = /VmHWM:\s+(\d+)\s+kB/.exec(readFileSync('/proc/self/status', 'utf8'));
    if (m) return Number(m[1]) / 1024;
  }
  return process.resourceUsage().maxRSS / 1024;
}

export interface RunMeasurement {
  result: EncodeResult;
  score: Score;
  /** The encoder's estimate of the held-out PSNR (encoder/estimate.ts), null where too few lights to cross-validate. */
  estimatedPsnr: number | null;
  /** Seconds to decode the training images (decodeCapture, 2 at a time): the faster of a decode right before and right after the encode. */
  decodeSeconds: number;
  peakRssMb: number;
  memorySource: MemorySource;
  /** Bytes of info.json and plane_0.jpg (what the viewer needs for its first image). */
  firstPlaneBytes: number;
}

async function timeDecode(lp: string): Promise<number> {
  const capture = await readCapture(lp);
  const t = performance.now();
  await decodeCapture(capture, undefined, 2);
  return (performance.now() - t) / 1000;
}

/** Encode `dataset` with `config` into `output` and score it on the held-out lights. */
export async function measureRun(dataset: BenchDataset, config: BenchConfig, output: string): Promise<RunMeasurement> {
  collectGarbage();
  const before = await timeDecode(dataset.lp);
  collectGarbage();
  const memorySource = resetPeakMemory();
  const result = await encodeStack({
    input: dataset.lp,
    output,
    force: true,
    basis: config.basis,
    planes: config.planes,
    quality: config.quality,
    resolution: config.resolution,
    colorProfile: config.profile,
    // the grid measures each configuration as asked, not the lower-order basis the guard may prefer
    exactBasis: true,
  });
  const peakRssMb = peakMemoryMb(memorySource);
  const after = await timeDecode(dataset.lp);
  const loaded = await loadDataset(output);
  const score = await scoreDataset(loaded, dataset.heldOut, true);
  // the encoder's own held-out estimate of this configuration (tiles, folds over the
  // training lights), to compare with the score on the held-out photos
  const estimate = await estimateCapture(dataset.lp, {
    basis: config.basis,
    planes: config.planes,
    quality: config.quality,
    resolution: config.resolution ?? 16,
    colorProfile: result.colorProfile,
  }).catch((e: Error) => {
    // reported, not hidden: an empty estimate column once hid an estimator crash
    console.warn(`${dataset.lp} ${config.basis} ${config.planes}: no estimate (${e.message})`);
    return undefined;
  });
  const { statSync } = await import('node:fs');
  const firstPlaneBytes = statSync(path.join(output, 'info.json')).size + statSync(path.join(output, 'plane_0.jpg')).size;
  return { result, score, estimatedPsnr: estimate?.psnr ?? null, decodeSeconds: Math.min(before, after), peakRssMb, memorySource, firstPlaneBytes };
}

const ERROR_GAIN = 4;
// inferno colour map, 5 stops (matplotlib)
const STOPS: [number, number, number][] = [
  [0, 0, 4],
  [87, 16, 110],
  [188, 55, 84],
  [249, 142, 9],
  [252, 255, 164],
];

function heat(v: number, out: Uint8Array, o: number): void {
  const t = Math.min(1, Math.max(0, v)) * (STOPS.length - 1);
  const i = Math.min(STOPS.length - 2, Math.floor(t));
  const f = t - i;
  for (let c = 0; c < 3; c++) out[o + c] = Math.round(STOPS[i][c] + f * (STOPS[i + 1][c] - STOPS[i][c]));
}

/**
 * Per-pixel error map of a dataset on the held-out lights: absolute error of the CPU
 * reference rendering against the photo, in 8-bit display units, averaged over lights
 * and channels, ×4, as an inferno heat map (black 0, white ≥ 64/255). Returns the mean
 * absolute error.
 */
export async function writeErrorMap(datasetDir: string, dataset: BenchDataset, file: string): Promise<number> {
  const loaded: LoadedDataset = await loadDataset(datasetDir);
  const { width, height } = loaded.model.info;
  const pixels = width * height;
  const sum = new Float64Array(pixels);
  for (const h of dataset.heldOut) {
    const truth = await readPhoto(h.path);
    const rendered = toBytes(renderImage(loaded.model, loaded.planes, h.light));
    for (let p = 0; p < pixels; p++)
      sum[p] += Math.abs(rendered[3 * p] - truth[3 * p]) + Math.abs(rendered[3 * p + 1] - truth[3 * p + 1]) + Math.abs(rendered[3 * p + 2] - truth[3 * p + 2]);
  }
  const rgb = new Uint8Array(pixels * 3);
  let total = 0;
  const norm = 3 * dataset.heldOut.length;
  for (let p = 0; p < pixels; p++) {
    const e = sum[p] / norm;
    total += e;
    heat((e * ERROR_GAIN) / 255, rgb, 3 * p);
  }
  await sharp(rgb, { raw: { width, height, channels: 3 } }).png({ palette: true, colours: 64, compressionLevel: 9 }).toFile(file);
  return total / pixels;
}
