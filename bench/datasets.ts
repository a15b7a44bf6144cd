/**
 * The benchmark's datasets and their held-out lights. Every dataset is encoded from a
 * training .lp that the real CLI can read too (the CLI has no option to leave lights
 * out), so a CSV row re-runs as `rti encode <input> <options>`:
 * - synthetic: the built-in scene rendered with writeSampleCapture into the scratch
 *   folder; scored on fresh random lights rendered with the ground truth (lossless PNG);
 * - realrti: every fifth light held out (holdOutSplit); the other rows of dirs.lp are
 *   written, unchanged, to a scratch dirs.lp next to symbolic links to the photos;
 * - synthrti: Dome/ is the training capture as it is, Test/ the held-out lights.
 */
import { existsSync, promises as fs } from 'node:fs';
import path from 'node:path';
import sharp from 'sharp';
import { createSyntheticScene, renderSyntheticImage } from '../core/synthetic.ts';
import { holdOutSplit, testSet, type HeldOutImage } from '../encoder/evaluate.ts';
import { readCapture } from '../encoder/read-stack.ts';
import { randomLights, SAMPLE_SCENE } from '../encoder/sample-command.ts';
import { writeSampleCapture } from '../encoder/sample.ts';

export const REPO = path.resolve(import.meta.dirname, '..');
export const SHARED_DATA = path.resolve(REPO, '../shared/data');
export const REALRTI_ITEMS = ['item1', 'item3', 'item5', 'item7', 'item9', 'item11'];
/** The synthrti sets the bench uses (each with Dome/ to fit and Test/ to score). */
export const SYNTHRTI_SETS = ['multi_object1_material1', 'multi_object1_material5', 'single_object1_material1', 'single_object1_material4', 'single_object1_material8'];

export type DatasetGroup = 'synthetic' | 'realrti' | 'synthrti';

export interface BenchDataset {
  name: string;
  group: DatasetGroup;
  /** Training light file, as the bench and `rti encode` read it. */
  lp: string;
  heldOut: HeldOutImage[];
  /** How the held-out lights were chosen, for the README. */
  protocol: string;
}

export interface DatasetSelection {
  /** Scratch folder for generated captures and training light files. */
  scratch: string;
  quick: boolean;
  /** Comma-separated names or groups to keep (substring match); empty keeps all. */
  filter?: string;
  /** Side of the synthetic scene (default SAMPLE_SCENE's 256). */
  syntheticSize?: number;
  /** Messages about skipped data. */
  onNotice?: (message: string) => void;
}

const SYNTHETIC_TEST_LIGHTS = 12;
const SYNTHETIC_TEST_SEED = 99;

/** Names of the datasets the selection would use, without preparing them. */
export function listDatasets(selection: Pick<DatasetSelection, 'quick' | 'filter' | 'onNotice'>): { name: string; group: DatasetGroup }[] {
  const notice = selection.onNotice ?? (() => {});
  const all: { name: string; group: DatasetGroup }[] = [{ name: 'synthetic', group: 'synthetic' }];
  const realDir = path.join(SHARED_DATA, 'realrti');
  if (existsSync(realDir)) {
    const items = selection.quick ? ['item1', 'item9'] : REALRTI_ITEMS;
    for (const item of items) if (existsSync(path.join(realDir, item, 'dirs.lp'))) all.push({ name: item, group: 'realrti' });
  } else notice(`skipping realrti: ${realDir} is absent`);
  const synthDir = path.join(SHARED_DATA, 'synthrti');
  if (existsSync(synthDir)) {
    for (const set of selection.quick ? SYNTHRTI_SETS.slice(2, 3) : SYNTHRTI_SETS)
      if (existsSync(path.join(synthDir, set, 'Dome', 'dirs.lp')) && existsSync(path.join(synthDir, set, 'Test', 'dirs.lp'))) all.push({ name: set, group: 'synthrti' });
  } else notice(`skipping synthrti: ${synthDir} is absent`);
  const wanted = (selection.filter ?? '').split(',').map((s) => s.trim()).filter(Boolean);
  return wanted.length === 0 ? all : all.filter((d) => wanted.some((w) => d.name === w || d.group === w || (w.length > 2 && d.name.includes(w))));
}

/** Prepare one dataset: training light file and held-out images. */
export async function prepareDataset(d: { name: string; group: DatasetGroup }, selection: DatasetSelection): Promise<BenchDataset> {
  const scratch = path.resolve(selection.scratch);
  if (d.group === 'synthetic') {
    const size = selection.syntheticSize ?? SAMPLE_SCENE.width;
    const scene = { ...SAMPLE_SCENE, width: size, height: size };
    const dir = path.join(scratch, 'data', `synthetic-${size}`);
    const { lp } = await writeSampleCapture(path.join(dir, 'capture'), { ...scene, lights: 48 });
    const truth = createSyntheticScene(scene);
    const testDir = path.join(dir, 'test');
    await fs.mkdir(testDir, { recursive: true });
    const heldOut: HeldOutImage[] = [];
    for (const [i, light] of randomLights(SYNTHETIC_TEST_LIGHTS, SYNTHETIC_TEST_SEED).entries()) {
      const file = path.join(testDir, `light${String(i).padStart(2, '0')}.png`);
      await sharp(renderSyntheticImage(truth, light), { raw: { width: size, height: size, channels: 3 } }).png().toFile(file);
      heldOut.push({ path: file, light });
    }
    return { ...d, lp, heldOut, protocol: `built-in scene ${size}×${size}, 48 dome lights; ${SYNTHETIC_TEST_LIGHTS} fresh random lights (seed ${SYNTHETIC_TEST_SEED}) rendered with the ground truth` };
  }
  if (d.group === 'realrti') {
    const source = path.join(SHARED_DATA, 'realrti', d.name, 'dirs.lp');
    const split = await holdOutSplit(source);
    const lp = await writeTrainingLightFile(source, split.exclude, path.join(scratch, 'data', 'realrti', d.name));
    return { ...d, lp, heldOut: split.heldOut, protocol: 'every fifth light held out (rows with index mod 5 = 2, holdOutSplit)' };
  }
  const base = path.join(SHARED_DATA, 'synthrti', d.name);
  return { ...d, lp: path.join(base, 'Dome', 'dirs.lp'), heldOut: await testSet(path.join(base, 'Test', 'dirs.lp')), protocol: 'fit Dome/ (49 lights), score Test/ (20 other lights)' };
}

/**
 * Write `dir/dirs.lp` with the rows of `source` that are kept (0-based indices after
 * missing images are dropped, as holdOutSplit counts them), lines copied verbatim, and
 * link each kept image into `dir`. Returns the new light file.
 */
export async function writeTrainingLightFile(source: string, exclude: readonly number[], dir: string): Promise<string> {
  const capture = await readCapture(source, { skipMissing: true });
  const lines = (await fs.readFile(source, 'utf8')).split(/\r\n|\r|\n/);
  const skip = new Set(exclude);
  const kept = capture.images.filter((_, i) => !skip.has(i));
  await fs.rm(dir, { recursive: true, force: true });
  await fs.mkdir(dir, { recursive: true });
  for (const img of kept) {
    const link = path.join(dir, img.file);
    await fs.mkdir(path.dirname(link), { recursive: true });
    await fs.symlink(img.absolutePath, link);
  }
  const lp = path.join(dir, 'dirs.lp');
  await fs.writeFile(lp, [String(kept.length), ...kept.map((img) => lines[img.line - 1])].join('\n') + '\n');
  return lp;
}
