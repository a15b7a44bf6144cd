/**
 * Stability study (`npm run bench:stability`, `-- --quick` for ~2 minutes): for each
 * basis, held-out PSNR as conditions worsen — fewer lights, clustered lights, held-out
 * lights below the lowest training light, noisy light vectors, saturated/dark pixels —
 * on the synthetic scene (ground truth at any light), on subsets of the realrti
 * captures' lights, and on the same subsets of the synthrti sets' Dome/ lights scored on
 * their Test/ photos (not with --quick); plus a sweep of render directions on every dataset. Writes
 * docs/stability/{results.csv, sweep.csv, *.svg, README.md}.
 *
 * Options: --quick, --out DIR, --size N (synthetic image side, default 96), --items a,b.
 */
import { promises as fs, existsSync } from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import * as vega from 'vega';
import * as vl from 'vega-lite';
import { encodeStack } from '../encoder/encode.ts';
import { loadDataset } from '../encoder/evaluate.ts';
import { createModel } from '../core/model.ts';
import { heldOutPsnr, LOWER_ORDER, METHODS, SAME_FAMILY_LOWER, realCases, sourceGroup, syntheticCases, synthrtiCases, synthrtiSource, type StudyCase } from './stability-cases.ts';
import { SYNTHRTI_SETS } from './datasets.ts';
import { sweepModel, type SweepResult } from './stability-sweep.ts';

const REPO = path.resolve(import.meta.dirname, '..');
const SHARED = path.resolve(REPO, '../shared/data');
/** The bar: no basis worse on held-out lights than a lower-order one by more than this. */
export const BAR_DB = 0.5;

export interface StudyRow {
  source: string;
  condition: string;
  level: string;
  order: number;
  method: string;
  trainingLights: number;
  /** Held-out PSNR (dB) with the viewer's extrapolation guard (default), and without. */
  psnr: number;
  psnrUnguarded: number;
  /** Best lower-order basis's PSNR minus this one's (dB); positive = worse. */
  gap: number;
  /** The same against same-family lower orders only (hsh16 → hsh9, hsh4; hsh9 → hsh4). */
  gapFamily: number;
  refused: string;
  warnings: string;
  seconds: number;
  /** What the encoder wrote when the basis guard swapped in a lower-order basis ("" = as asked). */
  written: string;
  /** Held-out PSNR of the basis as asked (--exact-basis), measured only where it was swapped. */
  psnrExact: number;
}

interface Options {
  quick: boolean;
  out: string;
  size: number;
  items: string[];
}

function parseArgs(argv: string[]): Options {
  const o: Options = { quick: false, out: path.join(REPO, 'docs/stability'), size: 96, items: ['item1', 'item3', 'item5', 'item7', 'item9', 'item11'] };
  for (let i = 0; i < argv.length; i++) {
    const a = argv[i];
    if (a === '--quick') o.quick = true;
    else if (a === '--out') o.out = path.resolve(argv[++i]);
    else if (a === '--size') o.size = Number(argv[++i]);
    else if (a === '--items') o.items = argv[++i].split(',');
    else throw new Error(`unknown option ${a}`);
  }
  if (o.quick && !argv.includes('--items')) o.items = ['item9'];
  return o;
}

const meanPsnr = (model: ReturnType<typeof createModel>, planes: Uint8Array[], c: StudyCase): number => heldOutPsnr(model, planes, c.heldOut);

