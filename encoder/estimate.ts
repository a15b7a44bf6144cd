/**
 * Honest, cheap held-out estimates: cross-validation over lights on a few image tiles,
 * through the whole pipeline — fit on the training lights, quantize, JPEG at the
 * candidate's quality, decode, render the left-out lights with the CPU reference — so
 * the estimate includes what PCA truncation, 8-bit storage and JPEG cost, not only the
 * model. Tiles (not scattered pixels) because JPEG needs real neighbourhoods.
 *
 * Used to choose the colour profile by default, and by `--basis auto`.
 */
import { sharp } from './sharp.ts';
import type { Vec3 } from '../core/lights.ts';
import { srgbToLinear } from '../core/color.ts';
import { projectBand } from '../core/project.ts';
import { createModel, computeRenderWeights } from '../core/model.ts';
import { shadedPsnr } from '../core/render.ts';
import { createRandom } from '../core/synthetic.ts';
import { buildPcaModel, buildTermFit, fixedTermFit, termFitWithChoice, termSampleGram, kernelColumns, selectSamplePixels, datasetInfo, makeLut, pcaFitFromModel, quantizePlanes, samplePixels, type PcaFit, type PcaModel } from './fits.ts';
import type { TermSampleGram } from './fits.ts';
import { encodePlaneRgb, expandFileQualities, planeFileRgb } from './write-planes.ts';
import type { Fit } from './pipeline.ts';
import { decodeImage, readCapture, gatherImageSamples } from './read-stack.ts';
import { stringifyInfo, type RtiInfo } from '../core/format.ts';
import { parseJpeg } from '../core/jpeg-dct.ts';
import type { BasisName } from './options.ts';
import { lightsMoments, type SampleMatrix, type SampleMoments } from '../core/fit.ts';
import { sampleCovariance } from '../core/gram-wasm.ts';

export interface Candidate {
  basis: BasisName;
  planes: number;
  quality: number;
  /**
   * Per-file JPEG qualities (plane_0.jpg, plane_1.jpg, …; the last entry applies to the
   * remaining files), overriding `quality`, which is then the last entry.
   */
  fileQualities?: number[];
  resolution: number;
  colorProfile: 'sRGB' | 'RGB';
}

export interface TileLayout {
  /** Side of a square tile in pixels. */
  size: number;
  /** Tiles across the mosaic. */
  columns: number;
  rows: number;
  /** Image pixel index of each mosaic pixel, mosaic raster order. */
  pixels: Int32Array;
}

/**
 * tileLayout's tile side and its mosaic's columns and rows of tiles. With --basis auto's
 * tiles (AUTO_TILES or more) the mosaic holds at most the image's pixels: on a small image
 * its tiles would otherwise cover it more than once, samples that every light's row of the
 * sample matrix holds and the walk gains nothing from (25 tiles of 48² on a 200 × 150 image:
 * 57 600 pixels of 30 000; at 150 lights the sample matrix took 122 MB of an encode's 404,
 * against a memory bar of 318; with tiles of 32², 295 MB in 15 s against 29–33). The
 * profile estimate's 12 tiles overlap too on images under about 166², but hold half as
 * many samples; they are left as they were.
 */
function tileGrid(width: number, height: number, count: number, size: number): { side: number; columns: number; rows: number } {
  const columns = Math.ceil(Math.sqrt(count));
  const rows = Math.ceil(count / columns);
  const fits = count >= AUTO_TILES ? Math.floor(Math.sqrt((width * height) / (columns * rows))) & ~7 : Infinity;
  const side = Math.max(8, Math.min(size, Math.floor(Math.min(width, height) / 2) & ~7, fits));
  return { side, columns, rows };
}

/** The pixels of tileLayout's mosaic (its `pixels.length`), without laying it out. */
export function tileMosaicPixels(width: number, height: number, count = 12, size = 48): number {
  const { side, columns, rows } = tileGrid(width, height, count, size);
  return columns * side * rows * side;
}

/**
 * Tiles spread over the image (a jittered grid), as a mosaic whose raster order is the
 * sample order. Small images get fewer/smaller tiles.
 */
export function tileLayout(width: number, height: number, count = 12, size = 48, seed = 5): TileLayout {
  const { side, columns, rows } = tileGrid(width, height, count, size);
  const random = createRandom(seed);
  const origins: [number, number][] = [];
  for (let r = 0; r < rows; r++) {
    for (let c = 0; c < columns; c++) {
      const cellW = width / columns;
      const cellH = height / rows;
      const x = Math.min(width - side, Math.max(0, Math.floor(c * cellW + random() * Math.max(0, cellW - side))));
      const y = Math.min(height - side, Math.max(0, Math.floor(r * cellH + random() * Math.max(0, cellH - side))));
      origins.push([x, y]);
    }
  }
  const mw = columns * side;
  const mh = rows * side;
  const pixels = new Int32Array(mw * mh);
  for (let my = 0; my < mh; my++) {
    for (let mx = 0; mx < mw; mx++) {
      const t = Math.floor(my / side) * columns + Math.floor(mx / side);
      const [ox, oy] = origins[t];
      pixels[my * mw + mx] = (oy + (my % side)) * width + ox + (mx % side);
    }
  }
  return { size: side, columns, rows, pixels };
}

