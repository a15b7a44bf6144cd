/**
 * Projection kernels (core/project.ts) against a plain float64 reference, on random
 * small data: the WebAssembly kernels and the JavaScript ones, every mode, 8- and 16-bit
 * samples, linear and non-linear lookup tables, partial blocks, grouped accumulation.
 * Tolerance: 1e-5 of the sum of the absolute terms of each output (float32 rounding of
 * up to a few hundred products; the outputs themselves may cancel to near zero).
 */
import { describe, expect, it } from 'vitest';
import { gram, rowGram, transpose } from '../core/linalg.ts';
import { rowGramWasm, sampleCovariance, sampleGramWasm } from '../core/gram-wasm.ts';
import { groupColumns, integerSteps, JointPlaneAccumulator, LrgbAccumulator, PlaneAccumulator, projectBand, projectBandJs, type ProjectionJob, type ProjectionMode } from '../core/project.ts';
import { wasmKernels } from '../core/project-wasm.ts';
import { createRandom } from '../core/synthetic.ts';
import { designMatrix, lightsMoments, lrgbTransform, ridgeProjection, sampleCovarianceJs, sampleGram, sampleGramJs } from '../core/fit.ts';
import { domeLights } from '../core/lights.ts';
import { lrgbCodes } from '../core/jpeg-dct.ts';
import { scoredSquaredError } from '../core/score-wasm.ts';
import { quantileRange } from '../core/quantize.ts';
import { buildPcaModel, buildTermFit, kernelColumns, makeLut, pcaFitFromModel, samplePixels, selectSamplePixels } from '../encoder/fits.ts';
import { srgbToLinear } from '../core/color.ts';
import { decodeImage, gatherImageSamples, readCapture } from '../encoder/read-stack.ts';
import { makeCapture } from './helpers.ts';

const TOLERANCE = 1e-5;
/**
 * The WebAssembly kernels of joint and separable mode on 8-bit values with a linear map sum
 * byte pairs with int16 coefficients: each coefficient is rounded to 1/65534 of its output's largest.
 */
const INTEGER_TOLERANCE = 1e-4;
const integerKernel = (c: Case, run: (job: ProjectionJob) => void): boolean => run === projectBand && c.mode !== 'lrgb' && c.depth === 8 && c.lut === 'linear';

interface Case {
  mode: ProjectionMode;
  width: number;
  height: number;
  lights: number;
  outputs: number;
  depth: 8 | 16;
  lut: 'linear' | 'curve';
}

function makeJob(c: Case, seed: number): ProjectionJob {
  const random = createRandom(seed);
  const pixels = c.width * c.height;
  const max = c.depth === 8 ? 255 : 65535;
  const images = Array.from({ length: c.lights }, () => {
    const img = c.depth === 8 ? new Uint8Array(pixels * 3) : new Uint16Array(pixels * 3);
    for (let i = 0; i < img.length; i++) img[i] = Math.floor(random() * (max + 1));
    return img;
  });
  const lut = new Float32Array(max + 1);
  for (let v = 0; v <= max; v++) lut[v] = c.lut === 'linear' ? v / max : (v / max) ** 2.2;
  const cols = c.mode === 'joint' ? 3 * c.lights : c.lights;
  const projection = Float32Array.from({ length: c.outputs * cols }, () => random() * 2 - 1);
  const offset = c.mode === 'joint' ? Float32Array.from({ length: c.outputs }, () => random() - 0.5) : new Float32Array(0);
  const planeCount = c.mode === 'joint' ? c.outputs : c.mode === 'separable' ? 3 * c.outputs : 3 + c.outputs;
  const planes = Array.from({ length: planeCount }, () => new Float32Array(pixels).fill(NaN));
  return { mode: c.mode, images, lut, width: c.width, rowStart: 0, rowEnd: c.height, projection, offset, outputs: c.outputs, planes };
}

/** Straightforward float64 reference: value and the sum of absolute terms of every output. */
function reference(job: ProjectionJob): { value: Float64Array[]; magnitude: Float64Array[] } {
  const { images, lut, projection: p, offset, outputs, width } = job;
  const n = images.length;
  const pixels = width * (job.rowEnd - job.rowStart);
  const count = job.planes.length;
  const value = Array.from({ length: count }, () => new Float64Array(pixels));
  const magnitude = Array.from({ length: count }, () => new Float64Array(pixels));
  for (let px = 0; px < pixels; px++) {
    const y = (i: number, c: number): number => lut[images[i][3 * px + c]];
    if (job.mode === 'separable') {
      for (let k = 0; k < outputs; k++)
        for (let c = 0; c < 3; c++)
          for (let i = 0; i < n; i++) {
            value[3 * k + c][px] += p[k * n + i] * y(i, c);
            magnitude[3 * k + c][px] += Math.abs(p[k * n + i] * y(i, c));
          }
    } else if (job.mode === 'joint') {
      for (let q = 0; q < outputs; q++) {
        value[q][px] = offset[q];
        magnitude[q][px] = Math.abs(offset[q]);
        for (let i = 0; i < n; i++)
          for (let c = 0; c < 3; c++) {
            value[q][px] += p[q * 3 * n + 3 * i + c] * y(i, c);
            magnitude[q][px] += Math.abs(p[q * 3 * n + 3 * i + c] * y(i, c));
          }
      }
    } else {
      let ss = 0;
      const sy = [0, 0, 0];
      for (let i = 0; i < n; i++) {
        const s = y(i, 0) + y(i, 1) + y(i, 2);
        ss += s * s;
        for (let c = 0; c < 3; c++) sy[c] += y(i, c) * s;
        for (let k = 0; k < outputs; k++) {
          value[3 + k][px] += p[k * n + i] * s;
          magnitude[3 + k][px] += Math.abs(p[k * n + i] * s);
        }
      }
      for (let c = 0; c < 3; c++) {
        value[c][px] = ss > 1e-9 ? sy[c] / ss : 1 / 3;
        magnitude[c][px] = Math.abs(value[c][px]);
      }
    }
  }
  return { value, magnitude };
}

