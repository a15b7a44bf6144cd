/**
 * What an encode writes, decided once the samples are gathered: the colour profile the
 * held-out estimate prefers, for --basis auto the candidate its walk chooses, and the fit
 * itself (of the basis asked for, or the lower-order one the basis guard swaps in).
 * encodeStack hands `FitPlan.build` to computePlanes and reads the choices back when the
 * planes are projected.
 *
 * The profile estimate runs on worker threads while this thread fits and projects the
 * display-value model, the usual winner (a speculative fit: a linear win re-fits and the
 * pipeline re-projects). In --basis auto, a worker builds the PCA of the finest grid
 * among the walk's estimates (speculatePca).
 */
import type { Vec3 } from '../core/lights.ts';
import { srgbToLinear } from '../core/color.ts';
import { candidateFamily, candidateKey, DEFAULT_FOLDS, estimateBytes, familyHolds, followGuardChoice, sameCandidate, estimateInput, foldCost, ESTIMATE_RANDOM_PIXELS, type Candidate, type TileLayout } from './estimate.ts';
import type { EstimatorPool } from './estimate-pool.ts';
import { autoFamilies, chooseAutomatically, type AutoChoice, type AutoEstimator, type AutoTarget } from './auto.ts';
import type { Fit, SpeculativeFit } from './pipeline.ts';
import { buildPcaModel, makeLut, pcaFitFromModel, selectSamplePixels, termFitWithNote, trendTermFit, type PcaFit, type PcaModel } from './fits.ts';
import type { BasisName } from './options.ts';
import type { KernelChoice, SampleMatrix } from '../core/fit.ts';

/** Linear fitting must beat display fitting by this much in the estimate to be chosen. */
const LINEAR_MARGIN_DB = 0.3;
/**
 * Folds of the colour-profile choice alone: one, in fixed encodes and in --basis auto.
 * It compares two estimates on the same tiles and lights, and on the 11 bench captures
 * one fold picks the same profile as three (the sRGB − linear differences, 0.3–10 dB,
 * keep their sign, on the 12 tiles of a fixed encode and the 24 of auto) for a third of
 * the CPU (docs/encode-speed.md). Its absolute value is noisier: the estimatedPsnr a
 * fixed encode records rests on a tenth of the lights (auto records its walk's, on three
 * folds).
 */
const PROFILE_FOLDS = [4];
/**
 * The fold --basis auto screens its families on (chooseAutomatically): the profile's,
 * whose estimate of the configuration asked for the walk's pca family then also gives.
 */
export const SCREEN_FOLD = PROFILE_FOLDS[0];

type Profile = 'sRGB' | 'RGB';

/** The configuration being written (a candidate of the estimator); FitPlan updates it as the choices are made. */
export type PlanChoice = Candidate;

export interface PlanContext {
  lights: Vec3[];
  depth: 8 | 16;
  pixels: number;
  /** The encoder's sampled pixels (computePlanes' samplePixels) and their tile layout. */
  samples: number;
  layout: TileLayout;
  /** --basis auto with its target. */
  auto: AutoTarget | null;
  /** Estimate the colour profile (--profile auto with enough lights to leave some out). */
  estimateProfile: boolean;
  exactBasis: boolean;
  /**
   * The basis guard reads every `guardTileStep`-th tile pixel (and every random one): where
   * the encoder samples few random pixels (encode.ts, TERM_SAMPLE_PIXELS), so that the tile
   * mosaic's patches do not outweigh the pixels spread over the image (guardSamples).
   */
  guardTileStep?: number;
  pool: EstimatorPool;
  warn: (m: string) => void;
  progress: (stage: 'estimate' | 'fit', done: number, total: number) => void;
}

/** One estimate behind the colour-profile choice: of the configuration asked for, on one fold of lights. */
export interface ProfileEstimate {
  colorProfile: Profile;
  psnr: number;
  /** The dataset's estimated bytes (plane files and info.json) per image pixel. */
  bpp: number;
  basis: BasisName;
  planes: number;
  quality: number;
}

export class FitPlan {
  /** The estimates behind the colour-profile choice. */
  estimates?: ProfileEstimate[];
  autoChoice?: AutoChoice;
  pcaFit?: PcaFit;
  private estimate?: number;
  /** The basis guard wrote another basis (or hsh order) than the one the estimate measured. */
  private swapped = false;

  constructor(
    readonly choice: PlanChoice,
    private readonly ctx: PlanContext,
  ) {}

