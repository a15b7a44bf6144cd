/**
 * Zoom and pan as pure state: which part of the image the canvas shows. Zoom 1 fits the
 * whole image in the canvas (aspect kept, letterboxed); the centre is in image units 0…1.
 */
import type { ViewRect } from './renderer.ts';

export interface ViewState {
  zoom: number;
  centerX: number;
  centerY: number;
}

export const MIN_ZOOM = 1;
export const MAX_ZOOM = 32;

export function createViewState(): ViewState {
  return { zoom: 1, centerX: 0.5, centerY: 0.5 };
}

/** CSS pixels per image pixel at this zoom. */
export function viewScale(view: ViewState, imageWidth: number, imageHeight: number, cssWidth: number, cssHeight: number): number {
  return Math.min(cssWidth / imageWidth, cssHeight / imageHeight) * view.zoom;
}

/** The image rectangle (image units) the canvas shows. */
export function computeViewRect(view: ViewState, imageWidth: number, imageHeight: number, cssWidth: number, cssHeight: number): ViewRect {
  const scale = viewScale(view, imageWidth, imageHeight, cssWidth, cssHeight);
  const width = cssWidth / (scale * imageWidth);
  const height = cssHeight / (scale * imageHeight);
  return { x: view.centerX - width / 2, y: view.centerY - height / 2, width, height };
}

/** Keep the centre where some of the image stays visible. */
function clampCenter(view: ViewState): void {
  view.centerX = Math.min(1, Math.max(0, view.centerX));
  view.centerY = Math.min(1, Math.max(0, view.centerY));
}

/** Move the view by a drag of (dx, dy) CSS pixels (the image follows the pointer). */
export function panView(view: ViewState, dx: number, dy: number, imageWidth: number, imageHeight: number, cssWidth: number, cssHeight: number): void {
  const scale = viewScale(view, imageWidth, imageHeight, cssWidth, cssHeight);
  view.centerX -= dx / (scale * imageWidth);
  view.centerY -= dy / (scale * imageHeight);
  clampCenter(view);
}

/** Zoom by a factor keeping the image point under (px, py) (CSS pixels in the canvas) fixed. */
export function zoomView(view: ViewState, factor: number, px: number, py: number, imageWidth: number, imageHeight: number, cssWidth: number, cssHeight: number): void {
  const before = computeViewRect(view, imageWidth, imageHeight, cssWidth, cssHeight);
  const u = before.x + (px / cssWidth) * before.width;
  const v = before.y + (py / cssHeight) * before.height;
  view.zoom = Math.min(MAX_ZOOM, Math.max(MIN_ZOOM, view.zoom * factor));
  const after = computeViewRect(view, imageWidth, imageHeight, cssWidth, cssHeight);
  view.centerX = u - (px / cssWidth - 0.5) * after.width;
  view.centerY = v - (py / cssHeight - 0.5) * after.height;
  clampCenter(view);
}

/** The size a width × height image takes within maxSide: the same aspect, each side at least 1 (planes past the GPU's limits). */
export function fitWithin(width: number, height: number, maxSide: number): { width: number; height: number } {
  const scale = Math.min(1, maxSide / Math.max(width, height));
  return scale >= 1 ? { width, height } : { width: Math.max(1, Math.floor(width * scale)), height: Math.max(1, Math.floor(height * scale)) };
}
