/**
 * The element / createViewer API, events, several viewers on a page, the visible canvas,
 * progressive display and dispose().
 */
import { join } from 'node:path';
import { compareWithReference, DEEPZOOM_DATASET, ENCODED_DEEPZOOM, GENERATED_DIR, loadReference, WIDE_FIT, worstColumnDifference } from './support/datasets.ts';
import { expect, openViewers, snapshotPng, test, waitReady } from './support/fixtures.ts';

type ViewerElement = HTMLElement & {
  setLight(x: number, y: number, z: number): void;
  getLight(): [number, number, number];
  loaded: boolean;
  ready: Promise<void>;
  snapshot(): Promise<Blob>;
  dispose(): void;
  viewerInstance: { loadedPlanes: number; totalPlanes: number; getView(): { zoom: number; centerX: number; centerY: number } } | null;
};

test('element API: light, events, loaded, snapshot size', async ({ page, server }) => {
  await openViewers(page, server, ['/gen/synthetic-ptm/'], '&light=0.3,0.2,0.9');
  expect(await waitReady(page)).toBeNull();
  const state = await page.evaluate(() => {
    const el = document.querySelector('rti-viewer') as ViewerElement;
    const initial = el.getLight();
    el.setLight(1, 0, 1);
    const after = el.getLight();
    el.setLight(1, 0, 1); // unchanged: no second event
    return { initial, after, loaded: el.loaded, events: (window as unknown as { viewerEvents: unknown[] }).viewerEvents };
  });
  expect(state.loaded).toBe(true);
  expect(Math.hypot(...state.initial)).toBeCloseTo(1, 6);
  expect(state.initial[0] / state.initial[2]).toBeCloseTo(0.3 / 0.9, 6);
  expect(state.after[0]).toBeCloseTo(Math.SQRT1_2, 6);
  expect(state.events).toEqual([{ type: 'load' }, { type: 'lightchange', light: state.after }]);
});

test('several viewers on one page, and createViewer', async ({ page, server }) => {
  await openViewers(page, server, ['/gen/synthetic-ptm/', '/gen/synthetic-hsh/', '/gen/synthetic-hsh-linear/']);
  for (let i = 0; i < 3; i++) expect(await waitReady(page, i)).toBeNull();
  const viaFunction = await page.evaluate(async () => {
    const { createViewer } = await import('/viewer/rti-viewer.js' as string);
    const div = document.createElement('div');
    div.style.cssText = 'width:200px;height:150px';
    document.body.append(div);
    const viewer = createViewer(div, { src: '/gen/synthetic-hsh/', light: [0, 0.5, 0.8] });
    const events: string[] = [];
    viewer.addEventListener('load', () => events.push('load'));
    viewer.addEventListener('lightchange', () => events.push('lightchange'));
    await viewer.ready;
    viewer.setLight(0, 0, 1);
    const blob: Blob = await viewer.snapshot();
    const bitmap = await createImageBitmap(blob);
    viewer.dispose();
    return { events, width: bitmap.width, type: blob.type, loaded: viewer.loaded, left: div.childElementCount };
  });
  expect(viaFunction).toEqual({ events: ['load', 'lightchange'], width: 96, type: 'image/png', loaded: true, left: 0 });
  // the three element viewers still render correctly beside each other
  const reference = await loadReference(join(GENERATED_DIR, 'synthetic-hsh'));
  const d = await compareWithReference(await snapshotPng(page, 1), reference, [0, 0, 1]);
  expect(d.max).toBeLessThanOrEqual(3);
});

