/**
 * Rings of lights (`npx tsx bench/rings.ts`, about a minute): lptm against ptm and hsh 12
 * planes when every light lies at one elevation, the layout where the basis guard never
 * weighs hsh 12 against ptm/lptm, and writes lptm as ptm 18 (encoder/fits.ts
 * RING_SPREAD_DEGREES, layoutSwap). The stability study's synthetic scene (three
 * seeds) under rings of 8, 16 and 32 lights at 20°–80°, each encoded as hsh 12, ptm 18 and
 * lptm 9 planes with --exact-basis, and as lptm with the guard on, scored (mean per-light
 * PSNR) at the study's 30 held-out lights over the hemisphere. Writes docs/stability/rings.{csv,md}.
 *
 * Then synthrti's Dome/ lights at each of their elevations, scored on Test/ (not with
 * --no-synthrti, or without ../shared/data/synthrti).
 *
 * Options: --out DIR, --seeds 3,7,11, --counts 8,16,32, --elevations 20,30,…, --no-synthrti
 */
import { existsSync, promises as fs } from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { encodeStack } from '../encoder/encode.ts';
import { loadDataset } from '../encoder/evaluate.ts';
import { createSyntheticScene } from '../core/synthetic.ts';
import { argValue, objectsToCsv, ROOT } from './args.ts';
import { HEMISPHERE_HELD_OUT, heldOutPsnr, renderScene, ring, synthrtiCapture, synthrtiSource, writeLightFile, writeSyntheticCapture, type HeldOut } from './stability-cases.ts';
import { SHARED_DATA as SHARED, SYNTHRTI_SETS } from './datasets.ts';
import { elevationDegrees } from '../core/lights.ts';
import { BAR_DB } from './stability.ts';

const SIZE = 96;
const list = (name: string, fallback: string): number[] => argValue(name, fallback).split(',').map(Number);
const args = process.argv.slice(2);

type Row = Record<string, string | number>;

/** hsh 12, ptm 18 and lptm 9 planes as asked (--exact-basis), and lptm with the guard on, encoded from `lp` and scored at `heldOut`. */
async function ringRow(label: { seed: string | number; lights: number; elevation: number }, lp: string, heldOut: readonly HeldOut[], work: string): Promise<Row> {
  const score = async (basis: 'hsh' | 'ptm' | 'lptm', planes: number, exactBasis: boolean): Promise<{ psnr: number; written: string }> => {
    const output = path.join(work, 'out');
    const r = await encodeStack({ input: lp, output, basis, planes, quality: 90, colorProfile: 'sRGB', force: true, threads: 2, exactBasis });
    const ds = await loadDataset(output);
    return { psnr: heldOutPsnr(ds.model, ds.planes, heldOut), written: `${r.basis} ${r.planes}` };
  };
  const hsh12 = await score('hsh', 12, true);
  const ptm = await score('ptm', 18, true);
  const lptm = await score('lptm', 9, true);
  const guarded = await score('lptm', 9, false);
  return {
    ...label,
    hsh12: hsh12.psnr.toFixed(2),
    ptm: ptm.psnr.toFixed(2),
    lptm: lptm.psnr.toFixed(2),
    written: guarded.written,
    written_psnr: guarded.psnr.toFixed(2),
    gap_asked: (hsh12.psnr - lptm.psnr).toFixed(2),
    gap_written: (hsh12.psnr - guarded.psnr).toFixed(2),
    gap_ptm: (hsh12.psnr - ptm.psnr).toFixed(2),
  };
}

function logRow(r: Row): void {
  console.log(`${typeof r.seed === 'number' ? `seed ${r.seed}` : r.seed}, ${r.lights} lights at ${r.elevation}°: hsh 12 ${r.hsh12}, ptm ${r.ptm}, lptm ${r.lptm}; written ${r.written} ${r.written_psnr}`);
}

/**
 * synthrti's Dome/ lights at each of their elevations (10°, 30°, 50°, 70°: rings of 8–18
 * lights), scored on the set's Test/ photos: rings of real-looking renders, at elevations the
 * stability study does not cut (it takes each capture's median elevation, 30° there).
 */
async function synthrtiRows(work: string): Promise<Row[]> {
  const root = path.join(SHARED, 'synthrti');
  if (!existsSync(root)) {
    console.log(`SKIPPED synthrti: ${root} not found`);
    return [];
  }
  const rows: Row[] = [];
  for (const set of SYNTHRTI_SETS) {
    const { train, heldOut, dir } = await synthrtiCapture(set, path.join(root, set), work);
    const byElevation = new Map<number, typeof train>();
    for (const t of train) {
      const e = Math.round(elevationDegrees(t.light));
      byElevation.set(e, [...(byElevation.get(e) ?? []), t]);
    }
    for (const [elevation, lights] of [...byElevation].sort((a, b) => a[0] - b[0])) {
      if (lights.length < 8) continue;
      const lp = await writeLightFile(path.join(dir, `ring${elevation}.lp`), lights);
      rows.push(await ringRow({ seed: synthrtiSource(set), lights: lights.length, elevation }, lp, heldOut, work));
      logRow(rows[rows.length - 1]);
    }
  }
  return rows;
}

