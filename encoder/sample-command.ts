/**
 * `rti sample` (the README's `npm start`): render the synthetic capture, encode it with
 * each basis, score each on fresh lights from the ground truth, and show the results
 * side by side in the viewer (served on localhost with --serve).
 */
import { promises as fs } from 'node:fs';
import path from 'node:path';
import { createRandom, createSyntheticScene, renderSyntheticImage } from '../core/synthetic.ts';
import { normalizeLight, type Vec3 } from '../core/lights.ts';
import { renderImage, toBytes } from '../core/render.ts';
import { psnr } from '../core/metrics.ts';
import { encodeStack, type EncodeResult } from './encode.ts';
import { loadDataset } from './evaluate.ts';
import { writeSampleCapture } from './sample.ts';
import type { BasisName } from './options.ts';

export const SAMPLE_SCENE = { width: 256, height: 256, seed: 1 };

/** Fresh random lights (not in the capture) between 20° and 90° elevation. */
export function randomLights(count: number, seed: number): Vec3[] {
  const random = createRandom(seed);
  return Array.from({ length: count }, () => {
    const z = Math.sin(((20 + 70 * random()) * Math.PI) / 180);
    const phi = 2 * Math.PI * random();
    const r = Math.sqrt(1 - z * z);
    return normalizeLight(r * Math.cos(phi), r * Math.sin(phi), z);
  });
}

export async function runSample(options: { output: string; serve: boolean; port?: number }): Promise<void> {
  const root = path.resolve(options.output);
  const captureDir = path.join(root, 'capture');
  process.stdout.write(`rendering the synthetic capture (${SAMPLE_SCENE.width}×${SAMPLE_SCENE.height}, 48 lights) into ${captureDir}\n`);
  await fs.rm(captureDir, { recursive: true, force: true });
  const { lp } = await writeSampleCapture(captureDir, { ...SAMPLE_SCENE, lights: 48 });
  const scene = createSyntheticScene(SAMPLE_SCENE);
  const testLights = randomLights(8, 99);
  const truths = testLights.map((l) => renderSyntheticImage(scene, l));
  const configs: { name: string; basis: BasisName; planes?: number }[] = [
    { name: 'pca', basis: 'pca' },
    { name: 'hsh', basis: 'hsh', planes: 27 },
    { name: 'ptm', basis: 'ptm' },
    { name: 'lptm', basis: 'lptm' },
  ];
  const results: { name: string; result: EncodeResult; heldOut: number }[] = [];
  for (const c of configs) {
    // each basis as named (the basis guard could swap a ptm for hsh on other lights)
    const result = await encodeStack({ input: lp, output: path.join(root, c.name), basis: c.basis, planes: c.planes, force: true, exactBasis: true });
    const dataset = await loadDataset(result.output);
    const heldOut =
      testLights.reduce((s, l, i) => s + psnr(toBytes(renderImage(dataset.model, dataset.planes, l)), truths[i]), 0) / testLights.length;
    results.push({ name: c.name, result, heldOut });
  }
  process.stdout.write('\nbasis  planes  bytes/px  fit dB  unseen-light dB  seconds\n');
  for (const r of results)
    process.stdout.write(
      `${r.name.padEnd(6)} ${String(r.result.planes).padStart(6)}  ${r.result.bpp.toFixed(3).padStart(8)}  ${r.result.fitPsnr.toFixed(2).padStart(6)}  ${r.heldOut.toFixed(2).padStart(15)}  ${r.result.seconds.toFixed(2).padStart(7)}\n`,
    );
  let gallery: string | null = null;
  try {
    const publish = await import('./publish.ts');
    if (typeof publish.writeGallery === 'function') {
      await publish.writeGallery(root, results.map((r) => ({ name: r.name, dir: r.result.output })));
      gallery = path.join(root, 'index.html');
    }
  } catch (e) {
    process.stderr.write(`warning: could not write the viewer page (${(e as Error).message})\n`);
  }
  if (gallery) process.stdout.write(`\nviewer page: ${gallery}\n`);
  if (options.serve && gallery) {
    const { serveFolder } = await import('./serve.ts');
    const url = await serveFolder(root, options.port ?? 8080);
    process.stdout.write(`serving ${root} at ${url} (Ctrl-C to stop)\n`);
  }
}
