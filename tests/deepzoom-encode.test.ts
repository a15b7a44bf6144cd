import { promises as fs } from 'node:fs';
import path from 'node:path';
import sharp, { type OverlayOptions } from 'sharp';
import { describe, expect, it } from 'vitest';
import { levelTiles, levelWithin, parseDeepZoom } from '../core/deepzoom.ts';
import { encodeStack } from '../encoder/encode.ts';
import { captureFixture, makeTempDir } from './helpers.ts';

/** Every file under a folder, relative to it, with its size. */
async function files(dir: string, prefix = ''): Promise<Map<string, number>> {
  const out = new Map<string, number>();
  for (const e of await fs.readdir(dir, { withFileTypes: true })) {
    const p = path.join(dir, e.name);
    if (e.isDirectory()) for (const [k, v] of await files(p, `${prefix}${e.name}/`)) out.set(k, v);
    else out.set(`${prefix}${e.name}`, (await fs.stat(p)).size);
  }
  return out;
}

/** The full-size level of plane_j's pyramid put together, as its descriptor and RELIGHT's level numbering place the tiles (core/deepzoom.ts). */
async function topLevel(dir: string, j: number): Promise<Buffer> {
  const d = parseDeepZoom(await fs.readFile(path.join(dir, `plane_${j}.dzi`), 'utf8'));
  const level = levelWithin(d, Infinity, 'onetile');
  const composite: OverlayOptions[] = levelTiles(d, level).map((t) => ({ input: path.join(dir, `plane_${j}_files`, String(level.directory), `${t.column}_${t.row}.${d.format}`), left: t.left, top: t.top }));
  return sharp({ create: { width: level.width, height: level.height, channels: 3, background: { r: 0, g: 0, b: 0 } } }).composite(composite).removeAlpha().raw().toBuffer();
}

describe('--layout deepzoom', () => {
  const capture = captureFixture({ width: 100, height: 76, lights: 20 });

  it('writes each plane file as a pyramid numbered as RELIGHT does, nearly the single files at full size', async () => {
    const out = await makeTempDir();
    const common = { input: capture.lp, basis: 'pca' as const, planes: 6, quality: 85, colorProfile: 'sRGB' as const };
    const single = await encodeStack({ ...common, output: path.join(out, 'image') });
    const tiled = await encodeStack({ ...common, output: path.join(out, 'dz'), layout: 'deepzoom', deepZoomTile: 32 });
    const written = await files(path.join(out, 'dz'));
    expect([...written.keys()].filter((f) => f.endsWith('.jpg'))).toEqual([]);
    expect([...written.keys()].filter((f) => f.endsWith('.dzi')).sort()).toEqual(['plane_0.dzi', 'plane_1.dzi']);
    // bytes as on disk
    expect(tiled.bytes).toBe([...written.values()].reduce((a, b) => a + b, 0));
    const info = JSON.parse(await fs.readFile(path.join(out, 'dz', 'info.json'), 'utf8'));
    expect(info.rti.layout).toBe('deepzoom');
    expect(tiled.layout).toBe('deepzoom');
    expect(single.layout).toBe('image');
    const dzi = await fs.readFile(path.join(out, 'dz', 'plane_0.dzi'), 'utf8');
    expect(dzi).toMatch(/TileSize="32"/);
    expect(dzi).toMatch(/Overlap="0"/);
    expect(dzi).toMatch(/Height="76"/);
    expect(dzi).toMatch(/Width="100"/);
    // RELIGHT's numbering: 100 → 50 → 25 (fits one 32-pixel tile): levels 2, 1, 0
    expect([...written.keys()].filter((f) => f.startsWith('plane_0_files/')).map((f) => f.split('/')[1]).filter((v, i, a) => a.indexOf(v) === i).sort()).toEqual(['0', '1', '2']);
    for (let j = 0; j < 2; j++) {
      const expected = await sharp(path.join(out, 'image', `plane_${j}.jpg`)).removeAlpha().raw().toBuffer();
      const got = await topLevel(path.join(out, 'dz'), j);
      let sum = 0;
      let max = 0;
      for (let i = 0; i < expected.length; i++) {
        const d = Math.abs(expected[i] - got[i]);
        sum += d;
        max = Math.max(max, d);
      }
      // the tiles start on the 8×8 block grid: re-encoding at the file's quality changes little
      expect(sum / expected.length).toBeLessThan(0.5);
      expect(max).toBeLessThanOrEqual(12);
    }
    expect(single.fitPsnr).toBe(tiled.fitPsnr);
    await fs.rm(out, { recursive: true, force: true });
  });

  it('names the option in the error for another layout', async () => {
    const out = await makeTempDir();
    await expect(encodeStack({ input: capture.lp, output: path.join(out, 'x'), layout: 'tiles' as never })).rejects.toThrow(/Expected one of image, deepzoom for layout but received "tiles"/);
    await fs.rm(out, { recursive: true, force: true });
  });
});
