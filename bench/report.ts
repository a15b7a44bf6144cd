/** docs/bench/README.md, written by the benchmark from its own results. */
import { promises as fs } from 'node:fs';
import path from 'node:path';
import { RELIGHT_REFERENCE } from './relight-reference.ts';
import { aggregateByConfig, mean, paretoFront, type AggregateRow, type ResultRow } from './results.ts';
import { chartFileName } from './figures.ts';
import type { BenchDataset } from './datasets.ts';
import type { MemorySource } from './measure.ts';
import type { RerunResult } from './rerun.ts';
import { RERUN_TOLERANCE_DB } from './rerun.ts';

export interface ErrorMapEntry {
  dataset: string;
  kind: 'best' | 'worst';
  config: string;
  psnr: number;
  meanAbsError: number;
  /** Relative to the README. */
  file: string;
}

export interface RunSummary {
  quick: boolean;
  date: string;
  machine: string;
  totalSeconds: number;
  encodeSeconds: number;
  renderSeconds: number;
  renderError: string | null;
  memorySource: MemorySource;
  datasets: BenchDataset[];
  configs: string[];
  defaultConfig: string;
  errorMaps: ErrorMapEntry[];
  verify: { row: number; config: string; dataset: string; result: RerunResult } | null;
  notices: string[];
}

const f = (v: number | null | undefined, d = 2): string => (v === null || v === undefined || !Number.isFinite(v) ? '–' : v.toFixed(d));
const code = (s: string): string => `\`${s}\``;

/** Our smallest configuration that beats `psnr` with fewer bytes per pixel than `bpp` (any size when bpp is null). */
export function smallestBeating(rows: readonly ResultRow[], psnr: number, bpp: number | null): ResultRow | null {
  const wins = rows.filter((r) => r.psnr > psnr && (bpp === null || r.bpp < bpp)).sort((a, b) => a.bpp - b.bpp);
  return wins[0] ?? null;
}

function bestAtMost(rows: readonly ResultRow[], bpp: number): ResultRow | null {
  const within = rows.filter((r) => r.bpp <= bpp);
  return within.length ? within.reduce((a, b) => (b.psnr > a.psnr ? b : a)) : null;
}

