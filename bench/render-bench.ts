/**
 * Render benchmark (`npx tsx bench/render-bench.ts [datasetDir…]`):
 * - frame time of a light change at 1024×1024 under SwiftShader, as a ratio to a page
 *   drawing one plane texture with a trivial shader (viewer/shaders/blit.frag.glsl), both
 *   measured side by side in one browser, frames interleaved, each frame synchronised
 *   with a 1-pixel readPixels;
 * - bytes downloaded before the first image appears (Resource Timing transfer sizes of
 *   everything that finished before the viewer's `firstimage` event, page and bundle
 *   included), on a throttled 10 Mbit/s, 20 ms link so the order of downloads matters.
 * Prints the numbers and writes docs/bench/render.csv.
 */
import { mkdirSync, writeFileSync, existsSync } from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';
import { ensureViewerBundle } from '../encoder/publish.ts';
import { startStaticServer } from '../tests/e2e/support/server.ts';

const REPO = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '..');
const ARGS = ['--no-sandbox', '--disable-gpu', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--disable-background-networking', '--disable-component-update', '--disable-sync', '--no-first-run'];
const SIZE = 1024;
const FRAMES = 30;

export interface RenderCost {
  /** frameMs / baselineMs. */
  renderRatio: number;
  /** Mean time of one light change + frame, relighting shader, 1024×1024. */
  frameMs: number;
  /** Mean time of one frame of the one-texture trivial shader, 1024×1024. */
  baselineMs: number;
  /** Bytes downloaded (page, bundle, info.json, planes…) before the first image is shown. */
  bytesToFirstImage: number;
}

const BENCH_PAGE = `<!doctype html><html><head><meta charset="utf-8"></head><body style="margin:0">
<script type="module">
  import { RtiRenderer, loadModel, loadPlane, resolveDatasetUrl } from '/viewer/rti-viewer.js';
  window.runBench = async (frames, size) => {
    const folder = resolveDatasetUrl('/data/');
    const model = await loadModel(folder);
    const bitmaps = await Promise.all(Array.from({ length: model.planeFiles }, (_, j) => loadPlane(folder, model.info, j)));
    const make = (baseline) => {
      const canvas = document.createElement('canvas');
      canvas.style.cssText = 'width:' + size + 'px;height:' + size + 'px';
      document.body.append(canvas);
      const r = new RtiRenderer(model, { canvas, baseline });
      r.setSize(size, size, 1);
      bitmaps.forEach((b, j) => r.setPlane(j, b));
      r.render(); r.finish(); r.render(); r.finish(); // upload, compile, warm up
      return r;
    };
    const relight = make(false);
    const baseline = make(true);
    let tr = 0, tb = 0;
    for (let i = 0; i < frames; i++) {
      const a = (i * 2.399) % (2 * Math.PI), r = 0.2 + 0.6 * ((i * 0.618) % 1);
      const light = [r * Math.cos(a), r * Math.sin(a), Math.sqrt(1 - r * r)];
      let t = performance.now();
      relight.setLight(light); relight.render(); relight.finish();
      tr += performance.now() - t;
      t = performance.now();
      baseline.setLight(light); baseline.render(); baseline.finish();
      tb += performance.now() - t;
    }
    return { frameMs: tr / frames, baselineMs: tb / frames };
  };
</script></body></html>`;

const FIRST_IMAGE_PAGE = `<!doctype html><html><head><meta charset="utf-8">
<script type="module" src="/viewer/rti-viewer.js"></script></head><body style="margin:0">
<rti-viewer src="/data/" style="width:512px;height:512px"></rti-viewer>
<script>
  window.firstImage = new Promise((resolve) => document.querySelector('rti-viewer').addEventListener('firstimage', (e) => {
    const now = performance.now();
    const nav = performance.getEntriesByType('navigation')[0];
    let bytes = nav ? nav.transferSize : 0;
    for (const r of performance.getEntriesByType('resource')) if (r.responseEnd <= now) bytes += r.transferSize;
    resolve({ bytes, planes: e.detail.planes, total: e.detail.total, ms: now });
  }, { once: true }));
</script></body></html>`;

/**
 * Measure the viewer's render cost and first-image bytes for one dataset folder.
 *
 * @example
 * const { renderRatio, bytesToFirstImage } = await measureRenderCost('out/sample/ptm');
 */
export async function measureRenderCost(datasetDir: string): Promise<RenderCost> {
  if (!existsSync(path.join(datasetDir, 'info.json'))) throw new Error(`${datasetDir} has no info.json`);
  const dist = await ensureViewerBundle();
  const pages = path.join(REPO, '.tmp/bench');
  mkdirSync(pages, { recursive: true });
  writeFileSync(path.join(pages, 'bench.html'), BENCH_PAGE);
  writeFileSync(path.join(pages, 'first.html'), FIRST_IMAGE_PAGE);
  const server = await startStaticServer({ '/viewer/': dist, '/data/': datasetDir, '/': pages });
  const browser = await chromium.launch({ executablePath: process.env.CHROMIUM_PATH ?? '/usr/bin/chromium', args: ARGS, headless: true });
  try {
    const page = await browser.newPage({ viewport: { width: SIZE * 2 + 20, height: SIZE + 20 } });
    await page.goto(`${server.url}/bench.html`);
    await page.waitForFunction(() => 'runBench' in window);
    const timing = await page.evaluate(([f, s]) => (window as unknown as { runBench(f: number, s: number): Promise<{ frameMs: number; baselineMs: number }> }).runBench(f, s), [FRAMES, SIZE] as const);
    await page.close();

    const context = await browser.newContext();
    const first = await context.newPage();
    const cdp = await context.newCDPSession(first);
    await cdp.send('Network.enable');
    await cdp.send('Network.emulateNetworkConditions', { offline: false, latency: 20, downloadThroughput: 10e6 / 8, uploadThroughput: 10e6 / 8 });
    await first.goto(`${server.url}/first.html`);
    const result = await first.evaluate(() => (window as unknown as { firstImage: Promise<{ bytes: number; planes: number; total: number }> }).firstImage);
    await context.close();
    return { renderRatio: timing.frameMs / timing.baselineMs, frameMs: timing.frameMs, baselineMs: timing.baselineMs, bytesToFirstImage: result.bytes };
  } finally {
    await browser.close();
    await server.close();
  }
}

async function main(): Promise<void> {
  const args = process.argv.slice(2);
  const samples = path.join(REPO, '../shared/data/relight-samples');
  const dirs = args.length > 0 ? args : ['ptm', 'hsh', 'rbf27', 'bilinear18'].map((n) => path.join(samples, n)).filter((d) => existsSync(d));
  if (dirs.length === 0) {
    console.log('no dataset: pass dataset folders, or provide ../shared/data/relight-samples');
    return;
  }
  const rows = ['dataset,frame_ms,baseline_ms,render_ratio,bytes_to_first_image,total_dataset_bytes'];
  for (const dir of dirs) {
    const cost = await measureRenderCost(dir);
    const { readdirSync, statSync } = await import('node:fs');
    const total = readdirSync(dir).filter((f) => /^(info\.json|materials\.bin|plane_\d+\.(jpg|png))$/.test(f)).reduce((s, f) => s + statSync(path.join(dir, f)).size, 0);
    const name = path.basename(dir);
    console.log(`${name.padEnd(12)} frame ${cost.frameMs.toFixed(1)} ms  baseline ${cost.baselineMs.toFixed(1)} ms  ratio ${cost.renderRatio.toFixed(2)}  bytes to first image ${cost.bytesToFirstImage} (dataset ${total})`);
    rows.push([name, cost.frameMs.toFixed(2), cost.baselineMs.toFixed(2), cost.renderRatio.toFixed(3), cost.bytesToFirstImage, total].join(','));
  }
  mkdirSync(path.join(REPO, 'docs/bench'), { recursive: true });
  writeFileSync(path.join(REPO, 'docs/bench/render.csv'), rows.join('\n') + '\n');
  console.log('wrote docs/bench/render.csv');
}

if (process.argv[1] && path.resolve(process.argv[1]) === fileURLToPath(import.meta.url)) await main();
