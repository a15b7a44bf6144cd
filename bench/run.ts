/**
 * The benchmark (`npm run bench`, `npm run bench:quick`): encode every dataset found with
 * a grid of configurations, score each on held-out lights, measure size, encode time
 * against the decode floor, peak memory and the viewer's render cost, and write
 * results.csv, SVG charts, error maps and README.md.
 *
 * Usage: npx tsx bench/run.ts [--out DIR] [--quick] [--no-render] [--no-verify]
 *          [--datasets item1,synthrti,…] [--configs pca9-r12-q85,…] [--synthetic-size N]
 */
import { existsSync, promises as fs } from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { parseArgs } from 'node:util';
import { benchGrid, configId, configSeries, defaultConfig, parseConfigId, configOptions, type BenchConfig } from './grid.ts';
import { listDatasets, prepareDataset, REPO, type BenchDataset } from './datasets.ts';
import { measureRun, writeErrorMap, type MemorySource } from './measure.ts';
import { toCsv, type ResultRow } from './results.ts';
import { writeCharts } from './figures.ts';
import { writeReadme, type ErrorMapEntry, type RunSummary } from './report.ts';
import { rerunRow, type RerunResult } from './rerun.ts';

export interface BenchOptions {
  /** Output folder for results.csv, charts, errors/ and README.md (default docs/bench). */
  out?: string;
  quick?: boolean;
  /** Measure the viewer's render cost in Chromium (default true). */
  render?: boolean;
  /** Re-run one row through the CLI at the end (default true). */
  verify?: boolean;
  /** Comma-separated dataset names or groups (synthetic, realrti, synthrti). */
  datasets?: string;
  /** Configuration ids replacing the grid, e.g. ['pca9-r12-q85', 'ptm18-q85']. */
  configs?: string[];
  syntheticSize?: number;
  /** Scratch folder for encoded datasets (default .tmp/bench-runs). */
  scratch?: string;
  log?: (line: string) => void;
}

export interface BenchOutput {
  rows: ResultRow[];
  files: string[];
  summary: RunSummary;
}

function renderKey(row: { basis: string; planes: number }): string {
  return `${row.basis}${row.planes}`;
}

