/**
 * Pointer, wheel and keyboard input. Maps events to a light in [−1, 1] (core lightFromDisk)
 * and to pan / zoom requests; it never touches GL or the DOM beyond its listeners.
 *
 * - drag (mouse, pen, one finger): the light follows the pointer as if it circled the
 *   object — the pointer's position over the element, centre = light from the front;
 * - drag with Shift, Ctrl, Alt or Meta, or with two fingers: pan; wheel / pinch: zoom;
 * - double-click: reset the view; arrow keys: move the light; Home or R: reset the light.
 */
import { lightFromDisk, type Vec3 } from '../core/lights.ts';

export interface ControllerCallbacks {
  getLight(): Vec3;
  setLight(light: Vec3): void;
  pan(dx: number, dy: number): void;
  /** factor > 1 zooms in, around (x, y) in CSS pixels relative to the element. */
  zoom(factor: number, x: number, y: number): void;
  resetView(): void;
  resetLight(): void;
}

/** Step of an arrow key, in disk units. */
export const KEY_STEP = 0.05;

/** Light for a pointer at (x, y) CSS pixels inside a box of the given size (y down). */
export function lightFromPointer(x: number, y: number, width: number, height: number): Vec3 {
  const radius = Math.min(width, height) / 2;
  return lightFromDisk((x - width / 2) / radius, (height / 2 - y) / radius);
}

/** Light after an arrow key: move its disk projection by (dx, dy), y up. */
export function lightFromKey(light: Readonly<Vec3>, key: string): Vec3 | null {
  const d: Record<string, [number, number]> = { ArrowLeft: [-KEY_STEP, 0], ArrowRight: [KEY_STEP, 0], ArrowUp: [0, KEY_STEP], ArrowDown: [0, -KEY_STEP] };
  const step = d[key];
  if (!step) return null;
  let x = light[0] + step[0];
  let y = light[1] + step[1];
  const r = Math.hypot(x, y);
  if (r > 1) {
    x /= r;
    y /= r;
  }
  return lightFromDisk(x, y);
}

interface TrackedPointer {
  x: number;
  y: number;
  mode: 'light' | 'pan';
}

/**
 * @example
 * const controller = new PointerLightController(canvas, { getLight, setLight, pan, zoom, resetView, resetLight });
 */
export class PointerLightController {
  private readonly element: HTMLElement;
  private readonly callbacks: ControllerCallbacks;
  private readonly pointers = new Map<number, TrackedPointer>();
  private pinchDistance = 0;
  private readonly abort = new AbortController();

  constructor(element: HTMLElement, callbacks: ControllerCallbacks) {
    this.element = element;
    this.callbacks = callbacks;
    const options = { signal: this.abort.signal };
    element.addEventListener('pointerdown', (e) => this.onPointerDown(e), options);
    element.addEventListener('pointermove', (e) => this.onPointerMove(e), options);
    element.addEventListener('pointerup', (e) => this.onPointerUp(e), options);
    element.addEventListener('pointercancel', (e) => this.onPointerUp(e), options);
    element.addEventListener('wheel', (e) => this.onWheel(e), { signal: this.abort.signal, passive: false });
    element.addEventListener('dblclick', (e) => {
      e.preventDefault();
      callbacks.resetView();
    }, options);
    element.addEventListener('keydown', (e) => this.onKey(e), options);
    element.addEventListener('contextmenu', (e) => e.preventDefault(), options);
  }

  private local(e: PointerEvent | WheelEvent): { x: number; y: number; width: number; height: number } {
    const rect = this.element.getBoundingClientRect();
    return { x: e.clientX - rect.left, y: e.clientY - rect.top, width: rect.width, height: rect.height };
  }

  private onPointerDown(e: PointerEvent): void {
    if (e.pointerType === 'mouse' && e.button !== 0 && e.button !== 1) return;
    e.preventDefault();
    this.element.focus({ preventScroll: true });
    try {
      this.element.setPointerCapture(e.pointerId);
    } catch {
      // synthetic events in tests have no active pointer to capture
    }
    const p = this.local(e);
    const pan = e.shiftKey || e.ctrlKey || e.altKey || e.metaKey || e.button === 1;
    this.pointers.set(e.pointerId, { x: p.x, y: p.y, mode: pan ? 'pan' : 'light' });
    if (this.pointers.size === 2) {
      for (const t of this.pointers.values()) t.mode = 'pan';
      this.pinchDistance = this.currentPinchDistance();
    } else if (!pan) {
      this.callbacks.setLight(lightFromPointer(p.x, p.y, p.width, p.height));
    }
  }

  private currentPinchDistance(): number {
    const [a, b] = [...this.pointers.values()];
    return a && b ? Math.hypot(a.x - b.x, a.y - b.y) : 0;
  }

  private onPointerMove(e: PointerEvent): void {
    const tracked = this.pointers.get(e.pointerId);
    if (!tracked) return;
    e.preventDefault();
    const p = this.local(e);
    const dx = p.x - tracked.x;
    const dy = p.y - tracked.y;
    tracked.x = p.x;
    tracked.y = p.y;
    if (this.pointers.size >= 2) {
      // two fingers: the midpoint pans by half each finger's motion, the spread zooms
      this.callbacks.pan(dx / 2, dy / 2);
      const distance = this.currentPinchDistance();
      if (this.pinchDistance > 0 && distance > 0) {
        const [a, b] = [...this.pointers.values()];
        this.callbacks.zoom(distance / this.pinchDistance, (a.x + b.x) / 2, (a.y + b.y) / 2);
      }
      this.pinchDistance = distance;
    } else if (tracked.mode === 'pan') {
      this.callbacks.pan(dx, dy);
    } else {
      this.callbacks.setLight(lightFromPointer(p.x, p.y, p.width, p.height));
    }
  }

  private onPointerUp(e: PointerEvent): void {
    this.pointers.delete(e.pointerId);
    if (this.pointers.size < 2) this.pinchDistance = 0;
    // the finger left after a pinch pans until lifted, it does not jump the light
  }

  private onWheel(e: WheelEvent): void {
    e.preventDefault();
    const p = this.local(e);
    const pixels = e.deltaMode === 1 ? e.deltaY * 16 : e.deltaMode === 2 ? e.deltaY * 400 : e.deltaY;
    this.callbacks.zoom(Math.exp(-pixels * 0.002), p.x, p.y);
  }

  private onKey(e: KeyboardEvent): void {
    if (e.altKey || e.ctrlKey || e.metaKey) return;
    const next = lightFromKey(this.callbacks.getLight(), e.key);
    if (next) {
      e.preventDefault();
      this.callbacks.setLight(next);
    } else if (e.key === 'Home' || e.key === 'r' || e.key === 'R') {
      e.preventDefault();
      this.callbacks.resetLight();
    }
  }

  dispose(): void {
    this.abort.abort();
    this.pointers.clear();
  }
}