async function main(): Promise<void> {
  const out = path.resolve(argValue('out', path.join(ROOT, 'docs/stability')));
  const seeds = list('seeds', '3,7,11');
  const counts = list('counts', '8,16,32');
  const elevations = list('elevations', '20,30,40,45,50,55,60,65,70,75,80');
  const work = await fs.mkdtemp(path.join(os.tmpdir(), 'rti-rings-'));
  const rows: Row[] = [];
  let synthrti: Row[] = [];
  try {
    for (const seed of seeds) {
      const scene = createSyntheticScene({ width: SIZE, height: SIZE, seed });
      const heldOut = HEMISPHERE_HELD_OUT.map((light) => ({ light, truth: renderScene(scene, light, 1) }));
      for (const count of counts)
        for (const elevation of elevations) {
          const lights = ring(count, elevation);
          const lp = await writeSyntheticCapture(path.join(work, `s${seed}-${count}-${elevation}`), scene, lights, lights, 1);
          rows.push(await ringRow({ seed, lights: count, elevation }, lp, heldOut, work));
          logRow(rows[rows.length - 1]);
        }
    }
    if (!args.includes('--no-synthrti')) synthrti = await synthrtiRows(work);
  } finally {
    await fs.rm(work, { recursive: true, force: true });
  }
  await fs.mkdir(out, { recursive: true });
  await fs.writeFile(path.join(out, 'rings.csv'), objectsToCsv([...rows, ...synthrti]));
  const missIn = (set: Row[], key: string): number => set.filter((r) => Number(r[key]) > BAR_DB).length;
  const miss = (key: string): number => missIn(rows, key);
  const tableRow = (r: Row): string => `| ${r.seed} | ${r.lights} | ${r.elevation}° | ${r.hsh12} | ${r.ptm} | ${r.lptm} | ${r.written} | ${r.written_psnr} | ${r.gap_asked} | ${r.gap_written} | ${r.gap_ptm} |`;
  const ptmBetter = rows.map((r) => Number(r.ptm) - Number(r.lptm));
  const md = [
    '# lptm on rings of lights',
    '',
    `Written by \`npx tsx bench/rings.ts\`; raw data [rings.csv](rings.csv). The stability study's synthetic scene (${SIZE}², seeds ${seeds.join(', ')}) under rings of ${counts.join(', ')} lights at one elevation, encoded at quality 90 on display values; held-out PSNR (dB) at the study's 30 lights over 12°–85°. lptm is written as ptm 18 on a ring (core/stability.ts RING_SPREAD_DEGREES); "written" is what the encoder wrote when asked for lptm. Gap = hsh 12 − lptm (the stability study holds lptm to hsh 12 planes, bar ${BAR_DB} dB); the last column the same for ptm 18.`,
    '',
    `- ptm − lptm as asked: ${Math.min(...ptmBetter).toFixed(2)} … ${Math.max(...ptmBetter).toFixed(2)} dB over the ${rows.length} rings.`,
    `- Gap over ${BAR_DB} dB: ${miss('gap_asked')} of ${rows.length} as asked, ${miss('gap_written')} as written (ptm 18: ${miss('gap_ptm')}).`,
    '',
    '| seed | lights | elevation | hsh 12 | ptm 18 | lptm 9 | written | its PSNR | gap as asked | gap as written | gap of ptm 18 |',
    '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |',
    ...rows.map(tableRow),
    '',
    ...(synthrti.length
      ? [
          '## synthrti',
          '',
          `Each synthrti set's Dome/ lights at one of their elevations (the rings of 8 lights or more), encoded as above and scored on the set's Test/ photos (${synthrti.length} rings). The stability study cuts each capture's median elevation (30° here); the others are not study cases.`,
          '',
          `- Gap over ${BAR_DB} dB: ${missIn(synthrti, 'gap_asked')} of ${synthrti.length} as asked, ${missIn(synthrti, 'gap_written')} as written (ptm 18: ${missIn(synthrti, 'gap_ptm')}: ${synthrti
            .filter((r) => Number(r.gap_ptm) > BAR_DB)
            .map((r) => `${r.seed} at ${r.elevation}°, ${r.gap_ptm} dB`)
            .join('; ') || 'none'}).`,
          '',
          '| set | lights | elevation | hsh 12 | ptm 18 | lptm 9 | written | its PSNR | gap as asked | gap as written | gap of ptm 18 |',
          '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |',
          ...synthrti.map(tableRow),
          '',
        ]
      : []),
  ].join('\n');
  await fs.writeFile(path.join(out, 'rings.md'), md);
  console.log(`wrote ${path.relative(ROOT, out)}/rings.{csv,md}`);
}

await main();
