/** Playwright fixtures: a loopback static server (one per worker) and page helpers. */
import { test as base, type Page } from '@playwright/test';
import { join } from 'node:path';
import { GENERATED_DIR, REPO, SAMPLES_DIR } from './datasets.ts';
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