function worstError(job: ProjectionJob, ref: { value: Float64Array[]; magnitude: Float64Array[] }): number {
  let worst = 0;
  job.planes.forEach((plane, j) => {
    for (let px = 0; px < plane.length; px++) {
      const e = Math.abs(plane[px] - ref.value[j][px]) / Math.max(1e-6, ref.magnitude[j][px]);
      worst = Math.max(worst, Number.isNaN(e) ? Infinity : e);
    }
  });
  return worst;
}

const CASES: Case[] = [
  { mode: 'separable', width: 41, height: 29, lights: 13, outputs: 6, depth: 8, lut: 'linear' }, // ptm, partial blocks
  { mode: 'separable', width: 67, height: 23, lights: 20, outputs: 9, depth: 8, lut: 'linear' }, // hsh 27
  { mode: 'separable', width: 30, height: 7, lights: 17, outputs: 16, depth: 8, lut: 'curve' }, // hsh 48, linear profile
  { mode: 'separable', width: 25, height: 9, lights: 9, outputs: 4, depth: 16, lut: 'curve' },
  // over many WebAssembly blocks of pixels (768), a count not a multiple of 4
  { mode: 'separable', width: 1003, height: 31, lights: 9, outputs: 6, depth: 8, lut: 'linear' },
  { mode: 'separable', width: 517, height: 37, lights: 10, outputs: 9, depth: 16, lut: 'curve' },
  { mode: 'separable', width: 800, height: 9, lights: 11, outputs: 9, depth: 8, lut: 'curve' }, // linear values, whole blocks summed where the planes live
  { mode: 'joint', width: 53, height: 31, lights: 15, outputs: 9, depth: 8, lut: 'linear' }, // pca 9
  { mode: 'joint', width: 19, height: 11, lights: 7, outputs: 1, depth: 8, lut: 'curve' },
  { mode: 'joint', width: 700, height: 20, lights: 9, outputs: 9, depth: 8, lut: 'linear' }, // several staging runs of 8 blocks
  { mode: 'joint', width: 350, height: 19, lights: 6, outputs: 5, depth: 16, lut: 'curve' },
  { mode: 'joint', width: 40, height: 21, lights: 12, outputs: 13, depth: 16, lut: 'linear' },
  { mode: 'lrgb', width: 37, height: 13, lights: 11, outputs: 6, depth: 8, lut: 'linear' },
  { mode: 'lrgb', width: 801, height: 3, lights: 23, outputs: 6, depth: 8, lut: 'curve' }, // over one WebAssembly block of pixels
  { mode: 'lrgb', width: 1501, height: 5, lights: 7, outputs: 6, depth: 8, lut: 'linear' }, // over one staging run
  { mode: 'lrgb', width: 29, height: 5, lights: 8, outputs: 6, depth: 16, lut: 'linear' },
  { mode: 'lrgb', width: 33, height: 4, lights: 14, outputs: 6, depth: 16, lut: 'curve' },
];

