/**
 * Conditions of the stability study (bench/stability.ts): light sets, held-out sets and
 * captures written to a temporary folder — synthetic ones from core's ground-truth
 * scene (rendered at any light, with an exposure factor and perturbed written lights),
 * real ones as subsets of the realrti captures' lights (images downscaled, never copied
 * into the repository).
 */
import { promises as fs } from 'node:fs';
import path from 'node:path';
import sharp from 'sharp';
import { domeLights, type Vec3 } from '../core/lights.ts';
import { linearToSrgb } from '../core/color.ts';
import { createRandom, createSyntheticScene, shadeSynthetic, type SyntheticScene } from '../core/synthetic.ts';
import { readCapture } from '../encoder/read-stack.ts';
import { readPhoto } from '../encoder/evaluate.ts';
import { renderImage, toBytes } from '../core/render.ts';
import { psnr } from '../core/metrics.ts';
import type { RtiModel } from '../core/model.ts';

export interface Method {
  name: string;
  basis: 'ptm' | 'lptm' | 'hsh' | 'pca';
  planes: number;
}

/** The bases studied, lowest order first. */
export const METHODS: readonly Method[] = [
  { name: 'hsh4', basis: 'hsh', planes: 12 },
  { name: 'ptm', basis: 'ptm', planes: 18 },
  { name: 'lptm', basis: 'lptm', planes: 9 },
  { name: 'hsh9', basis: 'hsh', planes: 27 },
  { name: 'hsh16', basis: 'hsh', planes: 48 },
  { name: 'pca9', basis: 'pca', planes: 9 },
];

/**
 * The lower-order bases each could have been replaced by (fewer terms per channel, same
 * least-squares family). pca9's grid resampling falls back on an HSH trend, so it is
 * held to hsh4.
 */
export const LOWER_ORDER: Readonly<Record<string, readonly string[]>> = {
  hsh4: [],
  ptm: ['hsh4'],
  lptm: ['hsh4'],
  hsh9: ['hsh4', 'ptm'],
  hsh16: ['hsh4', 'ptm', 'hsh9'],
  pca9: ['hsh4'],
};

/** The same-family subset of LOWER_ORDER: what the encoder's nested order choice can fall back to by itself. */
export const SAME_FAMILY_LOWER: Readonly<Record<string, readonly string[]>> = {
  hsh4: [],
  ptm: [],
  lptm: [],
  hsh9: ['hsh4'],
  hsh16: ['hsh4', 'hsh9'],
  pca9: [],
};

export interface HeldOut {
  light: Vec3;
  /** 8-bit sRGB truth, RGB interleaved. */
  truth: Uint8Array;
}

/** Mean per-light PSNR (dB) of a dataset's renders (CPU reference) at the held-out lights. */
export function heldOutPsnr(model: RtiModel, planes: Uint8Array[], heldOut: readonly HeldOut[]): number {
  let total = 0;
  for (const h of heldOut) total += psnr(toBytes(renderImage(model, planes, h.light)), h.truth);
  return total / heldOut.length;
}

/** Write a light file of named images (the study's subsets of a capture). */
export async function writeLightFile(lp: string, rows: readonly { name: string; light: Readonly<Vec3> }[]): Promise<string> {
  await fs.writeFile(lp, [String(rows.length), ...rows.map((t) => `${t.name} ${t.light.map((v) => v.toFixed(6)).join(' ')}`)].join('\n') + '\n');
  return lp;
}

/** Which of the study's three groups a case's source is: the synthetic scene, a realrti item, or a synthrti set. */
export function sourceGroup(source: string): 'synthetic' | 'realrti' | 'synthrti' {
  return source === 'synthetic' ? 'synthetic' : /^item\d+$/.test(source) ? 'realrti' : 'synthrti';
}

/** Short names of the synthrti sets as the study's sources (multi_object1_material1 → multi1). */
export function synthrtiSource(set: string): string {
  return set.replace(/^(multi|single)_object\d+_material(\d+)$/, '$1$2');
}

export interface StudyCase {
  source: string;
  condition: string;
  /** Level label (chart x axis, in order) and its position. */
  level: string;
  order: number;
  /** .lp of the training capture. */
  lp: string;
  trainingLights: number;
  heldOut: HeldOut[];
}

