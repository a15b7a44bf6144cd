/**
 * Benchmark charts: vega-lite specs compiled to vega and rendered to SVG headlessly
 * (`new vega.View(vega.parse(spec), { renderer: 'none' }).toSVG()`).
 */
import * as vega from 'vega';
import * as vl from 'vega-lite';
import { paretoFront } from './results.ts';

export const SERIES = ['ptm', 'ptm linear', 'lptm', 'hsh', 'hsh linear', 'pca', 'pca linear', 'RELIGHT best', 'RELIGHT default'];
const COLORS = ['#1f77b4', '#9ecae1', '#17becf', '#2ca02c', '#98df8a', '#d62728', '#ff9896', '#000000', '#7f7f7f'];
const SHAPES = ['circle', 'circle', 'square', 'triangle-up', 'triangle-up', 'diamond', 'diamond', 'cross', 'stroke'];

export interface ChartPoint {
  series: string;
  config: string;
  x: number;
  y: number;
}

export interface ReferenceMark {
  series: 'RELIGHT best' | 'RELIGHT default';
  psnr: number;
  /** A point at this x, */
  x?: number;
  /** or a horizontal segment over this x range, or (neither) a line across the chart. */
  range?: [number, number];
  label: string;
}

export interface ChartSpec {
  title: string;
  subtitle?: string;
  xTitle: string;
  xLog?: boolean;
  points: ChartPoint[];
  references?: ReferenceMark[];
}

function colorEncoding(used: string[]): Record<string, unknown> {
  const domain = SERIES.filter((s) => used.includes(s));
  return { field: 'series', type: 'nominal', title: null, scale: { domain, range: domain.map((s) => COLORS[SERIES.indexOf(s)]) } };
}

/** Build the vega-lite spec: our points, a line along each series' Pareto front, RELIGHT's marks. */
export function buildSpec(chart: ChartSpec): vl.TopLevelSpec {
  const refs = chart.references ?? [];
  const used = [...new Set([...chart.points.map((p) => p.series), ...refs.map((r) => r.series)])];
  const color = colorEncoding(used);
  const shapeDomain = SERIES.filter((s) => used.includes(s));
  const shape = { field: 'series', type: 'nominal', title: null, scale: { domain: shapeDomain, range: shapeDomain.map((s) => SHAPES[SERIES.indexOf(s)]) } };
  const fronts = [...new Set(chart.points.map((p) => p.series))].flatMap((s) =>
    paretoFront(chart.points.filter((p) => p.series === s).map((p) => ({ ...p, bpp: p.x, psnr: p.y }))).map((p, i) => ({ series: p.series, x: p.x, y: p.y, order: i })),
  );
  const xs = [...chart.points.map((p) => p.x), ...refs.flatMap((r) => (r.x !== undefined ? [r.x] : r.range ?? []))];
  const ys = [...chart.points.map((p) => p.y), ...refs.map((r) => r.psnr)];
  const pad = (lo: number, hi: number): [number, number] => [Math.floor(lo - 0.5), Math.ceil(hi + 0.5)];
  const x = { field: 'x', type: 'quantitative', title: chart.xTitle, scale: chart.xLog ? { type: 'log', nice: false, domain: [Math.min(...xs) / 1.2, Math.max(...xs) * 1.2] } : { zero: true, nice: true } };
  const y = { field: 'y', type: 'quantitative', title: 'held-out PSNR (dB)', scale: { zero: false, domain: pad(Math.min(...ys), Math.max(...ys)) } };
  const layers: unknown[] = [
    { data: { values: fronts }, mark: { type: 'line', strokeWidth: 1.5, opacity: 0.8 }, encoding: { x, y, color, detail: { field: 'series' }, order: { field: 'order' } } },
    { data: { values: chart.points }, mark: { type: 'point', filled: true, size: 45, opacity: 0.85 }, encoding: { x, y, color, shape, tooltip: [{ field: 'config' }, { field: 'x' }, { field: 'y' }] } },
  ];
  const pointRefs = refs.filter((r) => r.x !== undefined).map((r) => ({ series: r.series, x: r.x, y: r.psnr, label: r.label }));
  if (pointRefs.length)
    layers.push(
      { data: { values: pointRefs }, mark: { type: 'point', size: 120, strokeWidth: 2 }, encoding: { x, y, color, shape } },
      { data: { values: pointRefs }, mark: { type: 'text', dx: -10, dy: -8, align: 'right', fontSize: 10 }, encoding: { x, y, text: { field: 'label' } } },
    );
  const rangeRefs = refs.filter((r) => r.range).map((r) => ({ series: r.series, x: r.range![0], x2: r.range![1], y: r.psnr, label: r.label }));
  if (rangeRefs.length)
    layers.push(
      { data: { values: rangeRefs }, mark: { type: 'rule', strokeWidth: 3 }, encoding: { x, x2: { field: 'x2' }, y, color } },
      { data: { values: rangeRefs }, mark: { type: 'text', dy: -8, align: 'left', fontSize: 10 }, encoding: { x, y, text: { field: 'label' } } },
    );
  const lineRefs = refs.filter((r) => r.x === undefined && !r.range).map((r) => ({ series: r.series, y: r.psnr, label: r.label }));
  if (lineRefs.length)
    layers.push(
      { data: { values: lineRefs }, mark: { type: 'rule', strokeDash: [5, 4], strokeWidth: 1.5 }, encoding: { y, color } },
      { data: { values: lineRefs }, mark: { type: 'text', align: 'right', dy: -6, fontSize: 10, x: 'width' }, encoding: { y, text: { field: 'label' } } },
    );
  return {
    $schema: 'https://vega.github.io/schema/vega-lite/v6.json',
    title: chart.subtitle ? { text: chart.title, subtitle: chart.subtitle } : chart.title,
    width: 560,
    height: 340,
    layer: layers,
    config: { font: 'sans-serif', legend: { orient: 'right' } },
  } as vl.TopLevelSpec;
}

export async function renderChart(chart: ChartSpec): Promise<string> {
  const spec = vl.compile(buildSpec(chart)).spec;
  const view = new vega.View(vega.parse(spec), { renderer: 'none' });
  const svg = await view.toSVG();
  view.finalize();
  return svg;
}
