/** The benchmark's SVG charts, from the result rows. */
import { promises as fs } from 'node:fs';
import path from 'node:path';
import { renderChart, type ChartPoint, type ReferenceMark } from './charts.ts';
import { RELIGHT_REFERENCE } from './relight-reference.ts';
import { aggregateByConfig, mean, type ResultRow } from './results.ts';
import type { BenchDataset } from './datasets.ts';

/** RELIGHT's marks for one dataset: the best as a point (or a bpp range), the default as a line (its size is not published). */
export function relightMarks(dataset: string): ReferenceMark[] {
  const ref = RELIGHT_REFERENCE[dataset];
  if (!ref) return [];
  const best: ReferenceMark =
    ref.bestBpp !== null
      ? { series: 'RELIGHT best', psnr: ref.bestPsnr, x: ref.bestBpp, label: `RELIGHT best ${ref.bestPsnr} dB` }
      : { series: 'RELIGHT best', psnr: ref.bestPsnr, range: ref.bestBppRange, label: `RELIGHT best ${ref.bestPsnr} dB (somewhere in ${ref.bestBppRange!.join('–')} B/px)` };
  return [best, { series: 'RELIGHT default', psnr: ref.defaultPsnr, label: `RELIGHT default (rbf 9, q95) ${ref.defaultPsnr} dB, size not published` }];
}

export function chartFileName(dataset: string): string {
  return `rd-${dataset}.svg`;
}

/** Write every chart into `out`; returns the paths. */
export async function writeCharts(rows: readonly ResultRow[], datasets: readonly BenchDataset[], out: string): Promise<string[]> {
  const files: string[] = [];
  const write = async (name: string, svg: string): Promise<void> => {
    const file = path.join(out, name);
    await fs.writeFile(file, svg);
    files.push(file);
  };
  for (const d of datasets) {
    const own = rows.filter((r) => r.dataset === d.name);
    const points: ChartPoint[] = own.map((r) => ({ series: r.series, config: r.config, x: r.bpp, y: r.psnr }));
    await write(
      chartFileName(d.name),
      await renderChart({ title: `${d.name}: PSNR vs size`, subtitle: `${own[0].width}×${own[0].height}, ${own[0].held_out} held-out lights; lines join each basis' Pareto-best points`, xTitle: 'bytes per pixel', points, references: relightMarks(d.name) }),
    );
  }
  const all = aggregateByConfig(rows);
  const n = new Set(rows.map((r) => r.dataset)).size;
  if (all.length > 0) {
    await write(
      'rd-average.svg',
      await renderChart({ title: `PSNR vs size, mean over ${n} datasets`, subtitle: 'each point: one configuration, PSNR and bytes per pixel averaged over the datasets', xTitle: 'mean bytes per pixel', points: all.map((a) => ({ series: a.series, config: a.config, x: a.bpp, y: a.psnr })) }),
    );
    await write(
      'psnr-vs-encode.svg',
      await renderChart({ title: `PSNR vs encode time, mean over ${n} datasets`, subtitle: 'encode time as a multiple of the time to decode the same input images (log scale)', xTitle: 'encode time / decode time', xLog: true, points: all.map((a) => ({ series: a.series, config: a.config, x: a.encode_ratio, y: a.psnr })) }),
    );
    const rendered = all.filter((a) => a.render_ratio !== null);
    if (rendered.length > 0)
      await write(
        'psnr-vs-render.svg',
        await renderChart({ title: `PSNR vs render cost, mean over ${n} datasets`, subtitle: 'frame time of a light change at 1024×1024 as a multiple of a one-texture shader (SwiftShader)', xTitle: 'render cost (frame time / one-texture frame time)', points: rendered.map((a) => ({ series: a.series, config: a.config, x: a.render_ratio!, y: a.psnr })) }),
      );
  }
  const real = rows.filter((r) => r.group === 'realrti');
  const realItems = [...new Set(real.map((r) => r.dataset))];
  const realAgg = aggregateByConfig(real);
  if (realAgg.length > 0) {
    const refs = realItems.map((i) => RELIGHT_REFERENCE[i]).filter(Boolean);
    const bestPsnr = mean(refs.map((r) => r.bestPsnr));
    const bestBpp = mean(refs.map((r) => r.bestBpp!));
    const defaultPsnr = mean(refs.map((r) => r.defaultPsnr));
    await write(
      'rd-average-realrti.svg',
      await renderChart({
        title: `realrti: PSNR vs size, mean over ${realItems.length} items`,
        subtitle: realItems.join(', '),
        xTitle: 'mean bytes per pixel',
        points: realAgg.map((a) => ({ series: a.series, config: a.config, x: a.bpp, y: a.psnr })),
        references: [
          { series: 'RELIGHT best', psnr: bestPsnr, x: bestBpp, label: `RELIGHT best (mean) ${bestPsnr.toFixed(1)} dB` },
          { series: 'RELIGHT default', psnr: defaultPsnr, label: `RELIGHT default (mean) ${defaultPsnr.toFixed(1)} dB, size not published` },
        ],
      }),
    );
  }
  return files;
}
