/**
 * Datasets the e2e tests make themselves: the synthetic scene encoded by the real encoder
 * (ptm, hsh, linear hsh, pca), and
 * broken variants for the error tests. Also the Node-side CPU reference (core renderImage).
 */
import { mkdirSync, readFileSync, writeFileSync, existsSync, rmSync, cpSync } from 'node:fs';
import { join } from 'node:path';
import sharp from 'sharp';
import { needsBasis, parseInfo } from '../../../core/format.ts';
import type { Vec3 } from '../../../core/lights.ts';
import { createModel, type RtiModel } from '../../../core/model.ts';
import { renderImage, toBytes } from '../../../core/render.ts';
import { encodeStack } from '../../../encoder/encode.ts';
import type { BasisName } from '../../../encoder/options.ts';
import { writeSampleCapture } from '../../../encoder/sample.ts';

export const REPO = new URL('../../../', import.meta.url).pathname;
export const SAMPLES_DIR = join(REPO, '../shared/data/relight-samples');
export const GENERATED_DIR = join(REPO, '.tmp/e2e/datasets');
export const SAMPLE_NAMES = ['ptm', 'lptm', 'hsh', 'rbf27', 'bilinear18', 'ycc1044'] as const;

export function samplesAvailable(): boolean {
  return existsSync(join(SAMPLES_DIR, 'ptm/info.json'));
}

interface SyntheticFit {
  name: string;
  basis: BasisName;
  planes: number;
  linear: boolean;
  size: number;
  /** A width other than size (the height is then size). */
  width?: number;
  /** Written as Deep Zoom pyramids by the encoder (--layout deepzoom), tiles of this size. */
  deepZoomTile?: number;
}

export const SYNTHETIC_FITS: readonly SyntheticFit[] = [
  { name: 'synthetic-ptm', basis: 'ptm', planes: 18, linear: false, size: 128 },
  { name: 'synthetic-hsh', basis: 'hsh', planes: 27, linear: false, size: 96 },
  { name: 'synthetic-hsh-linear', basis: 'hsh', planes: 12, linear: true, size: 64 },
  { name: 'synthetic-pca', basis: 'pca', planes: 9, linear: false, size: 96 },
];

/** A strip wider than SwiftShader's texture and render limits (8192): the viewer must downscale it. */
export const WIDE_FIT: SyntheticFit = { name: 'wide-ptm', basis: 'ptm', planes: 18, linear: false, size: 8, width: 8320 };

/** Encode the synthetic scene with the real encoder (a small capture written as PNG first). */
async function writeFit(fit: SyntheticFit, dir: string): Promise<void> {
  const capture = `${dir}-capture`;
  rmSync(capture, { recursive: true, force: true });
  await writeSampleCapture(capture, { width: fit.width ?? fit.size, height: fit.size, seed: 3, lights: 30, format: 'png' });
  await encodeStack({
    input: capture,
    output: dir,
    basis: fit.basis,
    planes: fit.planes,
    quality: 95,
    colorProfile: fit.linear ? 'RGB' : 'sRGB',
    force: true,
    // the dataset is named by its basis: keep it whatever the basis guard would prefer
    exactBasis: true,
    ...(fit.deepZoomTile ? { layout: 'deepzoom' as const, deepZoomTile: fit.deepZoomTile } : {}),
  });
  rmSync(capture, { recursive: true, force: true });
}

/** Broken datasets, each with the message the viewer must show (a substring). */
export const BAD_DATASETS: readonly { name: string; expected: RegExp }[] = [
  { name: 'bad-json', expected: /not valid JSON/ },
  { name: 'bad-field', expected: /materials\[0\]\.scale/ },
  { name: 'unknown-type', expected: /type: expected one of/ },
  { name: 'missing-info', expected: /info\.json: HTTP 404/ },
  { name: 'missing-plane', expected: /plane_1\.jpg: HTTP 404/ },
  { name: 'wrong-size', expected: /plane_0\.jpg is 64×64 pixels but info\.json says 128×128/ },
  { name: 'missing-basis', expected: /materials\.bin/ },
  { name: 'html-in-text', expected: /<img src=x onerror=/ },
  { name: 'deepzoom-missing-tile', expected: /plane_1_files\/7\/1_2\.jpeg: not found on the server/ },
  { name: 'deepzoom-bad-descriptor', expected: /plane_0\.dzi: expected an integer of at least 1 for TileSize but found "0"/ },
];

