/**
 * Deep Zoom plane files read at one level (the pyramid's arithmetic: core/deepzoom.ts): the
 * largest level that fits the GPU's texture limit, its tiles put together into one image,
 * the same texture a single-file plane gives (no tiled rendering). Uses fetch (through the
 * caller's fetchTile) and a 2D canvas.
 */
import { levelTiles, levelWithin, tileExtent, type DeepZoomDescriptor } from '../core/deepzoom.ts';

/** A tile's name in messages: <plane>_files/<level>/<column>_<row>.<format>. */
export const tileName = (url: URL): string => url.pathname.split('/').slice(-3).join('/');

/** Tiles fetched at a time. */
const TILES_IN_FLIGHT = 8;

/**
 * One level of a Deep Zoom plane as one image: the largest level within maxSide, its tiles
 * fetched (`fetchTile(url)` returns the decoded tile, or null where the server has none)
 * and drawn in place. The level numbering is told by the first tile: the standard one's
 * (onepixel) is tried first, then RELIGHT's (onetile), whose directory numbers are smaller.
 */
export async function loadDeepZoomLevel(
  dziUrl: URL,
  d: DeepZoomDescriptor,
  maxSide: number,
  fetchTile: (url: URL) => Promise<ImageBitmap | null>,
): Promise<ImageBitmap> {
  const base = dziUrl.pathname.replace(/\.dzi$/i, '_files');
  const tileUrl = (directory: number, column: number, row: number): URL => new URL(`${base}/${directory}/${column}_${row}.${d.format}`, dziUrl);
  // the first tile, in each numbering in turn: the one whose tile exists with the size it should have
  let level: ReturnType<typeof levelWithin> | undefined;
  let first: ImageBitmap | undefined;
  const tried: string[] = [];
  for (const numbering of ['onepixel', 'onetile'] as const) {
    const candidate = levelWithin(d, maxSide, numbering);
    const url = tileUrl(candidate.directory, 0, 0);
    const tile = await fetchTile(url);
    const expected = tileExtent(d, candidate, 0, 0);
    if (tile && tile.width === expected.width && tile.height === expected.height) {
      level = candidate;
      first = tile;
      break;
    }
    tried.push(tile ? `${tileName(url)} is ${tile.width}×${tile.height}, expected ${expected.width}×${expected.height}` : `${tileName(url)}: not found on the server`);
    tile?.close();
  }
  if (!level || !first) throw new Error(`no level of the pyramid fits (${tried.join('; ')})`);
  const { width, height } = level;
  const canvas = typeof OffscreenCanvas !== 'undefined' ? new OffscreenCanvas(width, height) : Object.assign(document.createElement('canvas'), { width, height });
  const context = canvas.getContext('2d') as OffscreenCanvasRenderingContext2D | CanvasRenderingContext2D | null;
  if (!context) throw new Error('no 2D canvas to put the tiles together');
  context.drawImage(first, 0, 0);
  first.close();
  const tiles = levelTiles(d, level).slice(1);
  let next = 0;
  const worker = async (): Promise<void> => {
    while (next < tiles.length) {
      const t = tiles[next++];
      const url = tileUrl(level.directory, t.column, t.row);
      const tile = await fetchTile(url);
      if (!tile) throw new Error(`${tileName(url)}: not found on the server`);
      context.drawImage(tile, t.left, t.top);
      tile.close();
    }
  };
  await Promise.all(Array.from({ length: Math.min(TILES_IN_FLIGHT, tiles.length) }, worker));
  return 'transferToImageBitmap' in canvas ? canvas.transferToImageBitmap() : createImageBitmap(canvas);
}
