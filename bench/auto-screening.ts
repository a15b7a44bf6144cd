/**
 * Does the auto walk's screening (encoder/auto.ts SCREEN_MARGIN_DB) ever change its
 * choice? On each bench capture (realrti with every fifth light held out, synthrti Dome/)
 * and each colour profile, every auto family is measured on every fold, once; then the
 * choice is made twice from those numbers, for many targets and budgets: as the encoder
 * makes it (families screened on the screening fold, the rest on all folds) and with
 * every family on all folds.
 *
 *   npx tsx bench/auto-screening.ts [--out docs/bench]
 *
 * Writes auto-screening.md under --out. It measures no time (the walk's time is in
 * docs/encode-speed.md); it takes about 8 minutes.
 */
import { promises as fs } from 'node:fs';
import { existsSync } from 'node:fs';
import path from 'node:path';
import { candidateKey, captureEstimateInput, estimateFold, mergeFolds, AUTO_TILES, DEFAULT_FOLDS, type Estimate, type Family } from '../encoder/estimate.ts';
import { autoFamilies, chooseAutomatically, SCREEN_MARGIN_DB, type AutoPoint, type AutoTarget } from '../encoder/auto.ts';
import { SCREEN_FOLD } from '../encoder/fit-plan.ts';
import { holdOutSplit } from '../encoder/evaluate.ts';
import { argValue, REALRTI, ROOT } from './args.ts';
import { REALRTI_ITEMS, SYNTHRTI_SETS } from './datasets.ts';

const SYNTHRTI = path.resolve(REALRTI, '../synthrti');

const describe = (p: AutoPoint): string => `${p.candidate.basis}${p.candidate.planes}-r${p.candidate.resolution}-q${p.candidate.fileQualities?.join('/') ?? p.candidate.quality}`;
const describeTarget = (t: AutoTarget): string => (t.targetPsnr !== undefined ? `${t.targetPsnr} dB` : `${t.maxBpp!.toFixed(3)} B/px`);

