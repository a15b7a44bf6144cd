/**
 * The encoder library: an image stack and its light file in, a RELIGHT-compatible
 * dataset (info.json + plane_N.jpg) out. The CLI is a thin layer over `encodeStack`.
 */
import { promises as fs } from 'node:fs';
import path from 'node:path';
import { expectationError, RtiError } from '../core/errors.ts';
import { planeFileCount, stringifyInfo, type PlaneLayout, type RtiInfo } from '../core/format.ts';
import type { Vec3 } from '../core/lights.ts';
import { AUTO_TILES, encoderSample, PROFILE_TILES, SAMPLE_PIXELS, TERM_SAMPLE_PIXELS, tileMosaicPixels } from './estimate.ts';
import { EstimatorPool } from './estimate-pool.ts';
import { checkTarget, overBudget, type AutoChoice } from './auto.ts';
import { FitPlan, type ProfileEstimate } from './fit-plan.ts';
import { createModel, computeRenderWeights } from '../core/model.ts';
import { shadedPsnr } from '../core/render.ts';
import { readCapture } from './read-stack.ts';
import { defaultThreads, projectsInParallel } from './parallel.ts';
import { computePlanes, sampleStack, settledFit } from './pipeline.ts';
import { checkBasis, checkInteger, checkLayout, checkPlanes, defaultPlanes, DEFAULTS, type BasisName } from './options.ts';
import { planesToDeepZoom } from './deepzoom.ts';
import { designCondition, FRAGILE_LIGHTS_PER_TERM, lightWarnings } from '../core/stability.ts';
import { designMatrix, type SampleMatrix } from '../core/fit.ts';
import type { Fit } from './pipeline.ts';
import { expandFileQualities, planeQuantization, writePlaneFiles, writeSpilledPlaneFiles, type FileQualities, type PlaneQuantization } from './write-planes.ts';
import type { CodedFiles } from '../core/quantize.ts';
import type { LentThreads } from './jpeg-stack.ts';
import type { SpilledPlanes } from './spill.ts';
import { fixedTermFit, ILL_CONDITIONED, datasetInfo, layoutGuarded, makeLut, round, termsOf } from './fits.ts';
import { trackUnfinished } from './unfinished.ts';

export interface Progress {
  /** sample: a first pass over a large stack whose fit needs the samples (each image decoded and dropped). */
  stage: 'read' | 'sample' | 'decode' | 'estimate' | 'fit' | 'project' | 'write' | 'check';
  done: number;
  total: number;
}

export interface EncodeOptions {
  /** An .lp file, or a folder holding one, with its images. */
  input: string;
  /** Output dataset folder (must not exist unless `force`). */
  output: string;
  /** A basis, or "auto" with one of targetPsnr / maxBytes / maxBpp. */
  basis?: BasisName | 'auto';
  /** --basis auto: smallest dataset estimated to reach this held-out PSNR (dB). */
  targetPsnr?: number;
  /** --basis auto: most accurate dataset estimated to fit this many bytes. */
  maxBytes?: number;
  /** --basis auto: most accurate dataset estimated to fit this many bytes per pixel. */
  maxBpp?: number;
  /** Coefficient planes, counted as info.json's nplanes. */
  planes?: number;
  /** JPEG quality 1–100. */
  quality?: number;
  /**
   * JPEG quality per plane file (plane_0.jpg, plane_1.jpg, …; the last entry applies to the
   * remaining files), each 1–100; overrides `quality`. [90, 80] stores the strongest pca
   * components at 90 and the rest at 80 (issue #6). Recorded as info.json rti.fileQualities.
   */
  fileQualities?: number[];
  /** Octahedral grid side for pca (2–32). */
  resolution?: number;
  /**
   * Fit on display values ("sRGB"), linearized values ("RGB"), or "auto" (default): the
   * one the held-out estimate on image tiles prefers (linear must win by 0.3 dB).
   */
  colorProfile?: 'sRGB' | 'RGB' | 'auto';
  force?: boolean;
  /**
   * ptm/lptm/hsh: write the basis asked for even where leave-one-out over the lights says
   * a lower-order basis of the other family is better by 0.5 dB (default: write that one,
   * with a warning).
   */
  exactBasis?: boolean;
  skipMissing?: boolean;
  /**
   * The folder that holds the images: each .lp row's image is looked up there by its file
   * name alone, whatever path the .lp gives (RTIBuilder's list absolute Windows paths).
   * Default: names relative to the .lp's folder.
   */
  images?: string;
  /** 0-based rows of the .lp to leave out (held-out lights for evaluation). */
  exclude?: readonly number[];
  /** Smaller JPEGs with mozjpeg's trellis quantization (about 10× slower to write). */
  mozjpeg?: boolean;
  /**
   * "deepzoom": each plane file as a Deep Zoom pyramid (plane_k.dzi + plane_k_files/, levels
   * numbered as RELIGHT does) for large captures in OpenLIME; default "image" (plane_k.jpg).
   */
  layout?: PlaneLayout;
  /** Deep Zoom tile size (default DEEPZOOM_TILE, 256; for tests). */
  deepZoomTile?: number;
  /** One quantization step for all planes (default true) instead of a range per plane. */
  sharedScale?: boolean;
  /** ptm/hsh: stream stacks larger than this many decoded bytes (default: streamsStack's memory model). */
  streamAboveBytes?: number;
  /** Streaming: the most float-plane bytes one pass over the stack holds, more streaming in passes (default: what the memory bar leaves, passBudget, beside two groups of images; for tests). */
  passPlaneBytes?: number;
  /** Images of at least this many pixels are decoded and projected on worker threads (default about 4 megapixels: encoder/parallel.ts INLINE_PIXELS; for tests). */
  parallelFromPixels?: number;
  /** Large baseline JPEG stacks: project the DCT coefficients without decoding to pixels (default true unless RTI_JPEG=pixels; false: decode with sharp). */
  jpegCoefficients?: boolean;
  /** Plane files of at least this many pixels are encoded on worker threads (default 4 megapixels: write-planes.ts ENCODE_WORKER_PIXELS; for tests). */
  encodeWorkersFrom?: number;
  /** ptm and hsh projected on coefficients: hold the planes as 16-bit codes where they serve (pipeline.ts separableCodes; default true unless RTI_PLANES=float). */
  planeCodes?: boolean;
  /** Worker threads (default: all cores). */
  threads?: number;
  onProgress?: (p: Progress) => void;
  onWarning?: (message: string) => void;
}

