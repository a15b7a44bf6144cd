/**
 * Building a model from samples: the fit (projection matrices) for each basis, the
 * dataset's info.json skeleton, the quantization of coefficient planes and their JPEG
 * files. Shared by the encoder (whole image) and the estimator (tiles, held-out folds).
 */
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
  trendProjection,
  strideColumns,
  stridedSampleGram,
  type KernelChoice,
  type PcaResult,
  type SampleMatrix,
  type SampleMoments,
} from '../core/fit.ts';
import { createRandom } from '../core/synthetic.ts';
import {
  chooseTermFit,
  termProjection,
  coverageGaps,
  blockedLeaveOneOutPsnr,
  elevationBlocks,
  isBand,
  isRing,
  twoRings,
  zonalCentring,
  elevationSpread,
  lightRange,
  lrgbLeaveOneOutPsnr,
  nestedOrders,
  termOrders,
  fitColumns,
  fitDesign,
  neighbourBlocks,
  termOrderCap,
  FRAGILE_LIGHTS_PER_TERM,
  type TermFitChoice,
  type HoldOutBlocks,
} from '../core/stability.ts';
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

/** Sample pixels for the order/ridge choice of a ptm/hsh fit (core/stability.ts chooseTermFit). */
export interface TermFitSamples {
  /** N × columns values (the encoder's gathered samples). */
  y: SampleMatrix;
  columns: number;
  /** Fitting values from them (e.g. sRGB → linear; identity when absent), applied to the columns the choice reads rather than to the whole matrix. */
  curve?: (v: number) => number;
  /** The fit is of linear values (the planes' LUT linear), not display values: how a ring's fit changes with elevation (core/fit.ts zonalCentring). */
  linear?: boolean;
}

export interface TermFit extends Fit {
  /** Present when samples were given: the order and ridge chosen by leave-one-out. */
  choice?: TermFitChoice;
}

/** Pixel columns used for the leave-one-out choice (G = Y·Yᵀ costs N²·columns). */
const TERM_CHOICE_COLUMNS = 30000;

/** Terms per channel of a ptm/lptm (6) or hsh (planes / 3) fit. */
export function termsOf(basis: BasisName, planes: number): number {
  return basis === 'hsh' ? planes / 3 : 6;
}

/**
 * ptm/hsh least squares. Without samples: the fixed tiny ridge (RIDGE). With samples:
 * order (a prefix of the terms; the rest get zero planes) and ridge chosen by exact
 * leave-one-out over lights (stability guard, docs/stability), unchanged unless that
 * wins by TERM_FIT_MARGIN_DB.
 */
export function buildTermFit(basis: BasisName, planes: number, lights: Vec3[], samples?: TermFitSamples, gramOf: () => TermSampleGram = () => termSampleGram(samples!, lights.length)): TermFit {
  const n = lights.length;
  if (!samples || n < 3) return fixedTermFit(basis, planes, lights, samples?.linear);
  const terms = termsOf(basis, planes);
  const family = basis === 'hsh' ? 'hsh' : 'ptm';
  // (the choice on the design in fit order, its projection back in the terms' own order)
  const a = fitDesign(lights, family, terms, samples.linear);
  const { g, columns, storage } = gramOf();
  const band = isBand(lights);
  const choice = chooseTermFit(a, n, terms, termOrders(family, terms, n, band, a), g, columns, storage, termOrderCap(family, terms, n));
  return termFit(basis, planes, termProjection(lights, family, terms, choice.terms, choice.lambda, samples.linear, a), choice);
}

/**
 * ptm/hsh least squares with the fixed tiny ridge (RIDGE), before any sample is read (a
 * streamed guess, a fold with no choice to follow); `linear`: of linear values, which sets
 * how a ring's fit brightens towards the pole (core/fit.ts zonalCentring).
 */
export function fixedTermFit(basis: BasisName, planes: number, lights: Vec3[], linear = false): TermFit {
  const n = lights.length;
  const terms = termsOf(basis, planes);
  const family = basis === 'hsh' ? 'hsh' : 'ptm';
  const p = zonalCentring(lights, family, terms) ? termProjection(lights, family, terms, terms, RIDGE, linear) : ridgeProjection(designMatrix(lights, family, terms), n, terms, RIDGE);
  return termFit(basis, planes, p);
}

/** A ptm/hsh fit of these planes from its projection (T × N, the basis's own term order). */
function termFit(basis: BasisName, planes: number, p: Float64Array, choice?: TermFitChoice): TermFit {
  return { mode: basis === 'lptm' ? 'lrgb' : 'separable', projection: Float32Array.from(p), offset: new Float32Array(0), outputs: termsOf(basis, planes), planes, choice };
}