  /** --basis auto's candidates leave out what the basis guard would not write (unless --exact-basis). */
  private get layout(): readonly Vec3[] | undefined {
    return this.ctx.exactBasis ? undefined : this.ctx.lights;
  }

  /** The held-out PSNR to record: none where the estimate measured a basis that was not written. */
  get estimatedPsnr(): number | undefined {
    return this.swapped ? undefined : this.estimate;
  }

  /** computePlanes' fit builder: the samples (N × 3S display values) in, the fit to project out. */
  build = async (display: SampleMatrix): Promise<Fit | SpeculativeFit> => {
    const { ctx } = this;
    if (ctx.estimateProfile || ctx.auto) ctx.pool.setInput(estimateInput(ctx.lights, display, ctx.samples, ctx.layout, ESTIMATE_RANDOM_PIXELS, DEFAULT_FOLDS, true));
    const profile = ctx.estimateProfile ? this.chooseProfile() : Promise.resolve(this.choice.colorProfile);
    if (ctx.auto) {
      await this.chooseAutomatically(ctx.auto, profile, display);
      const guessed = await this.speculativeModel?.catch(() => undefined);
      // the walk asks nothing more: the workers go now, with their memory, not after the projection
      ctx.pool.release();
      const { choice } = this;
      if (guessed && choice.basis === 'pca' && choice.resolution === SPECULATIVE_RESOLUTION && choice.colorProfile === guessed.profile && choice.planes <= guessed.planes) this.model = guessed.model;
      return this.timedFit(display, this.choice.colorProfile);
    }
    if (!ctx.estimateProfile) return this.timedFit(display, this.choice.colorProfile);
    // the display-value fit is speculative: its notes are given only if it is kept
    const notes: string[] = [];
    const fit = this.timedFit(display, 'sRGB', (m) => notes.push(m));
    return {
      fit,
      // projected: this thread takes the estimate's queued folds instead of waiting for them
      whileWaiting: () => ctx.pool.helpInline(),
      confirm: profile.then((chosen) => {
        // a fixed encode asks nothing more of the estimator
        ctx.pool.release();
        this.choice.colorProfile = chosen;
        if (chosen === 'sRGB') {
          notes.forEach(ctx.warn);
          return null;
        }
        return this.timedFit(display, 'RGB');
      }),
    };
  };

  /** sRGB or linear fitting, by the held-out estimate of the configuration asked for. */
  private chooseProfile(): Promise<Profile> {
    const { ctx, choice } = this;
    // first in the queue: in --basis auto the walk's profile waits on it
    const alone = (colorProfile: Profile) => ctx.pool.estimate(candidateFamily({ ...choice, colorProfile }), PROFILE_FOLDS, Infinity);
    // --basis auto measures the configuration asked for on display values as part of a
    // family of its walk, on this fold (its screening fold): the same estimate, taken from there
    const walkFamily = ctx.auto ? autoFamilies(ctx.lights.length, 'sRGB', ctx.pixels, this.layout).find((f) => familyHolds(f, { ...choice, colorProfile: 'sRGB' })) : undefined;
    const srgb = walkFamily
      ? ctx.pool.estimate(walkFamily, PROFILE_FOLDS, Infinity).then((es) => es.filter((e) => sameCandidate(e.candidate, { ...choice, colorProfile: 'sRGB' })))
      : alone('sRGB');
    // on linear values as part of the same family, cut down to the candidate: the two
    // estimates are then made the same way (a pca family projects its largest plane count)
    const linear = walkFamily ? ctx.pool.estimate({ ...walkFamily, colorProfile: 'RGB', only: [candidateKey(choice)] }, PROFILE_FOLDS, Infinity) : alone('RGB');
    return Promise.all([srgb, linear]).then(([[srgb], [linear]]) => {
      this.estimates = [srgb, linear].map((e) => ({ colorProfile: e.candidate.colorProfile, psnr: e.psnr, bpp: estimateBytes(e, ctx.pixels) / ctx.pixels, basis: e.candidate.basis, planes: e.candidate.planes, quality: e.candidate.quality }));
      const chosen = linear.psnr > srgb.psnr + LINEAR_MARGIN_DB ? 'RGB' : 'sRGB';
      this.estimate = chosen === 'RGB' ? linear.psnr : srgb.psnr;
      return chosen;
    });
  }