export interface EncodeResult {
  output: string;
  info: RtiInfo;
  basis: BasisName;
  planes: number;
  /** JPEG quality (with fileQualities: the last file's). */
  quality: number;
  /** JPEG quality of each plane file, where not all files share `quality`. */
  fileQualities?: number[];
  resolution?: number;
  colorProfile: 'sRGB' | 'RGB';
  width: number;
  height: number;
  lights: number;
  /** Total bytes of info.json and the planes. */
  bytes: number;
  /** How the plane files were written (EncodeOptions.layout). */
  layout: PlaneLayout;
  bpp: number;
  seconds: number;
  /** PSNR (dB) of the written dataset at the training lights, on a pixel sample. */
  fitPsnr: number;
  /** pca: leave-one-out PSNR of the resampling alone (dB). */
  looPsnr?: number;
  /** Held-out PSNR (dB) estimated by cross-validation over lights on tiles, full pipeline. */
  estimatedPsnr?: number;
  /** The estimates behind the colour-profile choice (of the configuration asked for: with --basis auto, the one before the walk). */
  estimates?: ProfileEstimate[];
  /** --basis auto: the candidates measured, the Pareto front and the choice. */
  auto?: AutoChoice;
  warnings: string[];
}

/** ptm/hsh stacks larger than this (decoded) always stream instead of being held whole. */
const STREAM_STACK_BYTES = 1 << 30;

/**
 * Stacks and planes up to this size are always held whole: the small real captures, where
 * the fixed costs dominate, peaked 40–100 MB under the bar held whole (docs/encode-speed.md),
 * and held whole, a linear profile or another basis chosen after the samples is a second
 * projection, not a second decode (hsh 48 on realrti item1 and item11, 95 and 107 MB, would
 * otherwise stream by the margin below).
 */
const ALWAYS_HOLD_BYTES = 128e6;
/** Run to run, held-whole peaks moved by up to 45 MB (1024² × 60 ptm: 474 and 519 MB). */
const HOLD_MARGIN_BYTES = 60e6;

/**
 * Whether a ptm/hsh stack streams rather than being held whole. Held whole, an encode's
 * peak is about the stack and its float planes, plus 200 MB and a fifth of both (sharp's
 * buffers in flight, the plane files being written and read back, the samples and the
 * profile estimate): measured 474–519 and 563 MB for ptm and hsh 27 on a 1024² × 60 stack,
 * 1456 and 1623 MB on 2048² × 60, 290 and 298–302 on realrti item11, where this model says
 * 517, 562, 1468, 1650, 282 and 298. A stack is held whole only where the model stays
 * HOLD_MARGIN_BYTES under issue #2's memory bar (1.3 × the stack + 300 MB), or where stack and
 * planes are small (ALWAYS_HOLD_BYTES): the real captures (12–49 MB stacks) are held;
 * 1024² × 60 and larger are not. Streamed, those peaked at
 * 401 MB (1024², hsh 27, bar 545) and 1005–1165 MB (2048², bar 1281) with a fit known
 * up front. They now stream with a guess that the profile estimate and the basis guard
 * settle on the gathered samples (a second pass where those choose otherwise): 455–488 MB
 * and 1137–1230 MB (hsh 27).
 */
export function streamsStack(stackBytes: number, planeBytes: number, aboveBytes?: number): boolean {
  if (aboveBytes !== undefined) return stackBytes > aboveBytes;
  return stackBytes > STREAM_STACK_BYTES || holdsPastBar(stackBytes, planeBytes);
}

/**
 * Whether holding a stack whole, with its planes, would take the encode within
 * HOLD_MARGIN_BYTES of issue #2's memory bar or over it, by the model above (small stacks
 * never: ALWAYS_HOLD_BYTES). Such a pca stack of baseline JPEG files is projected on its
 * coefficients whatever its image size (pipeline.ts coefficientsAnySize). Held, 2048² pca 9
 * peaked at 602–624, 787–788, 874–943 and 1159–1196 MB with 20, 30, 40 and 60 lights,
 * against bars of 627, 791, 954 and 1281; on coefficients at 507–583 MB (30 lights, in
 * 3.1–4.2 s against 2.6–3.2) and 628 MB (60 lights, 5.3 s against 4.7).
 */