/**
 * A ptm/hsh fit with the order and ridge of a choice made on other lights (buildTermFit's on
 * a capture's lights, applied to a subset of them: the held-out estimate's folds). The order
 * is the largest of those these lights may take (termOrders, termOrderCap) that is no higher
 * than the choice's.
 */
export function termFitWithChoice(basis: BasisName, planes: number, lights: Vec3[], choice: Pick<TermFitChoice, 'terms' | 'lambda'>, linear = false): TermFit {
  const n = lights.length;
  const terms = termsOf(basis, planes);
  const family = basis === 'hsh' ? 'hsh' : 'ptm';
  const a = fitDesign(lights, family, terms, linear);
  const cap = termOrderCap(family, terms, n);
  const orders = termOrders(family, terms, n, isBand(lights), a).filter((k) => k <= cap);
  const k = Math.max(...orders.filter((o) => o <= choice.terms), Math.min(...orders));
  return termFit(basis, planes, termProjection(lights, family, terms, k, choice.lambda, linear, a));
}

/**
 * hsh 12 planes as the 4-term HSH trend of a PCA kernel choice that kept the trend alone
 * (core/fit.ts trendProjection, kernelResampling without the kernel): the same projection, with the ridge
 * that choice made, evaluated at any light rather than read off the grid (fit-plan.ts trendAlone).
 */
export function trendTermFit(lights: readonly Vec3[], trendLambda?: number): TermFit {
  return termFit('hsh', 12, trendProjection(lights, 4, trendLambda));
}

/** Condition number of AᵀA above which the encoder says the lights do not pin the terms down. */
export const ILL_CONDITIONED = 1e4;

/** How a warning names the first `k` of a fit's `terms` in fit order (hsh's 6: its first 4 terms and the sectoral two of order 2). */
function termsName(basis: BasisName, k: number, terms: number): string {
  return basis === 'hsh' && k === 6 ? `6 of the ${terms} terms (orders 0–1 and the two sectoral terms of order 2)` : `${k} of the ${terms} terms`;
}

/** The planes a fit of the first `k` terms in fit order leaves zero (1-based terms, as in info.json's plane order). */
function leftZero(basis: BasisName, k: number, terms: number): string {
  const zero = fitColumns(basis === 'hsh' ? 'hsh' : 'ptm', terms).slice(k).sort((x, y) => x - y);
  const highest = zero.every((t, i) => t === terms - zero.length + i);
  return highest ? 'higher planes' : `the planes of terms ${zero.map((t) => t + 1).join(', ')}`;
}

/** What the order/ridge guard of a ptm/hsh fit found (ill-conditioning, an order cap, a lower order or ridge), as warnings. */
function noteTermChoice(basis: BasisName, planes: number, lights: readonly Vec3[], c: TermFitChoice | undefined, warn: (m: string) => void): void {
  if (!c) return;
  const n = lights.length;
  const terms = termsOf(basis, planes);
  if (c.condition > ILL_CONDITIONED)
    warn(`--basis ${basis} with ${planes} planes: the least-squares system is ill-conditioned (condition number ${c.condition.toExponential(1)}); the lights do not separate all ${terms} terms`);
  const family = basis === 'hsh' ? 'hsh' : 'ptm';
  if (zonalCentring(lights, family, terms))
    warn(
      `--basis ${basis} with ${planes} planes: the ${n} lights lie within ${elevationSpread(lights).toFixed(1)}° of elevation (a ring), which cannot show whether the image brightens or darkens as the light rises or falls; fitted as ${family === 'ptm' ? 'brightening towards the pole as a matte surface does' : 'doing neither'} (the smallest coefficients would darken it towards the pole)`,
    );
  if (c.maxTerms < terms && termOrderCap(family, terms, n) >= terms)
    warn(
      `--basis ${basis} with ${planes} planes: the lights lie at too few elevations to determine all ${terms} terms; fitting at most ${termsName(basis, c.maxTerms, terms)} (${leftZero(basis, c.maxTerms, terms)} left zero): leave-one-out chose ${c.terms} with ridge ${c.lambda}`,
    );
  else if (c.maxTerms < terms)
    warn(
      `--basis ${basis} with ${planes} planes: ${n} lights are fewer than ${FRAGILE_LIGHTS_PER_TERM} per term for all ${terms} terms; fitting at most ${basis === 'hsh' && c.maxTerms === 6 ? termsName(basis, 6, terms) : c.maxTerms} (${leftZero(basis, c.maxTerms, terms)} left zero): leave-one-out chose ${c.terms} with ridge ${c.lambda}`,
    );
  else if (c.terms < terms || c.lambda !== RIDGE)
    warn(
      `--basis ${basis} with ${planes} planes: leave-one-out over the ${n} lights prefers ${c.terms < terms ? `${termsName(basis, c.terms, terms)} (${leftZero(basis, c.terms, terms)} left zero)` : `all ${terms} terms`} with ridge ${c.lambda} (${c.looPsnr.toFixed(1)} dB vs ${c.defaultLooPsnr.toFixed(1)} dB unregularized); using it`,
    );
}

