/**
 * Each broken dataset shows its message in the viewer (as text, never markup), fires an
 * `error` event, and rejects `ready`. Also: no WebGL2, and a lost and restored context.
 */
import { BAD_DATASETS } from './support/datasets.ts';
import { expect, openViewers, test, waitReady } from './support/fixtures.ts';

for (const bad of BAD_DATASETS) {
  test(`shows the error for ${bad.name}`, async ({ page, server }) => {
    await openViewers(page, server, [`/gen/${bad.name}/`]);
    const message = await waitReady(page);
    expect(message).toMatch(bad.expected);
    const shown = page.locator('rti-viewer .rti-message');
    await expect(shown).toBeVisible();
    await expect(shown).toHaveText(bad.expected);
    const events = await page.evaluate(() => (window as unknown as { viewerEvents: { type: string; message?: string }[] }).viewerEvents);
    expect(events.filter((e) => e.type === 'error')).toHaveLength(1);
    expect(events.find((e) => e.type === 'error')!.message).toMatch(bad.expected);
    expect(events.some((e) => e.type === 'load')).toBe(false);
    // dataset text is never parsed as HTML
    expect(await page.locator('rti-viewer img').count()).toBe(0);
    console.log(`${bad.name}: "${message}"`);
  });
}

test('without WebGL2 it says so', async ({ page, server }) => {
  await page.addInitScript(() => {
    const original = HTMLCanvasElement.prototype.getContext;
    HTMLCanvasElement.prototype.getContext = function (this: HTMLCanvasElement, type: string, ...rest: unknown[]) {
      if (type === 'webgl2') return null;
      return (original as (...a: unknown[]) => unknown).call(this, type, ...rest);
    } as typeof original;
  });
  await openViewers(page, server, ['/gen/synthetic-ptm/']);
  expect(await waitReady(page)).toMatch(/needs WebGL2/);
  await expect(page.locator('rti-viewer .rti-message')).toHaveText(/needs WebGL2/);
});

test('survives a lost and restored WebGL context', async ({ page, server }) => {
  await openViewers(page, server, ['/gen/synthetic-ptm/']);
  expect(await waitReady(page)).toBeNull();
  const lose = (restore: boolean) =>
    page.evaluate((r) => {
      const canvas = document.querySelector('rti-viewer')!.shadowRoot!.querySelector('canvas')!;
      const ext = (canvas.getContext('webgl2') as WebGL2RenderingContext).getExtension('WEBGL_lose_context')!;
      (window as unknown as { loseExt: WEBGL_lose_context }).loseExt ??= ext;
      const e = (window as unknown as { loseExt: WEBGL_lose_context }).loseExt;
      if (r) e.restoreContext();
      else e.loseContext();
    }, restore);
  await lose(false);
  await expect(page.locator('rti-viewer .rti-message')).toHaveText(/context was lost/);
  await lose(true);
  await expect(page.locator('rti-viewer .rti-message')).toBeHidden();
  const size = await page.evaluate(async () => {
    await new Promise((r) => setTimeout(r, 100));
    const blob = await (document.querySelector('rti-viewer') as unknown as { snapshot(): Promise<Blob> }).snapshot();
    const bitmap = await createImageBitmap(blob);
    const c = new OffscreenCanvas(bitmap.width, bitmap.height).getContext('2d')!;
    c.drawImage(bitmap, 0, 0);
    const d = c.getImageData(0, 0, bitmap.width, bitmap.height).data;
    let sum = 0;
    for (let i = 0; i < d.length; i += 4) sum += d[i] + d[i + 1] + d[i + 2];
    return { w: bitmap.width, mean: sum / (d.length / 4) / 3 };
  });
  expect(size.w).toBe(128);
  expect(size.mean).toBeGreaterThan(20); // textures came back: not a black image
});