describe('projection kernels', () => {
  it('has WebAssembly SIMD on this runtime', () => {
    expect(wasmKernels()).not.toBeNull();
  });

  for (const [index, c] of CASES.entries()) {
    const label = `${c.mode} ${c.outputs} outputs, ${c.lights} lights, ${c.width}×${c.height}, ${c.depth}-bit ${c.lut}`;
    it(`${label}: projectBand and projectBandJs match the float64 reference`, () => {
      const ref = reference(makeJob(c, 100 + index));
      for (const run of [projectBand, projectBandJs]) {
        const job = makeJob(c, 100 + index);
        run(job);
        expect(worstError(job, ref)).toBeLessThan(integerKernel(c, run) ? INTEGER_TOLERANCE : TOLERANCE);
      }
    });

    if (c.mode === 'lrgb') {
      it(`${label}: two groups of images (the first's partial sums, the second accumulating onto them) give the whole`, () => {
        const ref = reference(makeJob(c, 100 + index));
        for (const run of [projectBand, projectBandJs]) {
          const job = makeJob(c, 100 + index);
          const n = job.images.length;
          const cut = Math.floor(n / 2);
          const sumSquares = new Float32Array(c.width * c.height);
          run({ ...job, images: job.images.slice(0, cut), projection: groupColumns('lrgb', job.projection, c.outputs, n, 0, cut), partial: true, sumSquares });
          run({ ...job, images: job.images.slice(cut), projection: groupColumns('lrgb', job.projection, c.outputs, n, cut, n - cut), accumulate: true, sumSquares });
          expect(worstError(job, ref)).toBeLessThan(TOLERANCE);
        }
      });
      continue;
    }
    it(`${label}: grouped accumulation over bands sums to the whole`, () => {
      const ref = reference(makeJob(c, 100 + index));
      for (const run of [projectBand, projectBandJs]) {
        const job = makeJob(c, 100 + index);
        const n = job.images.length;
        const cols = c.mode === 'joint' ? 3 : 1;
        job.planes.forEach((p) => p.fill(0));
        const cuts = [0, Math.floor(n / 3), n];
        for (let g = 0; g + 1 < cuts.length; g++) {
          const [a, z] = [cuts[g], cuts[g + 1]];
          const projection = new Float32Array(c.outputs * (z - a) * cols);
          for (let k = 0; k < c.outputs; k++)
            for (let i = a; i < z; i++) for (let ch = 0; ch < cols; ch++) projection[k * (z - a) * cols + (i - a) * cols + ch] = job.projection[k * n * cols + i * cols + ch];
          // two bands of rows, so band edges are exercised too
          const mid = Math.floor(c.height / 2);
          for (const [r0, r1] of [[0, mid], [mid, c.height]])
            run({ ...job, images: job.images.slice(a, z), projection, rowStart: r0, rowEnd: r1, accumulate: true, addOffset: g === 0 });
        }
        expect(worstError(job, ref)).toBeLessThan(integerKernel(c, run) ? INTEGER_TOLERANCE : TOLERANCE);
      }
    });
  }

  for (const [index, c] of CASES.filter((c) => c.mode === 'separable').entries()) {
    it(`PlaneAccumulator, ${c.outputs} terms, ${c.lights} lights, ${c.width}×${c.height}, ${c.depth}-bit ${c.lut}: groups and bands sum to the whole`, () => {
      const job = makeJob(c, 200 + index);
      const ref = reference(job);
      const n = job.images.length;
      const acc = PlaneAccumulator.create(c.width, c.height, c.outputs, 8, job.lut, c.depth)!;
      expect(acc).not.toBeNull();
      for (let a = 0; a < n; a += 8) {
        const z = Math.min(n, a + 8);
        const projection = new Float32Array(c.outputs * (z - a));
        for (let k = 0; k < c.outputs; k++) for (let i = a; i < z; i++) projection[k * (z - a) + i - a] = job.projection[k * n + i];
        const mid = Math.floor(c.height / 3);
        const steps = integerSteps('separable', job.projection, c.outputs, n, job.lut);
        acc.add(job.images.slice(a, z), projection, 0, mid, steps);
        acc.add(job.images.slice(a, z), projection, mid, c.height, steps);
      }
      expect(worstError({ ...job, planes: acc.planes }, ref)).toBeLessThan(integerKernel(c, projectBand) ? INTEGER_TOLERANCE : TOLERANCE);
    });
  }

  for (const [index, c] of CASES.filter((c) => c.mode === 'joint').entries()) {
    it(`JointPlaneAccumulator, ${c.outputs} outputs, ${c.lights} lights, ${c.width}×${c.height}, ${c.depth}-bit ${c.lut}: groups and bands give the whole projection, in shared memory`, () => {
      const job = makeJob(c, 700 + index);
      const ref = reference(job);
      const n = job.images.length;
      const acc = JointPlaneAccumulator.create(c.width, c.height, c.outputs, c.outputs, 4, job.lut, job.offset)!;
      expect(acc).not.toBeNull();
      expect(acc.planes.every((p) => p.buffer instanceof SharedArrayBuffer)).toBe(true);
      const steps = integerSteps('joint', job.projection, c.outputs, n, job.lut);
      const mid = Math.floor(c.height / 3);
      for (let a = 0; a < n; a += 4) {
        const z = Math.min(n, a + 4);
        const columns = groupColumns('joint', job.projection, c.outputs, n, a, z - a);
        acc.add(job.images.slice(a, z), columns, 0, mid, steps);
        acc.add(job.images.slice(a, z), columns, mid, c.height, steps);
      }
      expect(worstError({ ...job, planes: acc.planes }, ref)).toBeLessThan(integerKernel(c, projectBand) ? INTEGER_TOLERANCE : TOLERANCE);
    });
  }

  for (const [index, c] of CASES.filter((c) => c.mode === 'lrgb').entries()) {
    const label = `${c.lights} lights, ${c.width}×${c.height}, ${c.depth}-bit ${c.lut}`;
    const lrgbColumns = (job: ProjectionJob, a: number, z: number): Float32Array => groupColumns('lrgb', job.projection, c.outputs, job.images.length, a, z - a);
    /** Groups of 5 images, each over two bands of rows, then finish(). */
    const accumulate = (acc: LrgbAccumulator, job: ProjectionJob): void => {
      const n = job.images.length;
      const mid = Math.floor(c.height / 3);
      for (let a = 0; a < n; a += 5) {
        const z = Math.min(n, a + 5);
        acc.add(job.images.slice(a, z), lrgbColumns(job, a, z), 0, mid);
        acc.add(job.images.slice(a, z), lrgbColumns(job, a, z), mid, c.height);
      }
      acc.finish();
    };
    // (widths of 801 and 1501 pixels: whole 768-pixel blocks summed in the accumulator's memory, the rest through the kernels' rows)
    it(`LrgbAccumulator, ${label}: groups and bands give the whole projection`, () => {
      const job = makeJob(c, 400 + index);
      const acc = LrgbAccumulator.create(c.width, c.height, c.outputs, 5, job.lut);
      accumulate(acc, job);
      expect(worstError({ ...job, planes: acc.planes }, reference(job))).toBeLessThan(TOLERANCE);
    });
    it(`LrgbAccumulator, ${label}: reused for a second stream (another LUT), its first planes' sums are not carried over`, () => {
      const first = makeJob(c, 500 + index);
      const acc = LrgbAccumulator.create(c.width, c.height, c.outputs, 5, first.lut);
      accumulate(acc, first);
      const second = { ...makeJob({ ...c, lut: c.lut === 'linear' ? 'curve' : 'linear' }, 600 + index) };
      const again = acc.reuse(c.outputs, second.lut)!;
      accumulate(again, second);
      expect(worstError({ ...second, planes: again.planes }, reference(second))).toBeLessThan(TOLERANCE);
    });
  }

  it('PlaneAccumulator: a band whose rows are partly summed already (a group added over other bands first) still sums to the whole', () => {
    const c = CASES.find((k) => k.mode === 'separable' && k.height >= 3)!;
    const job = makeJob(c, 300);
    const ref = reference(job);
    const n = job.images.length;
    const half = Math.ceil(n / 2);
    const acc = PlaneAccumulator.create(c.width, c.height, c.outputs, n, job.lut, c.depth)!;
    const columns = (a: number, z: number): Float32Array => {
      const out = new Float32Array(c.outputs * (z - a));
      for (let k = 0; k < c.outputs; k++) for (let i = a; i < z; i++) out[k * (z - a) + i - a] = job.projection[k * n + i];
      return out;
    };
    const mid = Math.floor(c.height / 2);
    const steps = integerSteps('separable', job.projection, c.outputs, n, job.lut);
    acc.add(job.images.slice(0, half), columns(0, half), 0, mid, steps); // rows 0…mid − 1 first stored
    acc.add(job.images.slice(half), columns(half, n), 0, c.height, steps); // mixed: added above mid, stored below
    acc.add(job.images.slice(0, half), columns(0, half), mid, c.height, steps);
    expect(worstError({ ...job, planes: acc.planes }, ref)).toBeLessThan(integerKernel(c, projectBand) ? INTEGER_TOLERANCE : TOLERANCE);
  });
});

