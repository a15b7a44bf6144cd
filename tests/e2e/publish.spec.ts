/**
 * Published folders work from a static server under a sub-path: publishDataset on a copy
 * of a RELIGHT sample and of a generated dataset, and writeGallery with a shared light.
 */
import { cpSync, existsSync, mkdirSync, rmSync } from 'node:fs';
import { join } from 'node:path';
import { publishDataset, writeGallery } from '../../encoder/publish.ts';
import { compareWithReference, GENERATED_DIR, loadReference, REPO, samplesAvailable, SAMPLES_DIR } from './support/datasets.ts';
import { expect, snapshotPng, test, waitReady } from './support/fixtures.ts';
import { startStaticServer } from './support/server.ts';

const OUT = join(REPO, '.tmp/e2e/published');

test('a published dataset works under a sub-path', async ({ page }, testInfo) => {
  const sources = [{ name: 'synthetic-hsh', dir: join(GENERATED_DIR, 'synthetic-hsh') }];
  if (samplesAvailable()) sources.push({ name: 'relight-rbf27', dir: join(SAMPLES_DIR, 'rbf27') });
  else console.log('SKIPPED the RELIGHT part: ../shared/data/relight-samples not found');
  const root = join(OUT, `worker-${testInfo.workerIndex}`);
  rmSync(root, { recursive: true, force: true });
  for (const s of sources) {
    const dest = join(root, s.name);
    mkdirSync(dest, { recursive: true });
    cpSync(s.dir, dest, { recursive: true });
    await publishDataset(dest, { title: `Test <${s.name}>` });
    expect(existsSync(join(dest, 'index.html'))).toBe(true);
    expect(existsSync(join(dest, 'viewer/rti-viewer.js'))).toBe(true);
  }
  const server = await startStaticServer({ '/deep/sub/path/': root });
  try {
    for (const s of sources) {
      await page.goto(`${server.url}/deep/sub/path/${s.name}/`);
      await expect(page).toHaveTitle(`Test <${s.name}>`);
      expect(await waitReady(page)).toBeNull();
      const light: [number, number, number] = [0.3, 0.4, Math.sqrt(0.75)];
      await page.evaluate((l) => (document.querySelector('rti-viewer') as unknown as { setLight(...a: number[]): void }).setLight(...l), light);
      const d = await compareWithReference(await snapshotPng(page), await loadReference(s.dir), light);
      console.log(`published ${s.name}: mean ${d.mean.toFixed(4)}/255 max ${d.max}/255`);
      expect(d.max).toBeLessThanOrEqual(3);
    }
  } finally {
    await server.close();
  }
});

test('publishDataset rejects a folder without info.json', async () => {
  const empty = join(OUT, 'empty');
  mkdirSync(empty, { recursive: true });
  await expect(publishDataset(empty)).rejects.toThrow(/has no info\.json/);
  await expect(publishDataset(join(OUT, 'does-not-exist'))).rejects.toThrow(/does not exist/);
});

test('a gallery shares one light between viewers', async ({ page }, testInfo) => {
  const root = join(OUT, `gallery-${testInfo.workerIndex}`);
  rmSync(root, { recursive: true, force: true });
  const names = ['synthetic-ptm', 'synthetic-hsh'];
  for (const n of names) cpSync(join(GENERATED_DIR, n), join(root, n), { recursive: true });
  await writeGallery(root, names.map((n) => ({ name: n, dir: join(root, n) })));
  const server = await startStaticServer({ '/g/': root });
  try {
    await page.goto(`${server.url}/g/`);
    expect(await waitReady(page, 0)).toBeNull();
    expect(await waitReady(page, 1)).toBeNull();
    const box = (await page.locator('rti-viewer').first().boundingBox())!;
    await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
    await page.mouse.down();
    await page.mouse.move(box.x + box.width * 0.8, box.y + box.height / 2, { steps: 4 });
    await page.mouse.up();
    const lights = await page.evaluate(() => [...document.querySelectorAll('rti-viewer')].map((v) => (v as unknown as { getLight(): number[] }).getLight()));
    expect(lights[0][0]).toBeGreaterThan(0.3);
    expect(lights[1][0]).toBeCloseTo(lights[0][0], 6);
    expect(lights[1][1]).toBeCloseTo(lights[0][1], 6);
  } finally {
    await server.close();
  }
});
