/**
 * The viewer: ties the loader, the renderer, the pointer controller and the UI together.
 * Shared by `createViewer(element, options)` and the `<rti-viewer>` element.
 *
 * Events (dispatched on the viewer, or on the `<rti-viewer>` element):
 * - `firstimage`: the first (possibly partial) image is shown, detail `{ planes, total }`;
 * - `load`: the first full image (all planes) is shown;
 * - `lightchange`: detail `{ light: [x, y, z] }`;
 * - `error`: detail `{ error, message }` (also shown in the viewer).
 */
import { normalizeLight, type Vec3 } from '../core/lights.ts';
import type { RtiModel } from '../core/model.ts';
import { PointerLightController } from './controller.ts';
import { UnsupportedError } from './errors.ts';
import { loadDataset, resolveDatasetUrl } from './loader.ts';
import { hasWebGL2, RtiRenderer } from './renderer.ts';
import { createViewerUi, type ViewerUi } from './ui.ts';
import { computeViewRect, createViewState, panView, zoomView, type ViewState } from './view.ts';

export interface ViewerOptions {
  /** Dataset folder (with info.json), relative to the page. */
  src: string;
  /** Initial light direction (normalized); default straight from the front. */
  light?: Readonly<Vec3>;
  /**
   * The largest side, in pixels, the planes are held at (default: the GPU's texture limit):
   * less GPU memory on phones, and for a Deep Zoom dataset a smaller level downloaded.
   */
  maxSize?: number;
}

/** What `createViewer` returns and `<rti-viewer>` implements. */
export interface RtiViewerApi {
  setLight(x: number, y: number, z: number): void;
  getLight(): Vec3;
  readonly loaded: boolean;
  readonly ready: Promise<void>;
  snapshot(): Promise<Blob>;
  dispose(): void;
}

const DEFAULT_LIGHT: Vec3 = [0, 0, 1];

function sameLight(a: Readonly<Vec3>, b: Readonly<Vec3>): boolean {
  return Math.abs(a[0] - b[0]) < 1e-9 && Math.abs(a[1] - b[1]) < 1e-9 && Math.abs(a[2] - b[2]) < 1e-9;
}

/** Normalize a light, folding it onto the upper hemisphere. */
export function toHemisphere(x: number, y: number, z: number): Vec3 {
  return normalizeLight(x, y, Math.max(0, z) + (x === 0 && y === 0 && z <= 0 ? 1 : 0));
}

export class RtiViewer extends EventTarget implements RtiViewerApi {
  readonly ready: Promise<void>;
  private readonly target: EventTarget;
  private readonly ui: ViewerUi;
  private readonly controller: PointerLightController;
  private readonly abort = new AbortController();
  private readonly loading = new AbortController();
  private readonly resizeObserver: ResizeObserver;
  private readonly initialLight: Vec3;
  private renderer: RtiRenderer | null = null;
  private model: RtiModel | null = null;
  private view: ViewState = createViewState();
  private light: Vec3;
  private frame = 0;
  private isLoaded = false;
  private allPlanes = false;
  /** The planes are larger than the GPU takes and are shown downscaled (said once). */
  private downscaled = false;
  private disposed = false;
  private resolveReady!: () => void;
  private rejectReady!: (e: unknown) => void;
  private failed: Error | null = null;
  private cssWidth = 0;
  private cssHeight = 0;
  private pixelRatio = 0;
  /** Plane files decoded so far, and how many the dataset has (0 until info.json is read). */
  loadedPlanes = 0;
  /** ViewerOptions.maxSize (Infinity: none). */
  private readonly maxSize: number;
  totalPlanes = 0;