describe('integer kernels (byte pairs × int16 coefficients)', () => {
  it('projects real pca and ptm fits of a synthetic capture within a hundredth of the planes\' 8-bit storage step of the float kernel', async () => {
    const { lp } = await makeCapture({ width: 64, height: 48, lights: 31 });
    const capture = await readCapture(lp);
    const lights = capture.images.map((im) => im.light);
    const images = await Promise.all(capture.images.map((im) => decodeImage(im, capture)));
    const lut = makeLut(8, 'sRGB');
    const pixels = 64 * 48;
    const sample = samplePixels(pixels, 2000, 3);
    const y = new Float64Array(lights.length * 3 * sample.length);
    images.forEach((img, i) => gatherImageSamples(y, i, sample.length, img, lut, sample));
    // pca (joint) and ptm (separable, its 18 planes: 6 terms × RGB)
    for (const fit of [pcaFitFromModel(buildPcaModel(9, 16, lights, y, sample.length), 9), buildTermFit('ptm', 18, lights)]) {
      const count = fit.mode === 'joint' ? fit.outputs : 3 * fit.outputs;
      const run = (integer: boolean): Float32Array[] => {
        const planes = Array.from({ length: count }, () => new Float32Array(pixels));
        projectBand({ mode: fit.mode, images, lut, width: 64, rowStart: 0, rowEnd: 48, projection: fit.projection, offset: fit.offset, outputs: fit.outputs, planes, integer });
        return planes;
      };
      const [a, b] = [run(true), run(false)];
      expect(a.length).toBe(fit.mode === 'joint' ? 9 : 18);
      // the storage step all planes share (write-planes.ts planeQuantization: the widest quantile range / 255)
      const step = Math.max(...b.map((p) => quantileRange(p).max - quantileRange(p).min)) / 255;
      let worst = 0;
      a.forEach((p, j) => p.forEach((v, i) => (worst = Math.max(worst, Math.abs(v - b[j][i])))));
      expect(worst).toBeGreaterThan(0); // two kernels, not one
      expect(worst / step).toBeLessThan(0.01);
    }
  });
});

