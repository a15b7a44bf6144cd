/**
 * Does a JPEG quality per plane file pay (issue #6, bit allocation)? On the real captures
 * (every fifth light held out), each basis is encoded at uniform qualities and with
 * decreasing per-file schedules (plane_0.jpg higher, the rest lower, `fileQualities`), all
 * through encodeStack, and each schedule's bytes are compared with what the uniform
 * curve needs for the same held-out PSNR (its Pareto front, interpolated in log bytes).
 *
 *   npx tsx bench/file-qualities.ts [--items item1,item3] [--configs pca:9,pca:18] [--out docs/bench]
 *
 * Writes file-qualities.csv and file-qualities.md under --out.
 */
import { promises as fs } from 'node:fs';
import path from 'node:path';
import { encodeStack } from '../encoder/encode.ts';
import { argValue, REALRTI, ROOT } from './args.ts';
import { holdOutSplit, loadDataset, scoreDataset } from '../encoder/evaluate.ts';
import type { BasisName } from '../encoder/options.ts';

const get = argValue;
const DATA = REALRTI;
const SCRATCH = path.join(ROOT, '.tmp', 'bench-file-qualities');
const UNIFORM = [20, 30, 40, 50, 55, 60, 65, 70, 75, 80, 84, 88, 91, 94, 96, 98];
const SCHEDULES = [
  [75, 65],
  [90, 80],
  [92, 87, 82],
];

interface Point {
  item: string;
  config: string;
  qualities: number[];
  uniform: boolean;
  bytes: number;
  psnr: number;
}

/** Bytes the uniform Pareto front needs for a PSNR (null outside its range). */
function bytesAt(uniform: Point[], psnr: number): number | null {
  const front: Point[] = [];
  for (const p of [...uniform].sort((a, b) => a.bytes - b.bytes)) if (!front.length || p.psnr > front[front.length - 1].psnr) front.push(p);
  if (front.length < 2 || psnr < front[0].psnr || psnr > front[front.length - 1].psnr) return null;
  for (let i = 1; i < front.length; i++)
    if (psnr <= front[i].psnr) {
      const t = (psnr - front[i - 1].psnr) / (front[i].psnr - front[i - 1].psnr);
      return Math.exp(Math.log(front[i - 1].bytes) * (1 - t) + Math.log(front[i].bytes) * t);
    }
  return null;
}

async function main(): Promise<void> {
  const items = get('items', 'item1,item3,item5,item7,item9,item11').split(',');
  const configs = get('configs', 'pca:9,pca:18').split(',').map((c) => {
    const [basis, planes] = c.split(':');
    return { basis: basis as BasisName, planes: Number(planes) };
  });
  const outDir = path.resolve(ROOT, get('out', 'docs/bench'));
  const points: Point[] = [];
  for (const item of items) {
    const lp = path.join(DATA, item, 'dirs.lp');
    const split = await holdOutSplit(lp);
    for (const c of configs) {
      const config = `${c.basis}${c.planes}`;
      for (const qualities of [...UNIFORM.map((q) => [q]), ...SCHEDULES]) {
        const dir = path.join(SCRATCH, `${item}-${config}-${qualities.join('_')}`);
        const r = await encodeStack({
          input: lp,
          output: dir,
          force: true,
          skipMissing: true,
          exclude: split.exclude,
          basis: c.basis,
          planes: c.planes,
          colorProfile: 'sRGB',
          ...(qualities.length === 1 ? { quality: qualities[0] } : { fileQualities: qualities }),
        });
        const score = await scoreDataset(await loadDataset(dir), split.heldOut, false);
        points.push({ item, config, qualities, uniform: qualities.length === 1, bytes: r.bytes, psnr: score.psnr });
        console.log(`${item} ${config} q${qualities.join('/')}: ${score.psnr.toFixed(2)} dB, ${r.bytes} bytes`);
      }
    }
  }
  const rows = points.map((p) => {
    const uniform = points.filter((u) => u.uniform && u.item === p.item && u.config === p.config);
    const matched = p.uniform ? null : bytesAt(uniform, p.psnr);
    return { ...p, saving: matched === null ? null : 1 - p.bytes / matched };
  });
  const csv = ['item,config,qualities,bytes,psnr,saving_vs_uniform', ...rows.map((r) => `${r.item},${r.config},${r.qualities.join('/')},${r.bytes},${r.psnr.toFixed(3)},${r.saving === null ? '' : r.saving.toFixed(4)}`)].join('\n') + '\n';
  await fs.writeFile(path.join(outDir, 'file-qualities.csv'), csv);
  const md = [
    '# JPEG quality per plane file',
    '',
    `Written by \`npx tsx bench/file-qualities.ts\` on ${new Date().toISOString().slice(0, 10)}; raw data [file-qualities.csv](file-qualities.csv). realrti, every fifth light held out, display-value fitting. Each schedule's bytes against what the same basis at uniform quality (${UNIFORM.join(', ')}) needs for the same held-out PSNR (Pareto front, interpolated in log bytes); positive = fewer bytes; blank = outside the uniform curve's range.`,
    '',
    `| config | schedule | ${items.join(' | ')} | mean |`,
    `| --- | --- | ${items.map(() => '---').join(' | ')} | --- |`,
  ];
  for (const c of configs) {
    const config = `${c.basis}${c.planes}`;
    for (const s of SCHEDULES) {
      const cells = items.map((item) => rows.find((r) => r.item === item && r.config === config && r.qualities.join('/') === s.join('/'))?.saving ?? null);
      const known = cells.filter((v): v is number => v !== null);
      md.push(`| ${config} | ${s.join('/')} | ${cells.map((v) => (v === null ? '' : `${(100 * v).toFixed(1)} %`)).join(' | ')} | ${known.length ? `${((100 * known.reduce((a, b) => a + b, 0)) / known.length).toFixed(1)} %` : ''} |`);
    }
  }
  md.push('');
  await fs.writeFile(path.join(outDir, 'file-qualities.md'), md.join('\n'));
  console.log(`wrote ${path.relative(ROOT, path.join(outDir, 'file-qualities.md'))}`);
}

await main();