test('the visible canvas shows the relit image (screenshot vs CPU reference)', async ({ page, server }) => {
  // 128×128 CSS pixels at devicePixelRatio 1 and zoom 1: one canvas pixel per image pixel
  await openViewers(page, server, ['/gen/synthetic-ptm/'], '&size=128x128');
  expect(await waitReady(page)).toBeNull();
  const light: [number, number, number] = [0.4, -0.3, Math.sqrt(1 - 0.25)];
  await page.evaluate((l) => (document.querySelector('rti-viewer') as ViewerElement).setLight(...l), light);
  // the overlays (reset button, light indicator) cover image pixels: hide them for the comparison
  await page.evaluate(() => {
    for (const e of document.querySelector('rti-viewer')!.shadowRoot!.querySelectorAll<HTMLElement>('.rti-reset, .rti-indicator')) e.style.visibility = 'hidden';
  });
  await page.waitForTimeout(100);
  const png = await page.locator('rti-viewer').screenshot();
  const reference = await loadReference(join(GENERATED_DIR, 'synthetic-ptm'));
  const d = await compareWithReference(png, reference, light);
  console.log(`visible canvas vs CPU reference: mean ${d.mean.toFixed(4)}/255 max ${d.max}/255`);
  expect(d.mean).toBeLessThanOrEqual(0.5);
  expect(d.max).toBeLessThanOrEqual(3);
});

test('devicePixelRatio 2 sizes the drawing buffer', async ({ browser, server }) => {
  const context = await browser.newContext({ deviceScaleFactor: 2 });
  const page = await context.newPage();
  await openViewers(page, server, ['/gen/synthetic-ptm/'], '&size=150x100');
  expect(await waitReady(page)).toBeNull();
  const size = await page.evaluate(() => {
    const c = document.querySelector('rti-viewer')!.shadowRoot!.querySelector('canvas')!;
    return [c.width, c.height];
  });
  expect(size).toEqual([300, 200]);
  await page.evaluate(() => ((document.querySelector('rti-viewer') as HTMLElement).style.width = '200px'));
  await expect.poll(() => page.evaluate(() => document.querySelector('rti-viewer')!.shadowRoot!.querySelector('canvas')!.width)).toBe(400);
  await context.close();
});

test('progressive: draws before the last plane arrives', async ({ page, server }) => {
  let release!: () => void;
  const held = new Promise<void>((r) => (release = r));
  await page.route(/plane_[1-9]\.jpg$/, async (route) => {
    await held;
    await route.continue();
  });
  await openViewers(page, server, ['/gen/synthetic-hsh/'], '&size=96x96');
  await expect.poll(() => page.evaluate(() => document.querySelector('rti-viewer')!.shadowRoot!.querySelector('.rti-root')!.getAttribute('data-state'))).toBe('partial');
  const partial = await page.evaluate(() => {
    const el = document.querySelector('rti-viewer') as ViewerElement;
    return { loaded: el.loaded, planes: el.viewerInstance!.loadedPlanes, total: el.viewerInstance!.totalPlanes };
  });
  expect(partial).toEqual({ loaded: false, planes: 1, total: 9 });
  const shot = await page.locator('rti-viewer').screenshot();
  const sharp = (await import('sharp')).default;
  const stats = await sharp(shot).stats();
  expect(stats.channels[0].mean).toBeGreaterThan(10); // not blank
  release();
  expect(await waitReady(page)).toBeNull();
});

test('dispose() removes the viewer and its canvas', async ({ page, server }) => {
  await openViewers(page, server, ['/gen/synthetic-ptm/']);
  expect(await waitReady(page)).toBeNull();
  const left = await page.evaluate(() => {
    const el = document.querySelector('rti-viewer') as ViewerElement;
    el.dispose();
    return el.shadowRoot!.querySelectorAll('canvas').length;
  });
  expect(left).toBe(0);
});