describe('8-bit images through their table (viaTable)', () => {
  it('project, bit for bit, as the same values in 16 bits do (the estimator\'s 8-bit tile mosaics), in every mode and profile', () => {
    const random = createRandom(31);
    const n = 7;
    const width = 333;
    const u8 = Array.from({ length: n }, () => Uint8Array.from({ length: 3 * width }, () => Math.floor(random() * 256)));
    const u16 = u8.map((im) => Uint16Array.from(im, (k) => k * 257));
    for (const profile of ['sRGB', 'RGB'] as const)
      for (const [mode, outputs] of [['joint', 5], ['separable', 6], ['lrgb', 6]] as const) {
        const cols = mode === 'joint' ? 3 * n : n;
        const projection = Float32Array.from({ length: outputs * cols }, () => random() - 0.5);
        const offset = mode === 'joint' ? Float32Array.from({ length: outputs }, () => random()) : new Float32Array(0);
        const planes = (): Float32Array[] => Array.from({ length: mode === 'joint' ? outputs : 3 * outputs }, () => new Float32Array(width));
        const run = (images: (Uint8Array | Uint16Array)[], depth: 8 | 16, viaTable: boolean): Float32Array[] => {
          const out = planes();
          projectBand({ mode, images, lut: makeLut(depth, profile), width, rowStart: 0, rowEnd: 1, projection, offset, outputs, planes: out, viaTable, ...(mode === 'lrgb' ? { sumSquares: new Float32Array(width) } : {}) });
          return out;
        };
        const wide = run(u16, 16, false);
        const narrow = run(u8, 8, true);
        narrow.forEach((p, j) => expect(Array.from(p), `${profile} ${mode} plane ${j}`).toEqual(Array.from(wide[j])));
      }
  });
});

