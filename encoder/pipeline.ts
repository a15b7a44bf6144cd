/**
 * From decoded images to float coefficient planes. The encoder asks for the planes
 * through `computePlanes`, handing it a fit builder; this module decides how images
 * are decoded, kept and projected (bands, workers, memory). Every run also gathers the
 * samples of a fixed set of pixels (for model choice, PCA and the fit check), so no
 * caller needs the decoded stack itself.
 *
 * Two ways through, both decoding two images at a time (sharp on libuv threads, as
 * the decode floor does):
 * - streaming, when the caller hands over a separable or lrgb fit up front (ptm, hsh,
 *   lptm: the fit depends on the lights only): images are projected in groups as soon as
 *   they are decoded, into planes held in the kernels' WebAssembly memory (lrgb: in
 *   ordinary memory, LrgbAccumulator), and dropped, so at
 *   most two groups of images are ever in memory (less than the whole stack, see
 *   STREAM_BYTES) and projection overlaps decoding. A fit that the samples may still
 *   change (the colour profile, the basis guard) streams as a guess (StreamGuess), settled
 *   once the last image is decoded; a different settled fit streams the stack again.
 *   Large images (worker threads) of 8-bit baseline JPEG files fitted on display values
 *   take the coefficient path instead (jpegSeparable): the planes and the samples in one
 *   pass over the files' DCT coefficients, on worker threads, nothing decoded to pixels
 *   (at 4096² × 60, ptm 18: 1.46–1.57× the decode floor against 1.74–1.88× streamed, 1.8 GB peak against 2.9);
 *   lptm as well, as the separable PTM fit of its luminance projection, turned into its
 *   planes once the guess stands (jpegLrgb);
 * - whole stack, when the fit needs the samples (pca, or a colour profile chosen from
 *   them): every image is kept, the fit is built, then projected band by band.
 * The whole stack is decoded, held and projected on worker threads, a run of
 * consecutive images each (parallel.ts StackWorkers). Small images, or one thread, are
 * decoded and projected on the main thread from sharp's buffers in place.
 * Large stacks of 8-bit baseline JPEG files fitted on display values (and smaller ones that
 * holding whole would take to the memory bar: coefficientsAnySize) are not decoded to
 * pixels at all on the whole-stack path: the samples come from one pass over the files'
 * DCT coefficients and the planes from a second (jpeg-stack.ts, core/jpeg-dct.ts), which
 * replays the coefficients the first kept (about 3 bytes each) where they fit; nothing of
 * the stack is held (at 4096² × 60, pca 9: 1.9–2.0 GB peak against 3.9–4.1 decoded and
 * held, and about 10 % faster).
 */
import { collectGarbage } from './gc.ts';
import { integerSteps, JointPlaneAccumulator, LrgbAccumulator, PlaneAccumulator, projectBand, type ProjectionMode } from '../core/project.ts';
import { decodeImages, gatherImageSamples, type Capture, type ImageData } from './read-stack.ts';
import { projectsInParallel, StackWorkers } from './parallel.ts';
import { JpegWorkers, jpegStackLayouts, keepsCoefficients, linearLut, type JpegFit, type LentThreads } from './jpeg-stack.ts';
import type { JpegLayout } from '../core/jpeg-dct.ts';
import { lrgbTransform, type SampleMatrix } from '../core/fit.ts';
import { quantileStep, quantizedRanges, type CodedFiles, type PlaneCodes, type PlaneRange } from '../core/quantize.ts';
import { SpilledPlanes } from './spill.ts';
import { touchedOnceFloat32 } from './touched-once.ts';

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

/**
 * A fit built before a choice it depends on is settled: the planes are projected with
 * `fit` while `confirm` settles; it resolves to null (keep them) or to the fit to
 * project instead.
 */
export interface SpeculativeFit {
  fit: Fit;
  confirm: Promise<Fit | null>;
  /** Called once the planes are projected, before waiting for `confirm` (e.g. to help settle it). */
  whileWaiting?: () => Promise<void>;
}

/**
 * A separable or lrgb fit to stream with before any pixel is read, and what settles it
 * once the samples are in (the colour-profile estimate, the basis guard): the fit to keep
 * (equal to `guess`: the streamed planes stand) or another, which the stack is streamed
 * again with (on the same plane memory where its planes are of the same kind).
 */
export interface StreamGuess {
  guess: Fit;
  /** A fit builder, as computePlanes takes: called with the samples once the last image is decoded. */
  settle: FitBuilder;
}

/** What builds a fit from the gathered samples (N × 3S): the fit, or a speculative one. */
export type FitBuilder = (samples: SampleMatrix) => Fit | SpeculativeFit | Promise<Fit | SpeculativeFit>;

/** The fit a builder's result comes to: a speculative one's confirmed fit, once `whileWaiting` (called first) is done. */
export async function settledFit(result: Fit | SpeculativeFit | Promise<Fit | SpeculativeFit>): Promise<Fit> {
  const built = await result;
  if (!('confirm' in built)) return built;
  await built.whileWaiting?.();
  return (await built.confirm) ?? built.fit;
}

export interface PipelineOptions {
  capture: Capture;
  lut: Float32Array;
  threads: number;
  /** Pixel indices whose samples are gathered (N × 3S, column 3s + c). */
  samplePixels: Int32Array;
  onDecode?: (done: number, total: number) => void;
  onProject?: (rows: number, total: number) => void;
  /** Streaming: images per group (default: as many as the memory budget allows). */
  groupImages?: number;
  /** Streaming: bytes the planes and the images held may take together (default and most STREAM_BYTES). */
  streamBytes?: number;
  /** Images of at least this many pixels are decoded and projected on worker threads (default: parallel.ts INLINE_PIXELS). */
  parallelFromPixels?: number;
  /**
   * Fits of such images (pca; ptm and hsh in one pass), where every file is an 8-bit
   * baseline JPEG and the fit is on display values: projected on the files' DCT
   * coefficients (jpeg-stack.ts) unless this is false (RTI_JPEG=pixels in encode.ts).
   */
  jpegCoefficients?: boolean;
  /**
   * With jpegCoefficients: images smaller than parallelFromPixels too (a stack that holding
   * whole would take over the memory bar, encode.ts holdsPastBar), on worker threads.
   */
  coefficientsAnySize?: boolean;
  /**
   * A stack that holding whole with its planes would take over the memory bar (encode.ts
   * holdsPastBar), for a fit that needs the samples first (pca): where it does not take the
   * files' coefficients (PNG, TIFF, 16-bit or progressive files), sampled in a first pass and
   * then streamed to the planes (sampleThenStream), never held.
   */
  streamPastBar?: boolean;
  /**
   * A stack decoded and held whole on this thread (decodeFitProject): the most bytes the
   * held images and the fit's float planes may take together. Where a fit's planes would
   * pass it (--basis auto choosing pca 24 or hsh 48 beside a stack of a few megapixels), the
   * held images are let go once the fit is built and the planes are streamed from a second
   * decode (streamSeparable). Unset: the planes are projected from the held images.
   * (A plane value counts HELD_PLANE_VALUE_BYTES: its float and the byte it is quantized to.)
   */
  holdBytes?: number;
  /**
   * ptm and hsh in one pass on coefficients (jpegSeparable): hold the planes as 16-bit codes
   * (PipelineResult.coded, half the memory) where their precision serves the written bytes
   * (separableCodes); encode.ts asks for it. `sharedScale`: the planes will be quantized with
   * one step (planeQuantization's `shared`, its default), which the precision is judged against.
   */
  planeCodes?: boolean;
  sharedScale?: boolean;
  /** The coefficient path: keep the coefficients between its two passes (default: where they fit, jpeg-stack.ts keepsCoefficients). */
  keepCoefficients?: boolean;
  /**
   * The most bytes of float planes one pass over the stack may hold (default: what
   * passStreamBytes leaves beside two groups of images). A separable fit with more is made in passes, each projecting a share of its terms (whole plane files: a
   * term's three planes), the planes of every pass but the last spilled to `spillFolder`:
   * on the kept coefficients of a large stack of baseline JPEG files (jpegWhole), else
   * streaming the decoded images (streamInPasses). Without a spill folder: one pass.
   */
  passPlaneBytes?: number;
  spillFolder?: string;
  /** In passes: the most bytes a pass may hold in planes and images together (in place of streamBytes where smaller). */
  passStreamBytes?: number;
}