  /**
   * --basis auto: the candidates are measured on display values while the profile
   * estimate runs (queued behind it: the usual winner), and again on linear values if
   * those win; the choice becomes this plan's configuration.
   */
  private async chooseAutomatically(target: AutoTarget, profile: Promise<Profile>, display: SampleMatrix): Promise<void> {
    const { ctx } = this;
    ctx.progress('estimate', 0, 1);
    // the screening folds ahead of every other fold of the walk (behind the profile's)
    const estimator: AutoEstimator = (f, folds) => (folds === 'screen' ? ctx.pool.estimate(f, [SCREEN_FOLD], SCREEN_PRIORITY + foldCost(f)) : ctx.pool.estimate(f));
    const walk = (p: Profile): Promise<AutoChoice> =>
      chooseAutomatically(estimator, autoFamilies(ctx.lights.length, p, ctx.pixels, this.layout), ctx.pixels, target, (done, total) => ctx.progress('estimate', done, total));
    const guess: Profile = ctx.estimateProfile ? 'sRGB' : this.choice.colorProfile;
    const first = walk(guess);
    first.catch(() => undefined); // handled below, whichever profile wins
    this.speculatePca(guess, display);
    const chosen = await profile;
    let choice: AutoChoice;
    if (chosen === guess) choice = await first;
    else {
      this.speculationWanted = false; // the guess lost: leave this thread to hand out the new walk's estimates
      await first.catch(() => undefined);
      choice = await walk(chosen);
    }
    this.autoChoice = choice;
    // the chosen candidate's qualities replace any given (fileQualities absent: uniform quality)
    Object.assign(this.choice, { ...choice.chosen.candidate, fileQualities: choice.chosen.candidate.fileQualities, colorProfile: chosen });
    this.estimate = choice.chosen.psnr;
    if (!choice.met) ctx.warn(`--basis auto: ${choice.message}`);
  }

  /**
   * --basis auto on worker threads: build the PCA of the finest grid, with the most planes
   * the walk measures, on the guessed profile's values, as a job of the estimator pool
   * (after the screening folds, before the others). The first k components of a PCA are
   * those of any larger one (the same fit, bit for bit), so a pca choice on that grid and
   * profile takes its fit from this model instead of building one after the walk. (Built
   * on this thread, it held up the handing out of folds, and at 4096² it ended the walk
   * alone for over a second.)
   */
  private speculatePca(profile: Profile, display: SampleMatrix): void {
    const { ctx } = this;
    const family = autoFamilies(ctx.lights.length, profile, ctx.pixels, this.layout).find((f) => f.basis === 'pca' && f.resolution === SPECULATIVE_RESOLUTION);
    if (!family || ctx.pool.inline) return;
    const planes = Math.max(...family.planes);
    const request = { maxPlanes: planes, resolution: SPECULATIVE_RESOLUTION, lights: ctx.lights, y: display, samples: ctx.samples, linear: profile === 'RGB' };
    this.speculativeModel = ctx.pool
      .buildPca(request, SPECULATIVE_PRIORITY, () => this.speculationWanted)
      .then((model) => (model ? { profile, planes, model } : undefined));
    this.speculativeModel.catch(() => undefined); // a failure only means no speculative model
  }

  private timedFit(display: SampleMatrix, profile: Profile, note: (m: string) => void = this.ctx.warn): Fit {
    this.ctx.progress('fit', 0, 1);
    const fit = this.fit(display, profile, note);
    this.ctx.progress('fit', 1, 1);
    return fit;
  }

