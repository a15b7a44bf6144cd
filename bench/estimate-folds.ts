/**
 * Is the held-out estimate honest fold by fold? (`npx tsx bench/estimate-folds.ts`, about
 * a minute per item.) For each realrti item, with the bench's held-out lights (every
 * fifth) removed as in every other bench, the lights the encoder sees are split into the
 * estimator's ten folds (index mod 10). For each fold: the estimator's PSNR on its tiles
 * (the 24 tiles of --basis auto) against the PSNR a full-resolution encode without that
 * fold measures on the fold's photos, for one configuration (default: pca 9 planes, grid
 * 12, q80, display values). Beside them, the bench's own held-out PSNR and where its lights
 * lie, to show how far a single held-out set can sit from the folds' spread. Writes
 * docs/bench/estimate-folds.{csv,md}.
 *
 * Options: --items a,b, --out DIR.
 */
import { promises as fs, existsSync } from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { holdOutSplit, loadDataset, scoreDataset } from '../encoder/evaluate.ts';
import { readCapture } from '../encoder/read-stack.ts';
import { AUTO_TILES, captureEstimateInput, estimateFamily, FOLD_PERIOD, type Family } from '../encoder/estimate.ts';
import { encodeStack } from '../encoder/encode.ts';
import { elevationDegrees } from '../core/stability.ts';
import { argValue, objectsToCsv, REALRTI, ROOT } from './args.ts';
import { REALRTI_ITEMS } from './datasets.ts';

const FAMILY: Family = { basis: 'pca', planes: [9], qualities: [80], resolution: 12, colorProfile: 'sRGB' };

interface FoldRow {
  item: string;
  /** 0…9, or "held out" for the bench's own held-out lights. */
  fold: string;
  lights: number;
  mean_elevation: number;
  estimated: number;
  measured: number;
  difference: number;
}

const mean = (v: number[]): number => v.reduce((a, b) => a + b, 0) / v.length;

async function measureItem(item: string, work: string): Promise<FoldRow[]> {
  const lp = path.join(REALRTI, item, 'dirs.lp');
  const split = await holdOutSplit(lp);
  const capture = await readCapture(lp, { skipMissing: true });
  const seen = capture.images.map((_, i) => i).filter((i) => !split.exclude.includes(i));
  const { input } = await captureEstimateInput(lp, { skipMissing: true, exclude: split.exclude }, AUTO_TILES);
  const encode = async (exclude: number[]): Promise<string> => {
    const output = path.join(work, 'out');
    await encodeStack({ input: lp, output, force: true, skipMissing: true, exclude, basis: 'pca', planes: 9, quality: 80, resolution: 12, colorProfile: 'sRGB', onWarning: () => undefined });
    return output;
  };
  const elevation = (indices: number[]): number => mean(indices.map((i) => elevationDegrees(capture.images[i].light)));
  const rows: FoldRow[] = [];
  const protocol = await scoreDataset(await loadDataset(await encode(split.exclude)), split.heldOut, false);
  const all = await estimateFamily({ ...input, folds: Array.from({ length: FOLD_PERIOD }, (_, f) => f) }, FAMILY);
  rows.push({ item, fold: 'held out', lights: split.exclude.length, mean_elevation: elevation(split.exclude), estimated: all[0].psnr, measured: protocol.psnr, difference: all[0].psnr - protocol.psnr });
  for (let f = 0; f < FOLD_PERIOD; f++) {
    const fold = seen.filter((_, j) => j % FOLD_PERIOD === f);
    if (fold.length === 0 || seen.length - fold.length < 4) continue;
    const [estimate] = await estimateFamily({ ...input, folds: [f] }, FAMILY);
    const heldOut = fold.map((i) => ({ path: capture.images[i].absolutePath, light: capture.images[i].light }));
    const measured = await scoreDataset(await loadDataset(await encode([...split.exclude, ...fold])), heldOut, false);
    rows.push({ item, fold: String(f), lights: fold.length, mean_elevation: elevation(fold), estimated: estimate.psnr, measured: measured.psnr, difference: estimate.psnr - measured.psnr });
  }
  return rows;
}

function report(rows: FoldRow[]): string {
  const f = (v: number): string => v.toFixed(2);
  const items = [...new Set(rows.map((r) => r.item))];
  const lines = [
    '# The held-out estimate, fold by fold',
    '',
    `Written by \`npx tsx bench/estimate-folds.ts\` on ${new Date().toISOString().slice(0, 10)}; raw data [estimate-folds.csv](estimate-folds.csv). pca 9 planes, grid 12, q80, display values. Each fold leaves out the lights the encoder sees with index mod 10 = f (the estimator's folds); "estimated" is the estimator on --basis auto's 24 tiles, "measured" a full-resolution encode without the fold, scored on the fold's photos (mean per-light PSNR, dB). The "held out" row is the bench's every-fifth-light set: estimated = the estimator over all ten folds, measured = the bench's score.`,
    '',
    '| item | folds: estimated − measured, mean (range) | measured per fold, range | bench held-out: measured (mean elevation) | folds: mean elevation, range | all folds estimated − bench held-out |',
    '| --- | --- | --- | --- | --- | --- |',
  ];
  for (const item of items) {
    const folds = rows.filter((r) => r.item === item && r.fold !== 'held out');
    const held = rows.find((r) => r.item === item && r.fold === 'held out')!;
    const d = folds.map((r) => r.difference);
    const m = folds.map((r) => r.measured);
    const e = folds.map((r) => r.mean_elevation);
    lines.push(
      `| ${item} | ${f(mean(d))} (${f(Math.min(...d))} … ${f(Math.max(...d))}) | ${f(Math.min(...m))} … ${f(Math.max(...m))} | ${f(held.measured)} (${held.mean_elevation.toFixed(0)}°) | ${Math.min(...e).toFixed(0)}° … ${Math.max(...e).toFixed(0)}° | ${f(held.difference)} |`,
    );
  }
  lines.push('');
  return lines.join('\n');
}

async function main(): Promise<void> {
  if (!existsSync(REALRTI)) {
    console.log(`bench/estimate-folds: ${REALRTI} not found; skipped`);
    return;
  }
  const items = argValue('items', REALRTI_ITEMS.join(',')).split(',');
  const out = path.resolve(ROOT, argValue('out', 'docs/bench'));
  const work = await fs.mkdtemp(path.join(os.tmpdir(), 'rti-folds-'));
  const rows: FoldRow[] = [];
  try {
    for (const item of items) {
      const r = await measureItem(item, work);
      rows.push(...r);
      for (const x of r) console.log(`${item} fold ${x.fold}: estimated ${x.estimated.toFixed(2)}, measured ${x.measured.toFixed(2)} (${x.lights} lights, mean elevation ${x.mean_elevation.toFixed(0)}°)`);
    }
  } finally {
    await fs.rm(work, { recursive: true, force: true });
  }
  await fs.mkdir(out, { recursive: true });
  await fs.writeFile(path.join(out, 'estimate-folds.csv'), objectsToCsv(rows));
  await fs.writeFile(path.join(out, 'estimate-folds.md'), report(rows));
  console.log(`wrote ${path.relative(ROOT, path.join(out, 'estimate-folds.md'))}`);
}

await main();
