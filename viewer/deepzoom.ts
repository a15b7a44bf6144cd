/**
 * Deep Zoom plane files, as RELIGHT writes a large dataset (FORMAT.md, "Tiled layouts"):
 * `plane_k.dzi` (an XML descriptor) and `plane_k_files/<level>/<x>_<y>.<format>`. The viewer
 * reads one level of the pyramid, the largest that fits the GPU's texture limit, and puts its
 * tiles together into one image: the same texture a single-file plane gives (no tiled
 * rendering). The descriptor and tile arithmetic are pure; only the tile loading uses fetch
 * and a 2D canvas.
 */

export interface DeepZoomDescriptor {
  tileSize: number;
  overlap: number;
  /** The tiles' file extension (Format: "jpg", "jpeg", "png"). */
  format: string;
  width: number;
  height: number;
}

/**
 * Parse a .dzi descriptor; throws an Error naming what is missing or malformed.
 *
 * @example
 * parseDeepZoom('<Image TileSize="256" Overlap="1" Format="jpg"><Size Width="4000" Height="3000"/></Image>')
 * // { tileSize: 256, overlap: 1, format: 'jpg', width: 4000, height: 3000 }
 */
export function parseDeepZoom(xml: string): DeepZoomDescriptor {
  const image = /<Image\b([^>]*)>/i.exec(xml);
  const size = /<Size\b([^>]*)\/?>/i.exec(xml);
  if (!image || !size) throw new Error('expected a Deep Zoom descriptor (<Image …><Size …/></Image>)');
  const attribute = (tag: string, name: string): string | undefined => new RegExp(`\\b${name}\\s*=\\s*"([^"]*)"`, 'i').exec(tag)?.[1];
  const integer = (tag: string, name: string, min: number): number => {
    const text = attribute(tag, name);
    const value = Number(text);
    if (text === undefined || !Number.isInteger(value) || value < min) throw new Error(`expected an integer of at least ${min} for ${name} but found ${text === undefined ? 'none' : `"${text}"`}`);
    return value;
  };
  const format = attribute(image[1], 'Format') ?? '';
  if (!/^(jpe?g|png)$/i.test(format)) throw new Error(`expected Format "jpg", "jpeg" or "png" but found "${format}"`);
  return {
    tileSize: integer(image[1], 'TileSize', 1),
    overlap: integer(image[1], 'Overlap', 0),
    format: format.toLowerCase(),
    width: integer(size[1], 'Width', 1),
    height: integer(size[1], 'Height', 1),
  };
}

/** The pyramid's top level (the full image): levels halve the size (rounding up) down to 1×1 at level 0. */
export function topLevel(d: Pick<DeepZoomDescriptor, 'width' | 'height'>): number {
  return Math.ceil(Math.log2(Math.max(d.width, d.height)));
}

/** The size of level `level`. */
export function levelSize(d: Pick<DeepZoomDescriptor, 'width' | 'height'>, level: number): { width: number; height: number } {
  const f = 2 ** (topLevel(d) - level);
  return { width: Math.ceil(d.width / f), height: Math.ceil(d.height / f) };
}

/** The highest level whose sides are at most maxSide (level 0 is 1×1). */
export function levelWithin(d: Pick<DeepZoomDescriptor, 'width' | 'height'>, maxSide: number): number {
  let level = topLevel(d);
  while (level > 0) {
    const s = levelSize(d, level);
    if (Math.max(s.width, s.height) <= maxSide) break;
    level--;
  }
  return level;
}

/** The tiles of a level: column, row, and where each tile's first pixel lands in the level's image (tiles carry `overlap` pixels from their neighbours). */
export function levelTiles(d: DeepZoomDescriptor, level: number): { column: number; row: number; left: number; top: number }[] {
  const { width, height } = levelSize(d, level);
  const tiles: { column: number; row: number; left: number; top: number }[] = [];
  for (let row = 0; row * d.tileSize < height; row++)
    for (let column = 0; column * d.tileSize < width; column++)
      tiles.push({ column, row, left: column * d.tileSize - (column > 0 ? d.overlap : 0), top: row * d.tileSize - (row > 0 ? d.overlap : 0) });
  return tiles;
}

/** Tiles fetched at a time. */
const TILES_IN_FLIGHT = 8;

/**
 * One level of a Deep Zoom plane as one image: the largest level within maxSide, its tiles
 * fetched (`fetchTile(url)` returns the decoded tile) and drawn in place.
 */
export async function loadDeepZoomLevel(
  dziUrl: URL,
  d: DeepZoomDescriptor,
  maxSide: number,
  fetchTile: (url: URL) => Promise<ImageBitmap>,
): Promise<ImageBitmap> {
  const level = levelWithin(d, maxSide);
  const { width, height } = levelSize(d, level);
  const base = dziUrl.pathname.replace(/\.dzi$/i, '_files');
  const canvas = typeof OffscreenCanvas !== 'undefined' ? new OffscreenCanvas(width, height) : Object.assign(document.createElement('canvas'), { width, height });
  const context = canvas.getContext('2d') as OffscreenCanvasRenderingContext2D | CanvasRenderingContext2D | null;
  if (!context) throw new Error('no 2D canvas to put the tiles together');
  const tiles = levelTiles(d, level);
  let next = 0;
  const worker = async (): Promise<void> => {
    while (next < tiles.length) {
      const t = tiles[next++];
      const url = new URL(`${base}/${level}/${t.column}_${t.row}.${d.format}`, dziUrl);
      const tile = await fetchTile(url);
      context.drawImage(tile, t.left, t.top);
      tile.close();
    }
  };
  await Promise.all(Array.from({ length: Math.min(TILES_IN_FLIGHT, tiles.length) }, worker));
  return 'transferToImageBitmap' in canvas ? canvas.transferToImageBitmap() : createImageBitmap(canvas);
}