export interface PipelineResult {
  /**
   * Every plane; where planes were spilled (`spilled`), the first `spilled.count` are empty
   * placeholders; none where they are held as codes (`coded`).
   */
  planes: Float32Array[];
  /**
   * The planes as 16-bit codes, value ≈ lo + code · step (PipelineOptions.planeCodes), in
   * place of `planes`: per plane file (planes 3j … 3j + 2) one array, its codes interleaved.
   */
  coded?: CodedFiles;
  samples: SampleMatrix;
  fit: Fit;
  /** The planes of the passes before the last, on disk (streamInPasses); the caller removes them. */
  spilled?: SpilledPlanes;
  /** Each plane's quantization range, where it was taken as the planes were made (the range quantileRange takes of the plane). */
  ranges?: PlaneRange[];
  /**
   * The stack's worker threads, lent for the plane files once the planes are made (they
   * encode plane-encode.ts's messages: no thread need start for the files); the caller
   * ends them (close()) whatever happens.
   */
  lent?: LentThreads;
}

/**
 * Streaming memory: the float planes plus the images held (at most two groups' worth,
 * decoding included) stay under this many bytes. Each group is one pass over the planes
 * (read and written), so the bigger the groups the less memory traffic; at 4096² × 60
 * this gives groups of 20 images for ptm (1.2 GB of planes), 15 for hsh 27 (1.8 GB).
 */
const STREAM_BYTES = 3.3e9;
/** Smallest group (below it the passes over the planes cost more than they save). */
const MIN_GROUP = 4;

/**
 * The streaming groups' sizes, in order: groups of `group` images, except that the last
 * ones halve down to MIN_GROUP (…, group, 16, 8, 4 from the end) and the first takes what
 * is left. The last group is projected only once its last image is decoded, with the
 * decoders done and one core idle: at 4096² × 60 ptm, three groups of 20 left 0.9 s of
 * projection after the decode. A tail of small groups leaves a few images' worth, for
 * a pass or two more over the planes while the decode still runs.
 */
export function groupSizes(n: number, group: number): number[] {
  const fromEnd: number[] = [];
  let left = n;
  for (let g = MIN_GROUP; left > 0; g = Math.min(group, 2 * g)) {
    const size = Math.min(left, g < group && left > g ? g : group);
    fromEnd.push(size);
    left -= size;
  }
  return fromEnd.reverse();
}
/** Pixels per band of rows: the unit of main-thread work between two looks at the event loop. */
const BAND_PIXELS = 1 << 18;

const nextTurn = (): Promise<void> => new Promise((resolve) => setImmediate(resolve));

/**
 * Decode, fit and project. `fit` is either a fit known before any pixel is read (it
 * then streams, see above) or a builder that receives the gathered samples (N × 3S).
 *
 * @example
 * const { planes, samples } = await computePlanes({ capture, lut, threads: 2, samplePixels }, buildTermFit('ptm', 18, lights));
 */
export async function computePlanes(options: PipelineOptions, fit: Fit | StreamGuess | FitBuilder): Promise<PipelineResult> {
  const guess = typeof fit !== 'function' && 'guess' in fit ? fit : null;
  // what the whole-stack path projects, where the stack does not stream
  let whole = guess ? guess.settle : (fit as Exclude<typeof fit, StreamGuess>);
  const known = guess ? guess.guess : typeof whole === 'function' ? null : whole;
  // large stacks of baseline JPEG files on display values, a separable fit known up front, in one pass: on their
  // coefficients. Planes as codes take half the bytes of floats, so that a fit whose float planes would take passes
  // (hsh 48 at 4096² × 60) takes one where the codes fit the pass budget with the quantile ranges' strided values
  // beside them (codeBytesPerValue). A guess among them too: where the samples settle it otherwise, the settled fit
  // is projected again into the same memory, a second decode of the files, against the samples pass and the float
  // passes the other path takes whatever the settle finds (hsh 48 at 4096² × 60: 4.4 s held, 8.1 s settled
  // otherwise, against 9.6 s; at 2232 × 2312 × 60, 1.73 s against 1.98; docs/encode-speed.md, stop 32).
  const oneCodePass = !!options.planeCodes && !!known && termShares(options, known, codeBytesPerValue(options.capture.width * options.capture.height), false).length === 1;
  // lptm likewise, as the separable PTM fit of its luminance projection, turned into its planes once the guess stands (jpegLrgb)
  if (known?.mode === 'lrgb' && options.jpegCoefficients !== false && options.planeCodes && projectsInParallel(options.capture.width * options.capture.height, options.threads, options.parallelFromPixels)) {
    const direct = await jpegLrgb(options, known, guess);
    if (direct) return direct;
  }
  if (known?.mode === 'separable' && options.jpegCoefficients !== false && (termShares(options, known).length === 1 || oneCodePass) && projectsInParallel(options.capture.width * options.capture.height, options.threads, options.parallelFromPixels)) {
    try {
      const direct = await jpegSeparable(options, known, guess);
      if (direct) return direct;
    } catch (e) {
      // codes that did not serve a fit whose float planes need passes: that fit, without codes (the other paths, in
      // passes), the codes' memory let go of first (collectGarbage; else counted as held, as in jpegSeparable)
      if (!(e instanceof FloatsInPasses)) throw e;
      return computePlanes({ ...afterGarbage(options, e.held), planeCodes: false }, e.fit);
    }
  }
  if (known?.mode === 'separable' && termShares(options, known).length > 1) {
    // planes past the pass budget: on a large stack of baseline JPEG files, in passes over
    // their kept coefficients (jpegWhole); else streamed in passes over the decoded images
    if (!(await takesCoefficients(options, known))) {
      const passed = await streamInPasses(options, known, guess);
      if (!('whole' in passed)) return passed;
      whole = passed.whole;
    }
  } else if (known?.mode === 'separable' || known?.mode === 'lrgb') {
    // the guess is settled as soon as the samples are in, while the last images are projected
    // (a speculative result's whileWaiting, e.g. this thread helping with its estimates, once they are)
    let settling: Promise<Fit | SpeculativeFit> | undefined;
    const streamed = await streamSeparable(options, known, undefined, guess ? (samples) => void (settling = Promise.resolve(guess.settle(samples))).catch(() => undefined) : undefined);
    if (streamed && !guess) return streamed;
    if (streamed && guess) {
      const settled = await settledFit(settling ?? guess.settle(streamed.samples));
      if (sameFit(settled, known, options.lut)) return streamed;
      // (a second decode of the stack: what the guess got wrong costs one more pass)
      const again = settled.mode === 'separable' || settled.mode === 'lrgb' ? await streamSeparable(options, settled, streamed) : null;
      if (again) return again;
      whole = settled;
    }
  }
  const large = projectsInParallel(options.capture.width * options.capture.height, options.threads, options.parallelFromPixels);
  // large stacks of baseline JPEG files: projected on their coefficients, never held (jpeg-stack.ts)
  if ((large || options.coefficientsAnySize) && options.jpegCoefficients !== false) {
    const layouts = await jpegStackLayouts(options.capture);
    if (layouts) return jpegWhole(options, whole, layouts, large);
  }
  if (options.streamPastBar) return sampleThenStream(options, whole, large);
  return pixelWhole(options, whole, large);
}