async function runCase(c: StudyCase, work: string, log: (s: string) => void): Promise<{ rows: StudyRow[]; sweeps: { dataset: string; sweep: SweepResult }[] }> {
  const rows: StudyRow[] = [];
  const sweeps: { dataset: string; sweep: SweepResult }[] = [];
  for (const m of METHODS) {
    const started = performance.now();
    const output = path.join(work, 'out', `${c.source}-${c.condition}-${c.level}-${m.name}`.replace(/[^\w.-]+/g, '_'));
    const row: StudyRow = { source: c.source, condition: c.condition, level: c.level, order: c.order, method: m.name, trainingLights: c.trainingLights, psnr: Number.NaN, psnrUnguarded: Number.NaN, gap: Number.NaN, gapFamily: Number.NaN, refused: '', warnings: '', seconds: 0, written: '', psnrExact: Number.NaN };
    try {
      const options = { input: c.lp, output, basis: m.basis, planes: m.planes, quality: 90, colorProfile: 'sRGB', force: true, threads: 2 } as const;
      const r = await encodeStack(options);
      row.warnings = r.warnings.join(' | ');
      if (r.basis !== m.basis || r.planes !== m.planes) {
        row.written = `${r.basis} ${r.planes}`;
        await encodeStack({ ...options, exactBasis: true });
        const exact = await loadDataset(output);
        row.psnrExact = meanPsnr(exact.model, exact.planes, c);
        await encodeStack(options);
      }
      const ds = await loadDataset(output);
      row.psnr = meanPsnr(ds.model, ds.planes, c);
      row.psnrUnguarded = meanPsnr(createModel(ds.model.info, undefined, { extrapolation: 'none' }), ds.planes, c);
      if (c.order === 0 || c.condition === 'clustered lights') sweeps.push({ dataset: `${c.source} ${c.level} ${m.name}`, sweep: sweepModel(ds.model, ds.planes) });
      await fs.rm(output, { recursive: true, force: true });
    } catch (e) {
      row.refused = (e as Error).message.replace(/^.*?: (\d+ lights)/, '$1');
    }
    row.seconds = (performance.now() - started) / 1000;
    rows.push(row);
  }
  for (const row of rows) {
    if (!Number.isFinite(row.psnr)) continue;
    const lower = rows.filter((r) => LOWER_ORDER[row.method].includes(r.method) && Number.isFinite(r.psnr));
    row.gap = lower.length ? Math.max(...lower.map((r) => r.psnr)) - row.psnr : Number.NaN;
    const family = lower.filter((r) => SAME_FAMILY_LOWER[row.method].includes(r.method));
    row.gapFamily = family.length ? Math.max(...family.map((r) => r.psnr)) - row.psnr : Number.NaN;
  }
  log(`${c.source} | ${c.condition} | ${c.level}: ${rows.map((r) => `${r.method} ${Number.isFinite(r.psnr) ? r.psnr.toFixed(2) : 'refused'}`).join(', ')}`);
  return { rows, sweeps };
}

function csvLine(values: unknown[]): string {
  return values.map((v) => (typeof v === 'number' ? (Number.isFinite(v) ? v.toFixed(3) : '') : `"${String(v).replace(/"/g, '""')}"`)).join(',');
}

async function chartSvg(title: string, rows: StudyRow[], field: 'psnr' | 'psnrUnguarded' | 'both'): Promise<string> {
  const levels = [...new Set([...rows].sort((a, b) => a.order - b.order).map((r) => r.level))];
  const values = rows.flatMap((r) => {
    const out = [];
    if (field !== 'psnrUnguarded' && Number.isFinite(r.psnr)) out.push({ level: r.level, series: r.method, psnr: r.psnr });
    if (field !== 'psnr' && Number.isFinite(r.psnrUnguarded)) out.push({ level: r.level, series: field === 'both' ? `${r.method} (no guard)` : r.method, psnr: r.psnrUnguarded });
    return out;
  });
  const spec: vl.TopLevelSpec = {
    $schema: 'https://vega.github.io/schema/vega-lite/v5.json',
    title: { text: title, subtitle: field === 'both' ? 'solid: viewer guard on (default); dashed: guard off' : 'held-out lights; missing point = encoder refused' },
    width: 520,
    height: 300,
    data: { values },
    mark: { type: 'line', point: true },
    encoding: {
      x: { field: 'level', type: 'ordinal', sort: levels, title: 'condition (worsening →)', axis: { labelAngle: -30 } },
      y: { field: 'psnr', type: 'quantitative', title: 'held-out PSNR (dB)', scale: { zero: false } },
      color: { field: 'series', type: 'nominal', title: null },
      ...(field === 'both' ? { strokeDash: { condition: { test: "indexof(datum.series, 'no guard') >= 0", value: [4, 3] }, value: [1, 0] } } : {}),
    },
  } as vl.TopLevelSpec;
  const compiled = vl.compile(spec).spec;
  return new vega.View(vega.parse(compiled), { renderer: 'none' }).toSVG();
}

function slug(s: string): string {
  return s.toLowerCase().replace(/[^a-z0-9]+/g, '-').replace(/^-|-$/g, '');
}