/** Run the benchmark; returns the rows and the files written. */
export async function runBench(options: BenchOptions = {}): Promise<BenchOutput> {
  const started = performance.now();
  const log = options.log ?? ((line: string) => process.stdout.write(line + '\n'));
  const out = path.resolve(options.out ?? path.join(REPO, 'docs/bench'));
  const scratch = path.resolve(options.scratch ?? path.join(REPO, '.tmp/bench-runs'));
  const quick = options.quick ?? false;
  const notices: string[] = [];
  const notice = (m: string): void => {
    notices.push(m);
    log(`note: ${m}`);
  };
  const gridFor = (group?: string): BenchConfig[] => (options.configs?.length ? options.configs.map(parseConfigId) : benchGrid(quick, group));
  const configs = [...new Map([...gridFor(), ...gridFor('synthrti')].map((c) => [configId(c), c])).values()];
  const selected = listDatasets({ quick, filter: options.datasets, onNotice: notice });
  if (selected.length === 0) throw new Error(`no dataset matches --datasets ${options.datasets}`);
  log(`bench: ${selected.length} datasets, ${configs.length} configurations (${quick ? 'quick' : 'full'}), scratch ${path.relative(REPO, scratch) || scratch}`);

  const rows: ResultRow[] = [];
  const runDirs = new Map<ResultRow, string>();
  const firstPlaneBytes = new Map<ResultRow, number>();
  const prepared: BenchDataset[] = [];
  let memorySource: MemorySource = 'VmHWM';
  const encodeStarted = performance.now();
  for (const d of selected) {
    const t0 = performance.now();
    const dataset = await prepareDataset(d, { scratch, quick, syntheticSize: options.syntheticSize, onNotice: notice });
    prepared.push(dataset);
    for (const config of gridFor(dataset.group)) {
      const id = configId(config);
      const dir = path.join(scratch, 'runs', dataset.name, id);
      const m = await measureRun(dataset, config, dir);
      memorySource = m.memorySource;
      const input = path.relative(REPO, dataset.lp);
      const row: ResultRow = {
        dataset: dataset.name,
        group: dataset.group,
        config: id,
        series: configSeries(config),
        basis: config.basis,
        planes: config.planes,
        quality: config.quality,
        resolution: config.basis === 'pca' ? config.resolution! : null,
        profile: config.profile,
        width: m.result.width,
        height: m.result.height,
        lights: m.result.lights,
        held_out: dataset.heldOut.length,
        bytes: m.result.bytes,
        bpp: m.result.bpp,
        psnr: m.score.psnr,
        ssim: m.score.ssim,
        fit_psnr: m.result.fitPsnr,
        encode_s: m.result.seconds,
        decode_s: m.decodeSeconds,
        encode_ratio: m.result.seconds / m.decodeSeconds,
        peak_rss_mb: m.peakRssMb,
        render_ratio: null,
        render_frame_ms: null,
        render_baseline_ms: null,
        bytes_to_first_image: null,
        render_measured_on: '',
        input: input.startsWith('../..') ? dataset.lp : input,
        options: configOptions(config),
        estimated_psnr: m.estimatedPsnr,
      };
      rows.push(row);
      runDirs.set(row, dir);
      firstPlaneBytes.set(row, m.firstPlaneBytes);
      log(
        `${dataset.name.padEnd(24)} ${id.padEnd(18)} ${row.psnr.toFixed(2).padStart(6)} dB  ssim ${row.ssim.toFixed(4)}  ${row.bpp.toFixed(3).padStart(6)} B/px  encode ${row.encode_s.toFixed(1).padStart(5)} s (×${row.encode_ratio.toFixed(1)} decode)  ${row.peak_rss_mb.toFixed(0)} MB`,
      );
    }
    log(`${dataset.name}: ${((performance.now() - t0) / 1000).toFixed(0)} s`);
  }
  const encodeSeconds = (performance.now() - encodeStarted) / 1000;

  // render cost depends on the plane files' type and count, not on the content: measure it
  // once per (basis, planes), on the first realrti item when there is one, and reuse it
  let renderSeconds = 0;
  let renderError: string | null = null;
  if (options.render ?? true) {
    const t0 = performance.now();
    try {
      const { measureRenderCost } = await import('./render-bench.ts');
      const preferred = (r: ResultRow): number => (r.group === 'realrti' ? 0 : r.group === 'synthrti' ? 1 : 2) * 10 + (r.quality === 85 ? 0 : 1) + (r.profile === 'sRGB' ? 0 : 2) + (r.resolution === null || r.resolution === 12 ? 0 : 4);
      for (const key of [...new Set(rows.map(renderKey))]) {
        const candidates = rows.filter((r) => renderKey(r) === key);
        const ref = candidates.reduce((a, b) => (preferred(b) < preferred(a) ? b : a));
        const cost = await measureRenderCost(runDirs.get(ref)!);
        log(`render ${key.padEnd(6)} on ${ref.dataset}/${ref.config}: frame ${cost.frameMs.toFixed(1)} ms, baseline ${cost.baselineMs.toFixed(1)} ms, ratio ${cost.renderRatio.toFixed(2)}, first image after ${cost.bytesToFirstImage} bytes`);
        for (const r of candidates) {
          r.render_ratio = cost.renderRatio;
          r.render_frame_ms = cost.frameMs;
          r.render_baseline_ms = cost.baselineMs;
          // the page, bundle and requests are the same; only info.json and plane_0 differ
          r.bytes_to_first_image = cost.bytesToFirstImage - firstPlaneBytes.get(ref)! + firstPlaneBytes.get(r)!;
          r.render_measured_on = `${ref.dataset}/${ref.config}`;
        }
      }
    } catch (e) {
      renderError = (e as Error).message.split('\n')[0];
      notice(`render cost not measured: ${renderError}`);
    }
    renderSeconds = (performance.now() - t0) / 1000;
  }

  await fs.mkdir(path.join(out, 'errors'), { recursive: true });
  for (const old of await fs.readdir(path.join(out, 'errors'))) if (old.endsWith('.png')) await fs.rm(path.join(out, 'errors', old));
  const errorMaps: ErrorMapEntry[] = [];
  for (const dataset of prepared) {
    const own = rows.filter((r) => r.dataset === dataset.name);
    const best = own.reduce((a, b) => (b.psnr > a.psnr ? b : a));
    const worst = own.reduce((a, b) => (b.psnr < a.psnr ? b : a));
    for (const [kind, row] of [['best', best], ['worst', worst]] as const) {
      const file = path.join(out, 'errors', `${dataset.name}-${kind}.png`);
      const meanAbsError = await writeErrorMap(runDirs.get(row)!, dataset, file);
      errorMaps.push({ dataset: dataset.name, kind, config: row.config, psnr: row.psnr, meanAbsError, file: path.relative(out, file) });
    }
  }

  let verify: { row: number; config: string; dataset: string; result: RerunResult } | null = null;
  if (options.verify ?? true) {
    // a mid-grid pca row of the first real capture (or the first row)
    const index = Math.max(0, rows.findIndex((r) => r.group === 'realrti' && r.basis === 'pca'));
    const row = rows[index];
    const result = await rerunRow(row, { scratch, dataset: prepared.find((d) => d.name === row.dataset) });
    verify = { row: index + 1, config: row.config, dataset: row.dataset, result };
    log(`re-run check, row ${index + 1} (${row.dataset} ${row.config}): Δ ${result.deltaPsnr.toFixed(3)} dB, Δ ${result.deltaBytes} bytes — ${result.ok ? 'ok' : 'FAILED'}`);
  }

  const files: string[] = [];
  const csv = path.join(out, 'results.csv');
  await fs.writeFile(csv, toCsv(rows));
  files.push(csv);
  files.push(...(await writeCharts(rows, prepared, out)));
  const summary: RunSummary = {
    quick,
    date: new Date().toISOString().slice(0, 16).replace('T', ' ') + ' UTC',
    machine: `${os.cpus().length} × ${os.cpus()[0]?.model ?? 'CPU'}, ${(os.totalmem() / 2 ** 30).toFixed(0)} GiB, Node ${process.version}`,
    totalSeconds: (performance.now() - started) / 1000,
    encodeSeconds,
    renderSeconds,
    renderError,
    memorySource,
    datasets: prepared,
    configs: configs.map(configId),
    defaultConfig: configId(defaultConfig()),
    errorMaps,
    verify,
    notices,
  };
  summary.totalSeconds = (performance.now() - started) / 1000;
  const readme = path.join(out, 'README.md');
  await writeReadme(readme, rows, summary);
  files.push(readme, ...errorMaps.map((e) => path.join(out, e.file)));
  log(`wrote ${files.length} files into ${path.relative(REPO, out) || out} in ${summary.totalSeconds.toFixed(0)} s`);
  return { rows, files, summary };
}

async function main(): Promise<void> {
  const { values } = parseArgs({
    options: {
      out: { type: 'string' },
      quick: { type: 'boolean' },
      'no-render': { type: 'boolean' },
      'no-verify': { type: 'boolean' },
      datasets: { type: 'string' },
      configs: { type: 'string' },
      'synthetic-size': { type: 'string' },
      scratch: { type: 'string' },
    },
  });
  if (!existsSync(path.join(REPO, '../shared/data'))) console.log(`note: ${path.join(REPO, '../shared/data')} is absent: only the built-in synthetic scene is benchmarked`);
  await runBench({
    out: values.out,
    quick: values.quick,
    render: !values['no-render'],
    verify: !values['no-verify'],
    datasets: values.datasets,
    configs: values.configs?.split(',').filter(Boolean),
    syntheticSize: values['synthetic-size'] ? Number(values['synthetic-size']) : undefined,
    scratch: values.scratch,
  });
}

if (process.argv[1] && path.resolve(process.argv[1]) === fileURLToPath(import.meta.url)) {
  main().catch((e: Error) => {
    console.error(`error: ${e.message}`);
    process.exit(1);
  });
}