/** Whether the whole-stack path would project `fit` on the files' coefficients (a large stack of baseline JPEG files, display values). */
async function takesCoefficients(options: PipelineOptions, fit: Fit): Promise<boolean> {
  const large = projectsInParallel(options.capture.width * options.capture.height, options.threads, options.parallelFromPixels);
  if (!(large || options.coefficientsAnySize) || options.jpegCoefficients === false || !linearLut(fit.lut ?? options.lut)) return false;
  return (await jpegStackLayouts(options.capture)) !== null;
}

/**
 * A stack too large to hold with its planes (PipelineOptions.streamPastBar), for a fit that
 * needs the samples first: the samples in a pass of their own (each image decoded and
 * dropped), the fit (a speculative one confirmed first: nothing is projected before), then
 * the planes streamed from a second decode of the stack (a joint fit: JointPlaneAccumulator).
 * PNG 3000² × 20 lights, pca 9 held whole, peaked at 1046 MB against a bar of 1002.
 */
async function sampleThenStream(options: PipelineOptions, fit: Fit | FitBuilder, large: boolean): Promise<PipelineResult> {
  const samples = await sampleStack(options);
  const result = typeof fit === 'function' ? await fit(samples) : fit;
  const speculative = 'confirm' in result ? result : null;
  await speculative?.whileWaiting?.();
  const built = (await speculative?.confirm) ?? (speculative ? speculative.fit : (result as Fit));
  // (the first pass's decoded images let go of)
  return (await streamAgain(options, built, samples)) ?? pixelWhole(options, built, large);
}

/**
 * The planes of `built` streamed from another decode of the stack, the samples in hand (no
 * gathering again), once the decoded images held before are let go (collectGarbage); null for
 * an lrgb fit, or where the planes take more than the kernels' memory holds.
 */
async function streamAgain(options: PipelineOptions, built: Fit, samples: SampleMatrix): Promise<PipelineResult | null> {
  collectGarbage();
  return built.mode === 'lrgb' ? null : streamSeparable(options, built, { samples });
}

/** The whole-stack path on decoded pixels: large images on worker threads, which start now (before the capture is decoded). */
async function pixelWhole(options: PipelineOptions, fit: Fit | FitBuilder, large: boolean): Promise<PipelineResult> {
  const stack = large ? new StackWorkers(options.threads, options.capture.images.length) : undefined;
  try {
    return await decodeFitProject(options, fit, stack);
  } finally {
    await stack?.close();
  }
}

/**
 * The whole-stack path on JPEG coefficients: the samples (the images shared among the
 * workers), the fit, then the planes (the images shared again, each file decoded a second
 * time). A fit on linear values cannot be projected on coefficients, nor here an lrgb one
 * (only a streamed one is: jpegLrgb): it is projected from the decoded pixels instead (a
 * second decode of the stack).
 */
async function jpegWhole(options: PipelineOptions, fit: Fit | FitBuilder, layouts: JpegLayout[], large: boolean): Promise<PipelineResult> {
  const { capture } = options;
  const workers = new JpegWorkers(options.threads);
  let built: Fit;
  let samples: Float32Array;
  const lending = workers.lending();
  try {
    // (the coefficients kept where they fit, so that the planes' pass decodes nothing again)
    const keep = options.keepCoefficients ?? (await keepsCoefficients(capture, layouts, options.threads));
    samples = await workers.samples(capture, options.lut, options.samplePixels, options.onDecode, keep);
    const result = typeof fit === 'function' ? await fit(samples) : fit;
    const speculative = 'confirm' in result ? result : null;
    built = speculative ? speculative.fit : (result as Fit);
    const job = (f: Fit): JpegFit => ({ mode: f.mode as JpegFit['mode'], projection: f.projection, offset: f.offset, outputs: f.outputs, planes: f.planes });
    const project = async (f: Fit): Promise<{ planes: Float32Array[]; spilled?: SpilledPlanes } | null> => {
      const line = f.mode === 'lrgb' ? null : linearLut(f.lut ?? options.lut);
      if (!line || f.mode === 'lrgb') return null;
      const shares = termShares(options, f);
      if (shares.length === 1) return { planes: await workers.project(capture, layouts, job(f), line, undefined, options.onProject, keep) };
      // planes past the pass budget: a share of the terms a pass (replays of the kept coefficients where they were kept)
      const { planes, spilled } = await spillingPasses(shares.length, options.spillFolder as string, async (k, previous?: { planes: Float32Array[] }) => ({
        planes: await workers.project(capture, layouts, job(termSlice(f, shares[k])), line, undefined, acrossPasses(options.onProject, k, shares.length), keep, { keepAfter: keep && k < shares.length - 1, into: previous?.planes }),
      }));
      return { planes, spilled };
    };
    let projected = await project(built);
    await speculative?.whileWaiting?.();
    const replacement = await speculative?.confirm;
    if (replacement) {
      built = replacement;
      await projected?.spilled?.remove();
      // (the speculative planes let go of before the replacement's are made: collectGarbage)
      projected = null;
      collectGarbage();
      projected = await project(built);
    }
    if (projected) return lending.lend({ planes: projected.planes, samples, fit: built, ...(projected.spilled ? { spilled: projected.spilled } : {}) });
  } finally {
    await lending.closeUnlent();
  }
  // (linear values: a separable fit streams, in passes where its planes need them, and so does a joint one (pca:
  // JointPlaneAccumulator; this path serves only large stacks and those that held whole would come near the memory
  // bar, coefficientsAnySize); lrgb is held; the speculative planes and the workers' kept coefficients let go of
  // first: collectGarbage)
  collectGarbage();
  if (built.mode === 'separable') {
    const streamed = termShares(options, built).length > 1 ? await streamInPasses(options, built, null) : await streamSeparable(options, built);
    if (streamed && !('whole' in streamed)) return streamed;
  }
  if (built.mode === 'joint') {
    // (the samples are in: the stream only projects)
    const streamed = await streamSeparable(options, built, { samples });
    if (streamed) return streamed;
  }
  return pixelWhole(options, built, large);
}