describe('row Gram matrices (the PCA covariance)', () => {
  it('sampleCovariance and its JavaScript fallback equal the mean and covariance computed directly', () => {
    let seed = 5;
    const random = (): number => (seed = (seed * 16807) % 2147483647) / 2147483647;
    for (const [n, s] of [[1, 3], [2, 2049], [5, 4099]]) {
      const y = Float64Array.from({ length: n * 3 * s }, random); // N × 3S, column 3j + c
      const got = sampleCovariance(y, n, s)!;
      const js = sampleCovarianceJs(y, n, s);
      const m = 3 * n;
      const mean = new Float64Array(m);
      for (let a = 0; a < m; a++) for (let j = 0; j < s; j++) mean[a] += y[Math.floor(a / 3) * 3 * s + 3 * j + (a % 3)] / s;
      for (let a = 0; a < m; a++) {
        expect(Math.abs(got.mean[a] - mean[a])).toBeLessThan(1e-12);
        expect(Math.abs(js.mean[a] - mean[a])).toBeLessThan(1e-12);
        for (let b = 0; b < m; b++) {
          let v = 0;
          for (let j = 0; j < s; j++) v += (y[Math.floor(a / 3) * 3 * s + 3 * j + (a % 3)] - mean[a]) * (y[Math.floor(b / 3) * 3 * s + 3 * j + (b % 3)] - mean[b]);
          expect(Math.abs(got.cov[a * m + b] - v / s)).toBeLessThan(1e-12);
          expect(Math.abs(js.cov[a * m + b] - v / s)).toBeLessThan(1e-12);
        }
      }
    }
  });

  it('the moments of some lights taken from those of all (lightsMoments) are, bit for bit, sampleCovariance of those lights alone', () => {
    let seed = 9;
    const random = (): number => (seed = (seed * 16807) % 2147483647) / 2147483647;
    const n = 13;
    const s = 4099; // two full column chunks and a short, odd one
    const y = Float32Array.from({ length: n * 3 * s }, random);
    const all = sampleCovariance(y, n, s)!;
    for (const rows of [[0, 1, 2, 3, 5, 8, 12], [1, 2, 4, 6, 7, 9, 10, 11], [3]]) {
      const alone = new Float32Array(rows.length * 3 * s);
      rows.forEach((r, k) => alone.set(y.subarray(r * 3 * s, (r + 1) * 3 * s), k * 3 * s));
      const direct = sampleCovariance(alone, rows.length, s)!;
      const taken = lightsMoments(all, n, rows);
      expect(Array.from(taken.mean)).toEqual(Array.from(direct.mean));
      expect(Array.from(taken.cov)).toEqual(Array.from(direct.cov));
    }
  });

  it('sampleCovariance (and its fallback) of mapped values at chosen pixels equals, bit for bit, that of the values selected and mapped first', () => {
    let seed = 21;
    const random = (): number => (seed = (seed * 16807) % 2147483647) / 2147483647;
    const n = 7;
    const s = 5003;
    const y = Float32Array.from({ length: n * 3 * s }, () => Math.fround(Math.round(random() * 255) / 255));
    const keep = Array.from({ length: 4101 }, (_, j) => (j * 13 + (j % 5)) % s); // two chunks and a short, odd one; repeats and any order
    for (const curve of [srgbToLinear, undefined]) {
      const copied = new Float64Array(n * 3 * keep.length);
      for (let i = 0; i < n; i++) keep.forEach((p, j) => { for (let c = 0; c < 3; c++) copied[i * 3 * keep.length + 3 * j + c] = (curve ?? ((v: number) => v))(y[i * 3 * s + 3 * p + c]); });
      const direct = sampleCovariance(copied, n, keep.length)!;
      const read = sampleCovariance(y, n, s, curve, keep)!;
      expect(Array.from(read.mean)).toEqual(Array.from(direct.mean));
      expect(Array.from(read.cov)).toEqual(Array.from(direct.cov));
    }
    const whole = Float64Array.from(y, srgbToLinear);
    const js = sampleCovarianceJs(y, n, s, srgbToLinear);
    const jsDirect = sampleCovarianceJs(whole, n, s);
    expect(Array.from(js.mean)).toEqual(Array.from(jsDirect.mean));
    expect(Array.from(js.cov)).toEqual(Array.from(jsDirect.cov));
  });

  it('a PCA model from mapped samples (buildPcaModel curve), or from moments and the kernel columns alone, is the model of the whole mapped sample', () => {
    let seed = 23;
    const random = (): number => (seed = (seed * 16807) % 2147483647) / 2147483647;
    const lights = Array.from({ length: 24 }, (_, i) => {
      const z = 0.25 + 0.7 * ((i * 7) % 24) / 24;
      const a = (i * 2.4) % (2 * Math.PI);
      const r = Math.sqrt(1 - z * z);
      return [r * Math.cos(a), r * Math.sin(a), z] as [number, number, number];
    });
    const n = lights.length;
    const s = 9001;
    const y = Float32Array.from({ length: n * 3 * s }, () => Math.fround(Math.round(random() * 255) / 255));
    const mapped = Float64Array.from(y, srgbToLinear);
    const reference = buildPcaModel(6, 8, lights, mapped, s);
    const curved = buildPcaModel(6, 8, lights, y, s, undefined, srgbToLinear);
    const moments = sampleCovariance(y, n, s, srgbToLinear)!;
    const columns = kernelColumns(s);
    expect(columns.length).toBeLessThan(s);
    const kernelOnly = new Float64Array(n * 3 * columns.length);
    for (let i = 0; i < n; i++) columns.forEach((p, j) => { for (let c = 0; c < 3; c++) kernelOnly[i * 3 * columns.length + 3 * j + c] = mapped[i * 3 * s + 3 * p + c]; });
    expect(kernelColumns(columns.length)).toEqual(columns.map((_, j) => j));
    const fromMoments = buildPcaModel(6, 8, lights, kernelOnly, columns.length, moments);
    for (const model of [curved, fromMoments]) {
      expect(model.kernel).toEqual(reference.kernel);
      expect(Array.from(model.w)).toEqual(Array.from(reference.w));
      expect(Array.from(model.pca.components)).toEqual(Array.from(reference.pca.components));
    }
  });

  it('rowGram and its WebAssembly kernel equal AᵀA of the transpose, odd sizes and chunk edges included', () => {
    let seed = 11;
    const random = (): number => ((seed = (seed * 16807) % 2147483647) / 2147483647) - 0.5;
    for (const [m, s] of [[1, 1], [1, 6], [2, 3], [3, 7], [7, 2049], [12, 4100]]) {
      const x = Float64Array.from({ length: m * s }, random);
      const reference = gram(transpose(x, m, s), s, m);
      const js = rowGram(x, m, s);
      const wasm = rowGramWasm(x, m, s);
      expect(wasm).not.toBeNull();
      for (let i = 0; i < m * m; i++) {
        const tolerance = 1e-12 * Math.max(1, Math.abs(reference[i]));
        expect(Math.abs(js[i] - reference[i])).toBeLessThan(tolerance);
        expect(Math.abs(wasm![i] - reference[i])).toBeLessThan(tolerance);
      }
    }
  });

  it('sampleGram takes the WebAssembly kernel on large float32 samples and gives the plain loop\'s Y·Yᵀ', () => {
    const random = createRandom(5);
    for (const [n, c] of [[3, 5], [25, 4099], [60, 30001]]) {
      const y = new Float32Array(new SharedArrayBuffer(n * c * 4));
      for (let i = 0; i < y.length; i++) y[i] = random();
      const js = sampleGramJs(y, n, c);
      const wasm = sampleGramWasm(y, n, c);
      expect(wasm).not.toBeNull();
      const chosen = sampleGram(y, n, c);
      for (let i = 0; i < n * n; i++) {
        expect(Math.abs(wasm![i] - js[i])).toBeLessThan(1e-12 * Math.max(1, Math.abs(js[i])));
        expect(chosen[i]).toBe(n * c > 1000 ? wasm![i] : js[i]);
      }
    }
  });
});


