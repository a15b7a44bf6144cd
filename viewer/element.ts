/**
 * `<rti-viewer src="datasets/coin/" light="0.3,0.2,0.93" max-size="2048">`: the viewer as a custom element,
 * with the API of createViewer (setLight, getLight, loaded, ready, snapshot, dispose) and
 * its events dispatched on the element.
 */
import type { Vec3 } from '../core/lights.ts';
import { RtiViewer, type RtiViewerApi } from './viewer.ts';

function parseLightAttribute(value: string | null): Vec3 | undefined {
  if (!value) return undefined;
  const n = value.split(/[\s,]+/).filter(Boolean).map(Number);
  return n.length === 3 && n.every(Number.isFinite) ? [n[0], n[1], n[2]] : undefined;
}

export class RtiViewerElement extends HTMLElement implements RtiViewerApi {
  static readonly observedAttributes = ['src'];
  private viewer: RtiViewer | null = null;
  private shadow: ShadowRoot;
  private pendingReady: { promise: Promise<void>; resolve: () => void; reject: (e: unknown) => void };

  constructor() {
    super();
    this.shadow = this.attachShadow({ mode: 'open' });
    const style = document.createElement('style');
    style.textContent = ':host { display: block; position: relative; width: 100%; aspect-ratio: var(--rti-aspect, 1); min-height: 60px; contain: content; }';
    this.shadow.append(style);
    this.pendingReady = RtiViewerElement.deferred();
  }

  private static deferred(): { promise: Promise<void>; resolve: () => void; reject: (e: unknown) => void } {
    let resolve!: () => void;
    let reject!: (e: unknown) => void;
    const promise = new Promise<void>((a, b) => {
      resolve = a;
      reject = b;
    });
    promise.catch(() => {});
    return { promise, resolve, reject };
  }

  connectedCallback(): void {
    if (!this.viewer) this.start();
  }

  disconnectedCallback(): void {
    // moving the element within the page re-connects it at once; only tear down if it stays out
    queueMicrotask(() => {
      if (!this.isConnected) this.stop();
    });
  }

  attributeChangedCallback(name: string, oldValue: string | null, value: string | null): void {
    if (name === 'src' && oldValue !== value && this.isConnected) {
      if (this.viewer) {
        this.stop();
        this.pendingReady = RtiViewerElement.deferred();
      }
      this.start();
    }
  }

  private start(): void {
    const src = this.getAttribute('src');
    if (src === null) return;
    const light = parseLightAttribute(this.getAttribute('light'));
    // (the viewer ignores a max-size that is not a number of at least 1)
    const maxSize = this.hasAttribute('max-size') ? Number(this.getAttribute('max-size')) : undefined;
    const viewer = new RtiViewer(this.shadow, { src, light, maxSize }, this);
    this.viewer = viewer;
    const host = this;
    viewer.ready.then(
      () => host.pendingReady.resolve(),
      (e) => host.pendingReady.reject(e),
    );
    // the viewer sets the aspect ratio on its root; mirror it on the host
    new MutationObserver((_, observer) => {
      const aspect = viewer.rootElement.style.getPropertyValue('--rti-aspect');
      if (aspect) {
        this.style.setProperty('--rti-aspect', aspect);
        observer.disconnect();
      }
    }).observe(viewer.rootElement, { attributes: true, attributeFilter: ['style'] });
  }

  private stop(): void {
    this.viewer?.dispose();
    this.viewer = null;
  }

  setLight(x: number, y: number, z: number): void {
    if (!this.viewer) throw new Error('<rti-viewer> has no src yet');
    this.viewer.setLight(x, y, z);
  }

  getLight(): Vec3 {
    return this.viewer ? this.viewer.getLight() : parseLightAttribute(this.getAttribute('light')) ?? [0, 0, 1];
  }

  get loaded(): boolean {
    return this.viewer?.loaded ?? false;
  }

  get ready(): Promise<void> {
    return this.pendingReady.promise;
  }

  /** The underlying viewer (zoom state, plane counts), for tests and advanced use. */
  get viewerInstance(): RtiViewer | null {
    return this.viewer;
  }

  snapshot(): Promise<Blob> {
    if (!this.viewer) return Promise.reject(new Error('<rti-viewer> has no src yet'));
    return this.viewer.snapshot();
  }

  dispose(): void {
    this.stop();
  }
}

/** Register `<rti-viewer>` (once). */
export function defineRtiViewerElement(name = 'rti-viewer'): void {
  if (!customElements.get(name)) customElements.define(name, RtiViewerElement);
}