export interface EstimateInput {
  lights: Vec3[];
  /** Display values (0…1) of the sampled pixels: N × 3S, column 3s + c (rows `stride` pixels long when given). */
  display: SampleMatrix;
  /** Number of sampled pixels S. */
  samples: number;
  /**
   * Where `display` is the encoder's whole sample matrix rather than a copy of the
   * estimator's pixels: its row length in pixels, and the columns of the estimator's
   * random pixels (sample j ≥ layout.pixels.length is column randomColumns[j − tiles]).
   */
  stride?: number;
  randomColumns?: Int32Array;
  /** The first layout.pixels.length samples are the tile mosaic, in raster order. */
  layout: TileLayout;
  /**
   * Light folds to leave out: fold f holds out lights with index mod FOLD_PERIOD = f. A
   * period of 10 trains each fold on 90 % of the lights, close to the final model's 100 %
   * (a period of 5 made the estimate 1–2 dB pessimistic).
   */
  folds?: number[];
}

export interface Estimate {
  candidate: Candidate;
  /** Mean held-out PSNR (dB) over the left-out lights of all folds. */
  psnr: number;
  /** Standard error of that mean (dB): the spread of the per-light PSNRs over √(lights). */
  standardError: number;
  /** Bytes per pixel of the plane JPEGs' entropy-coded data on the tiles. */
  bpp: number;
  /** Bytes that do not scale with the image: info.json (the pca basis) and the plane JPEGs' markers and tables. */
  fixedBytes: number;
}

/** The dataset's bytes an estimate comes to on an image of `pixels` pixels (its plane files' data scaled from the tiles, plus its fixed bytes). */
export function estimateBytes(e: Pick<Estimate, 'bpp' | 'fixedBytes'>, pixels: number): number {
  return e.bpp * pixels + e.fixedBytes;
}

/** A family of candidates that share their fits: one basis, several plane counts and qualities. */
export interface Family {
  basis: BasisName;
  planes: number[];
  qualities: number[];
  /** Per-file quality schedules measured besides the uniform qualities (Candidate.fileQualities). */
  schedules?: number[][];
  resolution: number;
  colorProfile: 'sRGB' | 'RGB';
  /**
   * Only these of its candidates (candidateKey) are measured (all when absent): what is
   * left of a family after --basis auto's screening. Its fits are the family's own, so a
   * kept candidate's estimate is the same as in the whole family.
   */
  only?: string[];
}

/** A candidate's key within its family: plane count and quality (or per-file schedule). */
export function candidateKey(c: Pick<Candidate, 'planes' | 'quality' | 'fileQualities'>): string {
  return variantKey(c.planes, c.fileQualities ? c.fileQualities.join(',') : String(c.quality));
}

const variantKey = (k: number, q: string): string => `${k}/${q}`;

/** Whether a family measures the candidate of plane count k and quality key q. */
function measures(family: Family, k: number, q: string): boolean {
  return !family.only || family.only.includes(variantKey(k, q));
}

/** The uniform qualities, then the schedules, of a family: what each candidate writes. */
function familyQualities(family: Family): { key: string; quality: number; fileQualities?: number[] }[] {
  return [
    ...family.qualities.map((q) => ({ key: String(q), quality: q })),
    ...(family.schedules ?? []).map((s) => ({ key: s.join(','), quality: s[s.length - 1], fileQualities: s })),
  ];
}

export const FOLD_PERIOD = 10;
/** Folds left out in turn unless the input names others (lights with index mod FOLD_PERIOD in these). */
export const DEFAULT_FOLDS = [1, 4, 7];

/**
 * Estimator input from the encoder's gathered samples (tiles first, then random pixels),
 * keeping the tiles and `randomPixels` of the random ones. With `inPlace` it reads them
 * from `display` itself (which must then be in shared memory for the estimator's
 * workers) instead of a copy: the encoder's way, a copy less in memory (on item3 33 MB).
 */
export function estimateInput(lights: Vec3[], display: SampleMatrix, samples: number, layout: TileLayout, randomPixels: number, folds?: number[], inPlace = false): EstimateInput {
  const tiles = layout.pixels.length;
  // the random pixels are stratified in raster order: take them evenly spaced, so they
  // still cover the whole image (the first ones alone would all lie near the top)
  const random = samples - tiles;
  const count = Math.min(random, randomPixels);
  const keep: number[] = [];
  for (let k = 0; k < tiles; k++) keep.push(k);
  for (let k = 0; k < count; k++) keep.push(tiles + Math.floor((k * random) / count));
  if (inPlace) return { lights, display, samples: keep.length, layout, folds, stride: samples, randomColumns: Int32Array.from(keep.slice(tiles)) };
  // in shared memory: the estimator's worker threads read it in place (float32: see SampleMatrix)
  const shared = new Float32Array(new SharedArrayBuffer(lights.length * 3 * keep.length * 4));
  const { y } = selectSamplePixels(display, lights.length, samples, keep, shared);
  return { lights, display: y, samples: keep.length, layout, folds };
}