/** A ptm/hsh fit with the basis and plane count it was built for (the asked one, or the lower-order one written instead). */
export interface NotedTermFit {
  fit: TermFit;
  basis: BasisName;
  planes: number;
  /** The order and ridge chosen for the basis and planes asked for (absent where the lights' layout swapped it unasked, or no choice was made): what the written fit has unless the guard swapped it. */
  askedChoice?: TermFitChoice;
}

/**
 * What the basis guard does with another basis it finds better: write it instead
 * ('apply', the default), only suggest it (--exact-basis), or not look for one ('off':
 * --basis auto, whose walk measured the basis asked for against the others on held-out
 * lights and chose it).
 */
export type GuardSwaps = 'apply' | 'suggest' | 'off';

/**
 * buildTermFit with samples, reporting through `warn` what the guard found and did.
 * When leave-one-out says a lower-order basis of the other family (hsh 12 planes for
 * ptm/lptm, ptm for hsh 27/48) is better on unseen lights by switchMargin, that one
 * is fitted and written instead, unless `swaps` says otherwise (GuardSwaps). The order
 * and ridge of the basis written are chosen (and noted) either way.
 */
export function termFitWithNote(basis: BasisName, planes: number, lights: Vec3[], samples: TermFitSamples, warn: (m: string) => void, swaps: GuardSwaps = 'apply'): NotedTermFit {
  const exactBasis = swaps !== 'apply';
  // the lights' layout alone may call for the other basis (layoutSwap), whatever leave-one-out says:
  // then only that one is fitted, and only its fit is reported
  const forced = layoutSwap(basis, planes, lights);
  const n = lights.length;
  // the samples' Gram matrix, made once for every fit and score below that needs it
  let gram: TermSampleGram | undefined;
  const sampleGramOnce = (): TermSampleGram => (gram ??= termSampleGram(samples, n));
  if (forced && !exactBasis) {
    warn(`${forced.why}; writing --basis ${forced.basis} --planes ${forced.planes} instead (--exact-basis keeps ${basis})`);
    const fit = buildTermFit(forced.basis, forced.planes, lights, samples, sampleGramOnce);
    noteTermChoice(forced.basis, forced.planes, lights, fit.choice, warn);
    return { fit, basis: forced.basis, planes: forced.planes };
  }
  const fit = buildTermFit(basis, planes, lights, samples, sampleGramOnce);
  const c = fit.choice;
  if (!c) return { fit, basis, planes };
  noteTermChoice(basis, planes, lights, c, warn);
  const asked = (noted: NotedTermFit): NotedTermFit => ({ ...noted, askedChoice: c });
  if (swaps === 'off') return asked({ fit, basis, planes });
  const terms = termsOf(basis, planes);
  const family = basis === 'hsh' ? 'hsh' : 'ptm';
  if (forced) {
    warn(`${forced.why}; consider --basis ${forced.basis} --planes ${forced.planes}`);
    return asked({ fit, basis, planes });
  }
  const capped = basis === 'hsh' ? bandOrderCap(planes, lights, c, sampleGramOnce) : null;
  if (capped) {
    const gain = `with these ${lights.length} lights, ${elevationScoreName(lights)} estimates its first 4 terms (--planes 12) ${(capped.low - capped.own).toFixed(1)} dB better on unseen lights (${capped.low.toFixed(1)} vs ${capped.own.toFixed(1)} dB)`;
    if (exactBasis) {
      warn(`--basis hsh with ${planes} planes: ${gain}; consider it`);
      return asked({ fit, basis, planes });
    }
    warn(`--basis hsh with ${planes} planes: ${gain}; writing that instead (--exact-basis keeps ${planes} planes)`);
    return asked({ fit: buildTermFit('hsh', 12, lights, samples, sampleGramOnce), basis: 'hsh', planes: 12 });
  }
  // a lower-order basis of the other family that the data prefer (the format of the one asked for cannot express it);
  // not hsh on a ring, whose elevation term it cannot determine (RING_SPREAD_DEGREES); not ptm for hsh on a band,
  // where leave-one-out among the band's lights does not see PTM's quadratic run away above and below it
  // (synthrti's Dome/ lights at 10° and 30°: it put ptm 3.2 dB above hsh's 6 terms in fit order, which held
  // Test/'s lights at 20°–80° 11 dB better; on the real captures' bands it never chose ptm)
  const alternatives =
    basis === 'hsh'
      ? terms > 6 && !isBand(lights)
        ? [{ basis: 'ptm' as const, planes: 18, family: 'ptm' as const, terms: 6 }]
        : []
      : isRing(lights)
        ? []
        : [{ basis: 'hsh' as const, planes: 12, family: 'hsh' as const, terms: 4 }];
  if (!alternatives.length) return asked({ fit, basis, planes });
  let best: { basis: BasisName; planes: number; loo: number } | undefined;
  const maxTerms = Math.max(terms, ...alternatives.map((a) => a.terms));
  // ptm/lptm on a band of elevations (BAND_SPREAD_DEGREES): unseen lights above and below
  // the band are extrapolations in elevation, where PTM's quadratic and HSH's terms part
  // ways: score both by leaving out the lowest, then the highest third of the lights
  const band = basis !== 'hsh' && isBand(lights) ? elevationBlocks(lights, maxTerms) : null;
  // ptm/lptm: where the lights leave parts of the hemisphere unsampled, unseen lights lie
  // beyond the captured ones and the viewer extrapolates up to its guard radius, where
  // PTM's quadratic runs away: score both bases by leaving out each light with its
  // neighbours within that radius. (Tried for hsh 27/48 against ptm and hsh 12 as well:
  // it swapped 25 more times in the stability study and lost in 16 of them, so hsh keeps
  // plain leave-one-out.)
  const range = !band && basis !== 'hsh' && coverageGaps(lights).length ? lightRange(lights) : null;
  const neighbours = range ? neighbourBlocks(lights, range.radius, maxTerms + 1) : [];
  const held: HoldOutBlocks | undefined = band ?? (neighbours.some((b) => b.length > 0) ? { blocks: neighbours } : undefined);
  const { g, columns, storage } = sampleGramOnce();
  const score = (a: Float64Array, t: number, choice: { terms: number; lambda: number; looPsnr: number }): number =>
    held ? blockedLeaveOneOutPsnr(a, n, t, choice, g, columns, held.blocks, storage, held.scored) : choice.looPsnr;
  // lptm writes colour as albedo × luminance: what that costs on unseen lights, from the rgb estimate
  const own = score(fitDesign(lights, family, terms, samples.linear), terms, c) - (basis === 'lptm' ? lrgbPenalty(lights, samples, c, held) : 0);
  for (const alt of alternatives) {
    const a = fitDesign(lights, alt.family, alt.terms, samples.linear);
    const loo = score(a, alt.terms, chooseTermFit(a, n, alt.terms, nestedOrders(alt.family, alt.terms), g, columns, storage, termOrderCap(alt.family, alt.terms, n)));
    if (loo > own + suggestMargin(basis) && (!best || loo > best.loo)) best = { basis: alt.basis, planes: alt.planes, loo };
  }
  if (!best) return asked({ fit, basis, planes });
  const option = `--basis ${best.basis} --planes ${best.planes}`;
  const how = band
    ? elevationScoreName(lights)
    : range && held
      ? `leave-one-out (each light with its neighbours within ${((2 * Math.asin(Math.min(1, range.radius / 2)) * 180) / Math.PI).toFixed(0)}°, ${(held.blocks.reduce((x, b) => x + b.length, 0) / n).toFixed(1)} on average, as the lights leave parts of the hemisphere unsampled)`
      : 'leave-one-out';
  const estimate =
    best.loo >= own
      ? `${(best.loo - own).toFixed(1)} dB better on unseen lights`
      : `${(own - best.loo).toFixed(1)} dB worse on unseen lights, within the ${(-LPTM_SWITCH_MARGIN_DB).toFixed(1)} dB that lptm must win by to be written (its colour model rarely pays)`;
  const gain = `with these ${lights.length} lights, ${how} estimates ${option} ${estimate} (${best.loo.toFixed(1)} vs ${own.toFixed(1)} dB)`;
  if (exactBasis || best.loo < own + switchMargin(basis, range !== null && held !== undefined)) {
    warn(`--basis ${basis} with ${planes} planes: ${gain}; consider it`);
    return asked({ fit, basis, planes });
  }
  warn(`--basis ${basis} with ${planes} planes: ${gain}; writing that instead (--exact-basis keeps ${basis})`);
  return asked({ fit: buildTermFit(best.basis, best.planes, lights, samples, sampleGramOnce), basis: best.basis, planes: best.planes });
}

