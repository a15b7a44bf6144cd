/** The benchmark's result rows: CSV columns, writing and reading, Pareto fronts. */

export interface ResultRow {
  dataset: string;
  group: string;
  config: string;
  series: string;
  basis: string;
  planes: number;
  quality: number;
  /** pca grid side; null for the other bases. */
  resolution: number | null;
  profile: string;
  width: number;
  height: number;
  /** Lights the encoder fitted. */
  lights: number;
  held_out: number;
  bytes: number;
  bpp: number;
  psnr: number;
  ssim: number;
  fit_psnr: number;
  encode_s: number;
  decode_s: number;
  encode_ratio: number;
  peak_rss_mb: number;
  /** Null where the browser measurement was skipped or failed. */
  render_ratio: number | null;
  render_frame_ms: number | null;
  render_baseline_ms: number | null;
  bytes_to_first_image: number | null;
  /** Dataset on which the render cost of this (type, planes) was measured. */
  render_measured_on: string;
  /** Training light file, relative to the repository root. */
  input: string;
  /** `rti encode` options that reproduce the row. */
  options: string;
  /** The encoder's cross-validated estimate of psnr (tiles, folds over the training lights); null where it could not be made. */
  estimated_psnr: number | null;
}

export const COLUMNS: (keyof ResultRow)[] = [
  'dataset', 'group', 'config', 'series', 'basis', 'planes', 'quality', 'resolution', 'profile', 'width', 'height', 'lights', 'held_out',
  'bytes', 'bpp', 'psnr', 'ssim', 'fit_psnr', 'encode_s', 'decode_s', 'encode_ratio', 'peak_rss_mb',
  'render_ratio', 'render_frame_ms', 'render_baseline_ms', 'bytes_to_first_image', 'render_measured_on', 'input', 'options', 'estimated_psnr',
];

const TEXT_COLUMNS = new Set<keyof ResultRow>(['dataset', 'group', 'config', 'series', 'basis', 'profile', 'render_measured_on', 'input', 'options']);

const DECIMALS: Partial<Record<keyof ResultRow, number>> = {
  bpp: 4, psnr: 3, ssim: 5, fit_psnr: 3, estimated_psnr: 3, encode_s: 3, decode_s: 3, encode_ratio: 2, peak_rss_mb: 1, render_ratio: 3, render_frame_ms: 2, render_baseline_ms: 2,
};

function formatCell(key: keyof ResultRow, value: unknown): string {
  if (value === null || value === undefined) return '';
  if (typeof value === 'number') return DECIMALS[key] !== undefined ? value.toFixed(DECIMALS[key]) : String(value);
  const s = String(value);
  return /[",\n]/.test(s) ? `"${s.replace(/"/g, '""')}"` : s;
}

export function toCsv(rows: readonly ResultRow[]): string {
  return [COLUMNS.join(','), ...rows.map((r) => COLUMNS.map((k) => formatCell(k, r[k])).join(','))].join('\n') + '\n';
}

/** Split one CSV line (RFC 4180 quoting). */
export function splitCsvLine(line: string): string[] {
  const out: string[] = [];
  let cell = '';
  let quoted = false;
  for (let i = 0; i < line.length; i++) {
    const ch = line[i];
    if (quoted) {
      if (ch === '"' && line[i + 1] === '"') (cell += '"'), i++;
      else if (ch === '"') quoted = false;
      else cell += ch;
    } else if (ch === '"') quoted = true;
    else if (ch === ',') out.push(cell), (cell = '');
    else cell += ch;
  }
  out.push(cell);
  return out;
}

export function parseCsv(text: string): ResultRow[] {
  const lines = text.split(/\r?\n/).filter((l) => l.length > 0);
  const header = splitCsvLine(lines[0]) as (keyof ResultRow)[];
  return lines.slice(1).map((line) => {
    const cells = splitCsvLine(line);
    const row: Record<string, unknown> = {};
    header.forEach((k, i) => {
      const v = cells[i] ?? '';
      row[k] = TEXT_COLUMNS.has(k) ? v : v === '' ? null : Number(v);
    });
    return row as unknown as ResultRow;
  });
}

/** Rows on the PSNR-vs-bpp Pareto front (nothing else is both smaller and at least as good), by bpp. */
export function paretoFront<T extends { bpp: number; psnr: number }>(rows: readonly T[]): T[] {
  const sorted = [...rows].sort((a, b) => a.bpp - b.bpp || b.psnr - a.psnr);
  const front: T[] = [];
  let best = -Infinity;
  for (const r of sorted) {
    if (r.psnr > best) {
      front.push(r);
      best = r.psnr;
    }
  }
  return front;
}

export function mean(values: readonly number[]): number {
  return values.reduce((s, v) => s + v, 0) / values.length;
}

export interface AggregateRow {
  config: string;
  series: string;
  options: string;
  datasets: number;
  bpp: number;
  psnr: number;
  ssim: number;
  encode_s: number;
  encode_ratio: number;
  peak_rss_mb: number;
  render_ratio: number | null;
}

/** Mean of each configuration over the datasets, keeping configurations run on all of them. */
export function aggregateByConfig(rows: readonly ResultRow[]): AggregateRow[] {
  const datasets = new Set(rows.map((r) => r.dataset)).size;
  const byConfig = new Map<string, ResultRow[]>();
  for (const r of rows) byConfig.set(r.config, [...(byConfig.get(r.config) ?? []), r]);
  return [...byConfig.values()]
    .filter((list) => list.length === datasets)
    .map((list) => ({
      config: list[0].config,
      series: list[0].series,
      options: list[0].options,
      datasets,
      bpp: mean(list.map((r) => r.bpp)),
      psnr: mean(list.map((r) => r.psnr)),
      ssim: mean(list.map((r) => r.ssim)),
      encode_s: mean(list.map((r) => r.encode_s)),
      encode_ratio: mean(list.map((r) => r.encode_ratio)),
      peak_rss_mb: Math.max(...list.map((r) => r.peak_rss_mb)),
      render_ratio: list[0].render_ratio,
    }))
    .sort((a, b) => a.bpp - b.bpp);
}