/** Random pixels (besides the tiles) the estimator keeps. */
export const ESTIMATE_RANDOM_PIXELS = 10000;
/** Pixels the encoder samples besides the tiles (seed and count shared with encodeStack). */
export const SAMPLE_PIXELS = 60000;
/**
 * … and for ptm and hsh on display values (or the profile estimate) on images projected
 * on worker threads (4.2 MP and more: parallel.ts projectsInParallel), which take the JPEG
 * coefficient path where they can. There each sample is a dot of its blocks' coefficients,
 * image by image, and each random pixel's MCU has its coefficients kept for it as the image
 * is decoded (a tile's pixels share theirs): at 4096², 20 000 random pixels added about
 * 20–25 ms of a core to each image's decode and 10 000 about 10 (`bench/sample-cost.ts`; the
 * decode alone takes about 45–55, a pass about 100 with the projection). For ptm and hsh
 * they serve only the basis guard, whose leave-one-out reads every sample (it thins them only
 * past twice TERM_CHOICE_COLUMNS), and the fit check; the profile estimate reads the tiles
 * only (a ptm or hsh family fits and scores the tile mosaics; the random pixels serve pca's).
 * Stop 24 cut them from 60 000 to 20 000, stop 31 to 10 000 and then 5 000: hsh 27 at 4096²
 * with the profile estimated, alternating against 10 000, a median of 1.41× the floor against
 * 1.51× (6.0 against 6.4 CPU s, shorter in 7 of 8 rounds); 10 000 against 20 000, 1.51×
 * against 1.57× (6 of 6). Read whole, the guard's samples would then be 85 % tile pixels
 * (58 % with 20 000, 32 % with 60 000), and 12 patches would weigh more in its choice (with
 * 10 000 and 5 000, a ridge near its margin went from 0.1 to 0.03 for ptm 18 on realrti item3
 * scaled up 8×); so the guard reads no more tile pixels than random ones here (every k-th:
 * fit-plan.ts guardSamples, encode.ts guardTileStep). At 4096² (the bench stack, and items 1, 3
 * and 9 scaled up 8×: ptm 18, hsh 27 and 48) every plane file is then that of 20 000; the fit
 * check (5 000 pixels) moves by up to 0.15 dB. lptm, projected from pixels where samples are
 * cheap (its colour estimate, 0.4 dB from its margin, chose hsh 12 with 20 000), keeps
 * 60 000; so do pca (its basis is the samples' principal components), linear values (pixels
 * too) and --basis auto.
 */
export const TERM_SAMPLE_PIXELS = 5000;
const SAMPLE_SEED = 13;

/**
 * Tiles of the estimate: 12 for the colour-profile choice (a difference between two
 * estimates on the same tiles), twice as many for --basis auto, whose choice rests on the
 * estimate's absolute value (more tiles, less spatial sampling error: on the real
 * captures the optimistic errors fell from up to 1.2 dB to 0.7, for a third more time).
 */
export const PROFILE_TILES = 12;
export const AUTO_TILES = 24;

/** The encoder's sampled pixels of a capture: the tile mosaic, then stratified random pixels. */
export function encoderSample(width: number, height: number, tiles = PROFILE_TILES, randomPixels = SAMPLE_PIXELS): { layout: TileLayout; sample: Int32Array } {
  const layout = tileLayout(width, height, tiles);
  const random = samplePixels(width * height, randomPixels, SAMPLE_SEED);
  const sample = new Int32Array(layout.pixels.length + random.length);
  sample.set(layout.pixels);
  sample.set(random, layout.pixels.length);
  return { layout, sample };
}

/**
 * The estimator input of a capture, without encoding: the encoder's sampled pixels (the
 * tile mosaic of `tiles` tiles, then the random pixels) of every image, decoded one at a
 * time (the whole stack is never held), and the three default folds.
 */
export async function captureEstimateInput(input: string, options: { skipMissing?: boolean; exclude?: readonly number[] } = {}, tiles = PROFILE_TILES): Promise<{ input: EstimateInput; pixels: number }> {
  const capture = await readCapture(input, options);
  const { layout, sample } = encoderSample(capture.width, capture.height, tiles);
  const lut = makeLut(capture.depth, 'sRGB');
  const n = capture.images.length;
  const display = new Float32Array(n * 3 * sample.length);
  for (let i = 0; i < n; i++) gatherImageSamples(display, i, sample.length, await decodeImage(capture.images[i], capture), lut, sample);
  const lights = capture.images.map((im) => im.light);
  return { input: estimateInput(lights, display, sample.length, layout, ESTIMATE_RANDOM_PIXELS), pixels: capture.width * capture.height };
}

