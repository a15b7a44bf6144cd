/**
 * `--basis auto` against its bar (issue #6) on the real captures:
 *
 *   npx tsx bench/auto.ts [--targets 30,33] [--items item1,item3] [--results docs/bench/results.csv] [--out docs/bench]
 *
 * For each item (every fifth light held out, as in the bench) and each target T it runs
 * `encodeStack({ basis: 'auto', targetPsnr: T })`, scores the dataset on the held-out
 * photos, and compares it with
 * - the oracle: the smallest run of the same item in the bench grid (results.csv) whose
 *   held-out PSNR meets T within 0.3 dB, found by encoding them all; and, reported beside
 *   it, the smallest run at or above T itself (the oracle without the tolerance auto gets);
 * - "RELIGHT's default settings", with our encoder: pca 9 planes at quality 95 (bench row
 *   pca9-r12-q95) and ptm 18 planes at quality 95 (encoded here): auto with T set to their
 *   held-out PSNR, bytes against theirs;
 * - the time of one fixed encode with the default options, run side by side.
 * Writes auto.csv and auto.md under --out.
 */
import { promises as fs } from 'node:fs';
import path from 'node:path';
import { encodeStack } from '../encoder/encode.ts';
import { argValue, REALRTI, ROOT } from './args.ts';
import { holdOutSplit, loadDataset, scoreDataset } from '../encoder/evaluate.ts';
import { parseCsv, type ResultRow } from './results.ts';
import { RELIGHT_REFERENCE } from './relight-reference.ts';
import { choiceId } from './grid.ts';

const get = argValue;
const DATA = REALRTI;
const SCRATCH = path.join(ROOT, '.tmp', 'bench-auto');
const TOLERANCE = 0.3;
const RELIGHT_DEFAULT = 'pca9-r12-q95';

interface AutoRow {
  item: string;
  kind: 'target' | 'relight-default' | 'relight-ptm' | 'relight-measured';
  target: number;
  chosen: string;
  estimated: number;
  psnr: number;
  met: boolean;
  bytes: number;
  bpp: number;
  oracle: string;
  oracle_bytes: number | null;
  bytes_vs_oracle: number | null;
  /** The smallest grid run with held-out PSNR ≥ T (no tolerance); target rows only. */
  strict_oracle: string;
  strict_oracle_bytes: number | null;
  bytes_vs_strict_oracle: number | null;
  auto_s: number;
  fixed_s: number;
  time_ratio: number;
}

const f = (v: number | null, d = 2): string => (v === null || !Number.isFinite(v) ? '' : v.toFixed(d));

