/**
 * Encoder configurations of the benchmark: every option is explicit (the encoder's
 * defaults change while it is tuned), and each configuration maps to the exact
 * `rti encode` options that reproduce it.
 */
import { DEFAULTS, type BasisName } from '../encoder/options.ts';

export interface BenchConfig {
  basis: BasisName;
  planes: number;
  quality: number;
  /** pca only: side of the octahedral light grid. */
  resolution?: number;
  /** 'sRGB': fit display values; 'RGB': fit linearized values (`--linear`). */
  profile: 'sRGB' | 'RGB';
}

/** Short identifier, e.g. `pca9-r12-q85`, `ptm18-q85-lin`; parsed back by parseConfigId. */
export function configId(c: BenchConfig): string {
  return idOf(c.basis, c.planes, String(c.quality), c.resolution, c.profile);
}

/** configId of what an encode wrote (an EncodeResult, or the choice an encode child reports), per-file qualities as `-q90/80`. */
export function choiceId(c: { basis: BasisName; planes: number; quality: number; fileQualities?: readonly number[]; resolution?: number; colorProfile: 'sRGB' | 'RGB' }): string {
  return idOf(c.basis, c.planes, c.fileQualities ? c.fileQualities.join('/') : String(c.quality), c.resolution, c.colorProfile);
}

function idOf(basis: BasisName, planes: number, quality: string, resolution: number | undefined, profile: 'sRGB' | 'RGB'): string {
  return `${basis}${planes}${basis === 'pca' ? `-r${resolution}` : ''}-q${quality}${profile === 'RGB' ? '-lin' : ''}`;
}

export function parseConfigId(id: string): BenchConfig {
  const m = /^(ptm|lptm|hsh|pca)(\d+)(?:-r(\d+))?-q(\d+)(-lin)?$/.exec(id.trim());
  if (!m) throw new Error(`Expected a configuration like pca9-r12-q85, hsh27-q85 or ptm18-q85-lin but received "${id}"`);
  const basis = m[1] as BasisName;
  if (basis === 'pca' && !m[3]) throw new Error(`Expected a resolution (-rN) in the pca configuration "${id}"`);
  return { basis, planes: Number(m[2]), quality: Number(m[4]), resolution: basis === 'pca' ? Number(m[3]) : undefined, profile: m[5] ? 'RGB' : 'sRGB' };
}

/** The `rti encode` options that reproduce the configuration. */
export function configOptions(c: BenchConfig): string {
  const parts = [`--basis ${c.basis}`, `--planes ${c.planes}`, `--quality ${c.quality}`];
  if (c.basis === 'pca') parts.push(`--resolution ${c.resolution}`);
  // explicit either way: the encoder's own default chooses the profile per capture
  parts.push(c.profile === 'RGB' ? '--linear' : '--srgb');
  return parts.join(' ');
}

/** The series a configuration is drawn in: basis, plus "linear" for linear fits. */
export function configSeries(c: BenchConfig): string {
  return c.profile === 'RGB' ? `${c.basis} linear` : c.basis;
}

/** The encoder's current defaults, read from encoder/options.ts at run time. */
export function defaultConfig(): BenchConfig {
  return {
    basis: DEFAULTS.basis,
    planes: DEFAULTS.basis === 'pca' ? DEFAULTS.pcaPlanes : DEFAULTS.basis === 'ptm' ? 18 : DEFAULTS.basis === 'lptm' ? 9 : 27,
    quality: DEFAULTS.quality,
    resolution: DEFAULTS.basis === 'pca' ? DEFAULTS.resolution : undefined,
    profile: DEFAULTS.colorProfile === 'RGB' ? 'RGB' : 'sRGB', // TODO(bench): 'auto' rows
  };
}

const FULL_GRID = [
  // fixed-basis fits (about 1–2 s each): every basis at q85, quality and linear variants
  'ptm18-q85', 'ptm18-q85-lin', 'lptm9-q85', 'hsh12-q85', 'hsh27-q85', 'hsh48-q85', 'hsh27-q75', 'hsh27-q95',
  // pca (about 8–10 s each here): the rate axis (planes) at r12 q85
  'pca3-r12-q85', 'pca6-r12-q85', 'pca9-r12-q85', 'pca18-r12-q85', 'pca27-r12-q85', 'pca9-r16-q80',
  // pca: light-grid resolution, JPEG quality and linear fitting around pca9, and the high-rate end
  'pca9-r8-q85', 'pca9-r16-q85', 'pca9-r12-q75', 'pca9-r12-q95', 'pca9-r12-q85-lin', 'pca27-r12-q95',
];

// synthrti (5 sets, 20 test lights each) gets a subset so the full bench fits in about 25 minutes
const SYNTHRTI_GRID = ['ptm18-q85', 'hsh27-q85', 'hsh48-q85', 'pca9-r12-q85', 'pca18-r12-q85', 'pca9-r12-q85-lin', 'pca27-r12-q95', 'pca9-r16-q80', 'pca9-r16-q80-lin'];

const QUICK_GRID = ['ptm18-q85', 'hsh27-q85', 'pca9-r12-q85', 'pca9-r12-q85-lin', 'pca27-r12-q95'];

/** The configuration grid for a dataset group (synthrti gets a subset in the full bench). */
export function benchGrid(quick: boolean, group?: string): BenchConfig[] {
  const ids = quick ? QUICK_GRID : group === 'synthrti' ? SYNTHRTI_GRID : FULL_GRID;
  return ids.map(parseConfigId);
}