/**
 * Planes up to this size stream in one pass whatever passStreamBytes leaves (encode.ts'
 * model of it goes below zero for stacks of under about 100 MB, which are held whole unless
 * a caller asks them to stream: there it would split the planes a term a pass). At 1024² ×
 * 60 (bar 545 MB, model 145 MB) hsh 48's 201 MB of planes in one pass peaked at 553–559 MB,
 * over the bar; hsh 27's 113 MB at 419–436 MB.
 */
const PASS_MIN_PLANE_BYTES = 64e6;

/**
 * The most float-plane bytes one PlaneAccumulator holds: its WebAssembly memory is at most
 * 65535 pages of 64 KiB, and the kernels' own layout (a band of a group's images) comes first.
 */
const ACCUMULATOR_PLANE_BYTES = 3.9e9;

/**
 * The terms of each pass of a separable fit, as [first, end) ranges: one pass
 * where its planes fit `passPlaneBytes` (and a PlaneAccumulator), else the fewest passes
 * that do, of nearly equal shares (the first the largest, so that the later ones fit in
 * its memory). One pass where no spill folder is given.
 */
export function termShares(options: Pick<PipelineOptions, 'capture' | 'passPlaneBytes' | 'passStreamBytes' | 'spillFolder'>, fit: Pick<Fit, 'mode' | 'outputs' | 'planes'>, bytesPerValue = 4, holdsImages = true): [number, number][] {
  const t = fit.outputs;
  const { width, height, depth } = options.capture;
  const perTerm = 3 * width * height * bytesPerValue;
  // (what a pass may hold, less two groups of the smallest size: the images a stream of decoded pixels holds beside
  // its planes. A pass on the files' coefficients, `holdsImages` false, holds none: with them counted, hsh 27 at
  // 4096² × 30, codes and strided values 1.02 GB against 1.01, took a pass that kept the coefficients and two more
  // that replayed them, 6.6 s against a floor of 1.9)
  const images = holdsImages ? 2 * MIN_GROUP * width * height * 3 * (depth / 8) : 0;
  const fromStream = options.passStreamBytes === undefined ? Infinity : Math.max(PASS_MIN_PLANE_BYTES, options.passStreamBytes - images);
  const limit = Math.min(options.passPlaneBytes ?? fromStream, ACCUMULATOR_PLANE_BYTES);
  if (fit.mode !== 'separable' || fit.planes !== 3 * t || !options.spillFolder || t * perTerm <= limit) return [[0, t]];
  let passes = 2;
  while (passes < t && Math.ceil(t / passes) * perTerm > limit) passes++;
  const shares: [number, number][] = [];
  for (let k = 0, first = 0; k < passes; k++) {
    const size = Math.ceil((t - first) / (passes - k));
    shares.push([first, first + size]);
    first += size;
  }
  return shares;
}

/** Terms [first, end) of a separable fit: its rows of P, and their planes. */
export function termSlice(fit: Fit, [first, end]: [number, number]): Fit {
  const n = fit.projection.length / fit.outputs;
  return { ...fit, projection: fit.projection.slice(first * n, end * n), outputs: end - first, planes: 3 * (end - first) };
}

/**
 * Stream a separable fit whose planes do not fit in memory with the images (termShares) in
 * passes over the stack, each projecting its share of the terms on the memory of the
 * first; the planes of each pass but the last are spilled to disk (SpilledPlanes, with
 * their quantization ranges) before the next. A guess is settled on the first pass's
 * samples: a settled fit of other first terms streams that pass again, one that fits in
 * one pass streams once on its memory. `{ whole }`: a fit to take the whole-stack path
 * (the planes could not be streamed). Each pass decodes the stack again: the progress
 * reported runs over all of them.
 */
async function streamInPasses(options: PipelineOptions, known: Fit, guess: StreamGuess | null): Promise<PipelineResult | { whole: Fit }> {
  let shares = termShares(options, known);
  const passOptions = (k: number): PipelineOptions => ({
    ...options,
    streamBytes: Math.min(options.streamBytes ?? Infinity, options.passStreamBytes ?? Infinity),
    onDecode: acrossPasses(options.onDecode, k, shares.length),
    onProject: acrossPasses(options.onProject, k, shares.length),
  });
  let fit = known;
  let settling: Promise<Fit | SpeculativeFit> | undefined;
  let pass = await streamSeparable(passOptions(0), termSlice(fit, shares[0]), undefined, guess ? (samples) => void (settling = Promise.resolve(guess.settle(samples))).catch(() => undefined) : undefined);
  if (!pass) return { whole: fit };
  if (guess) {
    const settled = await settledFit(settling ?? guess.settle(pass.samples));
    if (!sameFit(settled, fit, options.lut)) {
      fit = settled;
      const settledShares = settled.mode === 'separable' ? termShares(options, settled) : [[0, settled.outputs] as [number, number]];
      if (settledShares.length === 1) {
        // (another basis or order, in one pass: on the first pass's memory where it fits there)
        const capacity = pass.fit.outputs;
        const once = (settled.mode === 'lrgb' || settled.outputs <= capacity ? await streamSeparable(options, settled, pass) : null) ?? (await streamSeparable(options, settled));
        return once ?? { whole: settled };
      }
      shares = settledShares;
      const first = termSlice(settled, settledShares[0]);
      if (!sameFit(first, pass.fit, options.lut)) {
        pass = (settledShares[0][1] <= pass.fit.outputs ? await streamSeparable(passOptions(0), first, pass) : null) ?? (await streamSeparable(passOptions(0), first));
        if (!pass) return { whole: settled };
      }
    }
  }
  const { planes, spilled, last } = await spillingPasses(
    shares.length,
    options.spillFolder as string,
    async (k, previous) => {
      const next = await streamSeparable(passOptions(k), termSlice(fit, shares[k]), previous);
      if (!next) throw new Error(`streaming pass ${k + 1} of ${shares.length}: no memory for its planes`);
      return next;
    },
    pass,
  );
  return { planes, samples: last.samples, fit, spilled };
}

/**
 * Run `count` passes (`first`: the first one's result, already in hand), the planes of
 * each but the last spilled before the next, which may overwrite their memory; the planes
 * of all, those spilled as empty placeholders. The spill is removed where a pass fails.
 */
async function spillingPasses<T extends { planes: Float32Array[] }>(count: number, folder: string, pass: (k: number, previous: T | undefined) => Promise<T>, first?: T): Promise<{ planes: Float32Array[]; spilled: SpilledPlanes; last: T }> {
  const spilled = new SpilledPlanes(folder);
  let last = first;
  try {
    for (let k = first ? 1 : 0; k < count; k++) {
      if (last) await spilled.add(last.planes);
      last = await pass(k, last);
    }
  } catch (e) {
    await spilled.remove();
    throw e;
  }
  const done = last as T;
  return { planes: [...Array.from({ length: spilled.count }, () => new Float32Array(0)), ...done.planes], spilled, last: done };
}

