/**
 * Bands of elevation (`npx tsx bench/elevation-bands.ts`, about 3 minutes): which of ptm
 * and hsh 12 planes holds unseen lights better when the capture covers only a band of
 * elevations, and which score predicts it. From each realrti capture (downscaled as in
 * the stability study, every fifth photo held out) four bands of its training lights:
 * within 10° and 15° of the median elevation, the lowest and the highest 40 %. Each is
 * encoded as ptm 18, lptm 9, hsh 12 and hsh 27 planes with --exact-basis, and as ptm,
 * lptm and hsh 27 with the basis guard on (core/stability.ts BAND_SPREAD_DEGREES), and scored on the
 * held-out photos at every elevation. Beside that, hsh 12 − ptm as plain leave-one-out
 * and as the elevation cross-validation (core/stability.ts elevationBlocks) score them on
 * the band's own photos. The same bands of the synthrti sets' Dome/ lights follow, scored on
 * their Test/ photos (skipped with --items). Writes docs/stability/bands.{csv,md}.
 *
 * Options: --items a,b, --out DIR.
 */
import { promises as fs, existsSync } from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import sharp from 'sharp';
import { heldOutPsnr, realCases, synthrtiCapture, writeLightFile, type HeldOut } from './stability-cases.ts';
import { encodeStack } from '../encoder/encode.ts';
import { loadDataset } from '../encoder/evaluate.ts';
import { readCapture } from '../encoder/read-stack.ts';
import { designMatrix, sampleGram } from '../core/fit.ts';
import { blockedLeaveOneOutPsnr, chooseTermFit, elevationBlocks, elevationDegrees, nestedOrders } from '../core/stability.ts';
import { argValue, objectsToCsv, REALRTI, ROOT } from './args.ts';
import { REALRTI_ITEMS, SHARED_DATA, SYNTHRTI_SETS } from './datasets.ts';

const REPO = ROOT;
const DATA = REALRTI;

interface BandRow {
  item: string;
  band: string;
  lights: number;
  elevation_min: number;
  elevation_max: number;
  ptm: number;
  lptm: number;
  hsh12: number;
  /** What the guard wrote for --basis ptm / lptm, and its held-out PSNR. */
  ptm_written: string;
  ptm_guarded: number;
  lptm_written: string;
  lptm_guarded: number;
  /** hsh 27 planes with --exact-basis, and what --basis hsh --planes 27 wrote with the guard on (bands of 9 lights or more; NaN otherwise). */
  hsh27: number;
  hsh27_written: string;
  hsh27_guarded: number;
  /** hsh 12 − ptm (dB): on held-out photos, by leave-one-out, by the elevation cross-validation. */
  heldout_gain: number;
  loo_gain: number;
  elevation_cv_gain: number;
}

async function heldOutOf(dir: string, heldOut: readonly HeldOut[]): Promise<number> {
  const ds = await loadDataset(dir);
  return heldOutPsnr(ds.model, ds.planes, heldOut);
}

/** hsh 12 − ptm by plain leave-one-out and by the elevation cross-validation, on every pixel of the band's photos. */
async function scoreGains(lp: string): Promise<{ loo: number; elevation: number }> {
  const capture = await readCapture(lp, {});
  const n = capture.images.length;
  const lights = capture.images.map((im) => im.light);
  const photos = await Promise.all(capture.images.map((im) => sharp(im.absolutePath).removeAlpha().raw().toBuffer()));
  const columns = photos[0].length;
  const y = new Float64Array(n * columns);
  photos.forEach((b, i) => {
    for (let k = 0; k < columns; k++) y[i * columns + k] = b[k] / 255;
  });
  const g = sampleGram(y, n, columns);
  const held = elevationBlocks(lights, 6);
  const score = (family: 'ptm' | 'hsh', t: number): { loo: number; elevation: number } => {
    const a = designMatrix(lights, family, t);
    const c = chooseTermFit(a, n, t, nestedOrders(family, t), g, columns);
    return { loo: c.looPsnr, elevation: held ? blockedLeaveOneOutPsnr(a, n, t, c, g, columns, held.blocks, undefined, held.scored) : NaN };
  };
  const p = score('ptm', 6);
  const h = score('hsh', 4);
  return { loo: h.loo - p.loo, elevation: h.elevation - p.elevation };
}