export function holdsPastBar(stackBytes: number, planeBytes: number): boolean {
  if (stackBytes + planeBytes <= ALWAYS_HOLD_BYTES) return false;
  const held = 1.2 * (stackBytes + planeBytes) + 200e6;
  return held > 1.3 * stackBytes + 300e6 - HOLD_MARGIN_BYTES;
}
/**
 * A small stack held whole (one not projected on worker threads): whether its colour-profile
 * estimate may run on a worker thread of its own beside the fit, and how many random pixels
 * (besides the `tiles` pixels of the tile mosaic) to sample, within issue #2's memory bar
 * (1.3 × the stack + 300 MB) less SMALL_STACK_MARGIN_BYTES. Measured (pca 9, sRGB 8-bit
 * captures, `bench/encode-child.mjs`), an encode peaked at about 106 MB + the stack + the
 * sample matrix (N × 3 × 4 bytes a sampled pixel) + 1.1 MB a light + 50 bytes an image pixel
 * (SMALL_STACK_PIXEL_BYTES) with the estimate on a worker (the estimate's tile mosaics and
 * projections, the worker's heap and code): 192 MB for 200 × 150 × 40 lights, 299 MB at 600 ×
 * 450 × 60, 304 on realrti item3 (402 × 395 × 72), 480 at 600 × 450 × 120, 400 at 200 × 150 ×
 * 150, 665 at 1000 × 750 × 120 and 963–967 at 1500 × 1000 × 120 (bars 305, 363, 345, 426,
 * 318, 651 and 1002). With the estimate on this thread, after the fit, about 87 MB + the stack
 * + the samples + 1.0 MB a light + 50 bytes a pixel (0.3 MB a light without an estimate):
 * 433, 272, 348, 606–625 and 923 MB for the last five, and 11–31 % more time. So the
 * estimate runs here where the worker would pass that margin, and where this thread would
 * too, fewer random pixels are sampled (at least
 * MIN_RANDOM_PIXELS, or all there were). Where even the fewest would pass it (a tiny image
 * under very many lights: 120 × 90 × 200 peaked at 334–348 MB with the estimate, bar 308;
 * 227 MB without), the profile is not estimated (`estimate: false`): display values are
 * fitted, the usual choice. The real captures keep their worker and samples. Those figures
 * are pca's; ptm, hsh and lptm cost less with many lights (ESTIMATE_COSTS, `basis`).
 */
export function smallStackRoom(stackBytes: number, pixels: number, lights: number, tiles: number, random: number, estimate: boolean, basis: BasisName = 'pca'): { worker: boolean; random: number; estimate: boolean } {
  const bar = smallStackBar(stackBytes) - SMALL_STACK_PIXEL_BYTES * pixels;
  const cost = ESTIMATE_COSTS[basis === 'pca' || basis === 'lptm' ? basis : 'ptm'];
  // (random pixels left room for, with the estimate on a worker, on this thread, or without it)
  const room = ([fixed, perLight]: readonly [number, number]): number => randomRoom(bar, stackBytes, fixed + perLight * lights, lights, tiles);
  if (estimate && room(cost.worker) >= random) return { worker: true, random, estimate: true };
  const least = Math.min(random, MIN_RANDOM_PIXELS);
  if (estimate && room(cost.inline) >= least) return { worker: false, random: Math.min(random, room(cost.inline)), estimate: true };
  return { worker: false, random: Math.max(least, Math.min(random, room(NO_ESTIMATE_COST))), estimate: false };
}
/**
 * A small stack's peak besides the stack, the samples and its pixels, with the profile
 * estimate on a worker and on this thread: bytes, and bytes a light. ptm's and hsh's estimates
 * fit their few terms and cost no more with more lights (ptm 18 / hsh 27 with the worker:
 * 225–226 MB at 120 × 90 × 200, 265 at 200 × 150 × 150, 381–394 at 600 × 450 × 120; on this
 * thread 196–199, 236–243, 368–385); lptm's, with its luminance fit and albedo sums, about
 * 0.5 MB a light (281, 309, 408, and 258 on realrti item3; on this thread 255, 286, 389, 243).
 */
const ESTIMATE_COSTS: Record<'pca' | 'ptm' | 'lptm', { worker: readonly [number, number]; inline: readonly [number, number] }> = {
  pca: { worker: [106e6, 1.1e6], inline: [87e6, 1.0e6] },
  ptm: { worker: [165e6, 0], inline: [155e6, 0] },
  lptm: { worker: [115e6, 0.5e6], inline: [105e6, 0.4e6] },
};
/**
 * --basis auto on a small stack (projected on this thread): the walk's estimate workers (2,
 * else 1) and the random sampled pixels (at most `random`, at least MIN_RANDOM_PIXELS) that
 * keep its peak under the memory bar, by smallStackRoom's reckoning with the walk's costs
 * (autoWalkCost). With two workers and 60 000 random pixels, realrti's six captures peaked
 * at 371–468 MB against bars of 315–364; one worker costs 80–105 MB less, and they peaked at
 * 284–339 MB with this (docs/encode-speed.md, stop 36). `fits` is false where even one worker
 * with the fewest samples would pass the bar beside the held stack: the encoder then samples
 * the stack in a pass of its own and decodes it again for the planes, so that the stack is not
 * held during the walk (realrti item3 287–294 MB against 314–320; 600 × 450 × 120 438 against
 * 490, bar 426, and 361 in the CLI's two malloc arenas, bin/malloc-tunables.mjs; stop 37).
 */
export function autoWalkRoom(stackBytes: number, lights: number, tiles: number, random: number, threads: number): { workers: number; random: number; fits: boolean } {
  // (the planes of the choice come after the walk: SMALL_STACK_PIXEL_BYTES is not counted here)
  const bar = smallStackBar(stackBytes);
  const room = (workers: number): number => randomRoom(bar, stackBytes, autoWalkCost(workers, lights), lights, tiles);
  for (let workers = Math.min(2, threads); workers > 1; workers--) if (room(workers) >= random) return { workers, random, fits: true };
  const least = Math.min(random, MIN_RANDOM_PIXELS);
  return { workers: 1, random: Math.max(least, Math.min(random, room(1))), fits: room(1) >= least };
}
/**
 * --basis auto's peak on a small stack besides the stack and the sample matrix: a base, and
 * per estimate worker a part that grows with the lights (each fold's mosaics, PCA subsets
 * and kernel choice). Fitted to `/usr/bin/time` peaks of `--target-psnr 33` less the stack
 * and samples (15 000–60 000 random pixels): realrti's six captures (48–72 lights) 209–240
 * MB with one worker and 280–331 with two; synthetic 600 × 450 × 120, 200 × 150 × 150 and
 * 120 × 90 × 200 with one, 291, 314 and 351 MB. (SMALL_STACK_MARGIN_BYTES covers the spread.)
 */