/**
 * The held-out estimate of one configuration on a capture from the encoder's sampled
 * pixels (the profile choice's 12 tiles) and the three default folds, without encoding:
 * for reports that compare it with the PSNR measured on held-out photos. (A fixed encode
 * records a one-fold estimate, --basis auto one on 24 tiles.)
 */
export async function estimateCapture(input: string, candidate: Candidate, options: { skipMissing?: boolean; exclude?: readonly number[] } = {}): Promise<Estimate> {
  return estimateCandidate((await captureEstimateInput(input, options)).input, candidate);
}

/** The PCA's pixels of the estimator's sample: every 4th tile pixel and all random pixels after the tiles. */
function pcaPixels(input: EstimateInput): number[] {
  const tiles = input.layout.pixels.length;
  const keep: number[] = [];
  for (let k = 0; k < tiles; k += 4) keep.push(k);
  for (let k = tiles; k < input.samples; k++) keep.push(input.randomColumns ? input.randomColumns[k - tiles] : k);
  return keep;
}

/**
 * The PCA's sample for one fold, straight from the display values (no copy of the whole
 * fold): the training lights' rows at `pixels` (pcaPixels), in fitting units (`curve`,
 * e.g. sRGB → linear; identity when absent).
 */
function pcaSubset(input: EstimateInput, rows: readonly number[], pixels: readonly number[], curve?: (v: number) => number): { y: SampleMatrix; s: number } {
  // display values stay float32 (exact); mapped ones are float64
  const out = curve ? undefined : new Float32Array(rows.length * 3 * pixels.length);
  return selectSamplePixels(input.display, rows.length, input.stride ?? input.samples, pixels, out, rows, curve);
}

/**
 * The moments (core/fit.ts sampleCovariance) of the PCA subset (pcaSubset) of the training
 * lights `rows`, taken from those of every light's, made once per input and colour profile:
 * the same numbers, bit for bit (lightsMoments), where each fold and grid of a walk made them
 * again (the covariance was 14 % of the walk's CPU time, stop 27). Undefined without the
 * WebAssembly kernel (its JavaScript fallback then runs per fold, as before).
 */
const allMoments = new WeakMap<SampleMatrix, Map<string, SampleMoments | null>>();
function foldMoments(input: EstimateInput, rows: readonly number[], profile: 'sRGB' | 'RGB'): SampleMoments | undefined {
  let byProfile = allMoments.get(input.display);
  if (!byProfile) allMoments.set(input.display, (byProfile = new Map()));
  let all = byProfile.get(profile);
  if (all === undefined) {
    const n = input.lights.length;
    // read in place (a copy of the PCA's sample of every light, float64 on linear values, was 29 MB on a real capture's 72 lights)
    byProfile.set(profile, (all = sampleCovariance(input.display, n, input.stride ?? input.samples, profile === 'RGB' ? srgbToLinear : undefined, pcaPixels(input))));
  }
  return all ? lightsMoments(all, input.lights.length, rows) : undefined;
}

/**
 * A fold's ptm/hsh fit with the order and ridge the basis guard chooses on all the input's
 * lights (buildTermFit with samples: leave-one-out over the lights; the order no higher than
 * the fold's lights allow), so that the estimate is of the fit the encoder writes rather than
 * of the full order with the smallest ridge. Before stop 34 it was of the latter: on the six
 * real captures (`npx tsx bench/holdout.ts --configs hsh:48:80::,hsh:27:80::,ptm:18:80::,…`,
 * every fifth light held out, the colour profile estimated) hsh 48's estimate ran 2.4 dB
 * under the held-out PSNR measured on average, and 5.0 on item9; the mean gap |measured −
 * estimated| went 2.72 → 1.14 dB for hsh 48, 1.40 → 1.12 for hsh 27, 1.35 → 1.01 for hsh 12,
 * 1.75 → 1.53 for ptm and 1.49 → 1.25 for lptm. The guard's choice reads the PCA's sample
 * (pcaPixels) thinned to GUARD_CHOICE_PIXELS, not the encoder's own samples, so a choice near
 * its margin may differ; it costs 40–100 ms a candidate (at 4096²: 190 ms of a worker for hsh
 * 27's two colour profiles).
 */
function foldTermFit(input: EstimateInput, family: Family, planes: number, trainLights: Vec3[]): Fit {
  const choice = guardChoice(input, family, planes);
  const linear = family.colorProfile === 'RGB';
  return choice ? termFitWithChoice(family.basis, planes, trainLights, choice, linear) : fixedTermFit(family.basis, planes, trainLights, linear);
}

/** Pixels the guard's choice in the estimator reads (about a third of TERM_CHOICE_COLUMNS' pixels, the PCA's sample thinned). */
const GUARD_CHOICE_PIXELS = 10000;