/**
 * hsh 27/48 on a band of elevations (BAND_SPREAD_DEGREES, wider than a ring): HSH's
 * higher orders are then set by lights at a few elevations, and unseen lights above and
 * below the band are extrapolations in elevation, which leave-one-out among the band's
 * lights does not see. They are judged as ptm/lptm are there, by cross-validation over
 * elevation (elevationBlocks), against HSH's first 4 terms: where those are better by
 * SWITCH_MARGIN_DB, hsh 12 planes are written. On the 23 bands of 9 lights or more cut
 * from the six real captures (bench/elevation-bands.ts, scored on held-out photos at every
 * elevation; docs/stability/bands.md), hsh 27 was more than 0.5 dB under the better of
 * hsh 12 and ptm on 8 (up to 4.9 dB, on the lowest 40 % of the lights); with this cap, on
 * 4 (worst 2.4), and 7.0 dB better in all (+1.2 to +4.9 dB on four bands, −0.6 to −0.9 on
 * three, where the higher orders held). Against ptm the same score is no guide: it put
 * 9 terms 2–10 dB under ptm on bands where they were up to 3 dB better.
 * Returns the two estimates where the cap applies, else null.
 */
function bandOrderCap(planes: number, lights: Vec3[], choice: TermFitChoice, gramOf: () => TermSampleGram): { own: number; low: number } | null {
  const terms = termsOf('hsh', planes);
  if (choice.terms <= 4 || !isBand(lights)) return null;
  const held = elevationBlocks(lights, terms);
  if (!held) return null;
  const n = lights.length;
  const { g, columns, storage } = gramOf();
  const own = blockedLeaveOneOutPsnr(fitDesign(lights, 'hsh', terms), n, terms, choice, g, columns, held.blocks, storage, held.scored);
  const a4 = fitDesign(lights, 'hsh', 4);
  const c4 = chooseTermFit(a4, n, 4, nestedOrders('hsh', 4), g, columns, storage, termOrderCap('hsh', 4, n));
  const low = blockedLeaveOneOutPsnr(a4, n, 4, c4, g, columns, held.blocks, storage, held.scored);
  return low > own + SWITCH_MARGIN_DB ? { own, low } : null;
}