function autoWalkCost(workers: number, lights: number): number {
  return 125e6 + workers * (13e6 + 1.2e6 * lights);
}
/**
 * --basis auto on a small stack held whole: the process's peak once the walk is done, besides
 * the stack, the samples and the choice's planes (PipelineOptions.holdBytes). Fitted to
 * the peaks (the CLI's two processes together) of `--target-psnr 33` choosing pca 24 (synthetic 1500 × 1000 ×
 * 120, 1600 × 1200 × 80 and 2000 × 2000 × 120: 286, 354 and 514 MB past the stack and samples,
 * 91 bytes a pixel and 150 MB); where the choice's planes would pass the bar beside the held
 * stack (1600 × 1200 × 80 peaked at 909–928 MB against a bar of 899), they are streamed from a
 * second decode instead.
 */
const AUTO_CHOICE_BASE_BYTES = 160e6;
/** Issue #2's memory bar for a stack of these bytes (1.3 × the stack + 300 MB), less SMALL_STACK_MARGIN_BYTES. */
function smallStackBar(stackBytes: number): number {
  return 1.3 * stackBytes + 300e6 - SMALL_STACK_MARGIN_BYTES;
}
/**
 * Random sampled pixels that fit under `bar` beside the stack, a peak of `fixed` bytes and
 * the sample matrix (12 bytes a light a pixel, `tiles` of its pixels the tiles').
 */
function randomRoom(bar: number, stackBytes: number, fixed: number, lights: number, tiles: number): number {
  return Math.floor((bar - fixed - stackBytes) / sampleMatrixBytes(lights, 1)) - tiles;
}
/** The sample matrix's bytes: three float32 values a light a sampled pixel. */
function sampleMatrixBytes(lights: number, samples: number): number {
  return lights * 3 * 4 * samples;
}
/** The same without a profile estimate (pca's; the other bases' are lower). */
const NO_ESTIMATE_COST = [87e6, 0.3e6] as const;
/**
 * What each image pixel costs besides the stack (the planes, their codes and files): 1500 ×
 * 1000 × 120 peaked 40–61 MB above the model without it, 1000 × 750 × 120 12–21 MB.
 */
const SMALL_STACK_PIXEL_BYTES = 50;
/** Run to run, a small capture's peak moves by 10–25 MB (600 × 450 × 120, estimate here: 416–441 MB). */
const SMALL_STACK_MARGIN_BYTES = 30e6;
/** Random pixels a small stack samples at least (the profile estimate's ESTIMATE_RANDOM_PIXELS come from them). */
const MIN_RANDOM_PIXELS = 10000;

/**
 * What a streamed encode may hold in planes and images: 1.3× the decoded stack, less
 * STREAM_MARGIN_BYTES. The memory bar of issue #2 is 1.3× the stack + 300 MB, and the
 * process takes about 300 MB besides the planes and images (Node, sharp, the samples), and
 * more once it is done with them: glibc keeps some of the freed images' memory, and the
 * profile estimate's worker starts at the end. At 4096² × 60 this is above the pipeline's
 * own limit (STREAM_BYTES); a 36-light band at 4096² peaked at 2.55 GB with 1.3× the stack
 * (bar 2.66), 3.31 GB without.
 */
function streamBudget(stackBytes: number): number {
  return 1.3 * stackBytes - STREAM_MARGIN_BYTES;
}
/**
 * At 2048² × 60 hsh 27 (bar 1281 MB), with 1.3× the stack the CLI peaked at 1098–1286 MB
 * (groups of 20 images); with this margin at 993–1050 MB (groups of 13), as fast. Smaller
 * stacks get groups of MIN_GROUP images (1024² × 60: 436–448 MB against 454–466, bar 545).
 */
const STREAM_MARGIN_BYTES = 200e6;

/**
 * Encode a capture.
 *
 * @example
 * const r = await encodeStack({ input: 'capture/dirs.lp', output: 'out/coin', basis: 'pca', planes: 9 });
 * console.log(r.bpp, r.fitPsnr);
 */
