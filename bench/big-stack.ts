/**
 * A large non-square JPEG stack for memory checks beyond the encode-speed bench's square
 * ones (stop 20: hsh 48 on 6000 × 4000 × 40, whose float planes pass what one WebAssembly
 * memory holds):
 *
 *   npx tsx bench/big-stack.ts [--width 6000] [--height 4000] [--lights 40] [--format jpg|png]
 *   /usr/bin/time -f "%e s, %M KB" npx rti encode .tmp/speed/stack-6000x4000-40/dirs.lp -o /tmp/big --basis hsh --planes 48 --srgb
 *
 * The bench's 1024² synthetic tile (rendered by `npx tsx bench/encode-speed.ts` into
 * .tmp/speed/tile-1024-60, or here if missing) repeated over the frame, with ±2 levels of
 * noise, at q90: smooth files (about 0.8 bits a pixel), which favour the coefficient path.
 */
import { existsSync, promises as fs } from 'node:fs';
import path from 'node:path';
import sharp from 'sharp';
import { writeSampleCapture } from '../encoder/sample.ts';
import { argValue } from './args.ts';

const TMP = path.resolve(import.meta.dirname, '../.tmp/speed');
const width = Number(argValue('width', '6000'));
const height = Number(argValue('height', '4000'));
const lights = Number(argValue('lights', '40'));
// (png: lossless files, which take the decoded-pixel path, not the coefficients)
const format = argValue('format', 'jpg');
if (format !== 'jpg' && format !== 'png') throw new Error(`--format: expected jpg or png, found "${format}"`);
const tile = path.join(TMP, 'tile-1024-60');
if (!existsSync(path.join(tile, 'complete'))) {
  console.log('rendering the 1024² synthetic scene under 60 lights…');
  await writeSampleCapture(tile, { width: 1024, height: 1024, lights: 60, format: 'png', seed: 3 });
  await fs.writeFile(path.join(tile, 'complete'), '');
}
const dir = path.join(TMP, `stack-${width}x${height}-${lights}${format === 'png' ? '-png' : ''}`);
await fs.mkdir(dir, { recursive: true });
const rows = (await fs.readFile(path.join(tile, 'dirs.lp'), 'utf8')).trim().split('\n');
const out = [String(Math.min(lights, rows.length - 1))];
for (const row of rows.slice(1, lights + 1)) {
  const [name, ...rest] = row.split(/\s+/);
  const { data, info } = await sharp(path.join(tile, name)).raw().toBuffer({ resolveWithObject: true });
  const big = Buffer.alloc(width * height * 3);
  for (let y = 0; y < height; y++) {
    const src = (y % info.height) * info.width * 3;
    for (let x = 0; x < width; x += info.width) data.copy(big, (y * width + x) * 3, src, src + Math.min(info.width, width - x) * 3);
  }
  let noise = (out.length + 1) * 0x9e3779b1;
  for (let p = 0; p < big.length; p++) {
    noise = (noise * 1103515245 + 12345) >>> 0;
    const v = big[p] + ((noise >>> 16) % 5) - 2;
    big[p] = v < 0 ? 0 : v > 255 ? 255 : v;
  }
  const file = name.replace(/\.png$/, `.${format}`);
  const image = sharp(big, { raw: { width, height, channels: 3 } });
  await (format === 'png' ? image.png({ compressionLevel: 1 }) : image.jpeg({ quality: 90 })).toFile(path.join(dir, file));
  out.push([file, ...rest].join(' '));
}
await fs.writeFile(path.join(dir, 'dirs.lp'), out.join('\n') + '\n');
console.log(`wrote ${dir}`);