const written = async (dir: string): Promise<string> => {
  const info = JSON.parse(await fs.readFile(path.join(dir, 'info.json'), 'utf8'));
  return `${info.type}${info.type === 'hsh' ? ` ${info.nplanes}` : ''}`;
};

async function main(): Promise<void> {
  if (!existsSync(DATA)) {
    console.log(`bench/elevation-bands: ${DATA} not found; skipped`);
    return;
  }
  const items = argValue('items', REALRTI_ITEMS.join(',')).split(',');
  const out = path.resolve(REPO, argValue('out', 'docs/stability'));
  const work = await fs.mkdtemp(path.join(os.tmpdir(), 'rti-bands-'));
  const rows: BandRow[] = [];
  try {
    const sources: { item: string; all: { lp: string; heldOut: HeldOut[] } }[] = [];
    for (const item of items) {
      const cases = await realCases(item, path.join(DATA, item, 'dirs.lp'), work, false);
      sources.push({ item, all: cases.find((c) => c.level.startsWith('all'))! });
    }
    // synthrti: bands of Dome/'s lights (at 10°, 30°, 50°, 70° and 90°), scored on Test/'s photos
    const synth = path.join(SHARED_DATA, 'synthrti');
    if (existsSync(synth) && !argValue('items', '')) for (const set of SYNTHRTI_SETS) sources.push({ item: set, all: await synthrtiCapture(set, path.join(synth, set), work) });
    else if (!existsSync(synth)) console.log(`bench/elevation-bands: ${synth} not found; synthrti skipped`);
    for (const { item, all } of sources) {
      const train = (await readCapture(all.lp, {})).images.map((im) => ({ name: im.file, light: im.light }));
      const el = train.map((t) => elevationDegrees(t.light));
      const sorted = [...el].sort((a, b) => a - b);
      const median = sorted[Math.floor(sorted.length / 2)];
      const bands: [string, typeof train][] = [
        ['median ±10°', train.filter((_, i) => Math.abs(el[i] - median) <= 10)],
        ['median ±15°', train.filter((_, i) => Math.abs(el[i] - median) <= 15)],
        ['lowest 40 %', train.filter((_, i) => el[i] <= sorted[Math.floor(sorted.length * 0.4)])],
        ['highest 40 %', train.filter((_, i) => el[i] >= sorted[Math.floor(sorted.length * 0.6)])],
      ];
      for (const [band, subset] of bands) {
        if (subset.length < 8) continue;
        const lp = await writeLightFile(path.join(path.dirname(all.lp), `band-${rows.length}.lp`), subset);
        const encode = async (basis: 'ptm' | 'lptm' | 'hsh', planes: number, exactBasis: boolean): Promise<string> => {
          const output = path.join(work, `o-${basis}${planes}-${exactBasis}`);
          await encodeStack({ input: lp, output, basis, planes, quality: 90, colorProfile: 'sRGB', force: true, exactBasis, onWarning: () => undefined });
          return output;
        };
        const ptm = await heldOutOf(await encode('ptm', 18, true), all.heldOut);
        const lptm = await heldOutOf(await encode('lptm', 9, true), all.heldOut);
        const hsh12 = await heldOutOf(await encode('hsh', 12, true), all.heldOut);
        // hsh 27 needs 9 lights
        const hsh27 = subset.length >= 9 ? await heldOutOf(await encode('hsh', 27, true), all.heldOut) : NaN;
        const hshDir = subset.length >= 9 ? await encode('hsh', 27, false) : null;
        const ptmDir = await encode('ptm', 18, false);
        const lptmDir = await encode('lptm', 9, false);
        const gains = await scoreGains(lp);
        const e = subset.map((t) => elevationDegrees(t.light));
        rows.push({
          item,
          band,
          lights: subset.length,
          elevation_min: Math.min(...e),
          elevation_max: Math.max(...e),
          ptm,
          lptm,
          hsh12,
          ptm_written: await written(ptmDir),
          ptm_guarded: await heldOutOf(ptmDir, all.heldOut),
          lptm_written: await written(lptmDir),
          lptm_guarded: await heldOutOf(lptmDir, all.heldOut),
          hsh27,
          hsh27_written: hshDir ? await written(hshDir) : '',
          hsh27_guarded: hshDir ? await heldOutOf(hshDir, all.heldOut) : NaN,
          heldout_gain: hsh12 - ptm,
          loo_gain: gains.loo,
          elevation_cv_gain: gains.elevation,
        });
        const r = rows[rows.length - 1];
        console.log(`${item} ${band} (${r.lights}): hsh12 − ptm ${r.heldout_gain.toFixed(2)} held out, ${r.loo_gain.toFixed(2)} loo, ${r.elevation_cv_gain.toFixed(2)} elevation cv; guard wrote ${r.ptm_written} / ${r.lptm_written}`);
      }
    }
  } finally {
    await fs.rm(work, { recursive: true, force: true });
  }
  await fs.mkdir(out, { recursive: true });
  await fs.writeFile(path.join(out, 'bands.csv'), objectsToCsv(rows));
  await fs.writeFile(path.join(out, 'bands.md'), report(rows));
  console.log(`wrote ${path.relative(REPO, path.join(out, 'bands.md'))}`);
}