/** How the guard's warnings name the cross-validation over elevation of a band of lights. */
function elevationScoreName(lights: readonly Vec3[]): string {
  return `cross-validation over elevation (the lowest and the highest third of the lights left out in turn, as they span only ${elevationSpread(lights).toFixed(0)}° of elevation)`;
}

/**
 * The other basis that the lights' layout alone calls for, and why: on lights that leave
 * WIDE_GAP_QUADRANTS or more quadrants unsampled at every elevation, ptm/lptm and hsh 27/48
 * → hsh 12 planes; on a ring (RING_SPREAD_DEGREES), hsh 27/48 → ptm 18, and lptm → ptm 18
 * (more planes, the same six terms with colour per channel); on two rings
 * (TWO_RINGS_GAP_DEGREES), ptm/lptm → hsh 12 planes.
 */
export function layoutSwap(basis: BasisName, planes: number, lights: readonly Vec3[]): { basis: BasisName; planes: number; why: string } | null {
  const empty = coverageGaps(lights).filter((g) => g.band === 'all').length;
  if (basis === 'hsh' && planes / 3 > 4 && empty >= WIDE_GAP_QUADRANTS)
    return {
      basis: 'hsh',
      planes: 12,
      why: `--basis hsh with ${planes} planes: the lights leave ${empty} of the 4 quadrants unsampled at every elevation, where the viewer extrapolates, and HSH's higher orders extrapolate worse than its first 4 terms`,
    };
  if (basis === 'hsh') {
    if (planes / 3 <= 6 || !isRing(lights)) return null;
    const spread = elevationSpread(lights);
    return {
      basis: 'ptm',
      planes: 18,
      why: `--basis hsh with ${planes} planes: the ${lights.length} lights lie within ${spread.toFixed(1)}° of elevation (a ring), which cannot determine HSH's elevation terms; PTM's terms depend on where a light lies around the ring`,
    };
  }
  if (basis !== 'ptm' && basis !== 'lptm') return null;
  if (empty < WIDE_GAP_QUADRANTS) {
    const rings = twoRings(lights);
    if (rings)
      return {
        basis: 'hsh',
        planes: 12,
        why: `--basis ${basis} with ${planes} planes: the ${lights.length} lights lie at two elevations (${rings.map((e) => `${e.toFixed(0)}°`).join(' and ')}), where PTM's quadratic in elevation, set by those two alone, runs away above and below them (TWO_RINGS_GAP_DEGREES)`,
      };
    if (basis === 'lptm' && isRing(lights))
      return {
        basis: 'ptm',
        planes: 18,
        why: `--basis lptm with ${planes} planes: the ${lights.length} lights lie within ${elevationSpread(lights).toFixed(1)}° of elevation (a ring), where hsh 12 planes cannot stand in for it (HSH's elevation terms are undetermined), and lptm's colour model (albedo × one luminance PTM) did worse on unseen lights than a PTM per channel on every synthetic ring measured (RING_SPREAD_DEGREES)`,
      };
    return null;
  }
  return {
    basis: 'hsh',
    planes: 12,
    why: `--basis ${basis} with ${planes} planes: the lights leave ${empty} of the 4 quadrants unsampled at every elevation, where the viewer extrapolates, and PTM's quadratic extrapolates worse than HSH's 4 terms`,
  };
}

