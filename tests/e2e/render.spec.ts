/**
 * Pixel tests: the WebGL render (snapshot() at full resolution, read back as PNG) against
 * core's CPU reference renderImage, for each RELIGHT sample and the generated datasets.
 * Tolerance (8-bit units): mean ≤ 0.5, max ≤ 3 (GPU float32 vs CPU, and rounding).
 */
import { join } from 'node:path';
import type { Vec3 } from '../../core/lights.ts';
import { GENERATED_DIR, SAMPLE_NAMES, SAMPLES_DIR, SYNTHETIC_FITS } from './support/datasets.ts';
import { expectRendersLikeReference, test, type PixelCase } from './support/fixtures.ts';

const LIGHTS: Vec3[] = [
  [0, 0, 1],
  [0.5, 0.3, Math.sqrt(1 - 0.34)],
  [-0.7, 0.1, Math.sqrt(1 - 0.5)],
  [0.2, -0.9, Math.sqrt(1 - 0.85)],
];

const cases: PixelCase[] = [
  ...SAMPLE_NAMES.map((name) => ({ name, url: `/samples/${name}/`, dir: join(SAMPLES_DIR, name), sample: true })),
  ...SYNTHETIC_FITS.map((f) => ({ name: f.name, url: `/gen/${f.name}/`, dir: join(GENERATED_DIR, f.name), sample: false })),
];

for (const c of cases) {
  test(`renders ${c.name} like the CPU reference`, async ({ page, server }, testInfo) => {
    await expectRendersLikeReference(page, server, c, LIGHTS, testInfo);
  });
}