/** dB lost against the better of ptm and hsh 12 planes, summed and worst, when a score > margin swaps ptm for hsh 12. */
function regret(rows: BandRow[], gain: (r: BandRow) => number, margin: number): { sum: number; worst: number } {
  let sum = 0;
  let worst = 0;
  for (const r of rows) {
    const best = Math.max(r.ptm, r.hsh12);
    const lost = best - (gain(r) > margin ? r.hsh12 : r.ptm);
    sum += lost;
    worst = Math.max(worst, lost);
  }
  return { sum, worst };
}

function report(rows: BandRow[]): string {
  const f = (v: number): string => v.toFixed(2);
  const lines = [
    '# Bands of elevation: ptm or hsh 12 planes?',
    '',
    `Written by \`npx tsx bench/elevation-bands.ts\` on ${new Date().toISOString().slice(0, 10)}; raw data [bands.csv](bands.csv). Bands of each realrti capture's training lights (160 px wide, every fifth photo held out, as in the stability study), scored on the held-out photos at every elevation (dB); then the same bands of each synthrti set's Dome/ lights (at 10°, 30°, 50°, 70° and 90°, so its ±10° and ±15° bands are one ring and its lowest 40 % two), scored on its Test/ photos. "Gain" = hsh 12 − ptm: on held-out photos, and as plain leave-one-out and the elevation cross-validation (the lowest, then the highest third of the band's lights left out; core/stability.ts elevationBlocks) estimate it from the band's own photos. "Guard" = what \`--basis ptm\` / \`--basis lptm\` wrote, and its held-out PSNR.`,
    '',
    '| item | band | lights | elevations | ptm | lptm | hsh 12 | hsh 27 | gain held out | gain leave-one-out | gain elevation cv | guard ptm | guard lptm | guard hsh 27 |',
    '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |',
    ...rows.map(
      (r) =>
        `| ${r.item} | ${r.band} | ${r.lights} | ${r.elevation_min.toFixed(0)}°–${r.elevation_max.toFixed(0)}° | ${f(r.ptm)} | ${f(r.lptm)} | ${f(r.hsh12)} | ${Number.isFinite(r.hsh27) ? f(r.hsh27) : '–'} | ${f(r.heldout_gain)} | ${f(r.loo_gain)} | ${f(r.elevation_cv_gain)} | ${r.ptm_written} ${f(r.ptm_guarded)} | ${r.lptm_written} ${f(r.lptm_guarded)} | ${r.hsh27_written ? `${r.hsh27_written} ${f(r.hsh27_guarded)}` : '–'} |`,
    ),
  ];
  const real = rows.filter((r) => /^item\d+$/.test(r.item));
  const synth = rows.filter((r) => !/^item\d+$/.test(r.item));
  for (const [label, group] of [['realrti', real], ['synthrti', synth]] as const) if (group.length) lines.push('', `## ${label}`, '', ...summary(group));
  return lines.join('\n');
}