/** Broken Deep Zoom copies of the Deep Zoom dataset (BAD_DATASETS). */
function writeBadDeepZoom(good: string): void {
  const copy = (name: string, mutate: (dir: string) => void): void => {
    const dir = join(GENERATED_DIR, name);
    cpSync(good, dir, { recursive: true });
    mutate(dir);
  };
  copy('deepzoom-missing-tile', (dir) => rmSync(join(dir, 'plane_1_files', '7', '1_2.jpeg')));
  copy('deepzoom-bad-descriptor', (dir) => writeFileSync(join(dir, 'plane_0.dzi'), readFileSync(join(dir, 'plane_0.dzi'), 'utf8').replace(/TileSize="\d+"/, 'TileSize="0"')));
}

async function writeBadDatasets(good: string): Promise<void> {
  const info = JSON.parse(readFileSync(join(good, 'info.json'), 'utf8'));
  const copy = (name: string, mutate: (dir: string, info: Record<string, unknown>) => void | Promise<void>) => {
    const dir = join(GENERATED_DIR, name);
    cpSync(good, dir, { recursive: true });
    const clone = structuredClone(info);
    return Promise.resolve(mutate(dir, clone)).then(() => {
      if (!existsSync(join(dir, 'info.json')) || name !== 'bad-json') writeFileSync(join(dir, 'info.json'), JSON.stringify(clone));
    });
  };
  await copy('bad-json', (dir) => void writeFileSync(join(dir, 'info.json'), '{ "width": 128, '));
  await copy('bad-field', (_dir, i) => void ((i.materials as { scale: unknown[] }[])[0].scale[3] = 'x'));
  await copy('unknown-type', (_dir, i) => void (i.type = 'dmd'));
  await copy('html-in-text', (_dir, i) => void (i.type = '<img src=x onerror=alert(1)>'));
  await copy('missing-plane', (dir) => rmSync(join(dir, 'plane_1.jpg')));
  await copy('wrong-size', async (dir) => {
    await sharp(join(good, 'plane_0.jpg')).resize(64, 64).jpeg({ quality: 90, chromaSubsampling: '4:4:4' }).toFile(join(dir, 'plane_0.jpg'));
  });
  mkdirSync(join(GENERATED_DIR, 'missing-info'), { recursive: true });
  // A PCA dataset with neither "basis" nor materials.bin.
  const pcaDir = join(GENERATED_DIR, 'missing-basis');
  cpSync(good, pcaDir, { recursive: true });
  const pca = { ...info, type: 'bilinear', colorspace: 'mrgb', resolution: 8, nplanes: 18, materials: [{ ...info.materials[0], range: new Array(18).fill(100) }] };
  writeFileSync(join(pcaDir, 'info.json'), JSON.stringify(pca));
}

/**
 * A copy of a dataset with its planes as Deep Zoom pyramids (plane_k.dzi + plane_k_files/),
 * tiles of `tileSize` with a 1-pixel overlap, at JPEG quality 100 4:4:4; levels numbered
 * from 1 × 1 (`onepixel`, the standard) or, as RELIGHT numbers them, from the first level
 * that fits one tile (`onetile`).
 */
async function writeDeepZoom(source: string, dir: string, tileSize: number, depth: 'onepixel' | 'onetile'): Promise<void> {
  rmSync(dir, { recursive: true, force: true });
  mkdirSync(dir, { recursive: true });
  cpSync(join(source, 'info.json'), join(dir, 'info.json'));
  const info = JSON.parse(readFileSync(join(source, 'info.json'), 'utf8')) as { nplanes: number };
  for (let j = 0; j * 3 < info.nplanes; j++)
    await sharp(join(source, `plane_${j}.jpg`)).jpeg({ quality: 100, chromaSubsampling: '4:4:4' }).tile({ size: tileSize, overlap: 1, layout: 'dz', depth }).toFile(join(dir, `plane_${j}.dz`));
}

/** synthetic-ptm as the encoder writes it with --layout deepzoom (48-pixel tiles: 3 × 3 at full size). */
export const ENCODED_DEEPZOOM: SyntheticFit = { ...SYNTHETIC_FITS[0], name: 'synthetic-ptm-encoded-deepzoom', deepZoomTile: 48 };