/** Sample pixels for the lrgb estimate (each a whole RGB triple). */
const LRGB_CHOICE_PIXELS = 10000;

/** Leave-one-out dB the lrgb colour model loses against rgb with the same fit (core/stability.ts lrgbLeaveOneOutPsnr). */
function lrgbPenalty(lights: Vec3[], samples: TermFitSamples, choice: TermFitChoice, held?: HoldOutBlocks): number {
  const n = lights.length;
  const pixels = Math.floor(samples.columns / 3);
  const step = Math.max(1, Math.floor(pixels / LRGB_CHOICE_PIXELS));
  const keep = Array.from({ length: Math.ceil(pixels / step) }, (_, k) => k * step);
  const { y, s } = selectSamplePixels(samples.y, n, pixels, keep, undefined, undefined, samples.curve);
  const { lrgb, rgb } = lrgbLeaveOneOutPsnr(designMatrix(lights, 'ptm', 6), n, 6, choice, y as Float64Array, 3 * s, held?.blocks, held?.scored);
  return Math.max(0, rgb - lrgb);
}

export type TermSampleGram = { g: Float64Array; columns: number; storage: { y: SampleMatrix; columns: number } };

/** G = Y·Yᵀ on at most TERM_CHOICE_COLUMNS sample columns (termFitWithNote makes it once for its fits and scores). */
export function termSampleGram(samples: TermFitSamples, n: number): TermSampleGram {
  const step = Math.max(1, Math.floor(samples.columns / TERM_CHOICE_COLUMNS));
  const columns = Math.ceil(samples.columns / step);
  const storageStep = Math.max(1, Math.floor(samples.columns / STORAGE_COLUMNS));
  const storage = { y: strideColumns(samples.y, n, samples.columns, storageStep, samples.curve), columns: Math.ceil(samples.columns / storageStep) };
  return { g: stridedSampleGram(samples.y, n, samples.columns, step, samples.curve), columns, storage };
}

/** Pixel columns used to estimate coefficient ranges (and so the 8-bit storage noise) of each candidate. */
const STORAGE_COLUMNS = 3000;

/**
 * Whether the basis guard has a layout rule (layoutSwap) or a layout-specific score (a
 * band, for ptm/lptm and hsh 27/48) for these lights: a large stack is then sampled in a first pass
 * before it streams (encode.ts), so that the guard sees every image's samples.
 */
export function layoutGuarded(basis: BasisName, planes: number, lights: readonly Vec3[]): boolean {
  return layoutSwap(basis, planes, lights) !== null || ((basis !== 'hsh' || planes > 12) && isBand(lights));
}

