/**
 * Dataset loading: info.json (validated by core parseInfo), materials.bin for old RELIGHT
 * PCA folders, and the plane JPEGs decoded without colour conversion or premultiplication
 * (coefficients, not colours). plane_0 is fetched first on its own, then the others together;
 * each is reported as it arrives so the viewer can draw before the last one is in. No GL here.
 */
import { FormatError } from '../core/errors.ts';
import { needsBasis, parseInfo, planeFileCount, type PlaneLayout, type RtiInfo } from '../core/format.ts';
import { createModel, type RtiModel } from '../core/model.ts';
import { DatasetError } from './errors.ts';
import { parseDeepZoom, type DeepZoomDescriptor } from '../core/deepzoom.ts';
import { loadDeepZoomLevel, tileName } from './deepzoom.ts';
import { fitWithin } from './view.ts';

export interface LoadCallbacks {
  /** The model is known (info.json and basis parsed); planes follow. */
  onModel?(model: RtiModel): void;
  /** Plane file j is decoded. The receiver owns the bitmap (close it when done). */
  onPlane?(index: number, bitmap: ImageBitmap): void;
  /**
   * The largest side a plane may have (the GPU's texture limit), asked once the model is
   * known: larger planes are delivered downscaled to it. The coefficients are linear in the
   * texels, so a downscaled plane renders as the average of the pixels it covers.
   */
  maxTextureSize?(): number;
}

/** Resolve a dataset folder URL so that relative file names append to it. */
export function resolveDatasetUrl(src: string, base: string = document.baseURI): URL {
  const url = new URL(src, base);
  if (!url.pathname.endsWith('/') && !url.pathname.endsWith('.json')) url.pathname += '/';
  return url;
}

async function fetchChecked(url: URL, what: string, signal?: AbortSignal): Promise<Response> {
  let response: Response;
  try {
    response = await fetch(url, { signal });
  } catch (e) {
    if (signal?.aborted) throw e;
    throw new DatasetError(url.href, `could not fetch ${what} (${(e as Error).message})`);
  }
  if (!response.ok) throw new DatasetError(url.href, `could not fetch ${what}: HTTP ${response.status} ${response.statusText}`.trim(), response.status);
  return response;
}

/** Fetch and validate info.json (and materials.bin when the basis is not inline); returns the model. */
export async function loadModel(folder: URL, signal?: AbortSignal): Promise<RtiModel> {
  const infoUrl = folder.pathname.endsWith('.json') ? folder : new URL('info.json', folder);
  const text = await (await fetchChecked(infoUrl, 'info.json', signal)).text();
  const info: RtiInfo = parseInfo(text, infoUrl.pathname.split('/').slice(-2).join('/'));
  let basisBytes: Uint8Array | undefined;
  if (needsBasis(info) && !info.basis) {
    const binUrl = new URL('materials.bin', infoUrl);
    const response = await fetchChecked(binUrl, `materials.bin (type "${info.type}" needs a PCA basis and info.json has no "basis")`, signal);
    basisBytes = new Uint8Array(await response.arrayBuffer());
  }
  try {
    return createModel(info, basisBytes);
  } catch (e) {
    if (e instanceof FormatError) throw e;
    throw new DatasetError(infoUrl.href, (e as Error).message);
  }
}

/** File name of plane file j. */
export function planeFileName(info: RtiInfo, j: number): string {
  const ext = info.format === 'png' ? 'png' : 'jpg';
  return `plane_${j}.${ext}`;
}

/** Whether a fetch failed because the file is not there: HTTP 404, or 403 (a bucket that may not be listed) or 410. */
const isMissing = (e: unknown): e is DatasetError => e instanceof DatasetError && (e.status === 403 || e.status === 404 || e.status === 410);

/** Decode an image file's bytes as coefficients (no colour conversion, no premultiplication). */
async function decodePlaneImage(blob: Blob, url: URL, name: string): Promise<ImageBitmap> {
  try {
    return await createImageBitmap(blob, { colorSpaceConversion: 'none', premultiplyAlpha: 'none', imageOrientation: 'none' } as ImageBitmapOptions);
  } catch (e) {
    throw new DatasetError(url.href, `could not decode ${name} as an image (${(e as Error).message || 'invalid image data'})`);
  }
}

/** Plane file j of a Deep Zoom dataset (RELIGHT's tiled layout), at the largest level within maxSide. */
async function loadDeepZoomPlane(folder: URL, info: RtiInfo, j: number, signal: AbortSignal | undefined, maxSide: number, descriptor?: Response): Promise<ImageBitmap> {
  const name = `plane_${j}.dzi`;
  const url = new URL(name, folder);
  const xml = await (descriptor ?? (await fetchChecked(url, name, signal))).text();
  let d: DeepZoomDescriptor;
  try {
    d = parseDeepZoom(xml);
  } catch (e) {
    throw new DatasetError(url.href, `${name}: ${(e as Error).message}`);
  }
  if (d.width !== info.width || d.height !== info.height) throw new DatasetError(url.href, `${name} is ${d.width}×${d.height} pixels but info.json says ${info.width}×${info.height}`);
  const fetchTile = async (tile: URL): Promise<ImageBitmap | null> => {
    try {
      return await decodePlaneImage(await (await fetchChecked(tile, tileName(tile), signal)).blob(), tile, tileName(tile));
    } catch (e) {
      if (isMissing(e)) return null;
      throw e;
    }
  };
  try {
    return await loadDeepZoomLevel(url, d, maxSide, fetchTile);
  } catch (e) {
    if (e instanceof DatasetError || signal?.aborted) throw e;
    throw new DatasetError(url.href, `${name}: ${(e as Error).message}`);
  }
}

