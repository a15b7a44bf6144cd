/**
 * `--basis auto`: walk the candidates (basis × planes × quality, and grid resolution for
 * pca) with the tile estimator, and pick the smallest dataset that meets a held-out PSNR
 * target, or the most accurate one that fits a byte budget. Families share their fits,
 * so the whole walk costs a few fits, not one encode per candidate.
 */
import { RtiError } from '../core/errors.ts';
import { candidateKey, estimateBytes, type Estimate, type Family } from './estimate.ts';
import { layoutSwap } from './fits.ts';
import type { Vec3 } from '../core/lights.ts';
import type { BasisName } from './options.ts';

export interface AutoTarget {
  /** Held-out PSNR (dB) to reach with the fewest bytes. */
  targetPsnr?: number;
  /** Byte budget of the whole dataset (info.json + planes). */
  maxBytes?: number;
  /** Byte budget per pixel. */
  maxBpp?: number;
}

export interface AutoPoint extends Estimate {
  /** Estimated dataset size: planes at the tile rate plus info.json. */
  bytes: number;
}

export interface AutoChoice {
  chosen: AutoPoint;
  /** Whether the target (or budget) is met by the estimate. */
  met: boolean;
  /** Every candidate measured on all folds (those kept after screening). */
  curve: AutoPoint[];
  /** The candidates screened out, on the screening fold alone. */
  screenedOut: AutoPoint[];
  /** The candidates no other beats on both PSNR and bytes, by increasing bytes. */
  pareto: AutoPoint[];
  message: string;
}

/** Below this many pixels the pca basis in info.json is a sizeable share of the dataset. */
export const SMALL_IMAGE_PIXELS = 2_000_000;
export const AUTO_QUALITIES = [50, 65, 80, 92];
/**
 * --target-psnr picks the smallest candidate whose estimate clears the target by a
 * margin (where one does): at least TARGET_MARGIN_DB, and at least its standard error
 * less TARGET_TOLERANCE_DB. The estimate is a mean over a few left-out lights (standard
 * error 0.6–1.5 dB on the real captures); with this margin, an estimate that is one
 * standard error optimistic still lands within the tolerance of the target.
 */
export const TARGET_MARGIN_DB = 0.3;
/** How far under the target a result still counts as meeting it (issue #6: 0.3 dB). */
const TARGET_TOLERANCE_DB = 0.3;

/** The margin a candidate's estimate must clear the target by. */
function targetMargin(p: { standardError: number }): number {
  return Math.max(TARGET_MARGIN_DB, p.standardError - TARGET_TOLERANCE_DB);
}
/**
 * A byte budget's room for the estimate's error: a candidate must be estimated at most
 * budget ÷ (1 + BUDGET_MARGIN). On the six real captures (every fifth light held out,
 * budgets of 40, 100 and 250 kB) the files came to 0.93–1.07 of the estimate from the
 * tiles (the tiles compress a little differently from the whole image); at 4096² × 60,
 * 0.98.
 */
export const BUDGET_MARGIN = 0.05;

/** A target's byte budget on an image of `pixels` pixels (--max-bytes, or --max-bpp × pixels); undefined for --target-psnr. */
export function byteBudget(target: AutoTarget, pixels: number): number | undefined {
  return target.maxBytes ?? (target.maxBpp !== undefined ? target.maxBpp * pixels : undefined);
}

/**
 * With a byte budget, what to say when the files written came to more than it. The choice
 * is made on bytes estimated from image tiles, with room for their error (BUDGET_MARGIN),
 * which a capture can still exceed; where no candidate fitted, the walk said so already.
 */
export function overBudget(bytes: number, target: AutoTarget, pixels: number, choice: Pick<AutoChoice, 'met' | 'chosen'>): string | undefined {
  const budget = byteBudget(target, pixels);
  if (!choice.met || budget === undefined || bytes <= budget) return undefined;
  return `--basis auto: the dataset is ${bytes} bytes, over the budget of ${Math.round(budget)} (estimated on image tiles: ${choice.chosen.bytes})`;
}
export const AUTO_PCA_PLANES = [3, 6, 9, 12, 18, 24];
/**
 * pca candidates besides the uniform qualities: plane_0.jpg (the strongest components)
 * 10 higher than the other files. On the real captures (issue #6, .tmp/quality-schedule)
 * these reached the held-out PSNR of the uniform-quality curve with 3 % (base 65) and
 * 6–11 % (base 80) fewer bytes, on every item; ptm/hsh schedules were inconsistent.
 */
