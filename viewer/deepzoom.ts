/**
 * Deep Zoom plane files, as RELIGHT writes a large dataset (FORMAT.md, "Tiled layouts"):
 * `plane_k.dzi` (an XML descriptor) and `plane_k_files/<level>/<x>_<y>.<format>`, levels
 * numbered either way (LevelNumbering). The viewer
 * reads one level of the pyramid, the largest that fits the GPU's texture limit, and puts its
 * tiles together into one image: the same texture a single-file plane gives (no tiled
 * rendering). The descriptor and tile arithmetic are pure; only the tile loading uses fetch
 * and a 2D canvas.
 */

export interface DeepZoomDescriptor {
  tileSize: number;
  overlap: number;
  /** The tiles' file extension, as the descriptor spells it (Format: "jpg", "jpeg", "png"). */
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
    format,
    width: integer(size[1], 'Width', 1),
    height: integer(size[1], 'Height', 1),
  };
}

/**
 * How a pyramid numbers its levels. `onepixel`: the Deep Zoom standard (libvips' default,
 * OpenLIME's "deepzoom1px"): level 0 is 1×1, each level twice the one below, rounding up.
 * `onetile`: RELIGHT's (OpenLIME's "deepzoom"): level 0 is the first that fits in one
 * tile, sizes halved rounding down.
 */
export type LevelNumbering = 'onepixel' | 'onetile';

/** The level of a pyramid whose sides are at most maxSide, largest first: its directory number and size. */
export function levelWithin(d: Pick<DeepZoomDescriptor, 'width' | 'height' | 'tileSize'>, maxSide: number, numbering: LevelNumbering): { directory: number; width: number; height: number } {
  if (numbering === 'onepixel') {
    const top = Math.ceil(Math.log2(Math.max(d.width, d.height)));
    for (let halvings = 0; ; halvings++) {
      const f = 2 ** halvings;
      const width = Math.ceil(d.width / f);
      const height = Math.ceil(d.height / f);
      if (Math.max(width, height) <= maxSide || halvings === top) return { directory: top - halvings, width, height };
    }
  }
  // RELIGHT's levels: halve (rounding down) until both sides fit in one tile
  let levels = 1;
  for (let w = d.width, h = d.height; w > d.tileSize || h > d.tileSize; w >>= 1, h >>= 1) levels++;
  for (let halvings = 0; ; halvings++) {
    const width = Math.max(1, d.width >> halvings);
    const height = Math.max(1, d.height >> halvings);
    if (Math.max(width, height) <= maxSide || halvings === levels - 1) return { directory: levels - 1 - halvings, width, height };
  }
}

/** The tiles of a level of this size: column, row, and where each tile's first pixel lands (tiles carry `overlap` pixels from their neighbours). */
export function levelTiles(d: Pick<DeepZoomDescriptor, 'tileSize' | 'overlap'>, size: { width: number; height: number }): { column: number; row: number; left: number; top: number }[] {
  const tiles: { column: number; row: number; left: number; top: number }[] = [];
  for (let row = 0; row * d.tileSize < size.height; row++)
    for (let column = 0; column * d.tileSize < size.width; column++)
      tiles.push({ column, row, left: column * d.tileSize - (column > 0 ? d.overlap : 0), top: row * d.tileSize - (row > 0 ? d.overlap : 0) });
  return tiles;
}

/** The size tile (column, row) of a level has: the tile plus its overlaps, cut at the level's edges. */
function tileExtent(d: Pick<DeepZoomDescriptor, 'tileSize' | 'overlap'>, size: { width: number; height: number }, column: number, row: number): { width: number; height: number } {
  const side = (i: number, n: number): number => Math.min(n, (i + 1) * d.tileSize + d.overlap) - Math.max(0, i * d.tileSize - d.overlap);
  return { width: side(column, size.width), height: side(row, size.height) };
}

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
  const name = (url: URL): string => url.pathname.split('/').slice(-3).join('/');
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
    tried.push(tile ? `${name(url)} is ${tile.width}×${tile.height}, expected ${expected.width}×${expected.height}` : `${name(url)}: not found on the server`);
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
      if (!tile) throw new Error(`${name(url)}: not found on the server`);
      context.drawImage(tile, t.left, t.top);
      tile.close();
    }
  };
  await Promise.all(Array.from({ length: Math.min(TILES_IN_FLIGHT, tiles.length) }, worker));
  return 'transferToImageBitmap' in canvas ? canvas.transferToImageBitmap() : createImageBitmap(canvas);
}
