/**
 * The extrapolation guard in the browser: at grazing lights, the horizon and degenerate
 * lights (zero length, below the horizon) the WebGL render matches core's CPU reference
 * (which applies core/stability.ts's guard), so the viewer shows the guarded, finite image.
 * Tolerance as render.spec.ts (8-bit units): mean ≤ 0.5, max ≤ 3.
 */
import { join } from 'node:path';
import type { Vec3 } from '../../core/lights.ts';
import { GENERATED_DIR, SAMPLE_NAMES, SAMPLES_DIR, SYNTHETIC_FITS } from './support/datasets.ts';
import { expectRendersLikeReference, test, type PixelCase } from './support/fixtures.ts';

const LIGHTS: Vec3[] = [
  [1, 0, 0],
  [-0.6, -0.8, 0],
  [0.3, 0.95, 0.05],
  [0.85, 0.45, 0.27],
  [-0.5, 0.8, 0.33],
  [0, 0, 0],
  [0.7, 0.2, -0.3],
];

const cases: PixelCase[] = [
  ...SAMPLE_NAMES.map((name) => ({ name, url: `/samples/${name}/`, dir: join(SAMPLES_DIR, name), sample: true })),
  ...SYNTHETIC_FITS.slice(0, 2).map((f) => ({ name: f.name, url: `/gen/${f.name}/`, dir: join(GENERATED_DIR, f.name), sample: false })),
];

for (const c of cases) {
  test(`guards grazing and degenerate lights on ${c.name} like the CPU reference`, async ({ page, server }, testInfo) => {
    await expectRendersLikeReference(page, server, c, LIGHTS, testInfo);
  });
}
