import { mkdtempSync, readFileSync, readdirSync, rmSync } from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { afterAll, describe, expect, it } from 'vitest';
import { runBench } from '../bench/run.ts';
import { parseCsv, splitCsvLine, paretoFront } from '../bench/results.ts';
import { configId, configOptions, parseConfigId } from '../bench/grid.ts';

const REQUIRED = ['dataset', 'basis', 'planes', 'quality', 'bytes', 'bpp', 'psnr', 'ssim', 'encode_s', 'encode_ratio', 'render_ratio', 'options'];
const NUMERIC = ['planes', 'quality', 'bytes', 'bpp', 'psnr', 'ssim', 'encode_s', 'decode_s', 'encode_ratio', 'peak_rss_mb', 'fit_psnr', 'estimated_psnr'];

describe('configuration ids', () => {
  it('round-trip and map to rti encode options', () => {
    for (const id of ['pca9-r12-q85', 'pca27-r8-q95-lin', 'ptm18-q85', 'hsh48-q75', 'lptm9-q85-lin']) expect(configId(parseConfigId(id))).toBe(id);
    expect(configOptions(parseConfigId('pca9-r12-q85-lin'))).toBe('--basis pca --planes 9 --quality 85 --resolution 12 --linear');
    expect(configOptions(parseConfigId('hsh27-q95'))).toBe('--basis hsh --planes 27 --quality 95 --srgb');
    expect(() => parseConfigId('pca9-q85')).toThrow(/resolution/);
  });

  it('finds the Pareto front smallest first', () => {
    const front = paretoFront([{ bpp: 1, psnr: 30 }, { bpp: 2, psnr: 29 }, { bpp: 3, psnr: 33 }, { bpp: 0.5, psnr: 25 }]);
    expect(front.map((p) => p.bpp)).toEqual([0.5, 1, 3]);
  });
});

describe('tiny bench', () => {
  const out = mkdtempSync(path.join(os.tmpdir(), 'rti-bench-'));
  afterAll(() => rmSync(out, { recursive: true, force: true }));

  it('writes a well-formed results.csv, SVG charts, error maps and README', async () => {
    const { rows, summary } = await runBench({
      out,
      scratch: path.join(out, 'scratch'),
      datasets: 'synthetic',
      syntheticSize: 64,
      configs: ['ptm18-q85', 'hsh12-q75-lin'],
      render: false,
      verify: true, // re-runs row 1 through the real CLI
      log: () => {},
    });
    expect(rows).toHaveLength(2);
    expect(summary.verify?.result.ok).toBe(true);
    expect(Math.abs(summary.verify!.result.deltaPsnr)).toBeLessThan(0.3);

    const text = readFileSync(path.join(out, 'results.csv'), 'utf8');
    const lines = text.trim().split('\n');
    const header = splitCsvLine(lines[0]);
    for (const c of REQUIRED) expect(header).toContain(c);
    expect(lines).toHaveLength(3);
    for (const line of lines.slice(1)) expect(splitCsvLine(line)).toHaveLength(header.length);
    for (const row of parseCsv(text)) {
      for (const c of NUMERIC) expect(Number.isFinite(row[c as keyof typeof row]), `${c} = ${row[c as keyof typeof row]}`).toBe(true);
      expect(row.options.length).toBeGreaterThan(0);
      expect(row.options).toMatch(/^--basis \w+ --planes \d+ --quality \d+/);
      expect(row.psnr).toBeGreaterThan(15);
      expect(row.ssim).toBeGreaterThan(0);
      expect(row.ssim).toBeLessThanOrEqual(1);
      expect(row.render_ratio).toBeNull(); // --no-render
      // the encoder's estimate is of the same scene and configuration: near the measured PSNR
      expect(Math.abs(row.estimated_psnr! - row.psnr)).toBeLessThan(4);
    }
    expect(parseCsv(text)[1].options).toContain('--linear');

    const svgs = readdirSync(out).filter((f) => f.endsWith('.svg'));
    expect(svgs).toEqual(expect.arrayContaining(['rd-synthetic.svg', 'rd-average.svg', 'psnr-vs-encode.svg']));
    for (const f of svgs) expect(readFileSync(path.join(out, f), 'utf8')).toMatch(/^<svg[^>]*xmlns="http:\/\/www.w3.org\/2000\/svg"/);
    const errors = readdirSync(path.join(out, 'errors'));
    expect(errors.sort()).toEqual(['synthetic-best.png', 'synthetic-worst.png']);
    expect(readFileSync(path.join(out, 'errors', errors[0])).subarray(1, 4).toString()).toBe('PNG');
    const readme = readFileSync(path.join(out, 'README.md'), 'utf8');
    expect(readme).toContain('rd-average.svg');
    expect(readme).toContain('bench/rerun.ts');
    expect(readme).toContain('Is the estimate honest?');
  }, 30_000);
});