/** buildTermFit's choice (order and ridge) on all the input's lights, per input, profile, basis and planes (and the samples' Gram matrix, per profile). */
const guardChoices = new WeakMap<SampleMatrix, { choices: Map<string, { terms: number; lambda: number } | null>; samples?: { y: Float32Array; columns: number }; grams: Map<string, TermSampleGram> }>();
function guardChoice(input: EstimateInput, family: Family, planes: number): { terms: number; lambda: number } | null {
  const n = input.lights.length;
  if (n < 3) return null;
  const cache = guardCache(input.display);
  const key = guardKey(family.colorProfile, family.basis, planes);
  let choice = cache.choices.get(key);
  if (choice === undefined) {
    if (!cache.samples) {
      const all = pcaPixels(input);
      const step = Math.max(1, Math.floor(all.length / GUARD_CHOICE_PIXELS));
      const pixels = all.filter((_, j) => j % step === 0);
      const rows = Array.from({ length: n }, (_, i) => i);
      const { y, s } = selectSamplePixels(input.display, n, input.stride ?? input.samples, pixels, new Float32Array(n * 3 * pixels.length), rows);
      cache.samples = { y: y as Float32Array, columns: 3 * s };
    }
    // (display values, float32; on linear values the guard's curve maps the columns it reads)
    const samples = { ...cache.samples, curve: family.colorProfile === 'RGB' ? srgbToLinear : undefined, linear: family.colorProfile === 'RGB' };
    const grams = cache.grams;
    const gramOf = (): TermSampleGram => {
      let g = grams.get(family.colorProfile);
      if (!g) grams.set(family.colorProfile, (g = termSampleGram(samples, n)));
      return g;
    };
    const made = buildTermFit(family.basis, planes, input.lights, samples, gramOf).choice;
    cache.choices.set(key, (choice = made ? { terms: made.terms, lambda: made.lambda } : null));
  }
  return choice;
}

/**
 * The order and ridge the encoder's own fit chose (buildTermFit on all the lights, on its guard
 * samples) for a profile, basis and planes: this thread's estimates of them on `display` (an
 * estimate input's samples) then fit each fold with it instead of making the same choice again
 * on their own sample (guardChoice). So they measure the choice the encoder writes, and the
 * profile estimate of a fixed encode, which runs on this thread after the display-value fit
 * when the stack streams (encode.ts), does not pay a second leave-one-out search of its
 * orders and ridges (about 0.1 s at 4096² for hsh 27, a third of the estimate's time). An
 * estimate already made, or one on a worker thread, is not affected.
 */
export function followGuardChoice(display: SampleMatrix, colorProfile: 'sRGB' | 'RGB', basis: BasisName, planes: number, choice: { terms: number; lambda: number }): void {
  const { choices } = guardCache(display);
  const key = guardKey(colorProfile, basis, planes);
  if (!choices.has(key)) choices.set(key, { terms: choice.terms, lambda: choice.lambda });
}

/** guardChoices' entry of a sample matrix, made where there is none. */
function guardCache(display: SampleMatrix): NonNullable<ReturnType<typeof guardChoices.get>> {
  let cache = guardChoices.get(display);
  if (!cache) guardChoices.set(display, (cache = { choices: new Map(), grams: new Map() }));
  return cache;
}

/** The key of a guard choice in guardChoices' entry: profile, basis and planes. */
const guardKey = (colorProfile: 'sRGB' | 'RGB', basis: BasisName, planes: number): string => `${colorProfile}/${basis}/${planes}`;

/** Mean PSNR of the model (decoded planes) at the test lights over the mosaic pixels. */
function scoreFold(info: RtiInfo, decoded: Uint8Array[], test: number[], lights: Vec3[], truth: Uint8Array[], tilePixels: number): number[] {
  const model = createModel(info);
  // every other pixel: the JPEG saw all of them, half are enough to score
  const count = Math.ceil(tilePixels / 2);
  return test.map((t) => shadedPsnr(model, computeRenderWeights(model, lights[t]), decoded, truth[t], 0, count, 2, 2));
}

/** Standard error of a mean from the sum and the sum of squares of `count` values (sample variance). */
function standardError(sum: number, squares: number, count: number): number {
  if (count < 2) return 0;
  const variance = Math.max(0, (squares - (sum * sum) / count) / (count - 1));
  return Math.sqrt(variance / count);
}

/** Per-candidate sums of one fold (see estimateFold); `used` is false where the fold had too few lights. */
export interface FoldSums {
  used: boolean;
  sums: [string, { psnr: number; squares: number; count: number; bytes: number; fixedBytes: number }][];
}

function mosaicSize(layout: TileLayout): { mosaicW: number; mosaicH: number; tilePixels: number } {
  const mosaicW = layout.columns * layout.size;
  const mosaicH = layout.rows * layout.size;
  return { mosaicW, mosaicH, tilePixels: mosaicW * mosaicH };
}

/**
 * Light i's tile mosaic, display values × 65535 rounded (a 16-bit "image", exact for 8-bit
 * input), which a fold projects where it trains on light i, or × 255, what a fold that
 * leaves light i out compares with; each made once per input and light (every fold and
 * family uses them), only when a fold asks for it: a fold needs its training lights' 16-bit
 * mosaics and its left-out lights' 8-bit ones, not both of every light (in a fresh
 * estimate worker the whole of both took 0.25 s of its first fold's 0.43 at 4096²). Where
 * a light's values are 8-bit ones (each k/255 as float32: 8-bit input), its 8-bit mosaic
 * serves for both (trainingMosaics): a third of the memory (with 120 lights, 30 MB less).
 */