test("a dataset wider than the GPU's texture limit is shown downscaled, and snapshot() draws the largest size it can", async ({ page, server }) => {
  const { renderImage, toBytes } = await import('../../core/render.ts');
  const sharp = (await import('sharp')).default;
  const warnings: string[] = [];
  page.on('console', (m) => void (m.type() === 'warning' && warnings.push(m.text())));
  await openViewers(page, server, ['/gen/wide-ptm/'], '&light=0.3,0.2,0.9');
  expect(await waitReady(page)).toBeNull();
  const limits = await page.evaluate(() => {
    const gl = document.createElement('canvas').getContext('webgl2')!;
    return { texture: gl.getParameter(gl.MAX_TEXTURE_SIZE) as number, render: gl.getParameter(gl.MAX_RENDERBUFFER_SIZE) as number };
  });
  // (the case is real on this GPU: the strip is wider than both limits)
  expect(WIDE_FIT.width).toBeGreaterThan(Math.max(limits.texture, limits.render));
  expect(warnings.join('\n')).toMatch(new RegExp(`the planes are ${WIDE_FIT.width}×8 pixels, more than this GPU's texture limit \\(${limits.texture}\\)`));
  const light = await page.evaluate(() => (document.querySelector('rti-viewer') as unknown as { getLight(): [number, number, number] }).getLight());
  const { data, info } = await sharp(await snapshotPng(page)).removeAlpha().raw().toBuffer({ resolveWithObject: true });
  expect(info.width).toBe(Math.min(limits.texture, limits.render));
  // against the CPU reference at full size, averaged over 32 columns of the strip: the planes were uploaded and are in place
  const reference = await loadReference(join(GENERATED_DIR, WIDE_FIT.name));
  const expected = toBytes(renderImage(reference.model, reference.planes, light));
  const worst = worstColumnDifference({ data, width: info.width, height: info.height }, { data: expected, width: reference.model.info.width, height: reference.model.info.height }, 32);
  expect(worst).toBeLessThan(3);
});

for (const numbering of ['', '-onetile']) {
  test(`a Deep Zoom dataset (plane_k.dzi + plane_k_files/, levels numbered ${numbering ? 'as RELIGHT does' : 'from 1 × 1'}) renders like its single-file planes`, async ({ page, server }) => {
    await openViewers(page, server, [`/gen/${DEEPZOOM_DATASET}${numbering}/`], '&light=0.3,0.2,0.9');
    expect(await waitReady(page)).toBeNull();
    const light = await page.evaluate(() => (document.querySelector('rti-viewer') as unknown as { getLight(): [number, number, number] }).getLight());
    // the tiles were re-encoded at quality 100: within a few levels of the original planes' CPU render
    const d = await compareWithReference(await snapshotPng(page), await loadReference(join(GENERATED_DIR, 'synthetic-ptm')), light);
    expect(d.mean).toBeLessThan(1);
    expect(d.max).toBeLessThanOrEqual(8);
  });
}

test('a dataset the encoder wrote with --layout deepzoom renders like its single files, without looking for them', async ({ page, server }) => {
  const requested: string[] = [];
  page.on('request', (r) => void requested.push(new URL(r.url()).pathname));
  await openViewers(page, server, [`/gen/${ENCODED_DEEPZOOM.name}/`], '&light=0.3,0.2,0.9');
  expect(await waitReady(page)).toBeNull();
  // (info.json says rti.layout "deepzoom": no plane_k.jpg is asked for)
  expect(requested.filter((p) => p.endsWith('.jpg'))).toEqual([]);
  expect(requested.filter((p) => p.endsWith('.dzi'))).toHaveLength(6);
  const light = await page.evaluate(() => (document.querySelector('rti-viewer') as unknown as { getLight(): [number, number, number] }).getLight());
  const d = await compareWithReference(await snapshotPng(page), await loadReference(join(GENERATED_DIR, 'synthetic-ptm')), light);
  expect(d.mean).toBeLessThan(0.5);
  expect(d.max).toBeLessThanOrEqual(8);
});

