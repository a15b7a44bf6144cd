/**
 * Deep Zoom pyramids of plane files (FORMAT.md, "Tiled layouts": `plane_k.dzi`, an XML
 * descriptor, and `plane_k_files/<level>/<x>_<y>.<format>`): the descriptor and the level
 * and tile arithmetic, for the viewer that reads them and the tests of the encoder that
 * writes them. Levels are numbered either way (LevelNumbering).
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
export function tileExtent(d: Pick<DeepZoomDescriptor, 'tileSize' | 'overlap'>, size: { width: number; height: number }, column: number, row: number): { width: number; height: number } {
  const side = (i: number, n: number): number => Math.min(n, (i + 1) * d.tileSize + d.overlap) - Math.max(0, i * d.tileSize - d.overlap);
  return { width: side(column, size.width), height: side(row, size.height) };
}