export async function encodeStack(options: EncodeOptions): Promise<EncodeResult> {
  const started = performance.now();
  const auto = options.basis === 'auto';
  if (auto) checkTarget(options);
  else if (options.targetPsnr !== undefined || options.maxBytes !== undefined || options.maxBpp !== undefined)
    throw new RtiError('--target-psnr, --max-bytes and --max-bpp need --basis auto');
  let basis = auto ? 'pca' : checkBasis(options.basis ?? DEFAULTS.basis);
  let planes = checkPlanes(basis, options.planes ?? defaultPlanes(basis));
  let fileQualities = checkFileQualities(options.fileQualities);
  let quality = fileQualities ? fileQualities[fileQualities.length - 1] : checkInteger('quality', options.quality ?? DEFAULTS.quality, 1, 100);
  let resolution = checkInteger('resolution', options.resolution ?? DEFAULTS.resolution, 2, 32);
  const planeLayout = checkLayout(options.layout ?? 'image');
  const profileOption = options.colorProfile ?? DEFAULTS.colorProfile;
  if (profileOption !== 'sRGB' && profileOption !== 'RGB' && profileOption !== 'auto')
    throw new RtiError(`Expected "sRGB", "RGB" or "auto" for colorProfile but received "${profileOption}"`);
  const threads = options.threads ?? defaultThreads();
  const progress = options.onProgress ?? (() => {});
  const warnings: string[] = [];
  const warn = (m: string): void => {
    warnings.push(m);
    options.onWarning?.(m);
  };

  const output = path.resolve(options.output);
  await checkOutput(output, options.force ?? false);

  progress({ stage: 'read', done: 0, total: 1 });
  const capture = await readCapture(options.input, { skipMissing: options.skipMissing, exclude: options.exclude, images: options.images });
  capture.warnings.forEach(warn);
  const lights = capture.images.map((i) => i.light);
  const terms = basis === 'pca' ? planes : termsOf(basis, planes);
  const minLights = auto ? 4 : basis === 'pca' ? Math.max(4, Math.ceil(planes / 3) + 1) : terms;
  if (lights.length < minLights)
    throw new RtiError(`${capture.lpPath}: ${lights.length} lights is too few for --basis ${basis} with ${planes} planes (needs at least ${minLights}); use fewer planes or a lower-order basis`);
  // stability guard (docs/stability): unsampled hemisphere cells, high lowest light, fragile light counts
  const guardLabel = String(options.basis) === 'auto' ? '--basis auto' : `--basis ${basis} with ${planes} planes`;
  lightWarnings(lights, guardLabel, basis === 'pca' ? minLights : terms).forEach(warn);
  progress({ stage: 'read', done: 1, total: 1 });

  const displayLut = makeLut(capture.depth, 'sRGB');
  const pixels = capture.width * capture.height;
  // (linear values asked for up front are projected from pixels; display values, or a profile still to choose, may take the coefficient path)
  const mayTakeCoefficients = profileOption !== 'RGB';
  // (ptm/hsh/lptm on display values on worker threads sample fewer random pixels: TERM_SAMPLE_PIXELS)
  let randomPixels = (basis === 'ptm' || basis === 'hsh' || basis === 'lptm') && mayTakeCoefficients && projectsInParallel(pixels, threads, options.parallelFromPixels) ? TERM_SAMPLE_PIXELS : SAMPLE_PIXELS;
  const tileCount = auto ? AUTO_TILES : PROFILE_TILES;
  const stackBytes = pixels * 3 * lights.length * (capture.depth === 16 ? 2 : 1);
  // --basis auto on a small stack: as many walk workers and random pixels as the memory bar leaves room for
  let autoWorkers = Math.min(2, threads);
  let tightWalk = false;
  // (a walk that would pass the bar beside the held stack: the samples in a pass of their own, the stack not held during it)
  let walkSampledFirst = false;
  if (auto && !projectsInParallel(pixels, threads, options.parallelFromPixels)) {
    const room = autoWalkRoom(stackBytes, lights.length, tileMosaicPixels(capture.width, capture.height, tileCount), randomPixels, threads);
    walkSampledFirst = !room.fits;
    tightWalk = room.workers < autoWorkers || room.random < randomPixels;
    autoWorkers = room.workers;
    randomPixels = room.random;
  }
  let { layout, sample } = encoderSample(capture.width, capture.height, tileCount, randomPixels);
  let estimateProfile = profileOption === 'auto' && lights.length * 0.8 >= minLights + 1;
  // a small stack, held whole: the profile estimate on a worker of its own only where the
  // memory bar leaves room for it, and no more random sampled pixels than it leaves room for
  let profileWorker = true;
  if (!auto && !projectsInParallel(pixels, threads, options.parallelFromPixels)) {
    const tiles = layout.pixels.length;
    const room = smallStackRoom(stackBytes, pixels, lights.length, tiles, sample.length - tiles, estimateProfile, basis);
    profileWorker = room.worker;
    if (estimateProfile && !room.estimate) {
      estimateProfile = false;
      warn(`${lights.length} lights on ${capture.width} × ${capture.height} pixels: the colour profile is not estimated (its samples would need more memory than the encoder allows itself: 1.3 × the decoded images + 300 MB); display values (sRGB) are fitted, the usual choice (--profile linear fits linear values)`);
    }
    if (room.random < sample.length - tiles) ({ layout, sample } = encoderSample(capture.width, capture.height, tileCount, room.random));
  }
  // A ptm/lptm/hsh stack too large to hold within the memory bar (streamsStack) streams: each image is projected as it is decoded and dropped
  // (memory: the planes, not the stack). On well-spread lights the fit depends on the
  // lights only and is known before any pixel is read. Lights that are ill-conditioned,
  // few for the terms, or of a layout the guard has a rule or a score for (layoutGuarded)
  // need the samples before the fit: such a stack is sampled in a first pass (each image
  // decoded and dropped), then streams with the fit the guard settles. Held whole, stack
  // and planes together would pass the memory bar (issue #2: 1.3× the stack + 300 MB; a
  // 36-light band at 4096² peaked at 3.50 GB held whole, against a bar of 2.66, and at
  // 2.55 sampled first; 9.2 s against 6.6). On well-spread lights the stack streams with a
  // guess (the display-value fit of the basis asked for, the usual choice), gathering the
  // samples as it goes; the profile estimate and the basis guard then settle the fit on
  // them, and where they choose another (linear values, another order or basis) the stack
  // streams again with it (pipeline.ts StreamGuess).
  let knownFit: Fit | undefined;
  let streamGuess: Fit | undefined;
  let sampleFirst = false;
  // (lptm's planes while streaming: its 6 luminance terms, 3 albedo sums and Σ S²)
  if ((basis === 'ptm' || basis === 'hsh' || basis === 'lptm') && streamsStack(stackBytes, (basis === 'lptm' ? terms + 4 : planes) * pixels * 4, options.streamAboveBytes)) {
    const a = designMatrix(lights, basis === 'hsh' ? 'hsh' : 'ptm', terms);
    if (lights.length >= FRAGILE_LIGHTS_PER_TERM * terms && designCondition(a, lights.length, terms) < ILL_CONDITIONED && !layoutGuarded(basis, planes, lights))
      streamGuess = { ...fixedTermFit(basis, planes, lights, profileOption === 'RGB'), lut: makeLut(capture.depth, profileOption === 'RGB' ? 'RGB' : 'sRGB') };
    else sampleFirst = true;
  }
  // the profile estimate gets one worker beside the main thread's fit and projection;
  // --basis auto, whose estimates are the critical path, gets one per core (memory: each
  // worker holds its folds' copies of the samples, ~100–200 MB). A stack that streams with a
  // guess asks for estimates only once its last image is decoded, when both cores are busy
  // with the end of the pass, the quantile ranges and the fit: a worker starting then (its
  // code loaded and compiled, about 0.1 CPU s) made that part longer, so the estimate runs
  // on this thread after the fit (hsh 27 at 4096²: after the pass 1.49 and 1.57 s against
  // 1.68 and 1.90 with the worker, shorter in 11 of 14 alternating rounds; ptm 18: 1.59
  // against 1.71, 3 of 6; the same estimates).
  // (and a small stack near the memory bar runs it on this thread too: smallStackRoom)
  const estimateWorkers = !profileWorker || (streamGuess !== undefined && !auto) ? 0 : auto ? autoWorkers : 1;
  const pool = new EstimatorPool((estimateProfile || (auto && !knownFit)) && threads > 1 ? estimateWorkers : 0, undefined, streamGuess !== undefined, tightWalk);
  const plan = new FitPlan(
    { basis, planes, quality, resolution, fileQualities, colorProfile: profileOption === 'RGB' ? 'RGB' : 'sRGB' },
    {
      lights,
      depth: capture.depth,
      pixels,
      samples: sample.length,
      layout,
      auto: auto ? options : null,
      estimateProfile,
      exactBasis: options.exactBasis ?? false,
      // (few random pixels: the guard reads as many tile pixels as random ones, at most)
      ...(randomPixels === TERM_SAMPLE_PIXELS ? { guardTileStep: Math.max(1, Math.ceil(layout.pixels.length / Math.max(1, sample.length - layout.pixels.length))) } : {}),
      pool,
      warn,
      progress: (stage, done, total) => progress({ stage, done, total }),
    },
  );
  // planes that do not fit with the images under the memory bar stream in passes of whole files, spilled next to the output
  const spillFolder = `${output}.spill-${process.pid}-${Date.now()}`;
  const untrackSpill = trackUnfinished(spillFolder);
  // a pca stack that held whole with its planes would come near the memory bar
  const pcaPastBar = basis === 'pca' && holdsPastBar(stackBytes, planes * pixels * 4);
  const pipeline = {
    streamBytes: streamBudget(stackBytes),
    passPlaneBytes: options.passPlaneBytes,
    passStreamBytes: passBudget(stackBytes, stackBytes / lights.length),
    spillFolder,
    parallelFromPixels: options.parallelFromPixels,
    // (lptm as its luminance projection's separable PTM fit: pipeline.ts jpegLrgb)
    jpegCoefficients: (options.jpegCoefficients ?? process.env.RTI_JPEG !== 'pixels') && mayTakeCoefficients,
    coefficientsAnySize: pcaPastBar,
    // (and where they are not baseline JPEG files on display values: sampled, then streamed)
    streamPastBar: pcaPastBar || walkSampledFirst,
    // (--basis auto on a small stack held whole: its choice's planes, up to hsh 48's, beside the stack and the samples)
    ...(auto && !walkSampledFirst && !projectsInParallel(pixels, threads, options.parallelFromPixels) ? { holdBytes: smallStackBar(stackBytes) - sampleMatrixBytes(lights.length, sample.length) - AUTO_CHOICE_BASE_BYTES } : {}),
    // (ptm and hsh on coefficients: planes as 16-bit codes, half the memory; RTI_PLANES=float keeps floats)
    planeCodes: options.planeCodes ?? process.env.RTI_PLANES !== 'float',
    sharedScale: options.sharedScale ?? true,
    capture,
    lut: displayLut,
    threads,
    samplePixels: sample,
    onDecode: (done: number, total: number) => progress({ stage: 'decode', done, total }),
    onProject: (rows: number, total: number) => progress({ stage: 'project', done: rows, total }),
  };
  // sampled first: the plan's fit once its estimates are in (no speculation: the samples are in hand)
  if (sampleFirst) knownFit = await settledFit(plan.build(await sampleStack({ ...pipeline, onDecode: (done, total) => progress({ stage: 'sample', done, total }) })));
  const guess = streamGuess && { guess: streamGuess, settle: plan.build };
  const { planes: floatPlanes, coded, samples, spilled, ranges, lent } = await computePlanes(pipeline, knownFit ?? guess ?? plan.build)
    .catch(async (e: unknown) => {
      await fs.rm(spillFolder, { recursive: true, force: true });
      untrackSpill();
      throw e;
    })
    .finally(() => pool.close());
  // (the stack's threads, lent for the plane files, are ended whatever happens)
  try {
    if (!spilled) untrackSpill();
    ({ basis, planes, quality, resolution, fileQualities } = plan.choice);
    const { colorProfile } = plan.choice;
    const { estimatedPsnr, estimates, autoChoice, pcaFit: fit } = plan;

    const info = datasetInfo({ width: capture.width, height: capture.height, basis, planes, quality, resolution, colorProfile, lights, pca: fit });
    // (planes held as codes: one placeholder a plane, their ranges known)
    const planeData = coded ? Array.from({ length: 3 * coded.files.length }, () => new Float32Array(0)) : floatPlanes;
    const quantization = planeQuantization(planeData, info, options.sharedScale ?? true, undefined, ranges ?? spilled?.ranges);
    const files = Math.ceil(planeData.length / 3);
    const writtenQualities = fileQualities ? expandFileQualities(fileQualities, files) : undefined;
    const perFile = writtenQualities && writtenQualities.some((q) => q !== writtenQualities[0]) ? writtenQualities : undefined;
    if (writtenQualities && !perFile) info.quality = quality = writtenQualities[0];
    info.rti = {
      encoder: 'rti-web 0.1',
      ...(perFile ? { fileQualities: perFile } : {}),
      ...(fit
        ? {
            kernel: Number.isFinite(fit.kernel.lambda)
              ? { sigma: round(fit.kernel.sigma), lambda: fit.kernel.lambda, trendTerms: fit.kernel.trendTerms, trendLambda: fit.kernel.trendLambda }
              : { trendOnly: true, trendTerms: fit.kernel.trendTerms, trendLambda: fit.kernel.trendLambda },
          }
        : {}),
      ...(estimatedPsnr !== undefined ? { estimatedPsnr: Number(estimatedPsnr.toFixed(2)) } : {}),
      ...(autoChoice
        ? {
            auto: {
              target: { targetPsnr: options.targetPsnr, maxBytes: options.maxBytes, maxBpp: options.maxBpp },
              met: autoChoice.met,
              estimatedBytes: autoChoice.chosen.bytes,
              candidates: autoChoice.curve.length,
              ...(autoChoice.screenedOut.length ? { screenedOut: autoChoice.screenedOut.length } : {}),
            },
          }
        : {}),
      ...(warnings.length ? { warnings: [...warnings] } : {}),
    };

    const { bytes: totalBytes, fitPsnr } = await writeDataset({
      output,
      force: options.force ?? false,
      info,
      planeData,
      ...(coded ? { coded } : {}),
      quantization,
      quality: perFile ?? quality,
      mozjpeg: options.mozjpeg ?? false,
      ...(lent ? { lent } : {}),
      ...(spilled ? { spilled } : {}),
      ...(options.encodeWorkersFrom !== undefined ? { encodeWorkersFrom: options.encodeWorkersFrom } : {}),
      layout: planeLayout,
      ...(options.deepZoomTile !== undefined ? { deepZoomTile: options.deepZoomTile } : {}),
      sample,
      tiles: layout.pixels.length,
      samples,
      lights,
      progress,
    }).finally(() => spilled && untrackSpill());
    const over = autoChoice ? overBudget(totalBytes, options, pixels, autoChoice) : undefined;
    if (over) warn(over);
    const seconds = (performance.now() - started) / 1000;
    return {
      output,
      info,
      basis,
      planes,
      quality,
      ...(perFile ? { fileQualities: perFile } : {}),
      resolution: basis === 'pca' ? resolution : undefined,
      colorProfile,
      width: capture.width,
      height: capture.height,
      lights: lights.length,
      bytes: totalBytes,
      layout: planeLayout,
      bpp: totalBytes / pixels,
      seconds,
      fitPsnr,
      looPsnr: fit?.kernel.looPsnr,
      estimatedPsnr,
      estimates,
      auto: autoChoice,
      warnings,
    };
  } finally {
    await lent?.close();
  }
}