const mosaics = new WeakMap<SampleMatrix, Map<number, { wide: (Uint16Array | undefined)[]; narrow: (Uint8Array | undefined)[]; eight: (boolean | undefined)[] }>>();
function mosaicCache(input: EstimateInput, tilePixels: number): { wide: (Uint16Array | undefined)[]; narrow: (Uint8Array | undefined)[]; eight: (boolean | undefined)[] } {
  let byLayout = mosaics.get(input.display);
  if (!byLayout) mosaics.set(input.display, (byLayout = new Map()));
  // (one display matrix may serve inputs of different layouts)
  let cache = byLayout.get(tilePixels);
  if (!cache) byLayout.set(tilePixels, (cache = { wide: [], narrow: [], eight: [] }));
  return cache;
}
function wideMosaic(input: EstimateInput, tilePixels: number, i: number): Uint16Array {
  const cache = mosaicCache(input, tilePixels);
  return (cache.wide[i] ??= scaledRow(new Uint16Array(3 * tilePixels), input.display, i * 3 * (input.stride ?? input.samples), 65535));
}
function narrowMosaic(input: EstimateInput, tilePixels: number, i: number): Uint8Array {
  const cache = mosaicCache(input, tilePixels);
  return (cache.narrow[i] ??= scaledRow(new Uint8Array(3 * tilePixels), input.display, i * 3 * (input.stride ?? input.samples), 255));
}
/** Whether light i's mosaic values are all 8-bit ones: each exactly the float32 of k/255 for its 8-bit mosaic's k. */
function eightBitMosaic(input: EstimateInput, tilePixels: number, i: number): boolean {
  const cache = mosaicCache(input, tilePixels);
  let eight = cache.eight[i];
  if (eight === undefined) {
    const narrow = narrowMosaic(input, tilePixels, i);
    const offset = i * 3 * (input.stride ?? input.samples);
    eight = true;
    for (let k = 0; k < narrow.length && eight; k++) eight = input.display[offset + k] === DISPLAY_8BIT[narrow[k]];
    cache.eight[i] = eight;
  }
  return eight;
}
const DISPLAY_8BIT = makeLut(8, 'sRGB');

/**
 * The training lights' mosaics and the table of their values in fitting units: their 8-bit
 * mosaics where all are 8-bit (the 8-bit table's values are the 16-bit table's at k·257, so
 * a projection by the same kernel sums the same numbers), else their 16-bit ones.
 */
function trainingMosaics(input: EstimateInput, tilePixels: number, train: readonly number[], profile: 'sRGB' | 'RGB'): { images: (Uint8Array | Uint16Array)[]; lut: Float32Array } {
  if (train.every((i) => eightBitMosaic(input, tilePixels, i))) return { images: train.map((i) => narrowMosaic(input, tilePixels, i)), lut: makeLut(8, profile) };
  return { images: train.map((i) => wideMosaic(input, tilePixels, i)), lut: makeLut(16, profile) };
}
/** out[k] = round(display[offset + k] × max) for display values 0…1 (as ⌊x + ½⌋: a third of Math.round's time). */
function scaledRow<T extends Uint8Array | Uint16Array>(out: T, display: SampleMatrix, offset: number, max: number): T {
  for (let k = 0; k < out.length; k++) out[k] = (display[offset + k] * max + 0.5) | 0;
  return out;
}

/** The folds of an estimate (light index mod FOLD_PERIOD left out in turn). */
export function estimateFolds(input: EstimateInput): number[] {
  return input.folds ?? DEFAULT_FOLDS;
}

