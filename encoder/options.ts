/** Encoder options: names, defaults, and the one predicate helper behind every option error. */
import { expectationError } from '../core/errors.ts';
import { PLANE_LAYOUTS, type PlaneLayout } from '../core/format.ts';

export type BasisName = 'ptm' | 'lptm' | 'hsh' | 'pca';
export const BASES: readonly BasisName[] = ['ptm', 'lptm', 'hsh', 'pca'];

/**
 * Defaults, chosen from held-out measurements on real and synthetic captures
 * (README "Defaults"): PCA over the octahedral grid, fitted on display values.
 */
export const DEFAULTS = {
  basis: 'pca' as BasisName,
  pcaPlanes: 9,
  quality: 80,
  resolution: 16,
  colorProfile: 'auto' as 'sRGB' | 'RGB' | 'auto',
};

/** Planes each basis accepts (pca: any from 1 to 60). */
export function defaultPlanes(basis: BasisName): number {
  return basis === 'ptm' ? 18 : basis === 'lptm' ? 9 : basis === 'hsh' ? 27 : DEFAULTS.pcaPlanes;
}

export function checkPlanes(basis: BasisName, planes: unknown): number {
  const allowed: Record<BasisName, number[] | null> = { ptm: [18], lptm: [9], hsh: [12, 27, 48], pca: null };
  if (typeof planes !== 'number' || !Number.isInteger(planes) || planes < 1) throw expectationError('positive integer', 'planes', planes);
  const list = allowed[basis];
  if (list && !list.includes(planes)) throw expectationError(`${list.join(' or ')} (for --basis ${basis})`, 'planes', planes);
  if (basis === 'pca' && planes > 60) throw expectationError('integer from 1 to 60 (for --basis pca)', 'planes', planes);
  return planes;
}

export function checkInteger(name: string, value: unknown, min: number, max: number): number {
  if (typeof value !== 'number' || !Number.isInteger(value) || value < min || value > max)
    throw expectationError(`integer from ${min} to ${max}`, name, value);
  return value;
}

/** How plane files are written (core's PlaneLayout; encoder/deepzoom.ts writes the pyramids). */
export function checkLayout(value: unknown): PlaneLayout {
  if (typeof value !== 'string' || !PLANE_LAYOUTS.includes(value as PlaneLayout)) throw expectationError(`one of ${PLANE_LAYOUTS.join(', ')}`, 'layout', value);
  return value as PlaneLayout;
}

export function checkBasis(value: unknown): BasisName {
  if (typeof value !== 'string' || !BASES.includes(value as BasisName)) throw expectationError(`one of ${BASES.join(', ')}`, 'basis', value);
  return value as BasisName;
}