async function main(): Promise<void> {
  const o = parseArgs(process.argv.slice(2));
  const started = performance.now();
  const work = await fs.mkdtemp(path.join(os.tmpdir(), 'rti-stability-'));
  await fs.mkdir(o.out, { recursive: true });
  const log = (s: string): void => console.log(s);
  const cases: StudyCase[] = await syntheticCases(work, o.quick, o.size);
  const realAvailable = existsSync(path.join(SHARED, 'realrti'));
  if (!realAvailable) console.log(`SKIPPED realrti: ${path.join(SHARED, 'realrti')} not found`);
  else for (const item of o.items) cases.push(...(await realCases(item, path.join(SHARED, 'realrti', item, 'dirs.lp'), work, o.quick)));
  // synthrti: the same training sets drawn from each set's Dome/ lights, scored on its Test/ photos
  const synthrti = path.join(SHARED, 'synthrti');
  const synthAvailable = !o.quick && existsSync(synthrti);
  if (!existsSync(synthrti)) console.log(`SKIPPED synthrti: ${synthrti} not found`);
  else if (synthAvailable) for (const set of SYNTHRTI_SETS) cases.push(...(await synthrtiCases(synthrtiSource(set), path.join(synthrti, set), work, false)));
  const rows: StudyRow[] = [];
  const sweeps: { dataset: string; sweep: SweepResult }[] = [];
  for (const c of cases) {
    const r = await runCase(c, work, log);
    rows.push(...r.rows);
    sweeps.push(...r.sweeps);
  }
  // the sweep also covers RELIGHT's own datasets
  const samples = path.join(SHARED, 'relight-samples');
  if (existsSync(samples))
    for (const name of ['ptm', 'lptm', 'hsh', 'rbf27', 'bilinear18', 'ycc1044']) {
      const ds = await loadDataset(path.join(samples, name));
      sweeps.push({ dataset: `relight-samples ${name}`, sweep: sweepModel(ds.model, ds.planes, undefined, 97) });
    }
  else console.log(`SKIPPED relight-samples: ${samples} not found`);
  await fs.rm(work, { recursive: true, force: true });

  const header = ['source', 'condition', 'level', 'method', 'training_lights', 'psnr', 'psnr_unguarded', 'gap_to_lower_order', 'gap_to_same_family_lower_order', 'refused', 'warnings', 'seconds', 'written', 'psnr_exact_basis'];
  await fs.writeFile(
    path.join(o.out, 'results.csv'),
    [header.join(','), ...rows.map((r) => csvLine([r.source, r.condition, r.level, r.method, r.trainingLights, r.psnr, r.psnrUnguarded, r.gap, r.gapFamily, r.refused, r.warnings, r.seconds, r.written, r.psnrExact]))].join('\n') + '\n',
  );
  await fs.writeFile(
    path.join(o.out, 'sweep.csv'),
    ['dataset,directions,non_finite_weights,out_of_range_pixels,brightness_ratio', ...sweeps.map((s) => csvLine([s.dataset, s.sweep.directions, s.sweep.nonFiniteWeights, s.sweep.outOfRange, s.sweep.brightnessRatio]))].join('\n') + '\n',
  );
  const charts: string[] = [];
  const groups = new Map<string, StudyRow[]>();
  for (const r of rows) {
    const key = `${sourceGroup(r.source)}|${r.condition}`;
    groups.set(key, [...(groups.get(key) ?? []), r]);
  }
  for (const [key, group] of groups) {
    const [src, condition] = key.split('|');
    // real and synthrti captures: average over items per level position
    const plotted = src === 'synthetic' ? group : averageReal(group);
    const file = `${slug(src)}-${slug(condition)}.svg`;
    const both = condition.startsWith('extrapolation') || condition === 'clustered lights';
    await fs.writeFile(path.join(o.out, file), await chartSvg(`${src}: ${condition}`, plotted, both ? 'both' : 'psnr'));
    charts.push(file);
  }
  const { writeStabilityReadme } = await import('./stability-report.ts');
  await writeStabilityReadme(path.join(o.out, 'README.md'), rows, sweeps, charts, { quick: o.quick, seconds: (performance.now() - started) / 1000, size: o.size, items: realAvailable ? o.items : [], synthrti: synthAvailable ? SYNTHRTI_SETS.map(synthrtiSource) : [] });
  console.log(`wrote ${o.out} in ${((performance.now() - started) / 1000).toFixed(0)} s`);
}

/** Mean PSNR over realrti items per (level position, method); levels relabelled generically. */
function averageReal(group: StudyRow[]): StudyRow[] {
  const out: StudyRow[] = [];
  const keys = new Map<string, StudyRow[]>();
  for (const r of group) {
    const label = r.level.replace(/\s*\(\d+\)$/, '').replace(/^ring .*/, 'ring ±10°');
    const k = `${r.order}|${label}|${r.method}`;
    keys.set(k, [...(keys.get(k) ?? []), r]);
  }
  for (const [k, rs] of keys) {
    const [order, level, method] = k.split('|');
    const ok = rs.filter((r) => Number.isFinite(r.psnr));
    const mean = (f: 'psnr' | 'psnrUnguarded'): number => (ok.length === rs.length ? ok.reduce((s, r) => s + r[f], 0) / ok.length : Number.NaN);
    out.push({ ...rs[0], order: Number(order), level, method, psnr: mean('psnr'), psnrUnguarded: mean('psnrUnguarded') });
  }
  return out;
}

if (process.argv[1] && path.resolve(process.argv[1]) === path.resolve(import.meta.filename)) {
  main().catch((e) => {
    console.error(`error: ${(e as Error).stack ?? e}`);
    process.exit(1);
  });
}
