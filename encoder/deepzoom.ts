/**
 * `--layout deepzoom`: the written plane files as Deep Zoom pyramids, RELIGHT's layout for
 * large images (FORMAT.md "Tiled layouts": `plane_k.dzi` + `plane_k_files/<level>/<x>_<y>.jpg`),
 * which OpenLIME renders tile by tile and our viewer reads at the largest level its GPU takes.
 * Each plane_k.jpg is decoded and tiled by libvips (sharp's tile()) at the file's own quality
 * and quantization table, then removed. Levels are numbered as RELIGHT's deepzoom.cpp numbers
 * them (level 0 the first that fits one tile: OpenLIME's "deepzoom" layout; the arithmetic
 * the viewer reads them by is core/deepzoom.ts), and info.json
 * says `rti.layout: "deepzoom"`. Tiles of 256 pixels without overlap start on the 8×8
 * block grid, so the full-size level re-quantizes blocks the file already quantized the same
 * way (nearly lossless: measured in tests/deepzoom-encode.test.ts); the smaller levels are
 * averages of the coefficient planes, as rendering is linear in them.
 */
import { promises as fs } from 'node:fs';
import path from 'node:path';
import { sharp } from './sharp.ts';
import { expandFileQualities, fileTable, type FileQualities } from './write-planes.ts';

/** RELIGHT's tile size without overlap (its other choice, 254 with 1 of overlap, would not keep the 8×8 blocks). */
export const DEEPZOOM_TILE = 256;

/** Bytes of every file under a folder. */
async function folderBytes(dir: string): Promise<number> {
  let total = 0;
  for (const entry of await fs.readdir(dir, { withFileTypes: true })) {
    const p = path.join(dir, entry.name);
    total += entry.isDirectory() ? await folderBytes(p) : (await fs.stat(p)).size;
  }
  return total;
}

/**
 * Replace `files` plane files plane_k.jpg in `folder` by Deep Zoom pyramids; returns the
 * bytes of the pyramids (descriptors and tiles).
 *
 * @example
 * const bytes = await planesToDeepZoom(temporary, 3, 80, 'mrgb');
 */
export async function planesToDeepZoom(folder: string, files: number, quality: FileQualities, colorspace: string | undefined, tileSize = DEEPZOOM_TILE): Promise<number> {
  const qualities = expandFileQualities(quality, files);
  let total = 0;
  // (two files at a time: both cores)
  let next = 0;
  const one = async (j: number): Promise<void> => {
    const source = path.join(folder, `plane_${j}.jpg`);
    const table = fileTable(colorspace, j);
    // (the coefficients as stored: no colour management, RGB as written)
    const { data, info } = await sharp(source, { ignoreIcc: true }).removeAlpha().raw().toBuffer({ resolveWithObject: true });
    await sharp(data, { raw: { width: info.width, height: info.height, channels: 3 } })
      .jpeg({ quality: qualities[j], chromaSubsampling: '4:4:4', optimiseCoding: true, ...(table === undefined ? {} : { quantisationTable: table }) })
      .tile({ size: tileSize, overlap: 0, layout: 'dz', depth: 'onetile' })
      .toFile(path.join(folder, `plane_${j}.dz`));
    await fs.rm(source);
    // (libvips leaves a vips-properties.xml beside the levels: not part of the layout)
    await fs.rm(path.join(folder, `plane_${j}_files`, 'vips-properties.xml'), { force: true });
    // (the sum taken before it is added: `total += await …` would read total before the wait, and lose the other file's)
    const bytes = (await fs.stat(path.join(folder, `plane_${j}.dzi`))).size + (await folderBytes(path.join(folder, `plane_${j}_files`)));
    total += bytes;
  };
  const worker = async (): Promise<void> => {
    while (next < files) await one(next++);
  };
  await Promise.all([worker(), worker()]);
  return total;
}