export const AUTO_PCA_SCHEDULES = [
  [75, 65],
  [90, 80],
];

/**
 * The candidate families for a capture of `lights` lights. Given the lights themselves
 * (`layout`), the ptm/lptm/hsh candidates that the basis guard would not write as asked
 * (fits.ts layoutSwap: a ring, or quadrants without any light) are left out: their
 * estimate, cross-validated among the lights, is as blind to that as leave-one-out.
 */
export function autoFamilies(lights: number, colorProfile: 'sRGB' | 'RGB', pixels = 0, layout?: readonly Vec3[]): Family[] {
  const writable = (basis: BasisName, planes: number): boolean => !layout || layoutSwap(basis, planes, layout) === null;
  const families: Family[] = [
    { basis: 'ptm', planes: [18].filter((p) => writable('ptm', p)), qualities: AUTO_QUALITIES, resolution: 16, colorProfile },
    { basis: 'lptm', planes: [9].filter((p) => writable('lptm', p)), qualities: AUTO_QUALITIES, resolution: 16, colorProfile },
    { basis: 'hsh', planes: [12, 27, 48].filter((p) => p / 3 < lights * 0.6 && writable('hsh', p)), qualities: AUTO_QUALITIES, resolution: 16, colorProfile },
    // a coarser grid only pays where info.json's basis is a large share of the bytes
    ...(pixels < SMALL_IMAGE_PIXELS
      ? [{ basis: 'pca' as const, planes: AUTO_PCA_PLANES.filter((p) => p < lights * 0.6), qualities: AUTO_QUALITIES, schedules: AUTO_PCA_SCHEDULES, resolution: 12, colorProfile }]
      : []),
    { basis: 'pca', planes: AUTO_PCA_PLANES.filter((p) => p < lights * 0.6), qualities: AUTO_QUALITIES, schedules: AUTO_PCA_SCHEDULES, resolution: 16, colorProfile },
  ];
  return families.filter((f) => f.planes.length > 0 && (f.basis !== 'ptm' && f.basis !== 'lptm' ? true : lights * 0.8 > 7));
}

export function checkTarget(target: AutoTarget): void {
  const given = [target.targetPsnr, target.maxBytes, target.maxBpp].filter((v) => v !== undefined);
  if (given.length !== 1) throw new RtiError('--basis auto needs exactly one of --target-psnr DB, --max-bytes SIZE or --max-bpp N');
  for (const [name, v] of [['target-psnr', target.targetPsnr], ['max-bytes', target.maxBytes], ['max-bpp', target.maxBpp]] as const)
    if (v !== undefined && !(Number.isFinite(v) && v > 0)) throw new RtiError(`Expected a positive number for --${name} but received ${v}`);
}

/** Parse sizes like 2MB, 500kB, 1.5M, 2000000 (bytes; k/M/G are powers of 1000). */
export function parseBytes(text: string): number {
  const m = /^\s*(\d+(?:\.\d+)?)\s*([kKmMgG]?)(i?)[bB]?\s*$/.exec(text);
  if (!m) throw new RtiError(`Expected a size like 2MB, 500kB or 1500000 for --max-bytes but received "${text}"`);
  const unit = m[2].toLowerCase();
  const base = m[3] ? 1024 : 1000;
  const power = unit === 'k' ? 1 : unit === 'm' ? 2 : unit === 'g' ? 3 : 0;
  return Math.round(Number(m[1]) * base ** power);
}

function paretoFront(points: AutoPoint[]): AutoPoint[] {
  const sorted = [...points].sort((a, b) => a.bytes - b.bytes || b.psnr - a.psnr);
  const front: AutoPoint[] = [];
  let best = -Infinity;
  for (const p of sorted) {
    if (p.psnr > best + 1e-9) {
      front.push(p);
      best = p.psnr;
    }
  }
  return front;
}