/** Pass k of `count`'s progress, reported as one run over all of them. */
function acrossPasses(report: ((done: number, total: number) => void) | undefined, k: number, count: number): ((done: number, total: number) => void) | undefined {
  return report && ((done, total) => report(k * total + done, count * total));
}

/**
 * A separable fit known before any pixel is read (ptm, hsh), of a large stack of baseline
 * JPEG files on display values: the planes and the samples in one pass over the files'
 * coefficients, the images shared among the workers. A guess the samples settle otherwise
 * is projected again on coefficients where it can be (display values), else streamed on
 * pixels. Null where the stack is not such files (then it streams on pixels).
 */
async function jpegSeparable(options: PipelineOptions, known: Fit, guess: StreamGuess | null): Promise<PipelineResult | null> {
  const line = linearLut(known.lut ?? options.lut);
  const layouts = line ? await jpegStackLayouts(options.capture) : null;
  if (!line || !layouts) return null;
  const projected = await projectOnCodes(options, known, guess, line, layouts);
  if (!('settled' in projected)) return projected;
  // (linear values or lrgb: on decoded pixels, a second pass over the stack, in passes where its float planes need
  // them. The first projection's planes are garbage by now, but take memory until they are collected: collected
  // first where the process allows it, and else counted as held)
  const { settled } = projected;
  const stream = afterGarbage(options, projected.held);
  if (settled.mode === 'separable' && termShares(stream, settled).length > 1) {
    const passed = await streamInPasses(stream, settled, null);
    if (!('whole' in passed)) return passed;
  }
  return (await streamSeparable(stream, settled)) ?? pixelWhole(stream, settled, true);
}

/**
 * jpegSeparable's projection on the files' coefficients: the planes of `known` (with the samples), and where a guess
 * is settled otherwise, of the settled fit where it can be projected there too; else that fit, for jpegSeparable to
 * stream on pixels, and the bytes the first projection took (its planes and strided values).
 */
async function projectOnCodes(options: PipelineOptions, known: Fit, guess: StreamGuess | null, line: { scale: number; shift: number }, layouts: JpegLayout[]): Promise<PipelineResult | { settled: Fit; held: number }> {
  const { capture } = options;
  const n = capture.images.length;
  const samples = touchedOnceFloat32(n * 3 * options.samplePixels.length);
  const workers = new JpegWorkers(options.threads);
  let settled: Fit;
  let held = 0;
  const lending = workers.lending();
  try {
    // (the planes' quantization ranges from the values quantileRange would read, gathered as the rows are made: no pass over the planes after)
    const pixels = capture.width * capture.height;
    const strided = (f: Fit) => stridedValues(f.planes, pixels);
    // The planes of fit f (with the samples, where asked), as codes where asked for; their
    // ranges computed on the workers (idle once the planes are made) while this thread
    // settles the fit. Codes that do not serve the ranges (a value clamped, too coarse a
    // step) are projected again as floats.
    // (`into`: an earlier projection's code files or float planes, and its strided values, overwritten: a second pass takes no more memory than the first)
    const projectFit = async (f: Fit, l: { scale: number; shift: number }, sampling?: { samplePixels: Int32Array; samples: Float32Array; lut: Float32Array }, into?: { coded: Uint16Array[] | null; planes: Float32Array[] | null; values: ReturnType<typeof strided> }) => {
      const values = into && into.values.values.length >= f.planes ? { step: into.values.step, values: into.values.values.slice(0, f.planes) } : strided(f);
      const codes = options.planeCodes ? separableCodes(f, l, n) : null;
      const clamped = new Int32Array(new SharedArrayBuffer(4 * f.planes));
      const codesInto = into?.coded && into.coded.length >= f.outputs ? { into: into.coded } : {};
      const planesInto = into?.planes && into.planes.length >= f.planes ? { into: into.planes } : {};
      let coded = codes ? await workers.projectCodes(capture, layouts, separableJob(f), l, { codes, clamped }, sampling, options.onProject, { strided: values, ...codesInto }) : null;
      const planes = coded ? null : await workers.project(capture, layouts, separableJob(f), l, sampling, options.onProject, false, { strided: values, ...planesInto });
      const ranges = workers.ranges(values.values);
      // (a failure is the settle's to report first, or is awaited by result())
      ranges.catch(() => undefined);
      const result = async (): Promise<Pick<PipelineResult, 'planes' | 'coded' | 'ranges'>> => {
        const r = await ranges;
        if (coded && codes && codesServe(codes, clamped, r, options.sharedScale ?? true)) return { planes: [], coded: { files: coded, codes }, ranges: r };
        if (planes) return { planes, ranges: r };
        // (float planes past one pass's budget: in passes, by the other paths; the codes' memory let go first)
        const codeBytes = byteTotal(coded ?? []) + byteTotal(values.values);
        coded = null;
        if (termShares(options, f).length > 1) throw new FloatsInPasses(f, codeBytes);
        // (the strided values' memory too: their ranges are read)
        const floats = await workers.project(capture, layouts, separableJob(f), l, undefined, options.onProject, false, { strided: values });
        return { planes: floats, ranges: await workers.ranges(values.values) };
      };
      return { result, ranges, coded, planes, values };
    };
    const first = await projectFit(known, line, { samplePixels: options.samplePixels, samples, lut: options.lut });
    options.onDecode?.(n, n);
    if (!guess) return lending.lend({ samples, fit: known, ...(await first.result()) });
    settled = await settledFit(guess.settle(samples));
    if (sameFit(settled, known, options.lut)) return lending.lend({ samples, fit: known, ...(await first.result()) });
    await first.ranges.catch(() => undefined);
    held = byteTotal(first.coded ?? first.planes ?? []) + byteTotal(first.values.values);
    const again = settled.mode === 'separable' ? linearLut(settled.lut ?? options.lut) : null;
    if (again) return lending.lend({ samples, fit: settled, ...(await (await projectFit(settled, again, undefined, { coded: first.coded, planes: first.planes, values: first.values })).result()) });
  } finally {
    await lending.closeUnlent();
  }
  return { settled, held };
}

/**
 * lptm (an lrgb fit) on a large stack of baseline JPEG files on display values: its
 * luminance projection P applied to each channel, as a separable PTM fit (core/fit.ts
 * lrgbTransform), in one pass on the files' coefficients, with the planes as 16-bit codes
 * and the samples; then, where the guess stands, lptm's planes from those (core/jpeg-dct.ts
 * lrgbCodes): the luminance terms the channels' sums, each channel's albedo the least-squares
 * one against the luminance's least-squares fit, Σ C·L̃ ÷ Σ L̃² (on decoded pixels the encoder
 * takes the measured luminance's, Σ C·S ÷ Σ S², which needs each pixel's own products; held
 * out, the first is as good or better: core/fit.ts lrgbTransform). Where the settle chooses
 * another fit, that one is projected in a second pass: on coefficients again where it can be
 * (another order or ridge of lptm, or another basis, as computePlanes would), else from the
 * decoded pixels (linear values). Null where this path does not apply (no transform, files it
 * cannot read, planes past one pass, codes that would not serve).
 */
