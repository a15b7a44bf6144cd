/**
 * Faster drop-in versions of fits.ts's quantizePlanes and encodePlaneFiles, same
 * results: at 4096² their single-threaded loops and one-at-a-time JPEG encodes took
 * longer than decoding the whole stack (docs/encode-speed.md).
 *
 * - quantile ranges by selection (quickselect) instead of a full sort of the sample;
 *   the same strided sample and the same order statistics, so the same range;
 * - the quantize loop inlined (the same expression as quantizeValue, so the same bytes);
 * - JPEG files encoded two at a time (sharp runs each on a libuv thread: both cores).
 */
import sharp from 'sharp';
import type { RtiInfo } from '../core/format.ts';
import { DEFAULT_QUANTILE, rangeToScaleBias, widenRange, type PlaneRange } from '../core/quantize.ts';

/** k-th smallest of a (reordered in place), Floyd–Rivest-free Hoare quickselect. */
function select(a: Float64Array, k: number, lo = 0, hi = a.length - 1): number {
  while (hi > lo) {
    const pivot = a[(lo + hi) >> 1];
    let i = lo;
    let j = hi;
    while (i <= j) {
      while (a[i] < pivot) i++;
      while (a[j] > pivot) j--;
      if (i <= j) {
        const t = a[i];
        a[i] = a[j];
        a[j] = t;
        i++;
        j--;
      }
    }
    if (k <= j) hi = j;
    else if (k >= i) lo = i;
    else return a[k];
  }
  return a[k];
}

/** quantileRange (core/quantize.ts) by selection: identical result for finite values. */
export function quantileRangeBySelection(values: ArrayLike<number>, quantile = DEFAULT_QUANTILE, maxSamples = 1 << 20): PlaneRange {
  const n = values.length;
  const step = Math.max(1, Math.floor(n / maxSamples));
  const sample = new Float64Array(Math.ceil(n / step));
  let k = 0;
  for (let i = 0; i < n; i += step) sample[k++] = values[i];
  const s = sample.subarray(0, k);
  // NaN sorts last in TypedArray sort; selection would misplace it, so fall back
  for (let i = 0; i < k; i++) if (s[i] !== s[i]) return widenRange(...sortedPair(s, quantile));
  const lo = select(s, Math.min(k - 1, Math.floor(quantile * (k - 1))));
  const hi = select(s, Math.max(0, Math.ceil((1 - quantile) * (k - 1))));
  return widenRange(lo, hi);
}

function sortedPair(s: Float64Array, quantile: number): [number, number] {
  const k = s.length;
  const sorted = s.sort();
  return [sorted[Math.min(k - 1, Math.floor(quantile * (k - 1)))], sorted[Math.max(0, Math.ceil((1 - quantile) * (k - 1)))]];
}

/**
 * Quantize float coefficient planes to bytes, filling info.materials[0].scale/bias.
 * With `shared`, every plane gets the same step (the widest plane's quantile range),
 * centred on its own range: equal error per plane, so low-variance planes become
 * low-contrast images that JPEG stores almost for free. lrgb albedo planes keep
 * scale 1, bias 0 (FORMAT.md).
 */
export function quantizePlanes(planeData: Float32Array[], info: RtiInfo, shared: boolean, quantileSamples = 1 << 20): { bytes: Uint8Array[] } {
  const fixed = (p: number): boolean => info.colorspace === 'lrgb' && p < 3;
  const ranges = planeData.map((plane, p) => (fixed(p) ? { min: 0, max: 1 } : quantileRangeBySelection(plane, undefined, quantileSamples)));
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