const deg = Math.PI / 180;

function fromAngles(elevationDeg: number, azimuthDeg: number): Vec3 {
  const e = elevationDeg * deg;
  const a = azimuthDeg * deg;
  return [Math.cos(e) * Math.cos(a), Math.cos(e) * Math.sin(a), Math.sin(e)];
}

export function ring(count: number, elevationDeg: number, offsetDeg = 0): Vec3[] {
  return Array.from({ length: count }, (_, i) => fromAngles(elevationDeg, offsetDeg + (360 * i) / count));
}

/** Lights in one azimuth quadrant (upper-right of the image: x > 0, y > 0), spread over 10°–80°. */
function quadrantLights(count: number): Vec3[] {
  const out: Vec3[] = [];
  const rows = Math.ceil(Math.sqrt(count));
  for (let i = 0; out.length < count; i++) {
    const r = i % rows;
    const c = Math.floor(i / rows);
    out.push(fromAngles(10 + (70 * (r + 0.5)) / rows, 5 + (80 * (c + 0.5)) / Math.ceil(count / rows)));
  }
  return out;
}

export function renderScene(scene: SyntheticScene, light: Readonly<Vec3>, exposure: number): Uint8Array {
  const n = scene.width * scene.height;
  const out = new Uint8Array(n * 3);
  const px = new Float64Array(3);
  for (let i = 0; i < n; i++) {
    shadeSynthetic(scene, i, light, px);
    for (let c = 0; c < 3; c++) out[3 * i + c] = Math.round(linearToSrgb(Math.min(1, px[c] * exposure)) * 255);
  }
  return out;
}

/** Angular noise (degrees, per axis) and a length in 0.8…1.1 on the written vectors, as handheld captures have. */
function perturb(lights: readonly Vec3[], sigmaDeg: number, seed: number): Vec3[] {
  const random = createRandom(seed);
  const gauss = (): number => Math.sqrt(-2 * Math.log(1 - random())) * Math.cos(2 * Math.PI * random());
  return lights.map((l) => {
    const v: Vec3 = [l[0] + gauss() * sigmaDeg * deg, l[1] + gauss() * sigmaDeg * deg, l[2] + gauss() * sigmaDeg * deg];
    v[2] = Math.max(0.02, v[2]);
    const len = Math.hypot(...v);
    const written = sigmaDeg > 0 ? 0.8 + 0.3 * random() : 1;
    return v.map((x) => (x / len) * written) as Vec3;
  });
}

export async function writeSyntheticCapture(dir: string, scene: SyntheticScene, lights: readonly Vec3[], written: readonly Vec3[], exposure: number): Promise<string> {
  await fs.mkdir(dir, { recursive: true });
  const rows = [String(lights.length)];
  for (let i = 0; i < lights.length; i++) {
    const name = `image${String(i).padStart(3, '0')}.png`;
    await sharp(renderScene(scene, lights[i], exposure), { raw: { width: scene.width, height: scene.height, channels: 3 } })
      .png({ compressionLevel: 1 })
      .toFile(path.join(dir, name));
    rows.push(`${name} ${written[i].map((v) => v.toFixed(6)).join(' ')}`);
  }
  const lp = path.join(dir, 'dirs.lp');
  await fs.writeFile(lp, rows.join('\n') + '\n');
  return lp;
}

interface SyntheticSpec {
  condition: string;
  level: string;
  lights: Vec3[];
  heldOut: Vec3[];
  exposure?: number;
  noiseDeg?: number;
}

/** Held-out lights over the whole hemisphere (12°–85°), none of them a training light. */
export const HEMISPHERE_HELD_OUT = domeLights(30, 12, 1.234);

