/**
 * The extrapolation guard in the browser: at grazing lights, the horizon and degenerate
 * lights (zero length, below the horizon) the WebGL render matches core's CPU reference
 * (which applies core/stability.ts's guard), so the viewer shows the guarded, finite image.
 * Tolerance as render.spec.ts (8-bit units): mean ≤ 0.5, max ≤ 3.
 */
import { join } from 'node:path';
import type { Vec3 } from '../../core/lights.ts';
import { compareWithReference, GENERATED_DIR, loadReference, SAMPLE_NAMES, samplesAvailable, SAMPLES_DIR, SYNTHETIC_FITS } from './support/datasets.ts';
import { expect, openViewers, snapshotPng, test, waitReady } from './support/fixtures.ts';

const MEAN_TOLERANCE = 0.5;
const MAX_TOLERANCE = 3;

const LIGHTS: Vec3[] = [
  [1, 0, 0],
  [-0.6, -0.8, 0],
  [0.3, 0.95, 0.05],
  [0.85, 0.45, 0.27],
  [-0.5, 0.8, 0.33],
  [0, 0, 0],
  [0.7, 0.2, -0.3],
];

const cases = [
  ...SAMPLE_NAMES.map((name) => ({ name, url: `/samples/${name}/`, dir: join(SAMPLES_DIR, name), sample: true })),
  ...SYNTHETIC_FITS.slice(0, 2).map((f) => ({ name: f.name, url: `/gen/${f.name}/`, dir: join(GENERATED_DIR, f.name), sample: false })),
];

for (const c of cases) {
  test(`guards grazing and degenerate lights on ${c.name} like the CPU reference`, async ({ page, server }, testInfo) => {
    if (c.sample && !samplesAvailable()) {
      console.log(`SKIPPED ${c.name}: ../shared/data/relight-samples not found`);
      test.skip(true, '../shared/data/relight-samples not found');
    }
    const reference = await loadReference(c.dir);
    await openViewers(page, server, [c.url]);
    expect(await waitReady(page)).toBeNull();
    const lines: string[] = [];
    for (const light of LIGHTS) {
      await page.evaluate((l) => (document.querySelector('rti-viewer') as unknown as { setLight(x: number, y: number, z: number): void }).setLight(l[0], l[1], l[2]), light);
      const d = await compareWithReference(await snapshotPng(page), reference, light);
      lines.push(`${c.name} light (${light.map((v) => v.toFixed(2)).join(', ')}): mean ${d.mean.toFixed(4)}/255 max ${d.max}/255`);
      expect.soft(d.mean, lines.at(-1)).toBeLessThanOrEqual(MEAN_TOLERANCE);
      expect.soft(d.max, lines.at(-1)).toBeLessThanOrEqual(MAX_TOLERANCE);
    }
    console.log(lines.join('\n'));
    testInfo.annotations.push({ type: 'difference', description: lines.join('; ') });
  });
}