/** What writeDataset writes, and what its fit check reads. */
interface DatasetWrite {
  output: string;
  force: boolean;
  info: RtiInfo;
  /** The planes (with `coded`, placeholders: one a plane). */
  planeData: Float32Array[];
  coded?: CodedFiles;
  quantization: PlaneQuantization;
  quality: FileQualities;
  mozjpeg: boolean;
  /** The stack's threads, lent for the plane files (ended once they are written). */
  lent?: LentThreads;
  /** Planes of earlier passes, on disk (removed once written). */
  spilled?: SpilledPlanes;
  encodeWorkersFrom?: number;
  layout: PlaneLayout;
  deepZoomTile?: number;
  /** The sampled pixels (the tiles', then the random ones) and their values at the capture lights. */
  sample: Int32Array;
  tiles: number;
  samples: SampleMatrix;
  lights: Vec3[];
  progress: (p: Progress) => void;
}

/**
 * The dataset's files (plane_j.jpg, or their Deep Zoom pyramids, and info.json), written to a
 * temporary folder next to the output and renamed into place; the fit check reads the plane
 * files back as they are encoded. Nothing is left behind on a failure (the spilled planes
 * included).
 */
async function writeDataset(w: DatasetWrite): Promise<{ bytes: number; fitPsnr: number }> {
  const { info, output, progress } = w;
  const temporary = `${output}.tmp-${process.pid}-${Date.now()}`;
  const untrack = trackUnfinished(temporary);
  let bytes = 0;
  try {
    // (inside the try: a folder that cannot be made still removes the spilled planes)
    await fs.mkdir(temporary, { recursive: true });
    // the fit check reads the JPEGs back as they are encoded, at every stride-th of the
    // random sampled pixels (not the tiles: a dozen patches, which weighed their parts of
    // the image more, by a share that moved with the random pixels' count)
    const stride = checkStride(w.sample.length - w.tiles);
    const checkPixels = Int32Array.from({ length: Math.ceil((w.sample.length - w.tiles) / stride) }, (_, m) => w.sample[w.tiles + m * stride]);
    const write = {
      folder: temporary,
      planeData: w.planeData,
      ...(w.coded ? { coded: w.coded } : {}),
      quantization: w.quantization,
      width: info.width,
      height: info.height,
      quality: w.quality,
      mozjpeg: w.mozjpeg,
      colorspace: info.colorspace,
      checkPixels,
      consumePlanes: true,
      ...(w.lent ? { encodeThreads: w.lent.workers } : {}),
      ...(w.encodeWorkersFrom !== undefined ? { encodeWorkersFrom: w.encodeWorkersFrom } : {}),
      onFile: (done: number, total: number) => progress({ stage: 'write', done, total }),
    };
    const written = w.spilled ? await writeSpilledPlaneFiles(write, w.spilled) : await writePlaneFiles(write);
    // (the threads go now, not after the check)
    void w.lent?.close();
    bytes += written.bytes;
    progress({ stage: 'check', done: 0, total: 1 });
    const fitPsnr = measureFitPsnr(info, written.texels, w.samples, w.sample.length, w.tiles, stride, w.lights);
    progress({ stage: 'check', done: 1, total: 1 });
    if (w.layout === 'deepzoom') {
      // (the fit check read the single files as written; the pyramids are made from them)
      bytes = await planesToDeepZoom(temporary, planeFileCount(info.nplanes), w.quality, info.colorspace, w.deepZoomTile);
      info.rti = { ...info.rti, layout: 'deepzoom' };
    }
    const json = stringifyInfo(info);
    await fs.writeFile(path.join(temporary, 'info.json'), json);
    bytes += Buffer.byteLength(json);
    await moveIntoPlace(temporary, output, w.force);
    return { bytes, fitPsnr };
  } catch (e) {
    await fs.rm(temporary, { recursive: true, force: true });
    throw e;
  } finally {
    untrack();
    await w.spilled?.remove();
  }
}