async function jpegLrgb(options: PipelineOptions, known: Fit, guess: StreamGuess | null): Promise<PipelineResult | null> {
  const { capture } = options;
  const lights = capture.images.map((im) => im.light);
  const line = linearLut(known.lut ?? options.lut);
  const transform = line ? lrgbTransform(known.projection, lights, known.outputs) : null;
  const t = known.outputs;
  const separable: Fit = { mode: 'separable', projection: known.projection, offset: known.offset, outputs: t, planes: 3 * t };
  const pixels = capture.width * capture.height;
  if (!line || !transform || t !== 6 || termShares(options, separable, codeBytesPerValue(pixels), false).length !== 1) return null;
  const layouts = await jpegStackLayouts(capture);
  if (!layouts) return null;
  const n = capture.images.length;
  const samples = touchedOnceFloat32(n * 3 * options.samplePixels.length);
  const workers = new JpegWorkers(options.threads);
  const lending = workers.lending();
  let settled: Fit;
  try {
    const values = stridedValues(3 * t, pixels);
    const count = values.values[0].length;
    const codes = separableCodes(separable, line, n);
    const clamped = new Int32Array(new SharedArrayBuffer(4 * 3 * t));
    const files = await workers.projectCodes(capture, layouts, separableJob(separable), line, { codes, clamped }, { samplePixels: options.samplePixels, samples, lut: options.lut }, options.onProject, { strided: values });
    options.onDecode?.(n, n);
    // the luminance terms' values (the channels' sums) for their quantization ranges, on the workers while the guess settles
    const luminance = Array.from({ length: t }, (_, k) => {
      const [r, g, b] = [values.values[3 * k], values.values[3 * k + 1], values.values[3 * k + 2]];
      const sum = new Float32Array(count);
      for (let i = 0; i < count; i++) sum[i] = r[i] + g[i] + b[i];
      return sum;
    });
    const ranges = workers.ranges(luminance);
    ranges.catch(() => undefined);
    settled = guess ? await settledFit(guess.settle(samples)) : known;
    if (files && sameFit(settled, known, options.lut)) {
      const lum = await ranges;
      const made = await lrgbPlaneCodes(files, codes, clamped, lum, options.sharedScale ?? true, (lo, inv) => workers.lrgbCodes(files, pixels, codes, transform, lo, inv));
      if (made) return lending.lend({ samples, fit: known, planes: [], coded: made.coded, ranges: made.ranges });
    }
    await ranges.catch(() => undefined);
  } finally {
    await lending.closeUnlent();
  }
  // (the separable codes are garbage now: collected first where the process allows it)
  const stream = afterGarbage(options, 2 * 3 * t * pixels);
  if (settled.mode === 'separable') return computePlanes(stream, settled);
  // (lptm settled with another order or ridge, on display values: a second pass on coefficients)
  if (settled !== known && settled.mode === 'lrgb') {
    const again = await jpegLrgb(stream, settled, null);
    if (again) return again;
  }
  return (await streamSeparable(stream, settled, { samples })) ?? pixelWhole(stream, settled, true);
}

/**
 * lptm's codes (three files) and ranges from the separable fit's codes (jpegLrgb), in place in
 * its first three files; null where they would not serve: a value clamped, or a luminance
 * term's code step past MAX_CODE_STEP_LEVELS of its quantization step (its three channels'
 * steps added). The codes cover the ranges the planes are quantized over (core/quantize.ts
 * quantizedRanges): the albedo's lptm's fixed 0…1, the luminance terms' their own, widened to
 * the widest's width where the scale is shared.
 * `convert` makes the codes (JpegWorkers.lrgbCodes) with each plane's lo′ and 1 / step′.
 */
async function lrgbPlaneCodes(files: Uint16Array[], codes: PlaneCodes, clamped: Int32Array, luminance: PlaneRange[], shared: boolean, convert: (lo: number[], inv: number[]) => Promise<void>): Promise<{ coded: CodedFiles; ranges: PlaneRange[] } | null> {
  if (clamped.some((c) => c !== 0)) return null;
  const albedo = { min: 0, max: 1 };
  const ranges = [albedo, albedo, albedo, ...luminance];
  // (the codes cover the ranges the planes are quantized over)
  const written = quantizedRanges(ranges, shared, (p) => p < 3);
  for (let k = 0; k < luminance.length; k++) {
    const quantum = (written[3 + k].max - written[3 + k].min) / 255;
    if (!(quantum > 0) || codes.step[3 * k] + codes.step[3 * k + 1] + codes.step[3 * k + 2] > MAX_CODE_STEP_LEVELS * quantum) return null;
  }
  const lo = written.map((r) => r.min);
  const step = written.map((r) => (r.max - r.min) / 65535);
  await convert(lo, step.map((s) => 1 / s));
  return { coded: { files: files.slice(0, 3), codes: { lo: Float32Array.from(lo), step: Float32Array.from(step) } }, ranges };
}

/** A separable fit as the coefficient path's workers take it. */
const separableJob = (f: Fit): JpegFit => ({ mode: 'separable', projection: f.projection, offset: f.offset, outputs: f.outputs, planes: f.planes });

/** Room for each of `planes` planes' values at every quantileStep-th pixel (JpegProjectionJob.strided), in one buffer: one memory, not a mapping each. */
function stridedValues(planes: number, pixels: number): { step: number; values: Float32Array[] } {
  const step = quantileStep(pixels);
  const count = Math.ceil(pixels / step);
  const all = touchedOnceFloat32(planes * count);
  return { step, values: Array.from({ length: planes }, (_, p) => all.subarray(p * count, (p + 1) * count)) };
}

/** Bytes of some arrays. */
const byteTotal = (arrays: readonly ArrayBufferView[]): number => arrays.reduce((sum, a) => sum + a.byteLength, 0);

/**
 * `options` for a pass that follows memory which is garbage now but took `held` bytes: as they
 * are once that is collected (collectGarbage), else with the stream budgets less what it may
 * still hold.
 */
function afterGarbage(options: PipelineOptions, held: number): PipelineOptions {
  if (collectGarbage() || !(held > 0)) return options;
  return { ...options, streamBytes: (options.streamBytes ?? STREAM_BYTES) - held, ...(options.passStreamBytes === undefined ? {} : { passStreamBytes: options.passStreamBytes - held }) };
}

/**
 * Memory per plane value of a projection to 16-bit codes (JpegWorkers.projectCodes): the code,
 * and the plane's values at every quantileStep-th pixel that its quantization range is read
 * from (float32; at 2232 × 2312, every 4th: 248 MB for hsh 48's 48 planes beside its 495 MB of codes).
 */
function codeBytesPerValue(pixels: number): number {
  return 2 + (4 * Math.ceil(pixels / quantileStep(pixels))) / pixels;
}

