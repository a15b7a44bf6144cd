/** encoder/write-planes.ts gives the same bytes, scales, biases and JPEG files as a straightforward reference. */
import { describe, expect, it } from 'vitest';
import sharp from 'sharp';
import type { RtiInfo } from '../core/format.ts';
import { quantizeValue, rangeToScaleBias } from '../core/quantize.ts';
import { datasetInfo } from '../encoder/fits.ts';
import { encodePlaneFiles, quantizePlanes } from '../encoder/write-planes.ts';
import { quantileRange, widenRange, type PlaneRange } from '../core/quantize.ts';
import { createRandom } from '../core/synthetic.ts';

/* Quantile range by a full sort of the same strided sample. */
function sortedQuantileRange(values: ArrayLike<number>, quantile = 0.0025, maxSamples = 1 << 20): PlaneRange {
  const n = values.length;
  const step = Math.max(1, Math.floor(n / maxSamples));
  const sample = new Float64Array(Math.ceil(n / step));
  let k = 0;
  for (let i = 0; i < n; i += step) sample[k++] = values[i];
  const sorted = sample.subarray(0, k).sort();
  return widenRange(sorted[Math.min(k - 1, Math.floor(quantile * (k - 1)))], sorted[Math.max(0, Math.ceil((1 - quantile) * (k - 1)))]);
}

/* The straightforward implementations (sort-based quantiles, one JPEG at a time) the fast ones must match. */
/**
 * Quantize float coefficient planes to bytes, filling info.materials[0].scale/bias.
 * With `shared`, every plane gets the same step (the widest plane's quantile range),
 * centred on its own range: equal error per plane, so low-variance planes become
 * low-contrast images that JPEG stores almost for free. lrgb albedo planes keep
 * scale 1, bias 0 (FORMAT.md).
 */
function quantizeReference(planeData: Float32Array[], info: RtiInfo, shared: boolean): { bytes: Uint8Array[] } {
  const fixed = (p: number): boolean => info.colorspace === 'lrgb' && p < 3;
  const ranges = planeData.map((plane, p) => (fixed(p) ? { min: 0, max: 1 } : sortedQuantileRange(plane)));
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
    for (let i = 0; i < plane.length; i++) out[i] = quantizeValue(plane[i], scale, bias);
    return out;
  });
  return { bytes };
}

/** JPEG files (4:4:4) of byte planes, three planes per file as R, G, B. */
async function encodeReference(bytes: Uint8Array[], width: number, height: number, quality: number, mozjpeg: boolean): Promise<Buffer[]> {
  const pixels = width * height;
  const files = Math.ceil(bytes.length / 3);
  const out: Buffer[] = [];
  for (let j = 0; j < files; j++) {
    const rgb = new Uint8Array(pixels * 3);
    for (let c = 0; c < 3; c++) {
      const src = bytes[3 * j + c];
      if (!src) continue;
      for (let i = 0; i < pixels; i++) rgb[3 * i + c] = src[i];
    }
    out.push(await sharp(rgb, { raw: { width, height, channels: 3 } }).jpeg({ quality, chromaSubsampling: '4:4:4', mozjpeg }).toBuffer());
  }
  return out;
}

describe('write-planes', () => {
  it('quantile ranges by selection equal the sorted ones', () => {
    const random = createRandom(4);
    for (const n of [1, 2, 7, 1000, 5000]) {
      const v = Float32Array.from({ length: n }, () => (random() - 0.3) ** 3);
      expect(quantileRange(v, 0.0025, 1024)).toEqual(sortedQuantileRange(v, 0.0025, 1024));
    }
    const withNaN = Float32Array.from([3, NaN, 1, 2, 5, NaN, 0]);
    expect(quantileRange(withNaN, 0.2)).toEqual(sortedQuantileRange(withNaN, 0.2));
  });

  it('quantizes and writes planes exactly like the reference', async () => {
    const random = createRandom(9);
    const [w, h] = [33, 21];
    const planes = Array.from({ length: 9 }, (_, j) => Float32Array.from({ length: w * h }, () => (random() - 0.5) * (j + 1)));
    for (const shared of [true, false]) {
      const describe = { width: w, height: h, basis: 'hsh' as const, planes: 9, quality: 85, resolution: 12, colorProfile: 'sRGB' as const, lights: [[0, 0, 1] as [number, number, number]] };
      const a = datasetInfo(describe);
      const b = datasetInfo(describe);
      const ref = quantizeReference(planes, a, shared);
      const ours = quantizePlanes(planes, b, shared);
      expect(b.materials).toEqual(a.materials);
      ours.bytes.forEach((bytes, j) => expect(Buffer.compare(Buffer.from(bytes), Buffer.from(ref.bytes[j]))).toBe(0));
      const [x, y] = [await encodeReference(ref.bytes, w, h, 85, false), await encodePlaneFiles(ours.bytes, w, h, 85, false)];
      y.forEach((jpeg, j) => expect(jpeg.equals(x[j])).toBe(true));
    }
  });
});