  constructor(container: HTMLElement | ShadowRoot, options: ViewerOptions, eventTarget?: EventTarget) {
    super();
    this.target = eventTarget ?? this;
    this.ready = new Promise<void>((resolve, reject) => {
      this.resolveReady = resolve;
      this.rejectReady = reject;
    });
    this.ready.catch(() => {}); // the error event and the message report it; avoid an unhandled rejection
    this.initialLight = options.light ? toHemisphere(options.light[0], options.light[1], options.light[2]) : [...DEFAULT_LIGHT];
    this.light = [...this.initialLight];
    this.maxSize = options.maxSize !== undefined && Number.isFinite(options.maxSize) && options.maxSize >= 1 ? Math.floor(options.maxSize) : Infinity;
    this.ui = createViewerUi(container);
    this.ui.setIndicator(this.light);
    this.ui.onReset(() => {
      this.resetView();
      this.setLightInternal([...this.initialLight]);
    });
    this.controller = new PointerLightController(this.ui.root, {
      getLight: () => this.getLight(),
      setLight: (l) => this.setLightInternal(l),
      pan: (dx, dy) => this.pan(dx, dy),
      zoom: (f, x, y) => this.zoom(f, x, y),
      resetView: () => this.resetView(),
      resetLight: () => this.setLightInternal([...this.initialLight]),
    });
    this.resizeObserver = new ResizeObserver(() => this.requestRender());
    this.resizeObserver.observe(this.ui.root);
    const signal = this.abort.signal;
    this.ui.canvas.addEventListener('webglcontextlost', () => {
      if (!this.failed) this.ui.showMessage('The graphics context was lost; waiting for the browser to restore it…');
    }, { signal });
    this.ui.canvas.addEventListener('webglcontextrestored', () => {
      if (!this.failed) this.ui.hideMessage();
      this.requestRender();
    }, { signal });
    if (!options.src) {
      this.fail(new TypeError('Expected a dataset folder URL for src but received nothing'));
      return;
    }
    this.ui.showMessage('Loading…');
    void this.load(options.src);
  }

  private async load(src: string): Promise<void> {
    try {
      if (!hasWebGL2()) throw new UnsupportedError('This viewer needs WebGL2, which this browser does not provide (or it is turned off).');
      const folder = resolveDatasetUrl(src);
      await loadDataset(folder, {
        onModel: (model) => {
          if (this.disposed) return;
          this.model = model;
          this.totalPlanes = model.planeFiles;
          this.renderer = new RtiRenderer(model, { canvas: this.ui.canvas });
          this.renderer.setLight(this.light);
          const root = this.ui.root;
          root.style.setProperty('--rti-aspect', String(model.info.width / model.info.height));
          if (root.clientHeight < 2) root.style.aspectRatio = `${model.info.width} / ${model.info.height}`;
        },
        maxTextureSize: () => {
          const limit = this.renderer?.maxTextureSize ?? Infinity;
          const info = this.model?.info;
          if (info && Math.max(info.width, info.height) > limit && !this.downscaled) {
            this.downscaled = true;
            console.warn(`rti-viewer: ${src}: the planes are ${info.width}×${info.height} pixels, more than this GPU's texture limit (${limit}); showing them downscaled to fit it`);
          }
          // (a page's own limit, max-size, is not warned about)
          return Math.min(limit, this.maxSize);
        },
        onPlane: (j, bitmap) => {
          if (this.disposed || this.failed || !this.renderer) {
            bitmap.close();
            return;
          }
          this.renderer.setPlane(j, bitmap);
          this.loadedPlanes++;
          this.ui.hideMessage();
          this.requestRender();
        },
      }, this.loading.signal);
      if (this.disposed) return;
      this.allPlanes = true;
      this.requestRender();
    } catch (e) {
      if (this.disposed) return;
      this.fail(e instanceof Error ? e : new Error(String(e)));
    }
  }

  private fail(error: Error): void {
    if (this.failed) return;
    this.failed = error;
    this.loading.abort(); // the other planes are of no use now
    this.ui.root.dataset.state = 'error';
    this.ui.showMessage(error.message, 'error');
    this.rejectReady(error);
    this.target.dispatchEvent(new CustomEvent('error', { detail: { error, message: error.message } }));
  }

  /** Ask for a redraw; many requests in one frame give one draw. */
  requestRender(): void {
    if (this.frame || this.disposed) return;
    this.frame = requestAnimationFrame(() => {
      this.frame = 0;
      this.draw();
    });
  }

  private updateSize(): void {
    const rect = this.ui.root.getBoundingClientRect();
    const ratio = window.devicePixelRatio || 1;
    if (rect.width !== this.cssWidth || rect.height !== this.cssHeight || ratio !== this.pixelRatio) {
      this.cssWidth = rect.width;
      this.cssHeight = rect.height;
      this.pixelRatio = ratio;
      this.renderer?.setSize(rect.width, rect.height, ratio);
    }
  }

