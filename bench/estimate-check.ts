/**
 * Where the encoder's held-out estimate differs from the PSNR measured on held-out photos
 * (issue 6: is the estimate honest?), split in two: the estimator against the same
 * cross-validation done at full resolution, and that cross-validation against the
 * benchmark's held-out photos.
 *
 *   npx tsx bench/estimate-check.ts [--captures item1,item3,…,single_object1_material1] [--config pca9-r16-q80]
 *                                   [--csv docs/bench/estimate-check.csv] [--md docs/bench/estimate-check.md]
 *
 * For each capture (realrti: every fifth light held out, index mod 5 = 2; synthrti: fitted
 * on Dome/, scored on Test/; bench/datasets.ts) and one configuration (bench/grid.ts configId):
 * - estimate: the estimator's own number, as --basis auto takes it (24 tiles, the three
 *   default folds of the given lights: index mod 10 = 1, 4, 7), without encoding;
 * - folds at full resolution: for each of those folds, the capture encoded without the
 *   fold's lights (and without the held-out photos), every left-out light rendered at full
 *   resolution and scored against its photo, the PSNR averaged over the folds' lights as
 *   the estimator averages them;
 * - held-out photos: the capture encoded without the held-out photos, scored on them (the
 *   benchmark's protocol).
 * estimate − folds is the estimator's own error (its tiles, its sample, its JPEG of a tile
 * mosaic); folds − held-out is what the choice of lights held out does (which lights a
 * cross-validation among the given ones can leave out, against those the protocol left).
 */
import { promises as fs } from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { loadDataset, scoreDataset } from '../encoder/evaluate.ts';
import { readCapture } from '../encoder/read-stack.ts';
import { encodeStack, type EncodeOptions } from '../encoder/encode.ts';
import { AUTO_TILES, candidateFamily, captureEstimateInput, DEFAULT_FOLDS, estimateFamily, FOLD_PERIOD, type Candidate } from '../encoder/estimate.ts';
import { argValue, objectsToCsv, ROOT } from './args.ts';
import { listDatasets, prepareDataset, REALRTI_ITEMS, SYNTHRTI_SETS } from './datasets.ts';
import { configId, parseConfigId } from './grid.ts';
import { mean } from './results.ts';

interface Row {
  capture: string;
  config: string;
  given_lights: number;
  held_out: number;
  estimate: number;
  folds_full_resolution: number;
  held_out_photos: number;
  estimator_error: number;
  fold_effect: number;
  total: number;
}