/** One fold of estimateFamily: fit on the other lights, score the left-out ones, for every (planes, quality) of the family. */
export async function estimateFold(input: EstimateInput, family: Family, fold: number): Promise<FoldSums> {
  const { lights, layout } = input;
  const n = lights.length;
  const { mosaicW, mosaicH, tilePixels } = mosaicSize(layout);
  const variants = familyQualities(family);
  const sums = new Map<string, { psnr: number; squares: number; count: number; bytes: number; fixedBytes: number }>();
  const train: number[] = [];
  const test: number[] = [];
  for (let i = 0; i < n; i++) (i % FOLD_PERIOD === fold ? test : train).push(i);
  if (test.length === 0 || train.length < 4) return { used: false, sums: [] };
  const trainLights = train.map((i) => lights[i]);
  // the PCA needs a sample, not every tile pixel: the random pixels and every 4th tile pixel
  let model: PcaModel | undefined;
  if (family.basis === 'pca') {
    const curve = family.colorProfile === 'RGB' ? srgbToLinear : undefined;
    const pixels = pcaPixels(input);
    const moments = foldMoments(input, train, family.colorProfile);
    // with the moments known, the model reads only the kernel choice's columns: just those are copied
    const kernel = moments ? kernelColumns(pixels.length).map((j) => pixels[j]) : pixels;
    const columns = pcaSubset(input, train, kernel, curve);
    model = buildPcaModel(Math.max(...family.planes), family.resolution, trainLights, columns.y, columns.s, moments);
  }
  const { images, lut } = trainingMosaics(input, tilePixels, train, family.colorProfile);
  // (by light index: scoreFold reads those of the left-out lights)
  const truth: Uint8Array[] = [];
  for (const i of test) truth[i] = narrowMosaic(input, tilePixels, i);
  const counts = family.planes.filter((k) => variants.some((v) => measures(family, k, v.key)));
  const project = (fit: Fit): Float32Array[] => {
    const planes = Array.from({ length: fit.planes }, () => new Float32Array(tilePixels));
    // (viaTable: 8-bit mosaics through their table, as 16-bit ones are: the same sums)
    projectBand({ mode: fit.mode, images, lut, width: tilePixels, rowStart: 0, rowEnd: 1, projection: fit.projection, offset: fit.offset, outputs: fit.outputs, planes, viaTable: true });
    return planes;
  };
  // pca: the components are nested, so every plane count's planes are the first ones of the
  // family's largest count's, projected once, and a file whose planes and quantization are
  // the same in several counts is encoded once. (Each count's own least-squares projection,
  // what the encoder writes, differs from them by at most 1/10 of a quantization step on
  // the real captures: estimates within 0.003 dB, against 0.3 dB of target margin.) The
  // largest count of the whole family, not of the candidates measured, so that a family
  // cut down by Family.only gives the whole family's estimates.
  const top = model ? pcaFitFromModel(model, Math.max(...family.planes)) : undefined;
  const shared = top ? project(top) : undefined;
  // JPEG round trips by file, quality and quantization (and plane count, where planes are not shared)
  const trips = new Map<string, Promise<{ jpeg: Buffer; decoded: Uint8Array }>>();
  // (and each file's interleaved RGB, by file and quantization: the same for every quality)
  const rgbs = new Map<string, Uint8Array>();
  const roundTrip = (file: string, quality: number, bytes: Uint8Array[], j: number, colorspace: string): Promise<{ jpeg: Buffer; decoded: Uint8Array }> => {
    const key = `${file}/${quality}`;
    let trip = trips.get(key);
    if (!trip) {
      let rgb = rgbs.get(file);
      if (!rgb) rgbs.set(file, (rgb = planeFileRgb(bytes, j, mosaicW * mosaicH)));
      trip = encodePlaneRgb(rgb, j, mosaicW, mosaicH, quality, { colorspace }).then(async (jpeg) => {
        const data = await sharp(jpeg).raw().toBuffer();
        return { jpeg, decoded: new Uint8Array(data.buffer, data.byteOffset, data.length) };
      });
      trip.catch(() => undefined); // awaited below (a failure is thrown there)
      trips.set(key, trip);
    }
    return trip;
  };
  for (const k of counts) {
    const measured = variants.filter((v) => measures(family, k, v.key));
    let pca: PcaFit | undefined;
    const fit = model ? (pca = pcaFitFromModel(model, k)) : foldTermFit(input, family, k, trainLights);
    // fit.planes: pca drops components below the storage noise, as the encoder would write them
    const planes = shared ? shared.slice(0, fit.planes) : project(fit);
    const info = datasetInfo({ width: mosaicW, height: mosaicH, ...family, planes: fit.planes, quality: variants[0]?.quality ?? 80, lights: trainLights, pca });
    const { bytes: planeBytes } = quantizePlanes(planes, info, true, 8192);
    const { scale, bias } = info.materials[0];
    const infoBytes = stringifyInfo(info).length + 3 * Math.floor(lights.length - trainLights.length) * 10;
    const files = Math.ceil(fit.planes / 3);
    // the JPEG round trips run on sharp's threads: the next variant's are under way while
    // this thread scores the last one
    const start = (j: number): Promise<{ jpeg: Buffer; decoded: Uint8Array }[]> | null => {
      if (j >= measured.length) return null;
      const v = measured[j];
      const qualities = expandFileQualities(v.fileQualities ?? v.quality, files);
      return Promise.all(
        Array.from({ length: files }, (_, f) => {
          const quality = qualities[f];
          const planesOf = [0, 1, 2].map((c) => `${scale[3 * f + c]},${bias[3 * f + c]}`).join(';');
          return roundTrip(`${shared ? '' : k}/${f}/${planesOf}`, quality, planeBytes, f, info.colorspace);
        }),
      );
    };
    let next = start(0);
    next?.catch(() => undefined);
    for (const [j, v] of measured.entries()) {
      const trip = await next!;
      next = start(j + 1);
      next?.catch(() => undefined);
      const scores = scoreFold(info, trip.map((t) => t.decoded), test, lights, truth, tilePixels);
      const head = trip.reduce((a, b) => a + headers(b.jpeg), 0);
      sums.set(variantKey(k, v.key), {
        psnr: scores.reduce((a, b) => a + b, 0),
        squares: scores.reduce((a, b) => a + b * b, 0),
        count: scores.length,
        bytes: trip.reduce((a, b) => a + b.jpeg.length, 0) - head,
        fixedBytes: infoBytes + head,
      });
    }
  }
  return { used: true, sums: [...sums] };
}