  private draw(): void {
    const renderer = this.renderer;
    const model = this.model;
    this.ui.setIndicator(this.light);
    if (!renderer || !model || this.loadedPlanes === 0 || this.failed) return;
    this.updateSize();
    renderer.setView(computeViewRect(this.view, model.info.width, model.info.height, this.cssWidth || 1, this.cssHeight || 1));
    renderer.render();
    if (!this.ui.root.dataset.state) this.target.dispatchEvent(new CustomEvent('firstimage', { detail: { planes: this.loadedPlanes, total: this.totalPlanes } }));
    this.ui.root.dataset.state = this.allPlanes ? 'ready' : 'partial';
    if (this.allPlanes && !this.isLoaded && !renderer.contextLost) {
      this.isLoaded = true;
      this.resolveReady();
      this.target.dispatchEvent(new Event('load'));
    }
  }

  private setLightInternal(light: Vec3): void {
    if (sameLight(light, this.light)) return;
    this.light = light;
    this.renderer?.setLight(light);
    this.requestRender();
    this.target.dispatchEvent(new CustomEvent('lightchange', { detail: { light: [...light] } }));
  }

  /** Set the light direction (normalized; z below 0 is folded to the horizon). */
  setLight(x: number, y: number, z: number): void {
    this.setLightInternal(toHemisphere(x, y, z));
  }

  getLight(): Vec3 {
    return [...this.light];
  }

  /** The viewer's root element (canvas, indicator, messages). */
  get rootElement(): HTMLDivElement {
    return this.ui.root;
  }

  /** The size the planes are held at on the GPU (the dataset's, or less: the texture limit, maxSize, a Deep Zoom level); null before the first plane. */
  get planeSize(): { width: number; height: number } | null {
    return this.renderer?.planeSize() ?? null;
  }

  get loaded(): boolean {
    return this.isLoaded;
  }

  private pan(dx: number, dy: number): void {
    if (!this.model) return;
    panView(this.view, dx, dy, this.model.info.width, this.model.info.height, this.cssWidth || 1, this.cssHeight || 1);
    this.requestRender();
  }

  private zoom(factor: number, x: number, y: number): void {
    if (!this.model) return;
    zoomView(this.view, factor, x, y, this.model.info.width, this.model.info.height, this.cssWidth || 1, this.cssHeight || 1);
    this.requestRender();
  }

  /** Zoom level (1 = whole image) and centre in image units. */
  getView(): ViewState {
    return { ...this.view };
  }

  resetView(): void {
    this.view = createViewState();
    this.requestRender();
  }

  /**
   * A PNG of the relit image at the current light, at the dataset's full resolution.
   *
   * @example
   * const blob = await viewer.snapshot();
   */
  async snapshot(): Promise<Blob> {
    await this.ready;
    const renderer = this.renderer;
    if (!renderer || this.disposed) throw new Error('the viewer is disposed');
    const { width, height, data } = renderer.renderFullResolution();
    const canvas = document.createElement('canvas');
    canvas.width = width;
    canvas.height = height;
    const context = canvas.getContext('2d')!;
    context.putImageData(new ImageData(new Uint8ClampedArray(data.buffer as ArrayBuffer, data.byteOffset, data.byteLength), width, height), 0, 0);
    return await new Promise<Blob>((resolve, reject) => canvas.toBlob((b) => (b ? resolve(b) : reject(new Error('PNG encoding failed'))), 'image/png'));
  }

  dispose(): void {
    if (this.disposed) return;
    this.disposed = true;
    if (this.frame) cancelAnimationFrame(this.frame);
    this.abort.abort();
    this.loading.abort();
    this.resizeObserver.disconnect();
    this.controller.dispose();
    this.renderer?.dispose();
    this.renderer = null;
    this.ui.dispose();
    if (!this.isLoaded && !this.failed) this.rejectReady(new Error('the viewer was disposed before the image loaded'));
  }
}

/**
 * Create a viewer inside `element`.
 *
 * @example
 * const viewer = createViewer(document.querySelector('#coin'), { src: 'datasets/coin/' });
 * viewer.addEventListener('lightchange', (e) => console.log(e.detail.light));
 * await viewer.ready;
 */
export function createViewer(element: HTMLElement, options: ViewerOptions): RtiViewer {
  return new RtiViewer(element, options);
}