describe('scoring kernel (the estimator\'s squared error, core/score-wasm.ts)', () => {
  /** The folded loop of render.ts shadedPsnr, written out plainly. */
  function reference(planes: Uint8Array[], w: Float64Array, base: number[], truth: Uint8Array, offset: number, count: number, texelStep: number, truthStep: number): number {
    let se = 0;
    for (let j = 0; j < count; j++) {
      const p = 3 * j * texelStep;
      const acc = [...base];
      planes.forEach((px, f) => {
        for (let c = 0; c < 3; c++) acc[c] += w[9 * f + c] * px[p] + w[9 * f + 3 + c] * px[p + 1] + w[9 * f + 6 + c] * px[p + 2];
      });
      for (let c = 0; c < 3; c++) {
        const v = acc[c] > 0 ? (acc[c] < 1 ? acc[c] : 1) : 0;
        const d = Math.round(v * 255) - truth[offset + 3 * j * truthStep + c];
        se += d * d;
      }
    }
    return se;
  }

  it('gives the plain loop\'s squared error to the last bit: several files, strided texels and truth, values clamped above 1, below 0 and NaN', () => {
    const random = createRandom(17);
    for (const [files, count, texelStep, truthStep] of [
      [1, 1, 1, 1],
      [3, 257, 2, 2],
      [8, 1000, 2, 1],
      [5, 333, 1, 3],
    ]) {
      const planes = Array.from({ length: files }, () => Uint8Array.from({ length: 3 * count * texelStep }, () => Math.floor(random() * 256)));
      const w = Float64Array.from({ length: 9 * files }, () => (random() - 0.45) * 0.004);
      const base = [random() - 0.2, random(), random() + 0.3];
      const offset = 7;
      const truth = Uint8Array.from({ length: offset + 3 * count * truthStep }, () => Math.floor(random() * 256));
      const got = scoredSquaredError(planes, w, base as [number, number, number], truth, offset, count, texelStep, truthStep);
      expect(got).not.toBeNull();
      expect(got).toBe(reference(planes, w, base, truth, offset, count, texelStep, truthStep));
    }
    // NaN weights score as black, as in the loop
    const planes = [new Uint8Array([10, 20, 30])];
    const nan = new Float64Array(9).fill(Number.NaN);
    expect(scoredSquaredError(planes, nan, [0, 0, 0], new Uint8Array([1, 2, 3]), 0, 1, 1, 1)).toBe(1 + 4 + 9);
  });

  it('declines what it cannot read (too short planes or truth), so the caller falls back to JavaScript', () => {
    const w = new Float64Array(9);
    expect(scoredSquaredError([new Uint8Array(3)], w, [0, 0, 0], new Uint8Array(6), 0, 2, 1, 1)).toBeNull();
    expect(scoredSquaredError([new Uint8Array(6)], w, [0, 0, 0], new Uint8Array(3), 0, 2, 1, 1)).toBeNull();
  });
});

