/**
 * Held-out evaluation: render a dataset with the CPU reference at lights the encoder
 * did not see and compare with the photos (PSNR and SSIM on 8-bit display values).
 */
import { promises as fs } from 'node:fs';
import path from 'node:path';
import { sharp } from './sharp.ts';
import { parseInfo } from '../core/format.ts';
import { createModel, type RtiModel } from '../core/model.ts';
import { renderImage, toBytes } from '../core/render.ts';
import { psnr, ssim } from '../core/metrics.ts';
import type { Vec3 } from '../core/lights.ts';
import { readCapture } from './read-stack.ts';

export interface LoadedDataset {
  model: RtiModel;
  planes: Uint8Array[];
  bytes: number;
}

/** Load a dataset folder (ours or RELIGHT's) with its decoded planes. */
export async function loadDataset(dir: string): Promise<LoadedDataset> {
  const infoPath = path.join(dir, 'info.json');
  const info = parseInfo(await fs.readFile(infoPath, 'utf8'), infoPath);
  let basisBytes: Uint8Array | undefined;
  if ((info.type === 'rbf' || info.type === 'bilinear') && !info.basis) basisBytes = new Uint8Array(await fs.readFile(path.join(dir, 'materials.bin')));
  const model = createModel(info, basisBytes);
  const planes: Uint8Array[] = [];
  let bytes = (await fs.stat(infoPath)).size;
  for (let j = 0; j < model.planeFiles; j++) {
    const file = path.join(dir, `plane_${j}.jpg`);
    bytes += (await fs.stat(file)).size;
    const { data } = await sharp(file).removeAlpha().toColourspace('srgb').raw().toBuffer({ resolveWithObject: true });
    planes.push(new Uint8Array(data.buffer, data.byteOffset, data.length));
  }
  return { model, planes, bytes };
}

export interface HeldOutImage {
  path: string;
  light: Vec3;
}

export interface Score {
  psnr: number;
  ssim: number;
  perLight: { file: string; psnr: number; ssim: number }[];
}

/** Read a photo as 8-bit sRGB RGB bytes. */
export async function readPhoto(file: string): Promise<Uint8Array> {
  const { data } = await sharp(file).removeAlpha().toColourspace('srgb').raw().toBuffer({ resolveWithObject: true });
  return new Uint8Array(data.buffer, data.byteOffset, data.length);
}

/** Score a dataset on held-out photos: mean over lights of PSNR and SSIM. */
export async function scoreDataset(dataset: LoadedDataset, heldOut: HeldOutImage[], withSsim = true): Promise<Score> {
  const { width, height } = dataset.model.info;
  const perLight: Score['perLight'] = [];
  for (const h of heldOut) {
    const truth = await readPhoto(h.path);
    const rendered = toBytes(renderImage(dataset.model, dataset.planes, h.light));
    perLight.push({
      file: path.basename(h.path),
      psnr: psnr(rendered, truth),
      ssim: withSsim ? ssim(rendered, truth, width, height) : Number.NaN,
    });
  }
  const mean = (k: 'psnr' | 'ssim'): number => perLight.reduce((s, p) => s + p[k], 0) / perLight.length;
  return { psnr: mean('psnr'), ssim: withSsim ? mean('ssim') : Number.NaN, perLight };
}

/** The held-out protocol of the issues: rows (missing images dropped) with index mod 5 = 2. */
export async function holdOutSplit(lp: string, every = 5, phase = 2): Promise<{ exclude: number[]; heldOut: HeldOutImage[] }> {
  const capture = await readCapture(lp, { skipMissing: true });
  const exclude: number[] = [];
  const heldOut: HeldOutImage[] = [];
  capture.images.forEach((img, i) => {
    if (i % every === phase) {
      exclude.push(i);
      heldOut.push({ path: img.absolutePath, light: img.light });
    }
  });
  return { exclude, heldOut };
}

/** Lights and photos of a separate test set (synthrti's Test/ folder). */
export async function testSet(lp: string): Promise<HeldOutImage[]> {
  const capture = await readCapture(lp, { skipMissing: true });
  return capture.images.map((img) => ({ path: img.absolutePath, light: img.light }));
}