/**
 * Quadrants of azimuth without a light at any elevation from which ptm/lptm and hsh 27/48
 * are written as hsh 12 planes. The viewer then extrapolates over half the light
 * directions or more (it holds a light at the edge of the captured range), and what it
 * shows there comes from the model's behaviour beyond the lights, which leave-one-out
 * among them cannot see. In the stability study's eight one-quadrant and half-hemisphere
 * captures, hsh 12 planes did better than ptm on held-out lights in seven (by 1.5–13 dB;
 * leave-one-out had caught five of them) and worse in one (item3, by 1.5 dB). For hsh 9
 * terms it is a trade: over 25 such layouts of the six real captures and the synthetic
 * scene (each half and the one quadrant; .tmp scripts, and the study's half and quadrant
 * cases) the first 4 terms did 0.2 dB better on average, up to 4.3 dB better where 9 terms
 * ran away into the empty half (item1 with y ≥ 0, item5 with x < 0, item7 with y ≥ 0: 4.3,
 * 3.2, 2.2 dB) and up to 2.3 dB worse where they extrapolated well (item3's quadrant);
 * leave-one-out ranked the two the wrong way round in both kinds. Writing the lower order
 * bounds the loss against it, which is the bar of issue 5.
 */
export const WIDE_GAP_QUADRANTS = 2;

/** A lower-order basis of the other family must beat the chosen fit by this much in leave-one-out PSNR to be suggested… */
export const SUGGEST_MARGIN_DB = 0.5;

/**
 * … and by this much to be written instead (unless --exact-basis): about the standard
 * error of a PSNR averaged over a few dozen lights, so that noise in the estimate rarely
 * swaps out a basis that would have been better (docs/stability lists every swap the
 * study makes and what it did on held-out lights).
 */
export const SWITCH_MARGIN_DB = 1;

/**
 * lptm is written only where leave-one-out finds it at least 0.5 dB better than hsh 12
 * planes (a negative margin: hsh 12 is written where it is estimated better, as good, or
 * up to 0.5 dB worse). Its 9 planes take about the bytes of hsh 12's (item5 at q90: 38.4
 * against 35.6 kB), and its estimate runs high against hsh 12's: its leave-one-out (on
 * float fits) misses part of what lptm loses to JPEG on its luminance files (which led to
 * their quantization table, write-planes.ts fileTable), and on item5 with all 39 lights
 * the ptm fit it shares was estimated 0.6 dB above hsh 12, and was 0.15 dB under on the
 * held-out photos. In the stability study at the old margin (+0.5 dB, hsh 12 written only
 * where estimated that much better) lptm as asked was 0.48 dB under hsh 12 on held-out
 * lights in the median case, and of the lptm encodes kept, item5 with all its lights was
 * estimated 0.04 dB above hsh 12 and was 0.85 dB under (a miss of the 0.5 dB bar). With
 * this margin the study swaps 21 more lptm encodes: 2 misses of 330 against 4, the swaps
 * +1.4 dB in all on held-out lights (from -0.77 to +0.86 each).
 */
export const LPTM_SWITCH_MARGIN_DB = -0.5;

/** How much better leave-one-out must find the other basis for it to be suggested (lptm: as for writing it, LPTM_SWITCH_MARGIN_DB). */
function suggestMargin(basis: BasisName): number {
  return basis === 'lptm' ? LPTM_SWITCH_MARGIN_DB : SUGGEST_MARGIN_DB;
}

/**
 * ptm's margin where the lights leave parts of the hemisphere unsampled (where both bases
 * are scored leaving out each light with its neighbours) is the suggestion margin too:
 * unseen lights lie beyond the captured ones there, where PTM's quadratic runs away, and
 * the blocked score sees only part of that. In the stability study this swapped two more
 * ptm encodes, both gaining on held-out lights (item3 with a quarter of its lights +1.81
 * dB, which had missed the bar by 1.81; a synthetic extrapolation case +0.02), and changed
 * nothing else: 8 misses against 9.
 */
export const GAP_SWITCH_MARGIN_DB = SUGGEST_MARGIN_DB;

/** How much better leave-one-out must find the other basis for it to be written instead (`gaps`: the lights leave parts of the hemisphere unsampled). */
export function switchMargin(basis: BasisName, gaps = false): number {
  return basis === 'lptm' ? LPTM_SWITCH_MARGIN_DB : basis === 'ptm' && gaps ? GAP_SWITCH_MARGIN_DB : SWITCH_MARGIN_DB;
}

/**
 * The given sampled pixels (columns of an N × 3S sample matrix, 3 per pixel), as an
 * N × 3K matrix; with `rows`, only those rows (lights), and with `curve`, each value
 * mapped (e.g. sRGB → linear).
 */
