/** Mouse, keyboard, touch, wheel and double-click map to light and view changes. */
import { expect, openViewers, test, waitReady } from './support/fixtures.ts';

type ViewerElement = HTMLElement & {
  getLight(): [number, number, number];
  viewerInstance: { getView(): { zoom: number; centerX: number; centerY: number } };
};

const getLight = (page: import('@playwright/test').Page) => page.evaluate(() => (document.querySelector('rti-viewer') as ViewerElement).getLight());
const getView = (page: import('@playwright/test').Page) => page.evaluate(() => (document.querySelector('rti-viewer') as ViewerElement).viewerInstance.getView());

test.beforeEach(async ({ page, server }) => {
  await openViewers(page, server, ['/gen/synthetic-ptm/'], '&size=300x300');
  expect(await waitReady(page)).toBeNull();
});

test('a mouse drag moves the light in the direction of the drag', async ({ page }) => {
  const box = (await page.locator('rti-viewer').boundingBox())!;
  const cx = box.x + box.width / 2;
  const cy = box.y + box.height / 2;
  await page.mouse.move(cx, cy);
  await page.mouse.down();
  const start = await getLight(page);
  expect(start[2]).toBeGreaterThan(0.99);
  await page.mouse.move(cx + 90, cy, { steps: 5 });
  const right = await getLight(page);
  expect(right[0]).toBeGreaterThan(0.5);
  expect(Math.abs(right[1])).toBeLessThan(0.05);
  await page.mouse.move(cx + 90, cy - 60, { steps: 5 });
  const up = await getLight(page);
  expect(up[1]).toBeGreaterThan(0.3); // screen up is light +y
  await page.mouse.up();
  await page.mouse.move(cx - 100, cy + 100);
  expect(await getLight(page)).toEqual(up); // no button: no change
  // the indicator follows
  const dot = await page.locator('rti-viewer .rti-indicator circle').nth(1).getAttribute('cx');
  expect(Number(dot)).toBeCloseTo(up[0], 2);
  const events = await page.evaluate(() => (window as unknown as { viewerEvents: { type: string }[] }).viewerEvents.filter((e) => e.type === 'lightchange').length);
  expect(events).toBeGreaterThan(3);
});

test('arrow keys move the light, R resets it', async ({ page }) => {
  await page.locator('rti-viewer .rti-root').focus();
  await page.keyboard.press('ArrowRight');
  await page.keyboard.press('ArrowRight');
  await page.keyboard.press('ArrowUp');
  const l = await getLight(page);
  expect(l[0]).toBeCloseTo(0.1, 6);
  expect(l[1]).toBeCloseTo(0.05, 6);
  await page.keyboard.press('r');
  expect(await getLight(page)).toEqual([0, 0, 1]);
});

test('touch: one finger sets the light, two fingers pan and pinch-zoom', async ({ page }) => {
  const result = await page.evaluate(async () => {
    const el = document.querySelector('rti-viewer') as ViewerElement;
    const root = el.shadowRoot!.querySelector('.rti-root')!;
    const rect = root.getBoundingClientRect();
    const fire = (type: string, id: number, x: number, y: number) =>
      root.dispatchEvent(new PointerEvent(type, { pointerId: id, pointerType: 'touch', isPrimary: id === 1, clientX: rect.left + x, clientY: rect.top + y, bubbles: true, cancelable: true, button: 0, buttons: 1 }));
    fire('pointerdown', 1, 150, 150);
    fire('pointermove', 1, 150, 60);
    const light = el.getLight();
    fire('pointerup', 1, 150, 60);
    fire('pointerdown', 1, 100, 150);
    fire('pointerdown', 2, 200, 150);
    fire('pointermove', 1, 50, 150);
    fire('pointermove', 2, 250, 150);
    const view = el.viewerInstance.getView();
    const lightAfterPinch = el.getLight();
    fire('pointerup', 1, 50, 150);
    fire('pointerup', 2, 250, 150);
    return { light, view, lightAfterPinch };
  });
  expect(result.light[1]).toBeGreaterThan(0.5); // finger moved up: light from above
  expect(result.view.zoom).toBeCloseTo(2, 5); // spread doubled
  expect(result.lightAfterPinch).toEqual(await getLight(page));
});

test('wheel zooms, shift-drag pans, double-click resets the view', async ({ page }) => {
  const box = (await page.locator('rti-viewer').boundingBox())!;
  const cx = box.x + box.width / 2;
  const cy = box.y + box.height / 2;
  await page.mouse.move(cx, cy);
  await page.mouse.wheel(0, -300);
  await expect.poll(async () => (await getView(page)).zoom).toBeGreaterThan(1.5);
  const lightBefore = await getLight(page);
  await page.keyboard.down('Shift');
  await page.mouse.down();
  await page.mouse.move(cx + 60, cy, { steps: 3 });
  await page.mouse.up();
  await page.keyboard.up('Shift');
  const panned = await getView(page);
  expect(panned.centerX).toBeLessThan(0.45); // image follows the pointer to the right
  expect(await getLight(page)).toEqual(lightBefore);
  await page.mouse.dblclick(cx, cy);
  await expect.poll(async () => (await getView(page)).zoom).toBe(1);
});
