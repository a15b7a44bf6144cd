import { describe, expect, it } from 'vitest';
import { parseInfo, stringifyInfo } from '../core/format.ts';
import { FormatError } from '../core/errors.ts';
import { quantileRange, quantizeValue, dequantizeValue, rangeToScaleBias } from '../core/quantize.ts';
import { psnr, ssim } from '../core/metrics.ts';

const ptm = {
  width: 4,
  height: 2,
  format: 'jpg',
  type: 'ptm',
  colorspace: 'rgb',
  nplanes: 18,
  materials: [{ scale: Array(18).fill(1), bias: Array(18).fill(0) }],
};

describe('parseInfo', () => {
  it('accepts a RELIGHT ptm info.json and round-trips it', () => {
    const info = parseInfo(ptm);
    expect(parseInfo(stringifyInfo(info))).toEqual(info);
  });
  const cases: [string, unknown, RegExp][] = [
    ['invalid JSON', '{"width": 4,', /\(root\): not valid JSON/],
    ['missing width', { ...ptm, width: undefined }, /width: expected an integer from 1 .* but found nothing/],
    ['unknown type', { ...ptm, type: 'neural' }, /type: expected one of "ptm", "hsh", "rbf", "bilinear" but found "neural"/],
    ['wrong plane count', { ...ptm, nplanes: 9 }, /nplanes: ptm\/rgb needs 18 planes but found 9/],
    ['short scale', { ...ptm, materials: [{ scale: [1], bias: Array(18).fill(0) }] }, /materials\[0\]\.scale: expected 18 numbers but found 1/],
    ['NaN bias', { ...ptm, materials: [{ scale: Array(18).fill(1), bias: [...Array(17).fill(0), 'x'] }] }, /materials\[0\]\.bias\[17\]: expected a finite number/],
    ['bilinear without resolution', { ...ptm, type: 'bilinear', colorspace: 'mrgb', nplanes: 9, materials: [{ scale: Array(9).fill(1), bias: Array(9).fill(0), range: Array(9).fill(1) }] }, /resolution: expected an integer/],
    ['basis of the wrong length', { ...ptm, type: 'bilinear', colorspace: 'mrgb', nplanes: 3, resolution: 4, basis: [1, 2, 3], materials: [{ scale: [1, 1, 1], bias: [0, 0, 0], range: [1, 1, 1] }] }, /basis: expected 192 bytes/],
  ];
  for (const [name, input, message] of cases) {
    it(`names the field: ${name}`, () => {
      expect(() => parseInfo(input, 'd/info.json')).toThrow(FormatError);
      expect(() => parseInfo(input, 'd/info.json')).toThrow(message);
    });
  }
});

describe('quantization', () => {
  it('maps the quantile range onto 0…255 and clamps outliers', () => {
    const values = Float64Array.from({ length: 10001 }, (_, i) => i / 10000);
    values[0] = -100; // outlier
    const range = quantileRange(values, 0.0025);
    expect(range.min).toBeGreaterThan(0);
    expect(range.max).toBeLessThan(1);
    const { scale, bias } = rangeToScaleBias(range);
    expect(quantizeValue(-100, scale, bias)).toBe(0);
    expect(quantizeValue(range.max, scale, bias)).toBe(255);
    expect(dequantizeValue(quantizeValue(0.5, scale, bias), scale, bias)).toBeCloseTo(0.5, 2);
  });
  it('takes the order statistics of a full sort of its strided sample, on long planes with ties, outliers and any length', () => {
    let seed = 7;
    const random = () => ((seed = (seed * 1103515245 + 12345) >>> 0) / 2 ** 32);
    for (const [length, maxSamples] of [
      [200003, 1 << 20],
      [300001, 100000],
      [65539, 1 << 20],
    ]) {
      // a smooth plane quantized to few levels (ties at the thresholds), with a few outliers
      const values = Float32Array.from({ length }, (_, i) => Math.round(40 * Math.sin(i * 0.0007) + 8 * random()) / 16);
      for (let k = 0; k < 50; k++) values[Math.floor(random() * length)] = (random() - 0.5) * 1e4;
      // and a third of the plane at one value below the rest (the low quantile falls on the tie)
      if (maxSamples < 1 << 20) for (let k = 0; k < length / 3; k++) values[Math.floor(random() * length)] = -3;
      const step = Math.max(1, Math.floor(length / maxSamples));
      const sample = Float64Array.from({ length: Math.ceil(length / step) }, (_, k) => values[k * step]).sort();
      const count = sample.length;
      const range = quantileRange(values, 0.0025, maxSamples);
      expect(range.min).toBe(sample[Math.floor(0.0025 * (count - 1))]);
      expect(range.max).toBe(sample[Math.ceil(0.9975 * (count - 1))]);
    }
  });
  it('gives a finite range for a constant plane', () => {
    const r = quantileRange(new Float32Array(100).fill(0.3));
    expect(r.max - r.min).toBeGreaterThan(0);
  });
});

describe('metrics', () => {
  it('PSNR of a uniform error of 1 level is 48.13 dB; identical images give 100', () => {
    const a = new Uint8Array(300).fill(100);
    const b = new Uint8Array(300).fill(101);
    expect(psnr(a, b)).toBeCloseTo(48.13, 2);
    expect(psnr(a, a)).toBe(100);
  });
  it('SSIM is 1 for identical images and lower for noisy ones', () => {
    const a = Uint8Array.from({ length: 32 * 32 * 3 }, (_, i) => (i * 7) % 256);
    const b = a.map((v, i) => Math.max(0, Math.min(255, v + ((i * 13) % 41) - 20)));
    expect(ssim(a, a, 32, 32)).toBeCloseTo(1, 9);
    expect(ssim(a, b, 32, 32)).toBeLessThan(0.99);
  });
});
