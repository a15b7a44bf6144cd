/**
 * The viewer's DOM: canvas, light-direction indicator, reset button and message box.
 * Dataset text only ever reaches the page through textContent.
 */
import type { Vec3 } from '../core/lights.ts';

const STYLE = `
.rti-root { position: relative; width: 100%; height: 100%; overflow: hidden; background: #111; touch-action: none; user-select: none; -webkit-user-select: none; outline: none; }
.rti-root:focus-visible { box-shadow: inset 0 0 0 2px #6af; }
.rti-canvas { display: block; width: 100%; height: 100%; cursor: crosshair; touch-action: none; }
.rti-indicator { position: absolute; right: 8px; bottom: 8px; width: 44px; height: 44px; pointer-events: none; opacity: 0.85; }
.rti-reset { position: absolute; left: 8px; bottom: 8px; font: 13px/1 system-ui, sans-serif; padding: 5px 8px; border-radius: 4px; border: 1px solid #fff6; background: #000a; color: #fff; cursor: pointer; }
.rti-message { position: absolute; left: 50%; top: 50%; transform: translate(-50%, -50%); max-width: 85%; padding: 10px 14px; border-radius: 6px; background: #000c; color: #fff; font: 14px/1.4 system-ui, sans-serif; white-space: pre-wrap; overflow-wrap: anywhere; text-align: center; }
.rti-message[hidden], .rti-reset[hidden] { display: none; }
.rti-message.rti-error { background: #8b1a1acc; }
`;

const SVG = 'http://www.w3.org/2000/svg';

export interface ViewerUi {
  root: HTMLDivElement;
  canvas: HTMLCanvasElement;
  showMessage(text: string, kind?: 'info' | 'error'): void;
  hideMessage(): void;
  setIndicator(light: Readonly<Vec3>): void;
  onReset(handler: () => void): void;
  dispose(): void;
}

/** Build the viewer's DOM inside `container` (an element or a shadow root). */
export function createViewerUi(container: HTMLElement | ShadowRoot): ViewerUi {
  const style = document.createElement('style');
  style.textContent = STYLE;
  const root = document.createElement('div');
  root.className = 'rti-root';
  root.tabIndex = 0;
  root.setAttribute('role', 'application');
  root.setAttribute('aria-label', 'Relightable image: drag or use the arrow keys to move the light; wheel or pinch to zoom; Shift-drag to pan; double-click resets the view');
  const canvas = document.createElement('canvas');
  canvas.className = 'rti-canvas';
  const indicator = document.createElementNS(SVG, 'svg');
  indicator.setAttribute('class', 'rti-indicator');
  indicator.setAttribute('viewBox', '-1.1 -1.1 2.2 2.2');
  indicator.setAttribute('aria-hidden', 'true');
  const disk = document.createElementNS(SVG, 'circle');
  disk.setAttribute('r', '1');
  disk.setAttribute('fill', '#0008');
  disk.setAttribute('stroke', '#fff');
  disk.setAttribute('stroke-width', '0.08');
  const dot = document.createElementNS(SVG, 'circle');
  dot.setAttribute('r', '0.2');
  dot.setAttribute('fill', '#fd4');
  indicator.append(disk, dot);
  const reset = document.createElement('button');
  reset.type = 'button';
  reset.className = 'rti-reset';
  reset.textContent = 'Reset';
  reset.title = 'Reset the light and the view';
  const message = document.createElement('div');
  message.className = 'rti-message';
  message.setAttribute('role', 'status');
  message.hidden = true;
  root.append(canvas, indicator, reset, message);
  container.append(style, root);
  const abort = new AbortController();
  return {
    root,
    canvas,
    showMessage(text, kind = 'info') {
      message.textContent = text;
      message.classList.toggle('rti-error', kind === 'error');
      message.setAttribute('role', kind === 'error' ? 'alert' : 'status');
      message.hidden = false;
    },
    hideMessage() {
      message.hidden = true;
      message.textContent = '';
    },
    setIndicator(light) {
      dot.setAttribute('cx', light[0].toFixed(3));
      dot.setAttribute('cy', (-light[1]).toFixed(3));
    },
    onReset(handler) {
      reset.addEventListener('pointerdown', (e) => e.stopPropagation(), { signal: abort.signal });
      reset.addEventListener('dblclick', (e) => e.stopPropagation(), { signal: abort.signal });
      reset.addEventListener('click', handler, { signal: abort.signal });
    },
    dispose() {
      abort.abort();
      root.remove();
      style.remove();
    },
  };
}