/**
 * Fetch and decode one plane file, checking its size against info.json; downscaled to fit
 * maxSide. Where plane_j.jpg is missing (HTTP 404, or 403 or 410 as some hosts say it) and the layout is not known yet, a Deep
 * Zoom plane_j.dzi is looked for; the layout found is returned for the other planes.
 */
export async function loadPlane(folder: URL, info: RtiInfo, j: number, signal?: AbortSignal, maxSide = Infinity): Promise<ImageBitmap> {
  return (await loadPlaneAs(folder, info, j, signal, maxSide)).bitmap;
}

/** loadPlane, with the layout found (or given, for the planes after the first). */
async function loadPlaneAs(folder: URL, info: RtiInfo, j: number, signal?: AbortSignal, maxSide = Infinity, layout?: PlaneLayout): Promise<{ bitmap: ImageBitmap; layout: PlaneLayout }> {
  if (layout === 'deepzoom') return { bitmap: await loadDeepZoomPlane(folder, info, j, signal, maxSide), layout };
  const url = new URL(planeFileName(info, j), folder);
  let response: Response;
  try {
    response = await fetchChecked(url, planeFileName(info, j), signal);
  } catch (e) {
    if (layout || !isMissing(e)) throw e;
    // (no single-file plane: a Deep Zoom one, or the .jpg's error)
    const dzi = await fetch(new URL(`plane_${j}.dzi`, folder), { signal }).catch(() => null);
    if (!dzi?.ok) throw e;
    return { bitmap: await loadDeepZoomPlane(folder, info, j, signal, maxSide, dzi), layout: 'deepzoom' };
  }
  const bitmap = await decodePlaneImage(await response.blob(), url, planeFileName(info, j));
  if (bitmap.width !== info.width || bitmap.height !== info.height) {
    const message = `${planeFileName(info, j)} is ${bitmap.width}×${bitmap.height} pixels but info.json says ${info.width}×${info.height}`;
    bitmap.close();
    throw new DatasetError(url.href, message);
  }
  return { bitmap: await fitBitmap(bitmap, maxSide), layout: 'image' };
}

/** A bitmap downscaled (same aspect) to fit maxSide, or itself; the original is closed when replaced. */
async function fitBitmap(bitmap: ImageBitmap, maxSide: number): Promise<ImageBitmap> {
  const fitted = fitWithin(bitmap.width, bitmap.height, maxSide);
  if (fitted.width === bitmap.width && fitted.height === bitmap.height) return bitmap;
  try {
    return await createImageBitmap(bitmap, { resizeWidth: fitted.width, resizeHeight: fitted.height, resizeQuality: 'high', colorSpaceConversion: 'none', premultiplyAlpha: 'none' } as ImageBitmapOptions);
  } finally {
    bitmap.close();
  }
}

/**
 * Load a whole dataset, reporting the model and then each plane as it arrives.
 * Resolves when every plane is decoded; rejects with the first error.
 *
 * @example
 * await loadDataset(resolveDatasetUrl('datasets/coin/'), { onPlane: (j, bmp) => renderer.setPlane(j, bmp) });
 */
export async function loadDataset(folder: URL, callbacks: LoadCallbacks, signal?: AbortSignal): Promise<RtiModel> {
  const model = await loadModel(folder, signal);
  callbacks.onModel?.(model);
  const files = planeFileCount(model.info.nplanes);
  // (our encoder says so in info.json; other datasets are probed: plane_0.jpg, then plane_0.dzi)
  let layout: PlaneLayout | undefined = model.info.rti?.layout === 'deepzoom' ? 'deepzoom' : undefined;
  const deliver = async (j: number): Promise<void> => {
    const loaded = await loadPlaneAs(folder, model.info, j, signal, callbacks.maxTextureSize?.() ?? Infinity, layout);
    layout = loaded.layout;
    const bitmap = loaded.bitmap;
    if (signal?.aborted) {
      bitmap.close();
      return;
    }
    callbacks.onPlane?.(j, bitmap);
  };
  // plane_0 alone first (it carries the constant / mean term, enough for a first image),
  // so it does not share the bandwidth with the others; then the rest together.
  await deliver(0);
  await Promise.all(Array.from({ length: files - 1 }, (_, k) => deliver(k + 1)));
  return model;
}