function relightSection(rows: readonly ResultRow[], datasets: readonly BenchDataset[]): string[] {
  const lines: string[] = [];
  const real = datasets.filter((d) => d.group === 'realrti' && RELIGHT_REFERENCE[d.name]);
  if (real.length > 0) {
    lines.push(
      '### realrti: against RELIGHT',
      '',
      "RELIGHT's figures are taken as given (RELIGHT is not installed here; same protocol: every fifth light held out). \"Ours, fewest bytes beating it\" is our smallest configuration with a higher held-out PSNR than RELIGHT's best at fewer bytes per pixel; RELIGHT's default (rbf, 9 planes, q95) has no published size, so only its PSNR is compared.",
      '',
      '| item | RELIGHT best | ours, fewest bytes beating it | options | ours at ≤ RELIGHT\'s bpp, best PSNR | RELIGHT default | ours, fewest bytes beating the default |',
      '| --- | --- | --- | --- | --- | --- | --- |',
    );
    let wins = 0;
    for (const d of real) {
      const ref = RELIGHT_REFERENCE[d.name];
      const own = rows.filter((r) => r.dataset === d.name);
      const win = smallestBeating(own, ref.bestPsnr, ref.bestBpp);
      if (win) wins++;
      const best = bestAtMost(own, ref.bestBpp!);
      const def = smallestBeating(own, ref.defaultPsnr, null);
      lines.push(
        `| ${d.name} | ${ref.bestPsnr} dB at ${ref.bestBpp} B/px | ${win ? `**${win.config}**: ${f(win.psnr)} dB at ${f(win.bpp, 3)} B/px (${f((100 * win.bpp) / ref.bestBpp!, 0)} % of RELIGHT's bytes)` : '**none** of our configurations'} | ${win ? code(win.options) : '–'} | ${best ? `${best.config}: ${f(best.psnr)} dB at ${f(best.bpp, 3)} B/px` : '–'} | ${ref.defaultPsnr} dB | ${def ? `${def.config}: ${f(def.psnr)} dB at ${f(def.bpp, 3)} B/px` : 'none'} |`,
      );
    }
    lines.push('', wins === real.length ? `On all ${real.length} items a configuration of ours beats RELIGHT's best held-out PSNR with fewer bytes.` : `On ${wins} of ${real.length} items a configuration of ours beats RELIGHT's best held-out PSNR with fewer bytes; on the other ${real.length - wins} none of the configurations benchmarked does.`, '');
  }
  const synth = datasets.filter((d) => d.group === 'synthrti' && RELIGHT_REFERENCE[d.name]);
  if (synth.length > 0) {
    lines.push(
      '### synthrti: against RELIGHT',
      '',
      "RELIGHT's best per set is published without its size (its best configurations span 3.2–7.2 B/px over the sets), so the fair comparison is our best at ≤ 3.2 B/px: fewer bytes than any of RELIGHT's best.",
      '',
      '| set | RELIGHT best (3.2–7.2 B/px) | ours, best at ≤ 3.2 B/px | ours, best overall | RELIGHT default | ours, fewest bytes beating the default |',
      '| --- | --- | --- | --- | --- | --- |',
    );
    for (const d of synth) {
      const ref = RELIGHT_REFERENCE[d.name];
      const own = rows.filter((r) => r.dataset === d.name);
      const low = bestAtMost(own, ref.bestBppRange![0]);
      const top = own.reduce((a, b) => (b.psnr > a.psnr ? b : a));
      const def = smallestBeating(own, ref.defaultPsnr, null);
      const mark = (r: ResultRow | null): string => (r ? `${r.config}: ${f(r.psnr)} dB at ${f(r.bpp, 3)} B/px${r.psnr > ref.bestPsnr ? ' (beats it)' : ''}` : '–');
      lines.push(`| ${d.name} | ${ref.bestPsnr} dB | ${mark(low)} | ${mark(top)} | ${ref.defaultPsnr} dB | ${def ? `${def.config}: ${f(def.psnr)} dB at ${f(def.bpp, 3)} B/px` : 'none'} |`);
    }
    lines.push('');
  }
  return lines;
}

function paretoTables(rows: readonly ResultRow[], datasets: readonly BenchDataset[]): string[] {
  const lines: string[] = ['## Pareto-best configurations per dataset (PSNR vs bytes per pixel)', '', 'Each table lists the configurations that no other configuration beats on both size and held-out PSNR, smallest first.', ''];
  for (const d of datasets) {
    const own = rows.filter((r) => r.dataset === d.name);
    const ref = RELIGHT_REFERENCE[d.name];
    lines.push(`### ${d.name}`, '', `${own[0].width}×${own[0].height}, ${own[0].lights} training lights; held out: ${d.protocol}.${ref ? ` RELIGHT: best ${ref.bestPsnr} dB at ${ref.bestBpp ?? `${ref.bestBppRange!.join('–')} (per-set size not given)`} B/px, default ${ref.defaultPsnr} dB (size not given).` : ''}`, '');
    lines.push('| config | PSNR dB | SSIM | B/px | bytes | encode s (× decode) | render × | options |', '| --- | --- | --- | --- | --- | --- | --- | --- |');
    for (const r of paretoFront(own)) {
      const beats = ref && ref.bestBpp !== null && r.psnr > ref.bestPsnr && r.bpp < ref.bestBpp ? ' ★' : '';
      lines.push(`| ${r.config}${beats} | ${f(r.psnr)} | ${f(r.ssim, 4)} | ${f(r.bpp, 3)} | ${r.bytes} | ${f(r.encode_s, 1)} (×${f(r.encode_ratio, 1)}) | ${f(r.render_ratio)} | ${code(r.options)} |`);
    }
    if (ref && ref.bestBpp !== null) lines.push('', "★ beats RELIGHT's best held-out PSNR with fewer bytes.");
    lines.push('');
  }
  return lines;
}

function findings(rows: readonly ResultRow[], agg: AggregateRow[], summary: RunSummary): string[] {
  const out: string[] = [];
  const byId = new Map(agg.map((a) => [a.config, a]));
  const n = new Set(rows.map((r) => r.dataset)).size;
  const front = paretoFront(agg);
  if (front.length) out.push(`- Averaged over the ${n} datasets, the Pareto-best configurations from small to large are ${front.map((a) => `${a.config} (${f(a.psnr)} dB, ${f(a.bpp, 2)} B/px)`).join(', ')}.`);
  const q85 = ['ptm18-q85', 'lptm9-q85', 'hsh12-q85', 'hsh27-q85', 'hsh48-q85', 'pca9-r12-q85', 'pca18-r12-q85', 'pca27-r12-q85'].map((id) => byId.get(id)).filter((a): a is AggregateRow => Boolean(a));
  if (q85.length > 1) out.push(`- Bases at JPEG quality 85 (mean PSNR / mean B/px): ${q85.map((a) => `${a.config} ${f(a.psnr)} dB / ${f(a.bpp, 2)}`).join('; ')}.`);
  const pair = (a: string, b: string, what: string): void => {
    const x = byId.get(a);
    const y = byId.get(b);
    if (x && y) out.push(`- ${what}: ${b} vs ${a} changes the mean PSNR by ${f(y.psnr - x.psnr)} dB and the mean size by ${f((100 * (y.bpp - x.bpp)) / x.bpp, 0)} %.`);
  };
  pair('pca9-r12-q85', 'pca9-r12-q85-lin', 'Linear fitting (`--linear`), pca');
  pair('ptm18-q85', 'ptm18-q85-lin', 'Linear fitting (`--linear`), ptm');
  const res = ['pca9-r8-q85', 'pca9-r12-q85', 'pca9-r16-q85'].map((id) => byId.get(id));
  if (res.every(Boolean)) out.push(`- pca light-grid resolution 8 / 12 / 16 (9 planes, q85): ${res.map((a) => f(a!.psnr)).join(' / ')} dB, encode ${res.map((a) => f(a!.encode_s, 1)).join(' / ')} s.`);
  const qs = ['pca9-r12-q75', 'pca9-r12-q85', 'pca9-r12-q95'].map((id) => byId.get(id));
  if (qs.every(Boolean)) out.push(`- JPEG quality 75 / 85 / 95 (pca 9 planes): ${qs.map((a) => f(a!.psnr)).join(' / ')} dB at ${qs.map((a) => f(a!.bpp, 2)).join(' / ')} B/px.`);
  const byBasis = (b: string): AggregateRow[] => agg.filter((a) => a.series === b);
  const enc = ['ptm', 'lptm', 'hsh', 'pca'].map((b) => [b, byBasis(b)] as const).filter(([, l]) => l.length);
  if (enc.length) out.push(`- Encode time as a multiple of decoding the input: ${enc.map(([b, l]) => `${b} ×${f(Math.min(...l.map((a) => a.encode_ratio)), 1)}–${f(Math.max(...l.map((a) => a.encode_ratio)), 1)}`).join(', ')}; peak memory up to ${f(Math.max(...rows.map((r) => r.peak_rss_mb)), 0)} MB.`);
  const renders = agg.filter((a) => a.render_ratio !== null);
  if (renders.length) {
    const lo = renders.reduce((a, b) => (b.render_ratio! < a.render_ratio! ? b : a));
    const hi = renders.reduce((a, b) => (b.render_ratio! > a.render_ratio! ? b : a));
    out.push(`- Render cost ranges from ×${f(lo.render_ratio)} (${lo.config}) to ×${f(hi.render_ratio)} (${hi.config}) of the one-texture shader; it grows with the number of plane files, not with the basis alone.`);
  }
  const d = byId.get(summary.defaultConfig);
  if (d) out.push(`- The encoder's current default (${summary.defaultConfig}, read from encoder/options.ts) averages ${f(d.psnr)} dB at ${f(d.bpp, 2)} B/px${front.some((a) => a.config === d.config) ? ', on the averaged Pareto front' : ', not on the averaged Pareto front'}.`);
  return out;
}

/** The encoder's held-out estimate against the PSNR measured on the held-out photos (issue #6). */
function estimateSection(rows: readonly ResultRow[], datasets: readonly BenchDataset[], defaultConfig: string): string[] {
  const with_ = rows.filter((r) => r.estimated_psnr !== null && r.estimated_psnr !== undefined && Number.isFinite(r.estimated_psnr));
  if (with_.length === 0) return [];
  const lines = [
    '## Is the estimate honest? (estimated − measured held-out PSNR)',
    '',
    "For every run, the encoder's own estimate of the held-out PSNR (encoder/estimate.ts: cross-validation over the training lights on 12 image tiles, through fit, 8-bit storage and JPEG: the estimate behind the colour-profile choice; `--basis auto` uses 24 tiles) against the PSNR measured on the held-out photos at full resolution. Positive = optimistic.",
    '',
    '| dataset | runs | mean difference dB | mean absolute dB | worst dB | default config: estimated / measured |',
    '| --- | --- | --- | --- | --- | --- |',
  ];
  for (const d of datasets) {
    const own = with_.filter((r) => r.dataset === d.name);
    if (own.length === 0) continue;
    const diff = own.map((r) => r.estimated_psnr! - r.psnr);
    const worst = diff.reduce((a, b) => (Math.abs(b) > Math.abs(a) ? b : a), 0);
    const def = own.find((r) => r.config === defaultConfig);
    lines.push(`| ${d.name} | ${own.length} | ${f(mean(diff))} | ${f(mean(diff.map(Math.abs)))} | ${f(worst)} | ${def ? `${f(def.estimated_psnr!)} / ${f(def.psnr)}` : '–'} |`);
  }
  const all = with_.map((r) => r.estimated_psnr! - r.psnr);
  lines.push('', `Over all ${with_.length} runs: mean difference ${f(mean(all))} dB, mean absolute ${f(mean(all.map(Math.abs)))} dB. The estimate averages a few left-out training lights; where a capture's held-out photos are easier or harder than its typical light (realrti item3 and item5: inconsistent first photos) it is off by the difference, whatever the configuration — which is why the same offset runs through all of a dataset's rows.`, '');
  return lines;
}

export async function writeReadme(file: string, rows: readonly ResultRow[], summary: RunSummary): Promise<void> {
  const agg = aggregateByConfig(rows);
  const dir = path.dirname(file);
  const exists = async (name: string): Promise<boolean> => fs.access(path.join(dir, name)).then(() => true, () => false);
  const L: string[] = [
    '# Benchmark: which representation, at what cost',
    '',
    `Written by \`npm run bench${summary.quick ? ':quick' : ''}\` (bench/run.ts) on ${summary.date}; do not edit by hand. ${summary.quick ? '**Quick mode**: a subset of datasets and configurations.' : ''}`,
    '',
    `Machine: ${summary.machine}, shared with other work, so times are indicative. Wall time ${f(summary.totalSeconds / 60, 1)} min (encoding and scoring ${f(summary.encodeSeconds / 60, 1)} min, browser render cost ${f(summary.renderSeconds / 60, 1)} min). ${rows.length} runs over ${summary.datasets.length} datasets and ${summary.configs.length} configurations (${[...new Set(summary.datasets.map((d) => d.group))].map((g) => `${g}: ${new Set(rows.filter((r) => r.group === g).map((r) => r.config)).size} configurations each`).join(', ')}). Raw data: [results.csv](results.csv).`,
    '',
  ];
  if (summary.notices.length) L.push(...summary.notices.map((n) => `> note: ${n}`), '');
  L.push('## What the results show', '', ...findings(rows, agg, summary), '');
  L.push(...relightSection(rows, summary.datasets));
  L.push('## Charts', '');
  for (const [name, caption] of [
    ['rd-average.svg', 'Rate–distortion, mean over all datasets'],
    ['rd-average-realrti.svg', 'Rate–distortion, mean over the realrti items, with RELIGHT'],
    ['psnr-vs-encode.svg', 'PSNR vs encode time (ratio to the decode floor)'],
    ['psnr-vs-render.svg', 'PSNR vs render cost in the browser'],
  ] as const)
    if (await exists(name)) L.push(`![${caption}](${name})`, '');
  if (!(await exists('psnr-vs-render.svg'))) L.push(`(No render-cost chart: ${summary.renderError ? `the browser measurement failed: ${summary.renderError}` : 'run without --no-render to measure it'}.)`, '');
  L.push('Per dataset (lines join the Pareto-best points of each basis; RELIGHT best is a point, or a bar over its published size range; RELIGHT default a dashed line, since its size is not published):', '');
  for (const d of summary.datasets) L.push(`![${d.name}](${chartFileName(d.name)})`);
  L.push('');
  L.push('## Mean over datasets, per configuration', '', '| config | PSNR dB | SSIM | B/px | encode s | encode × decode | peak RSS MB | render × | options |', '| --- | --- | --- | --- | --- | --- | --- | --- | --- |');
  for (const a of agg) L.push(`| ${a.config}${a.config === summary.defaultConfig ? ' (default)' : ''} | ${f(a.psnr)} | ${f(a.ssim, 4)} | ${f(a.bpp, 3)} | ${f(a.encode_s, 1)} | ${f(a.encode_ratio, 1)} | ${f(a.peak_rss_mb, 0)} | ${f(a.render_ratio)} | ${code(a.options)} |`);
  L.push('');
  L.push(...estimateSection(rows, summary.datasets, summary.defaultConfig));
  L.push(...paretoTables(rows, summary.datasets));
  L.push('## Error maps', '', 'Best and worst configuration of each dataset by held-out PSNR: per-pixel absolute error of the CPU reference rendering against the held-out photo, in 8-bit display units, averaged over the held-out lights and the channels, ×4, inferno colours (black 0, white ≥ 64).', '', '| dataset | best | worst |', '| --- | --- | --- |');
  for (const d of summary.datasets) {
    const b = summary.errorMaps.find((e) => e.dataset === d.name && e.kind === 'best');
    const w = summary.errorMaps.find((e) => e.dataset === d.name && e.kind === 'worst');
    const cell = (e?: ErrorMapEntry): string => (e ? `${e.config}, ${f(e.psnr)} dB, mean abs error ${f(e.meanAbsError)}<br>![${e.config}](${e.file})` : '–');
    L.push(`| ${d.name} | ${cell(b)} | ${cell(w)} |`);
  }
  L.push('');
  L.push(
    '## Method',
    '',
    '- **Datasets.** ' + summary.datasets.map((d) => `${d.name}: ${d.protocol}`).join('; ') + '. realrti training light files are the original dirs.lp rows minus the held-out ones, lines copied verbatim, next to links to the photos (scratch folder `.tmp/bench-runs/`), so the CLI can encode exactly what the bench encoded.',
    '- **Accuracy.** Each dataset is decoded from its JPEG planes and rendered at the held-out lights with the CPU reference renderer (core/render.ts via encoder/evaluate.ts `scoreDataset`); PSNR and SSIM on 8-bit display values, averaged over the held-out lights. `fit_psnr` is the encoder\'s own PSNR at the training lights.',
    '- **Size.** `bytes`: info.json plus the plane JPEGs; `bpp`: bytes per image pixel.',
    '- **Encode time.** `encode_s` is encodeStack\'s own total (reading, decoding, fitting, projecting, writing, its fit check); `decode_s` is the decode floor: decoding the same training images with sharp (decodeCapture, 2 at a time) in the same process, timed right before and right after the encode, the faster of the two; `encode_ratio` = encode_s / decode_s.',
    `- **Peak memory.** \`peak_rss_mb\`: ${summary.memorySource === 'VmHWM' ? "the process's resident-set high-water mark (Linux VmHWM) over the encode alone: reset through /proc/self/clear_refs after a garbage collection right before the encode, read right after; it includes the bench's own baseline (the held-out photos are not loaded yet) and the encoder's worker threads." : 'process.resourceUsage().maxRSS, the lifetime peak of the bench process (/proc/self/clear_refs was not writable), so it only grows from row to row.'}`,
    '- **Render cost.** bench/render-bench.ts `measureRenderCost`: frame time of a light change in the viewer at 1024×1024 (Chromium, SwiftShader), as a ratio to a one-texture trivial shader drawn in the same page, and the bytes downloaded before the first image on a throttled link. It depends on the number and type of plane files, not on the content, so it is measured once per (basis, planes) on one dataset (`render_measured_on`, the first realrti item when present) and reused for the other rows; `bytes_to_first_image` of the other rows is the measured figure with the reference\'s info.json and plane_0.jpg sizes replaced by the row\'s own (the viewer fetches plane_0 first and shows the first image from it). Software rendering on a shared CPU: ratios are indicative.',
    '- **Reproducing a row.** `options` holds the exact `rti encode` options and `input` the light file: `npx rti encode <input> -o DIR <options>`. `npx tsx bench/rerun.ts <row#>` (row 1 = first data row of results.csv) does that through the real CLI (`node bin/rti.mjs encode … --json`), scores the result independently and reports the PSNR difference (it fails above ' + `${RERUN_TOLERANCE_DB} dB; encoding is deterministic, so it should be 0).` + (summary.verify ? ` In this run, row ${summary.verify.row} (${summary.verify.dataset} ${summary.verify.config}) re-ran with Δ PSNR ${f(Math.abs(summary.verify.result.deltaPsnr) < 5e-4 ? 0 : summary.verify.result.deltaPsnr, 3)} dB and Δ bytes ${summary.verify.result.deltaBytes}: ${summary.verify.result.ok ? 'ok' : '**failed**'}.` : ''),
    `- **Grid.** ${summary.configs.map(code).join(', ')}${summary.quick ? '' : ' (synthrti, with 5 sets of 20 test lights, gets a subset to keep the full bench near 25 minutes: see the per-dataset tables; the mean over all datasets uses only the configurations run on all of them)'}. Every option is passed explicitly (ids: basis and planes, \`-rN\` pca grid side, \`-qN\` JPEG quality, \`-lin\` linear fit); the encoder's current default is ${code(summary.defaultConfig)}.`,
    '- **Commands.** `npm run bench` (full grid; run `npm run build` first or let it build the viewer), `npm run bench:quick` (realrti item1 and item9, one synthrti set, the synthetic scene, 5 configurations). Options: `--out DIR`, `--quick`, `--no-render` (skip the browser), `--no-verify`, `--datasets item1,synthrti,…`, `--configs pca9-r12-q85,…`, `--synthetic-size N`.',
    '',
    '## Columns of results.csv',
    '',
    'dataset, group (synthetic | realrti | synthrti), config (id), series (chart series), basis, planes, quality, resolution (pca), profile (sRGB = display values, RGB = `--linear`), width, height, lights (fitted), held_out, bytes, bpp, psnr, ssim, fit_psnr, encode_s, decode_s, encode_ratio, peak_rss_mb, render_ratio, render_frame_ms, render_baseline_ms, bytes_to_first_image, render_measured_on, input, options, estimated_psnr (the encoder\'s cross-validated estimate of psnr).',
    '',
  );
  await fs.writeFile(file, L.join('\n'));
}