/**
 * What one streaming pass may hold in planes and images together (pipeline.ts termShares,
 * streamInPasses): issue #2's memory bar (1.3× the stack + 300 MB) less 350 MB and 10
 * images' worth for the rest of the process (Node, sharp's decodes and buffers, the samples,
 * the files being written). Planes that do not fit in it beside two groups of 4 images
 * (pipeline.ts termShares, never under its PASS_MIN_PLANE_BYTES) are made in passes: hsh 48
 * at 4096² × 60 (3.22 GB of planes against 2.97), 2048² × 60 (805 MB against 704), 1024² ×
 * 60 (201 MB against 139) and 6000 × 4000 × 40 (4.6 GB against 2.4); hsh 27 and ptm at none
 * of the first three. In one pass, hsh 48 peaked 380–700 MB
 * over its planes and 8 images at 4096² × 60 and 300–415 MB at 2048² × 60; in two passes at
 * 6000 × 4000 × 40 with 12 images held, 860 MB over them (4.03 GB against a bar of 4.04).
 */
function passBudget(stackBytes: number, imageBytes: number): number {
  return 1.3 * stackBytes + 300e6 - 350e6 - 10 * imageBytes;
}

function checkFileQualities(value: unknown): number[] | undefined {
  if (value === undefined) return undefined;
  if (!Array.isArray(value) || value.length === 0) throw expectationError('non-empty list of integers from 1 to 100', 'fileQualities', value);
  return value.map((q, j) => checkInteger(`fileQualities[${j}]`, q, 1, 100));
}