/** jpegSeparable's codes did not serve `fit`, whose float planes take more than one pass (computePlanes projects it again without codes). */
class FloatsInPasses extends Error {
  /** `held`: the bytes of the codes and strided values that did not serve, until they are collected. */
  constructor(
    readonly fit: Fit,
    readonly held: number,
  ) {
    super('the planes as floats take passes');
  }
}

/** Per image, how far past 0…255 a decoded value (before the decoder clamps it) may ring, in the codes' range (separableCodes). */
const CODE_OVERSHOOT = 32;

/**
 * The coarsest code step kept, in levels of the bytes written: a tenth of a level. A value
 * is then off by at most a twentieth of a level before quantization, which moves a byte (by
 * one) only where the value lay within that of a half level, adding at most a few per cent
 * to 8-bit rounding's own error. (On the bench's 4096² stack the steps are 0.011–0.022 of a
 * level for ptm 18 and hsh 27.)
 */
const MAX_CODE_STEP_LEVELS = 0.1;

/**
 * The 16-bit codes of a separable fit's planes (plane 3o + c of output o): each plane's
 * range is the most its values can take, Σ_i w_oi · (scale · v + shift) over the images'
 * values v in −CODE_OVERSHOOT … 255 + CODE_OVERSHOOT, in 65535 steps.
 */
export function separableCodes(f: Fit, line: { scale: number; shift: number }, n: number): PlaneCodes {
  const lo = new Float32Array(f.planes);
  const step = new Float32Array(f.planes);
  const a = line.scale * -CODE_OVERSHOOT + line.shift;
  const b = line.scale * (255 + CODE_OVERSHOOT) + line.shift;
  for (let o = 0; o < f.outputs; o++) {
    let min = 0;
    let max = 0;
    for (let i = 0; i < n; i++) {
      const w = f.projection[o * n + i];
      min += Math.min(w * a, w * b);
      max += Math.max(w * a, w * b);
    }
    for (let c = 0; c < 3 && 3 * o + c < f.planes; c++) {
      lo[3 * o + c] = min;
      step[3 * o + c] = max > min ? (max - min) / 65535 : 1;
    }
  }
  return { lo, step };
}

/**
 * Whether planes held as `codes` give the bytes their float values would: no value fell
 * outside its plane's codes (`clamped`), and every plane's code step is at most
 * MAX_CODE_STEP_LEVELS of the quantization step its range gives (the widest plane's where
 * the scale is shared).
 */
export function codesServe(codes: PlaneCodes, clamped: Int32Array, ranges: readonly PlaneRange[], shared: boolean): boolean {
  if (clamped.some((c) => c !== 0)) return false;
  const widths = ranges.map((r) => r.max - r.min);
  const widest = Math.max(...widths);
  return ranges.every((_, p) => {
    const quantum = (shared ? widest : widths[p]) / 255;
    return quantum > 0 && codes.step[p] <= MAX_CODE_STEP_LEVELS * quantum;
  });
}

/** What a plane value takes beside a held stack (PipelineOptions.holdBytes): its float, and its byte once quantized. */
const HELD_PLANE_VALUE_BYTES = 5;

/** Whether two fits project the same planes (the same weights, offsets and sample map). */
function sameFit(a: Fit, b: Fit, lut: Float32Array): boolean {
  const same = (x: ArrayLike<number>, y: ArrayLike<number>): boolean => {
    if (x.length !== y.length) return false;
    for (let i = 0; i < x.length; i++) if (x[i] !== y[i]) return false;
    return true;
  };
  return a.mode === b.mode && a.outputs === b.outputs && a.planes === b.planes && same(a.projection, b.projection) && same(a.offset, b.offset) && same(a.lut ?? lut, b.lut ?? lut);
}

async function decodeFitProject(options: PipelineOptions, fit: Fit | FitBuilder, stack?: StackWorkers): Promise<PipelineResult> {
  const { capture, lut } = options;
  const n = capture.images.length;
  const s = options.samplePixels.length;
  const images: ImageData[] = new Array(n);
  let samples: SampleMatrix;
  if (stack) samples = await stack.decode(capture, lut, options.samplePixels, options.onDecode);
  else {
    // (in shared memory: the estimator's workers read it in place)
    const gathered = new Float32Array(new SharedArrayBuffer(n * 3 * s * 4));
    await decodeAll(options, (i, data) => {
      gatherImageSamples(gathered, i, s, data, lut, options.samplePixels);
      images[i] = data;
    });
    samples = gathered;
  }
  const result = typeof fit === 'function' ? await fit(samples) : fit;
  const speculative = 'confirm' in result ? result : null;
  let built = speculative ? speculative.fit : (result as Fit);
  const pixels = capture.width * capture.height;
  const held = images.reduce((t, im) => t + im.byteLength, 0);
  if (!stack && !speculative && built.mode !== 'lrgb' && options.holdBytes !== undefined && held + built.planes * pixels * HELD_PLANE_VALUE_BYTES > options.holdBytes) {
    // (the held images let go first: the stream decodes them again, a group at a time)
    images.length = 0;
    return (await streamAgain(options, built, samples)) ?? decodeFitProject({ ...options, holdBytes: undefined }, built);
  }
  let planes = await projectWhole(options, stack ?? images, built);
  await speculative?.whileWaiting?.();
  const replacement = await speculative?.confirm;
  if (replacement) {
    built = replacement;
    // the same number of planes: overwrite them rather than hold two sets
    planes = await projectWhole(options, stack ?? images, built, planes.length === built.planes ? planes : undefined);
  }
  return { planes, samples, fit: built };
}

/**
 * Project the whole stack: on the stack's worker threads (shared planes), else band by
 * band on this thread (WebAssembly kernels), looking at the event loop between bands (so
 * worker threads waiting on this one, e.g. for their next estimate job, are not held up
 * for the whole projection).
 */
async function projectWhole(options: PipelineOptions, stack: ImageData[] | StackWorkers, built: Fit, reuse?: Float32Array[]): Promise<Float32Array[]> {
  const { capture, lut } = options;
  const pixels = capture.width * capture.height;
  const job = { mode: built.mode, lut: built.lut ?? lut, projection: built.projection, offset: built.offset, outputs: built.outputs };
  if (stack instanceof StackWorkers) {
    const planes = reuse ?? Array.from({ length: built.planes }, () => touchedOnceFloat32(pixels));
    await stack.project({ ...job, planes }, (rows) => options.onProject?.(rows, capture.height));
    return planes;
  }
  const planes = reuse ?? Array.from({ length: built.planes }, () => new Float32Array(pixels));
  const band = Math.max(1, Math.floor(BAND_PIXELS / capture.width));
  for (let r = 0; r < capture.height; r += band) {
    const rowEnd = Math.min(capture.height, r + band);
    projectBand({ ...job, images: stack, width: capture.width, planes, rowStart: r, rowEnd });
    options.onProject?.(rowEnd, capture.height);
    await nextTurn();
  }
  return planes;
}

/**
 * The samples alone (N × 3S), each image decoded and dropped: a first pass over a stack
 * too large to hold, for a fit that needs the samples before it can stream (the basis
 * guard on lights of a guarded layout). It costs one more decode of the stack.
 */