/** synthetic-ptm as Deep Zoom, 48-pixel tiles: 3 × 3 tiles at full size, edges and overlaps included (also numbered as RELIGHT does: `-onetile`). */
export const DEEPZOOM_DATASET = 'synthetic-ptm-deepzoom';

/** Write every generated dataset (idempotent within a run). */
export async function generateDatasets(): Promise<void> {
  rmSync(GENERATED_DIR, { recursive: true, force: true });
  for (const fit of [...SYNTHETIC_FITS, WIDE_FIT, ENCODED_DEEPZOOM]) await writeFit(fit, join(GENERATED_DIR, fit.name));
  await writeBadDatasets(join(GENERATED_DIR, 'synthetic-ptm'));
  await writeDeepZoom(join(GENERATED_DIR, 'synthetic-ptm'), join(GENERATED_DIR, DEEPZOOM_DATASET), 48, 'onepixel');
  await writeDeepZoom(join(GENERATED_DIR, 'synthetic-ptm'), join(GENERATED_DIR, `${DEEPZOOM_DATASET}-onetile`), 48, 'onetile');
  writeBadDeepZoom(join(GENERATED_DIR, DEEPZOOM_DATASET));
  await writeDeepZoom(join(GENERATED_DIR, WIDE_FIT.name), join(GENERATED_DIR, `${WIDE_FIT.name}-deepzoom`), 254, 'onetile');
}

/** Load a dataset folder in Node as core sees it: the model and its decoded planes. */
export async function loadReference(dir: string): Promise<{ model: RtiModel; planes: Uint8Array[] }> {
  const info = parseInfo(readFileSync(join(dir, 'info.json'), 'utf8'), join(dir, 'info.json'));
  const bin = needsBasis(info) && !info.basis ? new Uint8Array(readFileSync(join(dir, 'materials.bin'))) : undefined;
  const model = createModel(info, bin);
  const planes: Uint8Array[] = [];
  for (let j = 0; j < model.planeFiles; j++) {
    const { data } = await sharp(join(dir, `plane_${j}.jpg`)).removeAlpha().raw().toBuffer({ resolveWithObject: true });
    planes.push(new Uint8Array(data));
  }
  return { model, planes };
}

export interface Difference {
  max: number;
  mean: number;
}

/** Compare a PNG (RGB or RGBA) with the CPU reference at a light, in 8-bit units. */
export async function compareWithReference(png: Buffer, reference: { model: RtiModel; planes: Uint8Array[] }, light: Readonly<Vec3>): Promise<Difference> {
  const expected = toBytes(renderImage(reference.model, reference.planes, light));
  const { data, info } = await sharp(png).removeAlpha().raw().toBuffer({ resolveWithObject: true });
  if (info.width !== reference.model.info.width || info.height !== reference.model.info.height)
    throw new Error(`snapshot is ${info.width}×${info.height}, expected ${reference.model.info.width}×${reference.model.info.height}`);
  let max = 0;
  let sum = 0;
  for (let i = 0; i < expected.length; i++) {
    const d = Math.abs(expected[i] - data[i]);
    if (d > max) max = d;
    sum += d;
  }
  return { max, mean: sum / expected.length };
}

/**
 * Two RGB images of one scene at different sizes (a downscaled render against the full-size
 * reference), compared by the mean of each of `bins` bands of columns: the largest difference
 * of band means, in 8-bit levels.
 */
export function worstColumnDifference(a: { data: ArrayLike<number>; width: number; height: number }, b: { data: ArrayLike<number>; width: number; height: number }, bins: number): number {
  const mean = (img: typeof a, k: number): number => {
    let sum = 0;
    let n = 0;
    for (let y = 0; y < img.height; y++)
      for (let x = Math.floor((k * img.width) / bins); x < Math.floor(((k + 1) * img.width) / bins); x++)
        for (let c = 0; c < 3; c++, n++) sum += img.data[(y * img.width + x) * 3 + c];
    return sum / n;
  };
  let worst = 0;
  for (let k = 0; k < bins; k++) worst = Math.max(worst, Math.abs(mean(a, k) - mean(b, k)));
  return worst;
}