test('a Deep Zoom dataset wider than the texture limit, numbered as RELIGHT does, is read at the largest level that fits', async ({ page, server }) => {
  const { renderImage, toBytes } = await import('../../core/render.ts');
  const sharp = (await import('sharp')).default;
  const requested: string[] = [];
  page.on('request', (r) => void requested.push(new URL(r.url()).pathname));
  await openViewers(page, server, [`/gen/${WIDE_FIT.name}-deepzoom/`], '&light=0.3,0.2,0.9');
  expect(await waitReady(page)).toBeNull();
  // 8320 wide, numbered as RELIGHT does: level 6 is the full size, level 5 (4160 × 4) fits SwiftShader's 8192;
  // no tile of level 6 is fetched (the standard numbering's level 13 was tried first, and is not there)
  expect(requested.filter((p) => p.includes('/plane_0_files/')).slice(0, 2)).toEqual([`/gen/${WIDE_FIT.name}-deepzoom/plane_0_files/13/0_0.jpeg`, `/gen/${WIDE_FIT.name}-deepzoom/plane_0_files/5/0_0.jpeg`]);
  expect(requested.some((p) => p.includes('/plane_0_files/6/'))).toBe(false);
  const light = await page.evaluate(() => (document.querySelector('rti-viewer') as unknown as { getLight(): [number, number, number] }).getLight());
  const { data, info } = await sharp(await snapshotPng(page)).removeAlpha().raw().toBuffer({ resolveWithObject: true });
  const reference = await loadReference(join(GENERATED_DIR, WIDE_FIT.name));
  const expected = toBytes(renderImage(reference.model, reference.planes, light));
  const worst = worstColumnDifference({ data, width: info.width, height: info.height }, { data: expected, width: reference.model.info.width, height: reference.model.info.height }, 32);
  expect(worst).toBeLessThan(3);
});

test('max-size holds the planes at most that large, and takes a smaller Deep Zoom level (fewer bytes)', async ({ page, server }) => {
  const requested: string[] = [];
  page.on('request', (r) => void requested.push(new URL(r.url()).pathname));
  await openViewers(page, server, ['/gen/synthetic-ptm/', `/gen/${DEEPZOOM_DATASET}/`], '&max-size=40');
  for (const i of [0, 1]) expect(await waitReady(page, i)).toBeNull();
  const sizes = await page.evaluate(() => [...document.querySelectorAll('rti-viewer')].map((el) => (el as unknown as { viewerInstance: { planeSize: { width: number; height: number } } }).viewerInstance.planeSize));
  // 128 × 128 planes: downscaled to 40 × 40; the pyramid's level 5 (32 × 32, the largest within 40), one tile a plane
  expect(sizes).toEqual([{ width: 40, height: 40 }, { width: 32, height: 32 }]);
  const tiles = requested.filter((p) => p.includes(`/${DEEPZOOM_DATASET}/plane_0_files/`));
  expect(tiles).toEqual([`/gen/${DEEPZOOM_DATASET}/plane_0_files/5/0_0.jpeg`]);
  // the image still renders at the dataset's size, from the smaller planes: its detail is gone, its bands of columns are the full planes' render
  const { renderImage, toBytes } = await import('../../core/render.ts');
  const sharp = (await import('sharp')).default;
  const light = await page.evaluate(() => (document.querySelector('rti-viewer') as unknown as { getLight(): [number, number, number] }).getLight());
  const { data, info } = await sharp(await snapshotPng(page, 0)).removeAlpha().raw().toBuffer({ resolveWithObject: true });
  expect([info.width, info.height]).toEqual([128, 128]);
  const reference = await loadReference(join(GENERATED_DIR, 'synthetic-ptm'));
  const expected = toBytes(renderImage(reference.model, reference.planes, light));
  expect(worstColumnDifference({ data, width: 128, height: 128 }, { data: expected, width: 128, height: 128 }, 8)).toBeLessThan(3);
});

test('a host that answers 403 for a missing plane_0.jpg (a bucket that may not be listed) still gets the Deep Zoom planes', async ({ page, server }) => {
  await page.route(/synthetic-ptm-deepzoom\/plane_\d+\.jpg$/, (route) => route.fulfill({ status: 403, body: 'AccessDenied' }));
  await openViewers(page, server, [`/gen/${DEEPZOOM_DATASET}/`]);
  expect(await waitReady(page)).toBeNull();
});