export async function sampleStack(options: PipelineOptions): Promise<Float32Array> {
  const n = options.capture.images.length;
  const s = options.samplePixels.length;
  // (in shared memory: the estimator's workers read it in place)
  const samples = new Float32Array(new SharedArrayBuffer(n * 3 * s * 4));
  await decodeAll(options, (i, data) => gatherImageSamples(samples, i, s, data, options.lut, options.samplePixels));
  return samples;
}

/** Decode every image, `threads` at a time (at least 1), handing each over as it arrives and reporting progress. */
async function decodeAll(options: PipelineOptions, onImage: (index: number, data: ImageData) => void | Promise<void>, waitForRoom?: () => Promise<void>): Promise<void> {
  const n = options.capture.images.length;
  let done = 0;
  await decodeImages(
    options.capture,
    options.threads,
    async (i, data) => {
      await onImage(i, data);
      options.onDecode?.(++done, n);
    },
    waitForRoom ? () => waitForRoom().then(() => true) : undefined,
  );
}

interface StreamedPlanes extends PipelineResult {
  accumulator: PlaneAccumulator | LrgbAccumulator | JointPlaneAccumulator;
}

/**
 * The streaming path; null where the planes cannot live in WebAssembly memory. `previous`:
 * a stream of the same stack whose plane memory and samples this one takes over (its
 * planes are overwritten). `onSamples`: called with the samples once every image is
 * decoded (some may still be projecting).
 */
async function streamSeparable(options: PipelineOptions, fit: Fit, previous?: Pick<StreamedPlanes, 'samples'> & Partial<Pick<StreamedPlanes, 'accumulator'>>, onSamples?: (samples: SampleMatrix) => void): Promise<StreamedPlanes | null> {
  const { capture } = options;
  const n = capture.images.length;
  const s = options.samplePixels.length;
  const { width, height } = capture;
  const imageBytes = width * height * 3 * (capture.depth / 8);
  // lrgb (lptm): its luminance terms, three albedo sums and Σ S²; joint (pca): a plane an output
  const lrgb = fit.mode === 'lrgb';
  const joint = fit.mode === 'joint';
  const planeBytes = (lrgb ? fit.outputs + 4 : joint ? fit.planes : 3 * fit.outputs) * width * height * 4;
  const budget = Math.min(STREAM_BYTES, options.streamBytes ?? STREAM_BYTES);
  let group = Math.max(1, Math.min(n, options.groupImages ?? Math.max(MIN_GROUP, Math.floor((budget - planeBytes) / (2 * imageBytes)))));
  const lut = fit.lut ?? options.lut;
  // a second pass takes over the first's memory where its planes are of the same kind; else they go first
  // (a joint fit's planes are never taken over)
  const reusable = previous?.accumulator !== undefined && !joint && !(previous.accumulator instanceof JointPlaneAccumulator) && previous.accumulator instanceof LrgbAccumulator === lrgb;
  if (previous?.accumulator && reusable) group = Math.min(group, previous.accumulator.maxImages);
  if (previous && !reusable && previous.accumulator instanceof LrgbAccumulator) previous.accumulator.release();
  const accumulator =
    previous?.accumulator && reusable
      ? (previous.accumulator as PlaneAccumulator | LrgbAccumulator).reuse(fit.outputs, lut)
      : lrgb
        ? LrgbAccumulator.create(width, height, fit.outputs, group, lut)
        : joint
          ? JointPlaneAccumulator.create(width, height, fit.outputs, fit.planes, group, lut, fit.offset, touchedOnceFloat32)
          : PlaneAccumulator.create(width, height, fit.outputs, group, lut, capture.depth);
  if (!accumulator) return null;
  // every group rounds the integer kernel's coefficients as one job of all the images would
  const steps = integerSteps(fit.mode, fit.projection, fit.outputs, n, lut);
  // (in shared memory: the estimator's workers read it in place; a second pass has them already)
  const samples = previous ? (previous.samples as Float32Array) : new Float32Array(new SharedArrayBuffer(n * 3 * s * 4));
  const ready: { index: number; data: ImageData }[] = [];
  let decoding = true;
  let failure: unknown = null;
  // one waiter at a time on each side: the projector waits for images, decoders for room
  let wakeProjector: (() => void) | null = null;
  const roomWaiters: (() => void)[] = [];
  const changed = (): void => {
    wakeProjector?.();
    wakeProjector = null;
  };
  let projecting = 0;
  // images held: the group being projected, those waiting, and those being decoded
  const waitForRoom = async (): Promise<void> => {
    while (projecting + ready.length + inFlight >= 2 * group && !failure) await new Promise<void>((resolve) => roomWaiters.push(resolve));
    inFlight++;
  };
  let inFlight = 0;
  const decoder = decodeAll(
    options,
    (i, data) => {
      if (!previous) gatherImageSamples(samples, i, s, data, options.lut, options.samplePixels);
      inFlight--;
      ready.push({ index: i, data });
      changed();
    },
    waitForRoom,
  )
    .then(() => onSamples?.(samples))
    .catch((e) => {
      failure = e;
    })
    .finally(() => {
      decoding = false;
      changed();
    });
  const band = Math.max(1, Math.floor(BAND_PIXELS / width));
  const t = fit.outputs;
  let projected = 0;
  // (groups asked for by size stay fixed runs of that size)
  const sizes = options.groupImages ? Array.from({ length: Math.ceil(n / group) }, (_, k) => Math.min(group, n - k * group)) : groupSizes(n, group);
  let groupIndex = 0;
  while (projected < n) {
    // groups are fixed runs of consecutive images (groupSizes), each summed in index
    // order: the planes do not depend on the order the decodes finish in
    const size = sizes[groupIndex++];
    const inGroup = (e: { index: number }): boolean => e.index < projected + size;
    while (!failure && decoding && ready.filter(inGroup).length < size) await new Promise<void>((resolve) => (wakeProjector = resolve));
    if (failure) break;
    const take = ready.filter(inGroup).sort((a, b) => a.index - b.index);
    if (take.length < size) break; // decoding ended early: its failure is thrown below
    for (const e of take) ready.splice(ready.indexOf(e), 1);
    projecting = take.length;
    const g = take.length;
    // (joint: three columns an image)
    const per = joint ? 3 : 1;
    const columns = new Float32Array(t * per * g);
    for (let k = 0; k < t; k++) for (let j = 0; j < g; j++) for (let c = 0; c < per; c++) columns[(k * g + j) * per + c] = fit.projection[(k * n + take[j].index) * per + c];
    const images = take.map((e) => e.data);
    for (let r = 0; r < height; r += band) {
      accumulator.add(images, columns, r, Math.min(height, r + band), steps);
      await nextTurn();
    }
    projected += g;
    projecting = 0;
    take.length = 0;
    images.length = 0;
    roomWaiters.splice(0).forEach((r) => r());
    options.onProject?.(Math.round((height * projected) / n), height);
  }
  await decoder;
  if (failure) throw failure;
  if (projected < n) throw new Error(`streaming projection: ${n - projected} of ${n} images were never decoded`);
  if (accumulator instanceof LrgbAccumulator) accumulator.finish();
  return { planes: accumulator.planes, samples, fit, accumulator };
}