function syntheticSpecs(quick: boolean): SyntheticSpec[] {
  const h = HEMISPHERE_HELD_OUT;
  const specs: SyntheticSpec[] = [];
  const counts = quick ? [48, 16, 8, 5] : [64, 32, 16, 12, 8, 6, 5];
  for (const n of counts) specs.push({ condition: 'light count', level: `${n}`, lights: domeLights(n, 10, 0.4), heldOut: h });
  const cluster: [string, Vec3[]][] = [
    ['dome 32', domeLights(32, 10, 0.4)],
    ['half (x > 0)', domeLights(64, 10, 0.4).filter((l) => l[0] > 0)],
    ['quadrant 16', quadrantLights(16)],
    ['ring 16 at 20°', ring(16, 20)],
    ['ring 16 at 45°', ring(16, 45)],
    ['ring 16 at 70°', ring(16, 70)],
  ];
  for (const [level, lights] of quick ? cluster.filter((_, i) => i === 0 || i === 2 || i === 4) : cluster) specs.push({ condition: 'clustered lights', level, lights, heldOut: h });
  for (const min of quick ? [10, 40] : [10, 25, 40, 55]) {
    const heldOut = [...ring(8, Math.max(2, min - 15), 11), ...ring(8, min - 6, 33)];
    specs.push({ condition: 'extrapolation below the lowest light', level: `lowest ${min}°`, lights: domeLights(32, min, 0.4), heldOut });
  }
  for (const noise of quick ? [0, 5] : [0, 2, 5, 10]) specs.push({ condition: 'light vector noise', level: `${noise}°`, lights: domeLights(32, 10, 0.4), heldOut: h, noiseDeg: noise });
  for (const exposure of quick ? [0.25, 4] : [0.125, 0.25, 0.5, 1, 2, 4]) specs.push({ condition: 'exposure (saturated / dark pixels)', level: `×${exposure}`, lights: domeLights(32, 10, 0.4), heldOut: h, exposure });
  // lights at two elevations, too few to set HSH's terms of m = 0 above order 1 or PTM's run above and below them
  // (last, so that the cases before it keep their seeds)
  if (!quick) specs.push({ condition: 'clustered lights', level: 'two rings at 10° and 30°', lights: [...ring(16, 10), ...ring(16, 30, 11.25)], heldOut: h });
  return specs;
}

/** Synthetic cases: captures written under `work`, ground truth for the held-out lights. */
export async function syntheticCases(work: string, quick: boolean, size: number): Promise<StudyCase[]> {
  const scene = createSyntheticScene({ width: size, height: size, seed: 3 });
  const specs = syntheticSpecs(quick);
  const order = new Map<string, number>();
  const out: StudyCase[] = [];
  for (const [k, s] of specs.entries()) {
    const exposure = s.exposure ?? 1;
    const written = s.noiseDeg ? perturb(s.lights, s.noiseDeg, 17 + k) : s.lights;
    const lp = await writeSyntheticCapture(path.join(work, `synthetic-${k}`), scene, s.lights, written, exposure);
    const o = order.get(s.condition) ?? 0;
    order.set(s.condition, o + 1);
    out.push({
      source: 'synthetic',
      condition: s.condition,
      level: s.level,
      order: o,
      lp,
      trainingLights: s.lights.length,
      heldOut: s.heldOut.map((light) => ({ light, truth: renderScene(scene, light, exposure) })),
    });
  }
  return out;
}

export const REAL_WIDTH = 160;

/** A capture's photo as the study reads it: at most REAL_WIDTH pixels wide, RGB, PNG. */
async function writeStudyPhoto(source: string, width: number, file: string): Promise<void> {
  await sharp(source).resize({ width: Math.min(REAL_WIDTH, width) }).removeAlpha().png({ compressionLevel: 1 }).toFile(file);
}

/**
 * Real cases for one capture: every fifth light (phase 2) is held out throughout;
 * training sets are the rest, subsampled (1/2, 1/4, 1/8), one half (x ≥ 0) or one
 * quadrant of it, or a ring (lights within 10° of the median elevation).
 */
export async function realCases(item: string, source: string, work: string, quick: boolean): Promise<StudyCase[]> {
  const capture = await readCapture(source, { skipMissing: true });
  const dir = path.join(work, `real-${item}`);
  await fs.mkdir(dir, { recursive: true });
  const names: string[] = [];
  const heldOut: HeldOut[] = [];
  const train: { name: string; light: Vec3 }[] = [];
  for (const [i, img] of capture.images.entries()) {
    const name = `image${String(i).padStart(3, '0')}.png`;
    const file = path.join(dir, name);
    await writeStudyPhoto(img.absolutePath, capture.width, file);
    names.push(name);
    if (i % 5 === 2) heldOut.push({ light: img.light, truth: await readPhoto(file) });
    else train.push({ name, light: img.light });
  }
  return subsetCases(item, train, heldOut, dir, quick);
}