async function main(): Promise<void> {
  const targets = get('targets', '30,33').split(',').map(Number);
  const items = get('items', 'item1,item3,item5,item7,item9,item11').split(',');
  const results = parseCsv(await fs.readFile(path.resolve(ROOT, get('results', 'docs/bench/results.csv')), 'utf8'));
  const outDir = path.resolve(ROOT, get('out', 'docs/bench'));
  const rows: AutoRow[] = [];
  for (const item of items) {
    const lp = path.join(DATA, item, 'dirs.lp');
    const split = await holdOutSplit(lp);
    const base = { input: lp, force: true, skipMissing: true, exclude: split.exclude };
    const score = async (dir: string): Promise<number> => (await scoreDataset(await loadDataset(dir), split.heldOut, false)).psnr;
    const t0 = performance.now();
    await encodeStack({ ...base, output: path.join(SCRATCH, `${item}-fixed`) });
    const fixedSeconds = (performance.now() - t0) / 1000;
    const grid = results.filter((r) => r.dataset === item);
    const relight = grid.find((r) => r.config === RELIGHT_DEFAULT);
    const runs: { kind: AutoRow['kind']; target: number }[] = targets.map((t) => ({ kind: 'target' as const, target: t }));
    if (relight) runs.push({ kind: 'relight-default', target: Number(relight.psnr.toFixed(2)) });
    // RELIGHT's own default (rbf 9 planes, q95) as RELIGHT measured it: its PSNR is published,
    // its size is not, so our pca9-r12-q95 (the same three plane files at q95) stands in for it
    const measured = RELIGHT_REFERENCE[item]?.defaultPsnr;
    if (relight && measured !== undefined) runs.push({ kind: 'relight-measured', target: measured });
    // RELIGHT's other default, PTM 18 planes at quality 95 (encoded here: not in the bench grid)
    const ptmDir = path.join(SCRATCH, `${item}-ptm18-q95`);
    const ptm = await encodeStack({ ...base, output: ptmDir, basis: 'ptm', planes: 18, quality: 95, exactBasis: true });
    const ptmRow = { config: 'ptm18-q95', bytes: ptm.bytes, psnr: await score(ptmDir) } as ResultRow;
    runs.push({ kind: 'relight-ptm', target: Number(ptmRow.psnr.toFixed(2)) });
    for (const run of runs) {
      const dir = path.join(SCRATCH, `${item}-auto-${run.target}`);
      const t1 = performance.now();
      const r = await encodeStack({ ...base, output: dir, basis: 'auto', targetPsnr: run.target });
      const autoSeconds = (performance.now() - t1) / 1000;
      const psnr = await score(dir);
      const meeting = grid.filter((g) => g.psnr >= run.target - TOLERANCE).sort((a, b) => a.bytes - b.bytes);
      const oracle: ResultRow | undefined = run.kind === 'relight-default' || run.kind === 'relight-measured' ? relight : run.kind === 'relight-ptm' ? ptmRow : meeting[0];
      const strict = run.kind === 'target' ? meeting.find((g) => g.psnr >= run.target) : undefined;
      const row: AutoRow = {
        item,
        kind: run.kind,
        target: run.target,
        chosen: choiceId(r),
        estimated: r.estimatedPsnr ?? NaN,
        psnr,
        met: psnr >= run.target - TOLERANCE,
        bytes: r.bytes,
        bpp: r.bpp,
        oracle: oracle?.config ?? '',
        oracle_bytes: oracle?.bytes ?? null,
        bytes_vs_oracle: oracle ? r.bytes / oracle.bytes : null,
        strict_oracle: strict?.config ?? '',
        strict_oracle_bytes: strict?.bytes ?? null,
        bytes_vs_strict_oracle: strict ? r.bytes / strict.bytes : null,
        auto_s: autoSeconds,
        fixed_s: fixedSeconds,
        time_ratio: autoSeconds / fixedSeconds,
      };
      rows.push(row);
      console.log(
        `${item} ${run.kind} T=${run.target}: chose ${row.chosen} est ${f(row.estimated)} measured ${f(psnr)} ${row.met ? 'met' : 'NOT met'} bytes ${row.bytes} oracle ${row.oracle || '-'} ${row.oracle_bytes ?? '-'} (×${f(row.bytes_vs_oracle)}) time ${f(autoSeconds, 1)} s vs fixed ${f(fixedSeconds, 1)} s`,
      );
    }
  }
  const columns = Object.keys(rows[0]) as (keyof AutoRow)[];
  const csv = [columns.join(','), ...rows.map((r) => columns.map((c) => (typeof r[c] === 'number' ? f(r[c] as number, c === 'bytes' || c === 'oracle_bytes' || c === 'strict_oracle_bytes' ? 0 : 3) : String(r[c]))).join(','))].join('\n') + '\n';
  await fs.mkdir(outDir, { recursive: true });
  await fs.writeFile(path.join(outDir, 'auto.csv'), csv);
  const md: string[] = [
    '# `--basis auto` on the real captures',
    '',
    `Written by \`npx tsx bench/auto.ts\` on ${new Date().toISOString().slice(0, 10)}; raw data [auto.csv](auto.csv). Every fifth light held out (as in the bench); "met" = held-out PSNR at least the target − ${TOLERANCE} dB; the oracle is the smallest run of the same item in the bench grid ([results.csv](results.csv)) that meets the target (within the same ${TOLERANCE} dB), and "oracle ≥ T" the smallest whose held-out PSNR is at least the target itself; the "pca 9 q95" and "ptm 18 q95" rows (RELIGHT's default settings, encoded with our encoder: ${RELIGHT_DEFAULT} from the bench grid, ptm 18 q95 here) set the target to their held-out PSNR and compare bytes with theirs. The "RELIGHT rbf 9" rows set the target to the held-out PSNR RELIGHT itself measured with its default (rbf, 9 planes, q95: bench/relight-reference.ts); RELIGHT's size for it is not published, so the bytes are compared with our ${RELIGHT_DEFAULT} (three plane files at q95, as RELIGHT writes; RELIGHT quantizes each plane over its own range, which costs more bytes than our one step for all planes, so this stand-in is if anything smaller than RELIGHT's files).`,
    '',
    '| item | target dB | chosen | estimated dB | measured dB | met | bytes | oracle (bytes) | bytes ÷ oracle | oracle ≥ T (bytes) | bytes ÷ it | auto s ÷ fixed s |',
    '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |',
    ...rows.map((r) => `| ${r.item} | ${r.kind === 'relight-default' ? `${f(r.target)} (pca 9 q95)` : r.kind === 'relight-ptm' ? `${f(r.target)} (ptm 18 q95)` : r.kind === 'relight-measured' ? `${f(r.target)} (RELIGHT rbf 9)` : f(r.target, 0)} | ${r.chosen} | ${f(r.estimated)} | ${f(r.psnr)} | ${r.met ? 'yes' : '**no**'} | ${r.bytes} | ${r.oracle} (${r.oracle_bytes ?? '–'}) | ${f(r.bytes_vs_oracle)} | ${r.kind === 'target' ? `${r.strict_oracle} (${r.strict_oracle_bytes ?? '–'})` : ''} | ${f(r.bytes_vs_strict_oracle)} | ${f(r.auto_s, 1)} ÷ ${f(r.fixed_s, 1)} = ${f(r.time_ratio)} |`),
    '',
  ];
  for (const t of targets) {
    const at = rows.filter((r) => r.kind === 'target' && r.target === t);
    md.push(`- T = ${t} dB: met on ${at.filter((r) => r.met).length} of ${at.length} items; bytes within 5 % of the oracle on ${at.filter((r) => r.bytes_vs_oracle !== null && r.bytes_vs_oracle <= 1.05).length} (of the ${at.filter((r) => r.oracle_bytes !== null).length} items that have one); within 5 % of the oracle ≥ T on ${at.filter((r) => r.bytes_vs_strict_oracle !== null && r.bytes_vs_strict_oracle <= 1.05).length} (of ${at.filter((r) => r.strict_oracle_bytes !== null).length}).`);
  }
  for (const [kind, label] of [
    ['relight-default', 'pca 9 planes at q95 (our encoder)'],
    ['relight-ptm', 'ptm 18 planes at q95 (our encoder)'],
    ['relight-measured', 'rbf 9 planes at q95 as RELIGHT measured it (bytes: our pca 9 q95 as the stand-in)'],
  ] as const) {
    const rel = rows.filter((r) => r.kind === kind);
    if (rel.length) md.push(`- At the PSNR of RELIGHT's default settings ${label}: met on ${rel.filter((r) => r.met).length} of ${rel.length}; at most half their bytes on ${rel.filter((r) => r.bytes_vs_oracle !== null && r.bytes_vs_oracle <= 0.5).length} (bytes ÷ theirs ${rel.map((r) => f(r.bytes_vs_oracle)).join(', ')}).`);
  }
  md.push('');
  await fs.writeFile(path.join(outDir, 'auto.md'), md.join('\n'));
  console.log(`wrote ${path.relative(ROOT, path.join(outDir, 'auto.md'))}`);
}

await main();