/**
 * The bytes of a JPEG file that do not grow with its pixels: its markers and tables up to
 * the entropy-coded data, and EOI (about 350 for a plane file). Counted per tile mosaic and
 * scaled to the image with the rest, they made a 4096² dataset's estimate about 60 kB a
 * file too large, and a 48² one's a quarter too small.
 */
function headers(jpeg: Uint8Array): number {
  const layout = parseJpeg(jpeg);
  return typeof layout === 'string' ? 0 : layout.scanStart + 2;
}

/**
 * Relative cost of one fold of a family, to hand out the longest first: each plane
 * count's projection, JPEG round trips and scoring grow with its planes, once per
 * quality variant, and a pca fold builds its PCA first. (At 4096² × 60 lights, one fold
 * of auto's families took 0.2–0.3 CPU s for ptm and lptm, 0.9 for hsh 12/27/48 and 2–2.6
 * for pca 3–24: .tmp measurements, in this order.)
 */
export function foldCost(family: Family): number {
  const variants = familyQualities(family);
  const cost = family.planes.reduce((sum, k) => sum + variants.filter((v) => measures(family, k, v.key)).length * (k + 6), 0);
  return cost * (family.basis === 'pca' ? 1.5 : 1);
}

/** The estimates of a family from its folds' sums, in fold order. */
export function mergeFolds(input: EstimateInput, family: Family, folds: readonly FoldSums[]): Estimate[] {
  const { tilePixels } = mosaicSize(input.layout);
  const variants = familyQualities(family);
  const sums = new Map<string, { psnr: number; squares: number; count: number; bytes: number; fixedBytes: number }>();
  let foldsUsed = 0;
  for (const f of folds) {
    if (f.used) foldsUsed++;
    for (const [key, part] of f.sums) {
      const entry = sums.get(key) ?? { psnr: 0, squares: 0, count: 0, bytes: 0, fixedBytes: part.fixedBytes };
      entry.psnr += part.psnr;
      entry.squares += part.squares;
      entry.count += part.count;
      entry.bytes += part.bytes;
      sums.set(key, entry);
    }
  }
  const out: Estimate[] = [];
  for (const k of family.planes)
    for (const v of variants) {
      const e = measures(family, k, v.key) ? sums.get(variantKey(k, v.key)) : undefined;
      if (!e) continue;
      out.push({
        candidate: {
          basis: family.basis,
          planes: k,
          quality: v.quality,
          ...(v.fileQualities ? { fileQualities: v.fileQualities } : {}),
          resolution: family.resolution,
          colorProfile: family.colorProfile,
        },
        psnr: e.count ? e.psnr / e.count : 0,
        standardError: standardError(e.psnr, e.squares, e.count),
        bpp: e.bytes / (tilePixels * Math.max(1, foldsUsed)),
        fixedBytes: e.fixedBytes,
      });
    }
  return out;
}

/** Estimate held-out PSNR and size of every (planes, quality) of a family, sharing the fits. */
export async function estimateFamily(input: EstimateInput, family: Family): Promise<Estimate[]> {
  const parts: FoldSums[] = [];
  for (const fold of estimateFolds(input)) parts.push(await estimateFold(input, family, fold));
  return mergeFolds(input, family, parts);
}

/** The family of one candidate alone (its quality, or its per-file schedule). */
export function candidateFamily(candidate: Candidate): Family {
  const { fileQualities, ...rest } = candidate;
  return { ...rest, planes: [candidate.planes], qualities: fileQualities ? [] : [candidate.quality], schedules: fileQualities ? [fileQualities] : [] };
}

/** Whether a family measures a candidate (its basis, grid and profile, one of its plane counts, and its uniform quality or per-file schedule). */
export function familyHolds(f: Family, c: Candidate): boolean {
  return (
    f.basis === c.basis &&
    f.resolution === c.resolution &&
    f.colorProfile === c.colorProfile &&
    f.planes.includes(c.planes) &&
    (c.fileQualities ? (f.schedules ?? []).some((s) => s.join() === c.fileQualities!.join()) : f.qualities.includes(c.quality))
  );
}

/** Whether two candidates are the same configuration. */
export function sameCandidate(a: Candidate, b: Candidate): boolean {
  return a.basis === b.basis && a.planes === b.planes && a.resolution === b.resolution && a.colorProfile === b.colorProfile && a.quality === b.quality && (a.fileQualities ?? []).join() === (b.fileQualities ?? []).join();
}

/** Estimate held-out PSNR and size of one candidate. */
async function estimateCandidate(input: EstimateInput, candidate: Candidate): Promise<Estimate> {
  const [e] = await estimateFamily(input, candidateFamily(candidate));
  return e;
}