describe('lptm from a separable PTM fit\'s codes (lrgbTransform, core/jpeg-dct.ts lrgbCodes)', () => {
  const lights = domeLights(24, 15);
  const n = lights.length;
  const t = 6;
  const px = 43; // (four pixels a vector, and three more one at a time)
  const random = createRandom(7);
  // display values of n images, px pixels, RGB
  const images = Array.from({ length: n }, () => Float64Array.from({ length: 3 * px }, () => random()));
  const b = designMatrix(lights, 'ptm', t);
  /**
   * The lptm planes straight from the images: the luminance terms of S = R + G + B by the fit p,
   * the albedo against the least-squares (unregularized) fit L̃ of S on the terms `kept`.
   */
  const direct = (p: Float64Array, kept: number[]): Float64Array[] => {
    const bk = new Float64Array(n * kept.length);
    for (let i = 0; i < n; i++) kept.forEach((k, j) => (bk[i * kept.length + j] = b[i * t + k]));
    const ols = ridgeProjection(bk, n, kept.length, 0);
    const out = Array.from({ length: 3 + t }, () => new Float64Array(px));
    for (let x = 0; x < px; x++) {
      const coef = new Float64Array(t);
      const fitted = new Float64Array(kept.length);
      for (let i = 0; i < n; i++) {
        const s = images[i][3 * x] + images[i][3 * x + 1] + images[i][3 * x + 2];
        for (let k = 0; k < t; k++) coef[k] += p[k * n + i] * s;
        for (let j = 0; j < kept.length; j++) fitted[j] += ols[j * n + i] * s;
      }
      const num = [0, 0, 0];
      let den = 0;
      for (let i = 0; i < n; i++) {
        let l = 0;
        for (let j = 0; j < kept.length; j++) l += bk[i * kept.length + j] * fitted[j];
        for (let c = 0; c < 3; c++) num[c] += images[i][3 * x + c] * l;
        den += l * l;
      }
      for (let c = 0; c < 3; c++) out[c][x] = num[c] / den;
      for (let k = 0; k < t; k++) out[3 + k][x] = coef[k];
    }
    return out;
  };
  /** The separable fit's planes (plane 3k + c) of projection p. */
  const separable = (p: Float64Array): Float32Array[] => {
    const planes = Array.from({ length: 3 * t }, () => new Float32Array(px));
    for (let x = 0; x < px; x++) for (let k = 0; k < t; k++) for (let c = 0; c < 3; c++) for (let i = 0; i < n; i++) planes[3 * k + c][x] += p[k * n + i] * images[i][3 * x + c];
    return planes;
  };
  const check = (p: Float64Array, kept = [0, 1, 2, 3, 4, 5]): void => {
    const transform = lrgbTransform(p, lights, t);
    expect(transform).not.toBeNull();
    const planes = separable(p);
    // the separable planes as 16-bit codes over each one's range (term k's file: its R, G, B interleaved)
    const lo = planes.map((q) => Math.min(...q));
    const step = planes.map((q, j) => (Math.max(...q) - lo[j]) / 65535 || 1);
    const files = Array.from({ length: t }, (_, k) => {
      const file = new Uint16Array(3 * px);
      for (let x = 0; x < px; x++) for (let c = 0; c < 3; c++) file[3 * x + c] = Math.round((planes[3 * k + c][x] - lo[3 * k + c]) / step[3 * k + c]);
      return file;
    });
    const want = direct(p, kept);
    // lptm's codes over each of its planes' own range, in place in the first three files (the luminance terms and the albedo: 1 ± 0.5 here)
    const outLo = want.map((q) => Math.min(...q) - 0.01);
    const outStep = want.map((q, j) => (Math.max(...q) + 0.01 - outLo[j]) / 65535);
    lrgbCodes(files, 0, px, { lo, step }, transform!, outLo, outStep.map((s) => 1 / s));
    for (let j = 0; j < 3 + t; j++)
      for (let x = 0; x < px; x++) {
        const got = outLo[j] + files[Math.floor(j / 3)][3 * x + (j % 3)] * outStep[j];
        // (the codes' steps: a few hundred-thousandths of each range)
        expect(Math.abs(got - want[j][x])).toBeLessThan(2e-4 * (Math.max(...want[j]) - Math.min(...want[j])) + 1e-6);
      }
  };

  it('gives the albedo against the luminance\'s least-squares fit and the luminance terms, of ridge fits of all 6 terms (a small ridge and a large one)', () => {
    check(ridgeProjection(b, n, t, 1e-3));
    check(ridgeProjection(b, n, t, 0.3));
  });

  it('and of a fit that keeps 3 of the terms (the others zero)', () => {
    const keep = [3, 4, 5];
    const sub = new Float64Array(n * keep.length);
    for (let i = 0; i < n; i++) keep.forEach((k, j) => (sub[i * keep.length + j] = b[i * t + k]));
    const ps = ridgeProjection(sub, n, keep.length, 1e-2);
    const p = new Float64Array(t * n);
    keep.forEach((k, j) => p.set(ps.subarray(j * n, (j + 1) * n), k * n));
    check(p, keep);
  });

  it('is refused for a projection whose rows are not a fit of the plain design', () => {
    const p = Float64Array.from({ length: t * n }, () => random() - 0.5);
    expect(lrgbTransform(p, lights, t)).toBeNull();
  });
});

describe('selectSamplePixels', () => {
  it('gives each kept column of each row (runs copied whole, scattered columns one by one), mapped by a curve where given, into float32 or float64', () => {
    const random = createRandom(3);
    const n = 5;
    const s = 120;
    const y = Float64Array.from({ length: n * 3 * s }, () => random());
    // scattered columns, then a run of 40, then a short run, then the last ones
    const keep = [3, 7, 9, ...Array.from({ length: 40 }, (_, j) => 20 + j), 70, 71, 72, ...Array.from({ length: 20 }, (_, j) => 100 + j)];
    const rows = [4, 0, 2];
    const curve = (v: number) => v * v;
    for (const [out, r, f] of [
      [undefined, undefined, undefined],
      [new Float32Array(n * 3 * keep.length), undefined, undefined],
      [undefined, rows, undefined],
      [undefined, rows, curve],
      [new Float32Array(rows.length * 3 * keep.length), rows, undefined],
    ] as const) {
      const got = selectSamplePixels(y, n, s, keep, out, r, f);
      expect(got.s).toBe(keep.length);
      const lights = r ?? Array.from({ length: n }, (_, i) => i);
      lights.forEach((light, i) =>
        keep.forEach((col, j) => {
          for (let c = 0; c < 3; c++) {
            const v = y[light * 3 * s + 3 * col + c];
            const want = f ? f(v) : v;
            expect(got.y[i * 3 * keep.length + 3 * j + c]).toBe(out ? Math.fround(want) : want);
          }
        }),
      );
    }
  });
});