async function main(): Promise<void> {
  const captures = argValue('captures', [...REALRTI_ITEMS, ...SYNTHRTI_SETS].join(',')).split(',');
  const bench = parseConfigId(argValue('config', 'pca9-r16-q80'));
  const config = configId(bench);
  const candidate: Candidate = { basis: bench.basis, planes: bench.planes, quality: bench.quality, resolution: bench.resolution ?? 16, colorProfile: bench.profile };
  const csv = argValue('csv', path.join(ROOT, 'docs', 'bench', 'estimate-check.csv'));
  const md = argValue('md', path.join(ROOT, 'docs', 'bench', 'estimate-check.md'));
  const work = await fs.mkdtemp(path.join(os.tmpdir(), 'estimate-check-'));
  const rows: Row[] = [];
  const encode = (lp: string, output: string, exclude: number[]): Promise<unknown> => {
    const options: EncodeOptions = { input: lp, output, force: true, skipMissing: true, exclude, basis: candidate.basis, planes: candidate.planes, quality: candidate.quality, colorProfile: candidate.colorProfile, onWarning: () => undefined, ...(candidate.basis === 'pca' ? { resolution: candidate.resolution } : {}) };
    return encodeStack(options);
  };
  try {
    // (each dataset's training .lp holds only the lights the encoder is given: realrti's without the held-out rows)
    for (const d of listDatasets({ quick: false, filter: captures.join(','), onNotice: console.log }).filter((d) => d.group !== 'synthetic' && captures.includes(d.name))) {
      const name = d.name;
      const p = await prepareDataset(d, { scratch: path.join(work, 'data'), quick: false });
      const capture = await readCapture(p.lp, { skipMissing: true });
      const given = capture.images.map((_, i) => i);
      // the estimator, as --basis auto runs it
      const { input } = await captureEstimateInput(p.lp, { skipMissing: true }, AUTO_TILES);
      const [estimate] = await estimateFamily(input, candidateFamily(candidate));
      // the same folds at full resolution (fold f: the given lights j with j mod FOLD_PERIOD = f)
      const foldScores: number[] = [];
      for (const f of DEFAULT_FOLDS) {
        const fold = given.filter((_, j) => j % FOLD_PERIOD === f);
        if (fold.length === 0) continue;
        const output = path.join(work, `fold-${f}`);
        await encode(p.lp, output, fold);
        const score = await scoreDataset(await loadDataset(output), fold.map((i) => ({ path: capture.images[i].absolutePath, light: capture.images[i].light })), false);
        foldScores.push(...score.perLight.map((l) => l.psnr));
        await fs.rm(output, { recursive: true, force: true });
      }
      // the benchmark's protocol
      const output = path.join(work, 'held-out');
      await encode(p.lp, output, []);
      const measured = (await scoreDataset(await loadDataset(output), p.heldOut, false)).psnr;
      await fs.rm(output, { recursive: true, force: true });
      const folds = mean(foldScores);
      const row: Row = {
        capture: name,
        config,
        given_lights: given.length,
        held_out: p.heldOut.length,
        estimate: estimate.psnr,
        folds_full_resolution: folds,
        held_out_photos: measured,
        estimator_error: estimate.psnr - folds,
        fold_effect: folds - measured,
        total: estimate.psnr - measured,
      };
      rows.push(row);
      console.log(`${name}: estimate ${row.estimate.toFixed(2)} dB, the same folds at full resolution ${folds.toFixed(2)}, held-out photos ${measured.toFixed(2)} (estimator ${row.estimator_error >= 0 ? '+' : ''}${row.estimator_error.toFixed(2)}, folds against the protocol ${row.fold_effect >= 0 ? '+' : ''}${row.fold_effect.toFixed(2)})`);
    }
  } finally {
    await fs.rm(work, { recursive: true, force: true });
  }
  await fs.mkdir(path.dirname(csv), { recursive: true });
  await fs.writeFile(csv, objectsToCsv(rows));
  const signed = (v: number): string => `${v >= 0 ? '+' : '−'}${Math.abs(v).toFixed(2)}`;
  const lines = [
    '# Where the held-out estimate differs from the held-out photos',
    '',
    `Written by \`npx tsx bench/estimate-check.ts\`; raw data [${path.basename(csv)}](${path.basename(csv)}). Configuration ${config} on every capture. "estimate": the encoder's estimator as \`--basis auto\` runs it (${AUTO_TILES} tiles, the folds of the given lights with index mod ${FOLD_PERIOD} in ${DEFAULT_FOLDS.join(', ')}). "folds at full resolution": the same folds, each encoded without its lights and scored on their photos at full resolution. "held-out photos": the benchmark's protocol (realrti: every fifth light, index mod 5 = 2, held out; synthrti: Dome/ fitted, Test/ scored). PSNR in dB on display values.`,
    '',
    '| capture | estimate | folds at full resolution | held-out photos | estimator − folds | folds − held-out |',
    '| --- | --- | --- | --- | --- | --- |',
    ...rows.map((r) => `| ${r.capture} | ${r.estimate.toFixed(2)} | ${r.folds_full_resolution.toFixed(2)} | ${r.held_out_photos.toFixed(2)} | ${signed(r.estimator_error)} | ${signed(r.fold_effect)} |`),
    '',
    `Mean absolute estimator − folds: ${mean(rows.map((r) => Math.abs(r.estimator_error))).toFixed(2)} dB; mean absolute folds − held-out: ${mean(rows.map((r) => Math.abs(r.fold_effect))).toFixed(2)} dB.`,
  ];
  await fs.writeFile(md, lines.join('\n') + '\n');
  console.log(`wrote ${path.relative(process.cwd(), csv)} and ${path.relative(process.cwd(), md)}`);
}

main().catch((e: Error) => {
  console.error(`estimate-check: ${e.message}`);
  process.exit(1);
});
