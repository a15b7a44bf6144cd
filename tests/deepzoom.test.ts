import { describe, expect, it } from 'vitest';
import { levelSize, levelTiles, levelWithin, parseDeepZoom, topLevel } from '../viewer/deepzoom.ts';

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

  it('halves each level, rounding up, down to 1 × 1 at level 0', () => {
    const d = { width: 4000, height: 3000 };
    expect(topLevel(d)).toBe(12);
    expect(levelSize(d, 12)).toEqual({ width: 4000, height: 3000 });
    expect(levelSize(d, 11)).toEqual({ width: 2000, height: 1500 });
    expect(levelSize(d, 9)).toEqual({ width: 500, height: 375 });
    expect(levelSize(d, 8)).toEqual({ width: 250, height: 188 });
    expect(levelSize(d, 0)).toEqual({ width: 1, height: 1 });
    expect(levelWithin(d, 4096)).toBe(12);
    expect(levelWithin(d, 3999)).toBe(11);
    expect(levelWithin(d, 1)).toBe(0);
  });

  it('places tiles with their overlap, the last ones cut at the edge', () => {
    const d = { tileSize: 48, overlap: 1, format: 'jpeg', width: 128, height: 100 };
    const tiles = levelTiles(d, topLevel(d));
    expect(tiles).toHaveLength(9);
    expect(tiles[0]).toEqual({ column: 0, row: 0, left: 0, top: 0 });
    expect(tiles[1]).toEqual({ column: 1, row: 0, left: 47, top: 0 });
    expect(tiles[8]).toEqual({ column: 2, row: 2, left: 95, top: 95 });
    // level 6: 64 × 50, two tiles by two
    expect(levelTiles(d, 6).map((t) => [t.column, t.row])).toEqual([[0, 0], [1, 0], [0, 1], [1, 1]]);
  });
});