async function main(): Promise<void> {
  const outDir = path.resolve(ROOT, argValue('out', 'docs/bench'));
  const captures: { name: string; lp: string; split: boolean }[] = [
    ...REALRTI_ITEMS.map((i) => ({ name: i, lp: path.join(REALRTI, i, 'dirs.lp'), split: true })),
    ...SYNTHRTI_SETS.map((s) => ({ name: s, lp: path.join(SYNTHRTI, s, 'Dome', 'dirs.lp'), split: false })),
  ].filter((c) => existsSync(c.lp));
  if (captures.length === 0) {
    console.log(`skipping: no captures under ${path.dirname(REALRTI)}`);
    return;
  }
  const targets: AutoTarget[] = [];
  for (let t = 20; t <= 48; t += 0.25) targets.push({ targetPsnr: t });
  for (let b = 0.02; b <= 4; b *= 1.15) targets.push({ maxBpp: b });
  const screenIndex = DEFAULT_FOLDS.indexOf(SCREEN_FOLD);
  const lines: string[] = [];
  let cases = 0;
  let changed = 0;
  let families = 0;
  let screenedOut = 0;
  let candidatesCut = 0;
  let candidatesAll = 0;
  const perCapture: string[] = [];
  for (const c of captures) {
    const exclude = c.split ? (await holdOutSplit(c.lp)).exclude : [];
    const { input, pixels } = await captureEstimateInput(c.lp, { skipMissing: true, exclude }, AUTO_TILES);
    const n = input.lights.length;
    for (const profile of ['sRGB', 'RGB'] as const) {
      const fams = autoFamilies(n, profile, pixels);
      const measured = new Map<Family, { screen: Estimate[]; all: Estimate[] }>();
      for (const f of fams) {
        const folds = [];
        for (const fold of DEFAULT_FOLDS) folds.push(await estimateFold(input, f, fold));
        measured.set(f, { screen: mergeFolds(input, f, [folds[screenIndex]]), all: mergeFolds(input, f, folds) });
      }
      // the walk asks for what screening keeps of a family as the family with `only` set
      const lookup = (f: Family, folds: 'screen' | 'all'): Estimate[] => {
        const { only, ...whole } = f;
        const base = fams.find((g) => JSON.stringify(g) === JSON.stringify(whole))!;
        return measured.get(base)![folds].filter((e) => !only || only.includes(candidateKey(e.candidate)));
      };
      const screening = async (f: Family, folds: 'screen' | 'all'): Promise<Estimate[]> => lookup(f, folds);
      // without screening: all folds from the start (what it then leaves out is dominated on all folds, never chosen)
      const everyFold = async (f: Family): Promise<Estimate[]> => lookup(f, 'all');
      let out: string[] = [];
      let prunedHere = { cut: 0, of: 0 };
      for (const t of targets) {
        const a = await chooseAutomatically(everyFold, fams, pixels, t);
        const b = await chooseAutomatically(screening, fams, pixels, t);
        cases++;
        if (describe(a.chosen) !== describe(b.chosen)) {
          changed++;
          // the screened choice's estimate on all folds (it is on the curve either way)
          const bAll = a.curve.find((p) => describe(p) === describe(b.chosen));
          lines.push(`| ${c.name} | ${profile} | ${describeTarget(t)} | ${describe(a.chosen)} (${a.chosen.bytes} B, ${a.chosen.psnr.toFixed(2)} dB) | ${describe(b.chosen)} (${b.chosen.bytes} B, ${bAll ? bAll.psnr.toFixed(2) : '?'} dB) |`);
        }
        // families none of whose candidates is left, and candidates screened out
        const left = new Set(b.curve.map((p) => `${p.candidate.basis} ${p.candidate.resolution}`));
        out = fams.filter((f) => !left.has(`${f.basis} ${f.resolution}`)).map((f) => `${f.basis} ${f.planes.join('/')}${f.basis === 'pca' ? ` r${f.resolution}` : ''}`);
        prunedHere = { cut: b.screenedOut.length, of: b.screenedOut.length + b.curve.length };
      }
      families += fams.length;
      screenedOut += out.length;
      candidatesCut += prunedHere.cut;
      candidatesAll += prunedHere.of;
      perCapture.push(`| ${c.name} | ${profile} | ${out.join(', ') || '—'} | ${prunedHere.cut} of ${prunedHere.of} |`);
      console.log(c.name, profile, 'screened out:', out.join(', ') || 'none');
    }
  }
  const md = [
    '# `--basis auto`: does screening change the choice?',
    '',
    `Written by \`npx tsx bench/auto-screening.ts\` on ${new Date().toISOString().slice(0, 10)}. The walk measures every family on fold ${SCREEN_FOLD} first; a candidate that another beats there by at least ${SCREEN_MARGIN_DB} dB with no more bytes is measured no further, and a family with no candidate left is dropped (encoder/auto.ts). Here every family was measured on all folds (${DEFAULT_FOLDS.join(', ')}), and the choice made both ways for ${targets.length} targets per capture and profile (targets 20–48 dB in steps of 0.25, byte budgets 0.02–4 bytes per pixel).`,
    '',
    `**The choice changed in ${changed} of ${cases} cases.** Screening left out ${screenedOut} of ${families} families, and ${candidatesCut} of ${candidatesAll} candidates (those of the families left out included).`,
    '',
    '| capture | profile | families screened out | candidates screened out |',
    '| --- | --- | --- | --- |',
    ...perCapture,
    ...(lines.length ? ['', 'Where the choice changed (bytes, and the estimate on all folds):', '', '| capture | profile | target | all folds | screened |', '| --- | --- | --- | --- | --- |', ...lines] : []),
    '',
  ].join('\n');
  await fs.mkdir(outDir, { recursive: true });
  await fs.writeFile(path.join(outDir, 'auto-screening.md'), md);
  console.log(`changed ${changed} of ${cases}; screened out ${screenedOut} of ${families} families, ${candidatesCut} of ${candidatesAll} candidates; wrote ${path.join(outDir, 'auto-screening.md')}`);
}

await main();
