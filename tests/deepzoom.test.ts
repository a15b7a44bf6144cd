import { describe, expect, it } from 'vitest';
import { levelTiles, levelWithin, parseDeepZoom } from '../core/deepzoom.ts';

// as libvips (sharp's tile()) writes it; RELIGHT's differ in Format="jpg" and the tile size
const LIBVIPS = `<?xml version="1.0" encoding="UTF-8"?>
<Image xmlns="http://schemas.microsoft.com/deepzoom/2008"
  Format="jpeg"
  Overlap="1"
  TileSize="254"
  >
  <Size 
    Height="3000"
    Width="4000"
  />
</Image>`;

describe('Deep Zoom descriptors and levels', () => {
  it('parses a descriptor', () => {
    expect(parseDeepZoom(LIBVIPS)).toEqual({ tileSize: 254, overlap: 1, format: 'jpeg', width: 4000, height: 3000 });
    expect(parseDeepZoom('<Image TileSize="256" Overlap="0" Format="jpg"><Size Width="5" Height="7"/></Image>')).toEqual({ tileSize: 256, overlap: 0, format: 'jpg', width: 5, height: 7 });
  });

  it('names what is wrong in a bad descriptor', () => {
    expect(() => parseDeepZoom('<html>')).toThrow(/expected a Deep Zoom descriptor/);
    expect(() => parseDeepZoom(LIBVIPS.replace('TileSize="254"', 'TileSize="x"'))).toThrow('expected an integer of at least 1 for TileSize but found "x"');
    expect(() => parseDeepZoom(LIBVIPS.replace(/Width="\d+"/, ''))).toThrow('expected an integer of at least 1 for Width but found none');
    expect(() => parseDeepZoom(LIBVIPS.replace('Format="jpeg"', 'Format="webp"'))).toThrow('expected Format "jpg", "jpeg" or "png" but found "webp"');
  });

  it('numbers levels from 1 × 1 (the standard, rounding up) or from one tile (RELIGHT, rounding down)', () => {
    const d = { width: 4001, height: 3000, tileSize: 256 };
    // standard: level 12 is the full size, each level below half of it, rounded up
    expect(levelWithin(d, 8192, 'onepixel')).toEqual({ directory: 12, width: 4001, height: 3000 });
    expect(levelWithin(d, 4000, 'onepixel')).toEqual({ directory: 11, width: 2001, height: 1500 });
    expect(levelWithin(d, 300, 'onepixel')).toEqual({ directory: 8, width: 251, height: 188 });
    expect(levelWithin(d, 1, 'onepixel')).toEqual({ directory: 0, width: 1, height: 1 });
    // RELIGHT's deepzoom.cpp: 4001, 2000, 1000, 500, 250 (fits one tile: level 0)
    expect(levelWithin(d, 8192, 'onetile')).toEqual({ directory: 4, width: 4001, height: 3000 });
    expect(levelWithin(d, 4000, 'onetile')).toEqual({ directory: 3, width: 2000, height: 1500 });
    expect(levelWithin(d, 300, 'onetile')).toEqual({ directory: 0, width: 250, height: 187 });
    // (no level smaller than one tile: the smallest there is)
    expect(levelWithin(d, 100, 'onetile')).toEqual({ directory: 0, width: 250, height: 187 });
  });

  it('places tiles with their overlap, the last ones cut at the edge', () => {
    const d = { tileSize: 48, overlap: 1 };
    const tiles = levelTiles(d, { width: 128, height: 100 });
    expect(tiles).toHaveLength(9);
    expect(tiles[0]).toEqual({ column: 0, row: 0, left: 0, top: 0 });
    expect(tiles[1]).toEqual({ column: 1, row: 0, left: 47, top: 0 });
    expect(tiles[8]).toEqual({ column: 2, row: 2, left: 95, top: 95 });
    expect(levelTiles(d, { width: 64, height: 50 }).map((t) => [t.column, t.row])).toEqual([[0, 0], [1, 0], [0, 1], [1, 1]]);
  });
});