/**
 * How the walk measures a family: on the screening fold alone, or on all the folds (the
 * screening fold's result reused).
 */
export type AutoEstimator = (family: Family, folds: 'screen' | 'all') => Promise<Estimate[]>;

/**
 * Screening: every family is first measured on one fold; a candidate that another beats
 * there by SCREEN_MARGIN_DB or more, with no more bytes, is measured no further and cannot
 * be chosen (a dominated candidate is never on the Pareto front the choice is made on),
 * and a family none of whose candidates is left is dropped. The rest of each family is
 * measured on the other folds (the screening fold's estimates reused). Comparing
 * candidates on the same fold, lights and tiles cancels most of a fold's noise: on the
 * 11 bench captures, over 3322 targets and budgets, screening changed the choice twice,
 * both times for a smaller candidate with the same estimate (docs/bench/auto-screening.md).
 */
export const SCREEN_MARGIN_DB = 1;

/** Measure the families (screening first) and choose. */
export async function chooseAutomatically(
  estimate: AutoEstimator,
  families: Family[],
  pixels: number,
  target: AutoTarget,
  onFamily?: (done: number, total: number) => void,
): Promise<AutoChoice> {
  checkTarget(target);
  const points = (estimates: Estimate[]): AutoPoint[] => estimates.map((e) => ({ ...e, bytes: Math.round(estimateBytes(e, pixels)) }));
  let done = 0;
  const counted = <T>(p: Promise<T>): Promise<T> => {
    const q = p.then((v) => {
      onFamily?.(++done, families.length);
      return v;
    });
    q.catch(() => undefined); // awaited below; a failure meanwhile must not go unhandled
    return q;
  };
  // the screening fold of every family first, then the other folds of what screening keeps
  const screen = await Promise.all(families.map((f) => estimate(f, 'screen').then(points)));
  const front = paretoFront(screen.flat());
  const beaten = (c: AutoPoint): boolean => front.some((d) => d.psnr >= c.psnr + SCREEN_MARGIN_DB && d.bytes <= c.bytes);
  const screenedOut: AutoPoint[] = [];
  const full: Promise<AutoPoint[]>[] = [];
  families.forEach((f, i) => {
    // (a family the screening fold could not measure, too few lights, is measured on the others)
    const kept = screen[i].filter((c) => !beaten(c));
    screenedOut.push(...screen[i].filter(beaten));
    if (screen[i].length > 0 && kept.length === 0) onFamily?.(++done, families.length);
    else full.push(counted(estimate(kept.length === screen[i].length ? f : { ...f, only: kept.map((c) => candidateKey(c.candidate)) }, 'all').then(points)));
  });
  const curve = (await Promise.all(full)).flat();
  if (curve.length === 0) throw new RtiError('--basis auto: too few lights to cross-validate any candidate');
  const pareto = paretoFront(curve);
  const budget = byteBudget(target, pixels);
  let chosen: AutoPoint;
  let met: boolean;
  let message: string;
  if (target.targetPsnr !== undefined) {
    // aim above the target by the estimate's uncertainty (targetMargin)
    const safe = pareto.filter((p) => p.psnr >= target.targetPsnr! + targetMargin(p));
    const ok = safe.length > 0 ? safe : pareto.filter((p) => p.psnr >= target.targetPsnr!);
    met = ok.length > 0;
    chosen = met ? ok[0] : pareto[pareto.length - 1];
    message = met
      ? `smallest candidate estimated to reach ${target.targetPsnr} dB`
      : `no candidate is estimated to reach ${target.targetPsnr} dB; writing the most accurate (${chosen.psnr.toFixed(2)} dB)`;
  } else {
    const ok = pareto.filter((p) => p.bytes * (1 + BUDGET_MARGIN) <= budget!);
    met = ok.length > 0;
    chosen = met ? ok[ok.length - 1] : pareto[0];
    message = met
      ? `most accurate candidate estimated to fit ${Math.round(budget!)} bytes with ${BUDGET_MARGIN * 100} % to spare`
      : `no candidate is estimated to fit ${Math.round(budget!)} bytes; writing the smallest (${chosen.bytes} bytes)`;
  }
  return { chosen, met, curve, screenedOut, pareto, message };
}
