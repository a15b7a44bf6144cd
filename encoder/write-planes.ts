/**
 * Plane quantization and JPEG writing, built for speed (the first versions' loops and
 * one-at-a-time JPEG encodes, at 4096² their single-threaded loops and one-at-a-time JPEG encodes took
 * longer than decoding the whole stack (docs/encode-speed.md).
 *
 * - quantile ranges by selection (core/quantize.ts);
 * - the quantize loop inlined (the same expression as quantizeValue, so the same bytes);
 * - JPEG files encoded two at a time (sharp runs each on a libuv thread: both cores).
 */
import sharp from 'sharp';
import type { RtiInfo } from '../core/format.ts';
import { quantileRange, rangeToScaleBias } from '../core/quantize.ts';

/**
 * Quantize float coefficient planes to bytes, filling info.materials[0].scale/bias.
 * With `shared`, every plane gets the same step (the widest plane's quantile range),
 * centred on its own range: equal error per plane, so low-variance planes become
 * low-contrast images that JPEG stores almost for free. lrgb albedo planes keep
 * scale 1, bias 0 (FORMAT.md).
 */
export function quantizePlanes(planeData: Float32Array[], info: RtiInfo, shared: boolean, quantileSamples = 1 << 20): { bytes: Uint8Array[] } {
  const fixed = (p: number): boolean => info.colorspace === 'lrgb' && p < 3;
  const ranges = planeData.map((plane, p) => (fixed(p) ? { min: 0, max: 1 } : quantileRange(plane, undefined, quantileSamples)));
  const step = Math.max(...ranges.map((r, p) => (fixed(p) ? 0 : r.max - r.min)));
  info.materials[0].scale = [];
  info.materials[0].bias = [];
  const bytes = planeData.map((plane, p) => {
    let range = ranges[p];
    if (shared && !fixed(p)) {
      const mid = (range.min + range.max) / 2;
      range = { min: mid - step / 2, max: mid + step / 2 };
    }
    const { scale, bias } = rangeToScaleBias(range);
    info.materials[0].scale.push(scale);
    info.materials[0].bias.push(bias);
    const out = new Uint8Array(plane.length);
    for (let i = 0; i < plane.length; i++) {
      const b = Math.round((plane[i] / scale + bias) * 255);
      out[i] = b < 0 ? 0 : b > 255 ? 255 : b;
    }
    return out;
  });
  return { bytes };
}

/** JPEG files (4:4:4) of byte planes, three planes per file as R, G, B; `concurrency` files at a time. */
export async function encodePlaneFiles(bytes: Uint8Array[], width: number, height: number, quality: number, mozjpeg: boolean, concurrency = 2): Promise<Buffer[]> {
  const pixels = width * height;
  const files = Math.ceil(bytes.length / 3);
  const out: Buffer[] = new Array(files);
  let next = 0;
  const work = async (): Promise<void> => {
    while (next < files) {
      const j = next++;
      const rgb = new Uint8Array(pixels * 3);
      for (let c = 0; c < 3; c++) {
        const src = bytes[3 * j + c];
        if (!src) continue;
        for (let i = 0, o = c; i < pixels; i++, o += 3) rgb[o] = src[i];
      }
      out[j] = await sharp(rgb, { raw: { width, height, channels: 3 } }).jpeg({ quality, chromaSubsampling: '4:4:4', mozjpeg }).toBuffer();
    }
  };
  await Promise.all(Array.from({ length: Math.min(concurrency, files) }, work));
  return out;
}