/** Every stride-th random sampled pixel is checked: plenty for a PSNR (≥ 15 000 of them, or all). */
function checkStride(samples: number): number {
  return Math.max(1, Math.floor(samples / 15000));
}

/**
 * PSNR of the written dataset at the training lights: `texels[j]` holds plane_j.jpg's
 * decoded RGB at sampled pixels first, first + stride, first + 2·stride, … of the `s`
 * (writePlaneFiles' checkPixels).
 */
export function measureFitPsnr(info: RtiInfo, texels: Uint8Array[], samples: SampleMatrix, s: number, first: number, stride: number, lights: Vec3[]): number {
  const model = createModel(info);
  const count = Math.ceil((s - first) / stride);
  let total = 0;
  lights.forEach((l, i) => (total += shadedPsnr(model, computeRenderWeights(model, l), texels, samples, (i * s + first) * 3, count, 1, stride)));
  return total / lights.length;
}

async function checkOutput(output: string, force: boolean): Promise<void> {
  let stat;
  try {
    stat = await fs.stat(output);
  } catch {
    return;
  }
  if (!stat.isDirectory()) throw new RtiError(`${output}: the output path is a file; expected a folder for the dataset`);
  if (!force) throw new RtiError(`${output}: a dataset already exists there; pass --force to replace it`);
}

async function moveIntoPlace(temporary: string, output: string, force: boolean): Promise<void> {
  await fs.mkdir(path.dirname(output), { recursive: true });
  let old: string | null = null;
  let untrack = (): void => {};
  try {
    await fs.stat(output);
    if (!force) throw new RtiError(`${output}: a dataset already exists there; pass --force to replace it`);
    old = `${output}.old-${process.pid}-${Date.now()}`;
    untrack = trackUnfinished(old, output);
    await fs.rename(output, old);
  } catch (e) {
    if (e instanceof RtiError) throw e;
  }
  try {
    await fs.rename(temporary, output);
    if (old) await fs.rm(old, { recursive: true, force: true });
  } finally {
    untrack();
  }
}
