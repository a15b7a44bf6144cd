/** Playwright fixtures: a loopback static server (one per worker) and page helpers. */
import { expect, test as base, type Page, type TestInfo } from '@playwright/test';
import { join } from 'node:path';
import type { Vec3 } from '../../../core/lights.ts';
import { compareWithReference, GENERATED_DIR, loadReference, REPO, samplesAvailable, SAMPLES_DIR } from './datasets.ts';
import { startStaticServer, type StaticServer } from './server.ts';

export const test = base.extend<{}, { server: StaticServer }>({
  server: [
    async ({}, use) => {
      const server = await startStaticServer({
        '/viewer/': join(REPO, 'dist/viewer'),
        '/fixtures/': join(REPO, 'tests/e2e/fixtures'),
        '/samples/': SAMPLES_DIR,
        '/gen/': GENERATED_DIR,
      });
      await use(server);
      await server.close();
    },
    { scope: 'worker' },
  ],
});

export { expect } from '@playwright/test';

/** Open the test page with one viewer per folder (paths under the server root). */
export async function openViewers(page: Page, server: StaticServer, sources: string[], query = ''): Promise<void> {
  const errors: string[] = [];
  page.on('pageerror', (e) => errors.push(e.message));
  await page.goto(`${server.url}/fixtures/page.html?src=${sources.map(encodeURIComponent).join(',')}${query}`);
  await page.waitForFunction(() => customElements.get('rti-viewer') !== undefined);
}

/** snapshot() of viewer i as PNG bytes. */
export async function snapshotPng(page: Page, index = 0): Promise<Buffer> {
  const base64 = await page.evaluate(async (i) => {
    const el = document.querySelectorAll('rti-viewer')[i] as unknown as { snapshot(): Promise<Blob> };
    const bytes = new Uint8Array(await (await el.snapshot()).arrayBuffer());
    let s = '';
    for (let k = 0; k < bytes.length; k += 0x8000) s += String.fromCharCode(...bytes.subarray(k, k + 0x8000));
    return btoa(s);
  }, index);
  return Buffer.from(base64, 'base64');
}

/** Wait for viewer i's ready promise (returns the error message if it rejects). */
export async function waitReady(page: Page, index = 0): Promise<string | null> {
  return page.evaluate(async (i) => {
    const el = document.querySelectorAll('rti-viewer')[i] as unknown as { ready: Promise<void> };
    try {
      await el.ready;
      return null;
    } catch (e) {
      return (e as Error).message;
    }
  }, index);
}

/** A dataset the pixel tests open: its URL on the test server and its folder on disk. */
export interface PixelCase {
  name: string;
  url: string;
  dir: string;
  /** A RELIGHT sample from ../shared/data (skipped with a message when absent). */
  sample: boolean;
}

/** Pixel tolerance (8-bit units) of WebGL against the CPU reference: float32 GPU math and rounding. */
export const PIXEL_TOLERANCE = { mean: 0.5, max: 3 };

/**
 * Open one dataset, set each light, and compare the full-resolution snapshot with core's
 * CPU reference render (soft assertions, one line per light in the report).
 */
export async function expectRendersLikeReference(page: Page, server: StaticServer, c: PixelCase, lights: readonly Vec3[], testInfo: TestInfo): Promise<void> {
  if (c.sample && !samplesAvailable()) {
    testInfo.annotations.push({ type: 'skip', description: `../shared/data/relight-samples is absent` });
    console.log(`SKIPPED ${c.name}: ../shared/data/relight-samples not found`);
    base.skip(true, '../shared/data/relight-samples not found');
  }
  const reference = await loadReference(c.dir);
  await openViewers(page, server, [c.url]);
  expect(await waitReady(page)).toBeNull();
  const lines: string[] = [];
  for (const light of lights) {
    await page.evaluate((l) => (document.querySelector('rti-viewer') as unknown as { setLight(x: number, y: number, z: number): void }).setLight(l[0], l[1], l[2]), light);
    const d = await compareWithReference(await snapshotPng(page), reference, light);
    lines.push(`${c.name} light (${light.map((v) => v.toFixed(2)).join(', ')}): mean ${d.mean.toFixed(4)}/255 max ${d.max}/255`);
    expect.soft(d.mean, lines.at(-1)).toBeLessThanOrEqual(PIXEL_TOLERANCE.mean);
    expect.soft(d.max, lines.at(-1)).toBeLessThanOrEqual(PIXEL_TOLERANCE.max);
  }
  console.log(lines.join('\n'));
  testInfo.annotations.push({ type: 'difference', description: lines.join('; ') });
}