  /** The fit of the current choice on display or linear values (pca drops planes below storage noise; ptm/hsh may swap basis). */
  private fit(display: SampleMatrix, profile: Profile, note: (m: string) => void): Fit {
    const { ctx, choice } = this;
    let fit: Fit;
    // what was asked for: a linear re-fit starts again from it (the speculative display-value
    // fit may have dropped pca planes or swapped a ptm/hsh basis, and its notes go with it)
    const asked = (this.asked ??= { basis: choice.basis, planes: choice.planes });
    if (asked.basis === 'pca') {
      // (a model built ahead with at least this many components gives the same fit)
      const model = this.model ?? buildPcaModel(asked.planes, choice.resolution, ctx.lights, display, ctx.samples, undefined, profile === 'RGB' ? srgbToLinear : undefined);
      if (trendAlone(model.kernel) && !ctx.auto) {
        // the kernel choice kept the trend alone: hsh's first 4 terms, which hsh 12 planes hold
        // without the grid's interpolation (trendAlone)
        const why = `pca: with these ${ctx.lights.length} lights leave-one-out keeps no kernel over the grid's 4-term HSH trend, which --basis hsh --planes 12 fits without the grid's interpolation`;
        if (ctx.exactBasis) note(`${why}; consider it`);
        else {
          note(`${why}; writing that instead (--exact-basis keeps pca)`);
          fit = trendTermFit(ctx.lights, model.kernel.trendLambda);
          // (no pca fit goes with it: a display-value one made before a linear re-fit is dropped)
          this.pcaFit = undefined;
          Object.assign(choice, { basis: 'hsh', planes: 12 });
          this.swapped = true;
          fit.lut = makeLut(ctx.depth, profile);
          return fit;
        }
      }
      fit = this.pcaFit = pcaFitFromModel(model, asked.planes);
      choice.planes = fit.planes;
      if (fit.planes < asked.planes) note(`pca: components ${fit.planes + 1}–${asked.planes} carry less signal than 8-bit storage noise; writing ${fit.planes} planes instead of ${asked.planes}`);
    } else {
      const guard = guardSamples(display, ctx.lights.length, ctx.samples, ctx.layout.pixels.length, ctx.guardTileStep ?? 1);
      const noted = termFitWithNote(asked.basis, asked.planes, ctx.lights, { ...guard, curve: profile === 'RGB' ? srgbToLinear : undefined, linear: profile === 'RGB' }, note, ctx.auto ? 'off' : ctx.exactBasis ? 'suggest' : 'apply');
      ({ fit, basis: choice.basis, planes: choice.planes } = noted);
      this.swapped = choice.basis !== asked.basis || choice.planes !== asked.planes;
      // (the estimates of this configuration still to run on this thread fit their folds with this choice)
      if (noted.askedChoice) followGuardChoice(display, profile, asked.basis, asked.planes, noted.askedChoice);
    }
    fit.lut = makeLut(ctx.depth, profile);
    return fit;
  }

  /** The basis and planes of the first fit, before it changed them: a re-fit (on linear values) starts again from them. */
  private asked?: { basis: BasisName; planes: number };
  /** --basis auto: the PCA built during the walk (speculatePca) and, once it fits the choice, the model to fit from. */
  private speculativeModel?: Promise<{ profile: Profile; planes: number; model: PcaModel } | undefined>;
  private speculationWanted = true;
  private model?: PcaModel;
}

/**
 * Whether a PCA model's kernel choice kept the trend alone (no kernel, with fewer than
 * KERNEL_MARGIN_LIGHTS lights): its grid then holds HSH's first 4 terms, and bilinear
 * interpolation between the grid's nodes only adds error. Such a pca is written as hsh 12
 * planes holding that trend, with the ridge its choice made (fits.ts trendTermFit), unless
 * --exact-basis (or --basis auto, whose estimates are of the pca). In the stability study
 * the trend alone was kept in 20 of 515 encodes (5–11 lights); written as hsh 12 they gained
 * 2.35 dB in all on held-out lights (best +0.47: synthrti single1's 7 lights, 37.05 → 37.52 dB,
 * where pca had been 0.76 dB under hsh 12 planes as fitted on their own; worst −0.16), in
 * fewer bytes (single1: 40 045 → 28 935; realrti item1's 6 lights 47 930 → 29 389: the pca
 * basis in info.json is a large share of a small dataset). The grid at 24 or 32 nodes a side
 * did no better than at 16 (37.00 and 37.20 dB on single1).
 */
export function trendAlone(kernel: KernelChoice): boolean {
  return !Number.isFinite(kernel.lambda) && kernel.trendTerms === 4;
}

/** Above every fold's cost (estimate.ts foldCost): the walk's screening folds go first. */
const SCREEN_PRIORITY = 1e9;
/** The speculative PCA (speculatePca): after the screening folds, before the other folds. */
const SPECULATIVE_PRIORITY = SCREEN_PRIORITY - 1;

/** The grid of the PCA built ahead in --basis auto (the finest the walk measures). */
const SPECULATIVE_RESOLUTION = 16;

/**
 * The samples the basis guard reads (N × 3S values, column 3s + c, the `tiles` tile pixels
 * first): all of them, or, with a `tileStep` above 1, every tileStep-th tile pixel and every
 * random one, copied into a matrix of their own.
 */
export function guardSamples(display: SampleMatrix, n: number, samples: number, tiles: number, tileStep: number): { y: SampleMatrix; columns: number } {
  if (tileStep <= 1) return { y: display, columns: 3 * samples };
  const keep: number[] = [];
  for (let k = 0; k < tiles; k += tileStep) keep.push(k);
  for (let k = tiles; k < samples; k++) keep.push(k);
  // (float32, as the samples are: half the memory of selectSamplePixels' default)
  const { y } = selectSamplePixels(display, n, samples, keep, new Float32Array(n * 3 * keep.length));
  return { y, columns: 3 * keep.length };
}