/**
 * A synthrti set as a real capture of the study: its Dome/ photos (160 px wide) to draw the
 * training sets from, its Test/ photos (lights none of Dome/'s) held out.
 */
export async function synthrtiCases(set: string, source: string, work: string, quick: boolean): Promise<StudyCase[]> {
  const { train, heldOut, dir } = await synthrtiCapture(set, source, work);
  return subsetCases(set, train, heldOut, dir, quick);
}

/** A synthrti set's Dome/ photos 160 px wide under `work` (train, and the light file of them all) and its Test/ photos (held out). */
export async function synthrtiCapture(set: string, source: string, work: string): Promise<{ train: { name: string; light: Vec3 }[]; heldOut: HeldOut[]; dir: string; lp: string }> {
  const dome = await readCapture(path.join(source, 'Dome', 'dirs.lp'), { skipMissing: true });
  const test = await readCapture(path.join(source, 'Test', 'dirs.lp'), { skipMissing: true });
  const dir = path.join(work, `synthrti-${set}`);
  await fs.mkdir(dir, { recursive: true });
  const train: { name: string; light: Vec3 }[] = [];
  for (const [i, img] of dome.images.entries()) {
    const name = `image${String(i).padStart(3, '0')}.png`;
    await writeStudyPhoto(img.absolutePath, dome.width, path.join(dir, name));
    train.push({ name, light: img.light });
  }
  const heldOut: HeldOut[] = [];
  for (const img of test.images) {
    const file = path.join(dir, `test${String(heldOut.length).padStart(3, '0')}.png`);
    await writeStudyPhoto(img.absolutePath, test.width, file);
    heldOut.push({ light: img.light, truth: await readPhoto(file) });
  }
  return { train, heldOut, dir, lp: await writeLightFile(path.join(dir, 'dome.lp'), train) };
}

/** The study's training sets drawn from a capture's training lights (light count, clustered lights), each scored on `heldOut`. */
async function subsetCases(item: string, train: { name: string; light: Vec3 }[], heldOut: HeldOut[], dir: string, quick: boolean): Promise<StudyCase[]> {
  const writeLp = (label: string, subset: typeof train): Promise<string> => writeLightFile(path.join(dir, `${label}.lp`), subset);
  const cases: StudyCase[] = [];
  const every = (k: number): typeof train => train.filter((_, i) => i % k === 0);
  const fractions = quick ? [1, 4] : [1, 2, 4, 8];
  for (const [o, k] of fractions.entries()) {
    const subset = every(k);
    cases.push({ source: item, condition: 'light count', level: k === 1 ? `all (${subset.length})` : `1/${k} (${subset.length})`, order: o, lp: await writeLp(`every${k}`, subset), trainingLights: subset.length, heldOut });
  }
  const half = train.filter((t) => t.light[0] >= 0);
  const quadrant = train.filter((t) => t.light[0] >= 0 && t.light[1] >= 0);
  const elevations = train.map((t) => Math.asin(t.light[2]) / deg).sort((a, b) => a - b);
  const median = elevations[Math.floor(elevations.length / 2)];
  const ringSet = train.filter((t) => Math.abs(Math.asin(t.light[2]) / deg - median) <= 10);
  cases.push({ source: item, condition: 'clustered lights', level: `all (${train.length})`, order: 0, lp: await writeLp('every1', train), trainingLights: train.length, heldOut });
  if (!quick) cases.push({ source: item, condition: 'clustered lights', level: `half, x ≥ 0 (${half.length})`, order: 1, lp: await writeLp('half', half), trainingLights: half.length, heldOut });
  cases.push({ source: item, condition: 'clustered lights', level: `quadrant (${quadrant.length})`, order: 2, lp: await writeLp('quadrant', quadrant), trainingLights: quadrant.length, heldOut });
  if (!quick)
    cases.push({ source: item, condition: 'clustered lights', level: `ring ${median.toFixed(0)}°±10° (${ringSet.length})`, order: 3, lp: await writeLp('ring', ringSet), trainingLights: ringSet.length, heldOut });
  return cases;
}
