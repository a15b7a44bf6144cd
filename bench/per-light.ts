/**
 * Held-out PSNR light by light (issue #6: is the estimate honest?). On each realrti item,
 * one fixed configuration (pca 9 planes, grid 12, q80, display values) is encoded with the
 * benchmark's protocol lights held out (index mod 5 = 2), and again for each of ten folds of
 * the lights it was given (the encoder's own cross-validation: index mod 10 of those lights,
 * the protocol's held out as well), each scored at full resolution on the lights it left out.
 * The protocol's mean is what the bench measures; the folds' mean is what a cross-validation
 * among the given lights can see. Prints, per item, both means by band of elevation, and
 * writes a CSV (item, set, index, x, y, z, elevation, psnr) and a summary in Markdown.
 *
 *   npx tsx bench/per-light.ts [--items item1,item3] [--csv docs/bench/per-light.csv] [--md docs/bench/per-light.md]
 */
import { promises as fs } from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { holdOutSplit, loadDataset, scoreDataset } from '../encoder/evaluate.ts';
import { readCapture } from '../encoder/read-stack.ts';
import { encodeStack } from '../encoder/encode.ts';
import { argValue, objectsToCsv, REALRTI, ROOT } from './args.ts';

const FOLDS = 10;
/** Bands of elevation (degrees, lower bounds) the summary groups the lights by. */
const BANDS = [0, 30, 45, 60];

interface Row {
  item: string;
  set: string;
  index: number;
  x: number;
  y: number;
  z: number;
  elevation: number;
  psnr: number;
}

function band(elevation: number): string {
  let b = 0;
  for (let k = 0; k < BANDS.length; k++) if (elevation >= BANDS[k]) b = k;
  return b + 1 < BANDS.length ? `${BANDS[b]}°–${BANDS[b + 1]}°` : `≥ ${BANDS[b]}°`;
}

const mean = (v: number[]): number => v.reduce((a, b) => a + b, 0) / Math.max(1, v.length);

/** The PSNRs of one item's lights in one set (protocol or folds), in one band of elevation if given. */
function psnrs(rows: readonly Row[], item: string, set: string, b?: string): number[] {
  return rows.filter((r) => r.item === item && r.set === set && (b === undefined || band(r.elevation) === b)).map((r) => r.psnr);
}

async function main(): Promise<void> {
  const items = argValue('items', 'item1,item3,item5,item7,item9,item11').split(',');
  const csv = argValue('csv', path.join(ROOT, 'docs', 'bench', 'per-light.csv'));
  const md = argValue('md', path.join(ROOT, 'docs', 'bench', 'per-light.md'));
  const work = await fs.mkdtemp(path.join(os.tmpdir(), 'per-light-'));
  const rows: Row[] = [];
  try {
    for (const item of items) {
      const lp = path.join(REALRTI, item, 'dirs.lp');
      const split = await holdOutSplit(lp);
      const capture = await readCapture(lp, { skipMissing: true });
      const given = capture.images.map((_, i) => i).filter((i) => !split.exclude.includes(i));
      const sets: [string, number[]][] = [['protocol', split.exclude]];
      for (let f = 0; f < FOLDS; f++) sets.push([`fold ${f}`, given.filter((_, j) => j % FOLDS === f)]);
      for (const [name, held] of sets) {
        const output = path.join(work, 'out');
        const exclude = name === 'protocol' ? held : [...split.exclude, ...held];
        await encodeStack({ input: lp, output, force: true, skipMissing: true, exclude, basis: 'pca', planes: 9, quality: 80, resolution: 12, colorProfile: 'sRGB', onWarning: () => undefined });
        const score = await scoreDataset(await loadDataset(output), held.map((i) => ({ path: capture.images[i].absolutePath, light: capture.images[i].light })), false);
        held.forEach((i, k) => {
          const [x, y, z] = capture.images[i].light;
          const elevation = (Math.asin(Math.max(-1, Math.min(1, z / Math.hypot(x, y, z)))) * 180) / Math.PI;
          rows.push({ item, set: name === 'protocol' ? 'protocol' : 'folds', index: i, x, y, z, elevation, psnr: score.perLight[k].psnr });
        });
      }
      const [protocol, folds] = [psnrs(rows, item, 'protocol'), psnrs(rows, item, 'folds')];
      console.log(`${item}: protocol ${mean(protocol).toFixed(2)} dB (${protocol.length} lights), folds ${mean(folds).toFixed(2)} dB (${folds.length})`);
    }
  } finally {
    await fs.rm(work, { recursive: true, force: true });
  }
  await fs.mkdir(path.dirname(csv), { recursive: true });
  await fs.writeFile(csv, objectsToCsv(rows));
  const bands = BANDS.map((_, k) => band(BANDS[k]));
  const cell = (v: number[]): string => (v.length ? `${mean(v).toFixed(2)} (${v.length})` : '–');
  const lines = [
    '# Held-out PSNR light by light: the protocol\'s lights against the encoder\'s folds',
    '',
    `Written by \`npx tsx bench/per-light.ts\`; raw data [${path.basename(csv)}](${path.basename(csv)}). pca 9 planes, grid 12, q80, display values. "protocol": the bench's held-out lights (index mod 5 = 2), the model fitted on all the others. "folds": each light the encoder was given, left out in one of ${FOLDS} folds (index mod ${FOLDS} among them) with the protocol's lights, the model fitted on the rest, as the encoder's own estimate does (on its tiles; here on whole photos). Mean PSNR (dB) and, in brackets, lights, by band of elevation.`,
    '',
    `| item | set | all | ${bands.join(' | ')} |`,
    `| --- | --- | --- | ${bands.map(() => '---').join(' | ')} |`,
  ];
  for (const item of items)
    for (const set of ['protocol', 'folds']) lines.push(`| ${item} | ${set} | ${cell(psnrs(rows, item, set))} | ${bands.map((b) => cell(psnrs(rows, item, set, b))).join(' | ')} |`);
  await fs.writeFile(md, lines.join('\n') + '\n');
  console.log(`wrote ${path.relative(process.cwd(), csv)} and ${path.relative(process.cwd(), md)}`);
}

main().catch((e: Error) => {
  console.error(`per-light: ${e.message}`);
  process.exit(1);
});
