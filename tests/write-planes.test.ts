/** encoder/write-planes.ts gives the same bytes, scales, biases and JPEG files as fits.ts. */
import { describe, expect, it } from 'vitest';
import { datasetInfo, encodePlaneFiles as encodeReference, quantizePlanes as quantizeReference } from '../encoder/fits.ts';
import { encodePlaneFiles, quantileRangeBySelection, quantizePlanes } from '../encoder/write-planes.ts';
import { quantileRange } from '../core/quantize.ts';
import { createRandom } from '../core/synthetic.ts';

describe('write-planes', () => {
  it('quantile ranges by selection equal the sorted ones', () => {
    const random = createRandom(4);
    for (const n of [1, 2, 7, 1000, 5000]) {
      const v = Float32Array.from({ length: n }, () => (random() - 0.3) ** 3);
      expect(quantileRangeBySelection(v, 0.0025, 1024)).toEqual(quantileRange(v, 0.0025, 1024));
    }
    const withNaN = Float32Array.from([3, NaN, 1, 2, 5, NaN, 0]);
    expect(quantileRangeBySelection(withNaN, 0.2)).toEqual(quantileRange(withNaN, 0.2));
  });

  it('quantizes and writes planes exactly like fits.ts', async () => {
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