/** The scores' and the guard's losses on a group of bands. */
function summary(rows: BandRow[]): string[] {
  const f = (v: number): string => v.toFixed(2);
  const lines = [
    'dB lost against the better of ptm and hsh 12 planes (sum over the bands, worst) when each score swaps ptm for hsh 12 above a margin:',
    '',
    '| score | margin 0 | margin 0.5 dB | margin 1 dB |',
    '| --- | --- | --- | --- |',
  ];
  for (const [name, gain] of [
    ['leave-one-out', (r: BandRow) => r.loo_gain],
    ['elevation cross-validation', (r: BandRow) => r.elevation_cv_gain],
  ] as const) {
    const cells = [0, 0.5, 1].map((m) => regret(rows, gain, m)).map((x) => `${f(x.sum)} (worst ${f(x.worst)})`);
    lines.push(`| ${name} | ${cells.join(' | ')} |`);
  }
  const lostBy = (guarded: (r: BandRow) => number, asked: (r: BandRow) => number): string => {
    const lost = rows.map((r) => Math.max(asked(r), r.hsh12) - guarded(r));
    return `${f(lost.reduce((a, b) => a + b, 0))} (worst ${f(Math.max(...lost))})`;
  };
  lines.push(
    '',
    `The guard as built (against the better of the basis asked and hsh 12): ptm loses ${lostBy((r) => r.ptm_guarded, (r) => r.ptm)}, lptm ${lostBy((r) => r.lptm_guarded, (r) => r.lptm)}; never swapping would lose ${f(rows.reduce((a, r) => a + Math.max(0, r.hsh12 - r.ptm), 0))} for ptm.`,
    '',
  );
  // hsh 27 against its lower-order alternatives (issue #5's bar): the better of hsh 12 and ptm
  const hsh = rows.filter((r) => Number.isFinite(r.hsh27));
  const short = (v: (r: BandRow) => number): string => {
    const lost = hsh.map((r) => Math.max(r.hsh12, r.ptm) - v(r));
    return `${f(lost.reduce((a, b) => a + Math.max(0, b), 0))} dB in all, worst ${f(Math.max(...lost))}, more than 0.5 dB on ${lost.filter((x) => x > 0.5).length}`;
  };
  const capped = hsh.filter((r) => r.hsh27_written !== 'hsh 27');
  lines.push(
    `hsh 27 planes on the ${hsh.length} bands of 9 lights or more, against the better of hsh 12 and ptm: as asked (--exact-basis) it falls short by ${short((r) => r.hsh27)}; with the guard (on a band of 14 lights or more its terms in fit order, no lower than 6 and none the lights do not determine; hsh 12 written where cross-validation over elevation finds HSH's first 4 terms 1 dB better, ptm 18 on a ring: on ${capped.length} bands) by ${short((r) => r.hsh27_guarded)}. The guard's gain over hsh 27 as asked: ${f(hsh.reduce((a, r) => a + r.hsh27_guarded - r.hsh27, 0))} dB in all.`,
  );
  return lines;
}

await main();