export function selectSamplePixels(
  y: SampleMatrix,
  n: number,
  s: number,
  keep: ArrayLike<number>,
  out?: SampleMatrix,
  rows?: ArrayLike<number>,
  curve?: (v: number) => number,
): { y: SampleMatrix; s: number } {
  const k = keep.length;
  const count = rows ? rows.length : n;
  const dst = out ?? new Float64Array(count * 3 * k);
  for (let i = 0; i < count; i++) {
    const src = (rows ? rows[i] : i) * 3 * s;
    const o = i * 3 * k;
    for (let j = 0; j < k; j++)
      for (let c = 0; c < 3; c++) {
        const v = y[src + 3 * keep[j] + c];
        dst[o + 3 * j + c] = curve ? curve(v) : v;
      }
  }
  return { y: dst, s: k };
}

/**
 * The columns of an S-column sample the kernel choice reads (every step-th, about
 * SAMPLE_PIXELS_KERNEL of them, fewer than twice as many): a sample of just these columns
 * gives all of its own columns back, so a caller may pass buildPcaModel only them.
 */
export function kernelColumns(s: number): number[] {
  const step = Math.max(1, Math.floor(s / SAMPLE_PIXELS_KERNEL));
  return Array.from({ length: Math.ceil(s / step) }, (_, j) => j * step);
}

/** The part of a PCA fit that does not depend on the number of planes kept. */
export interface PcaModel {
  lights: Vec3[];
  resolution: number;
  kernel: KernelChoice;
  /** Grid resampling operator (D × N). */
  w: Float64Array;
  /** Components by decreasing variance (up to the most planes asked for). */
  pca: PcaResult;
}

/**
 * Kernel choice, grid resampling and PCA with up to `maxPlanes` components, of the samples
 * `y` each mapped by `curve` when given (e.g. sRGB → linear: the same model as from the
 * mapped samples, without a float64 copy of them, twice the size of float32 samples).
 * Given the samples' `moments`, only their kernelColumns are read: `y` may hold just those.
 */
export function buildPcaModel(maxPlanes: number, resolution: number, lights: Vec3[], y: SampleMatrix, s: number, moments?: SampleMoments, curve?: (v: number) => number): PcaModel {
  const n = lights.length;
  const sub = selectSamplePixels(y, n, s, kernelColumns(s), undefined, undefined, curve);
  const kernel = chooseKernel(lights, resolution, sub.y, 3 * sub.s);
  const w = gridResampling(lights, resolution, kernel); // D × N
  const d = resolution * resolution;
  return { lights, resolution, kernel, w, pca: gridPrincipalComponents(w, d, n, y, s, maxPlanes, moments, curve) };
}

/** The fit keeping the first `planes` components of a PCA model (components are nested). */
/**
 * A component whose variance is below this fraction of the first component's carries
 * less than the 8-bit storage noise of its plane: all planes share one quantization step,
 * about 6·√λ₁/255 (the first coefficient's quantile range over 255 levels), whose
 * rounding noise has variance step²/12 = λ₁·36/(255²·12) ≈ 4.6e-5·λ₁.
 */
export const NOISE_VARIANCE_FRACTION = 36 / (255 * 255 * 12);

/**
 * Planes worth writing of the first `planes` components: whole files (three planes each)
 * up to the last component above the storage noise, at least one file.
 */
export function signalPlanes(variance: ArrayLike<number>, planes: number): number {
  const floor = (variance[0] ?? 0) * NOISE_VARIANCE_FRACTION;
  let signal = 0;
  for (let q = 0; q < Math.min(planes, variance.length); q++) if (variance[q] > floor) signal = q + 1;
  return Math.min(planes, Math.max(3, Math.ceil(signal / 3) * 3));
}

export function pcaFitFromModel(model: PcaModel, planes: number): PcaFit {
  const d = model.resolution * model.resolution;
  const m = 3 * d;
  // planes that would store only noise are not written (their files would be flat)
  const kept = Math.min(signalPlanes(model.pca.variance, planes), model.pca.components.length / m);
  const truncated: PcaResult = {
    ...model.pca,
    components: model.pca.components.slice(0, kept * m),
    variance: model.pca.variance.slice(0, kept),
  };
  const quantized = quantizeBasis(alignComponentsToJpeg(truncated, m), m);
  const { projection, offset } = pcaProjection(quantized, model.w, d, model.lights.length);
  return {
    mode: 'joint',
    projection: Float32Array.from(projection),
    offset: Float32Array.from(offset),
    outputs: kept,
    planes: kept,
    basisBytes: quantized.bytes,
    range: quantized.range.map(round),
    kernel: model.kernel,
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

export { encodePlaneFiles, quantizePlanes } from './write-planes.ts';
