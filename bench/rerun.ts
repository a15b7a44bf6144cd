/**
 * Re-run check: re-encode one row of results.csv from its `options` through the real CLI
 * (`node bin/rti.mjs encode <input> -o DIR --force --json <options>`), score the result
 * independently on the dataset's held-out lights, and report the differences.
 * Usage: npx tsx bench/rerun.ts [--csv docs/bench/results.csv] <row#>   (row 1 = first data row)
 * Exits 1 when the PSNR differs by more than 0.3 dB.
 */
import { spawn } from 'node:child_process';
import { existsSync, promises as fs } from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { loadDataset, scoreDataset } from '../encoder/evaluate.ts';
import { prepareDataset, REPO, type BenchDataset, type DatasetGroup } from './datasets.ts';
import { parseCsv, type ResultRow } from './results.ts';

export const RERUN_TOLERANCE_DB = 0.3;

export interface RerunResult {
  command: string;
  psnr: number;
  bytes: number;
  deltaPsnr: number;
  deltaBytes: number;
  ok: boolean;
}

function runCli(args: string[]): Promise<string> {
  return new Promise((resolve, reject) => {
    const child = spawn(process.execPath, [path.join(REPO, 'bin/rti.mjs'), ...args], { cwd: REPO, stdio: ['ignore', 'pipe', 'pipe'] });
    let out = '';
    let err = '';
    child.stdout.on('data', (d) => (out += d));
    child.stderr.on('data', (d) => (err += d));
    child.on('error', reject);
    child.on('close', (code) => (code === 0 ? resolve(out) : reject(new Error(`rti ${args.join(' ')} exited with ${code}: ${err.trim()}`))));
  });
}

/**
 * Re-encode `row` through the CLI and score it. `dataset` is the prepared dataset of the
 * row (its training light file and held-out lights); prepared afresh when not given.
 */
export async function rerunRow(row: ResultRow, options: { scratch: string; dataset?: BenchDataset }): Promise<RerunResult> {
  const dataset =
    options.dataset ?? (await prepareDataset({ name: row.dataset, group: row.group as DatasetGroup }, { scratch: options.scratch, quick: false, syntheticSize: row.group === 'synthetic' ? row.width : undefined }));
  const input = path.resolve(REPO, row.input);
  const lp = existsSync(input) ? input : dataset.lp;
  const output = path.join(path.resolve(options.scratch), 'rerun', `${row.dataset}-${row.config}`);
  const args = ['encode', path.relative(REPO, lp), '-o', output, '--force', '--json', ...row.options.split(/\s+/).filter(Boolean)];
  const stdout = await runCli(args);
  const json = JSON.parse(stdout.trim().split('\n').pop()!) as { bytes: number };
  const score = await scoreDataset(await loadDataset(output), dataset.heldOut, false);
  await fs.rm(output, { recursive: true, force: true });
  const deltaPsnr = score.psnr - row.psnr;
  return { command: `npx rti ${args.map((a) => (a === output ? 'DIR' : a)).join(' ')}`, psnr: score.psnr, bytes: json.bytes, deltaPsnr, deltaBytes: json.bytes - row.bytes, ok: Math.abs(deltaPsnr) <= RERUN_TOLERANCE_DB };
}

const signed = (v: number): string => (Math.abs(v) < 5e-4 ? '0.000' : `${v > 0 ? '+' : ''}${v.toFixed(3)}`);

async function main(): Promise<void> {
  const args = process.argv.slice(2);
  const csvIndex = args.indexOf('--csv');
  const csv = csvIndex >= 0 ? args.splice(csvIndex, 2)[1] : path.join(REPO, 'docs/bench/results.csv');
  const n = Number(args[0]);
  const rows = parseCsv(await fs.readFile(csv, 'utf8'));
  if (!Number.isInteger(n) || n < 1 || n > rows.length) throw new Error(`Expected a row number from 1 to ${rows.length} but received "${args[0] ?? ''}"`);
  const row = rows[n - 1];
  console.log(`row ${n}: ${row.dataset} ${row.config} (${row.options}): ${row.psnr.toFixed(3)} dB, ${row.bytes} bytes`);
  const r = await rerunRow(row, { scratch: path.join(REPO, '.tmp/bench-runs') });
  console.log(`re-run: ${r.command}`);
  console.log(`        ${r.psnr.toFixed(3)} dB (Δ ${signed(r.deltaPsnr)} dB), ${r.bytes} bytes (Δ ${r.deltaBytes})`);
  console.log(r.ok ? `ok: within ${RERUN_TOLERANCE_DB} dB` : `FAILED: PSNR differs by more than ${RERUN_TOLERANCE_DB} dB`);
  if (!r.ok) process.exitCode = 1;
}

if (process.argv[1] && path.resolve(process.argv[1]) === fileURLToPath(import.meta.url)) {
  main().catch((e: Error) => {
    console.error(`error: ${e.message}`);
    process.exit(1);
  });
}
