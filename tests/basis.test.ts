import { describe, expect, it } from 'vitest';
import { ptmWeights } from '../core/basis/ptm.ts';
import { hshWeights, associatedLegendre } from '../core/basis/hsh.ts';
import { octahedralNode, octahedralWeights } from '../core/basis/octahedral.ts';
import { rbfWeights } from '../core/basis/rbf.ts';
import { normalizeLight } from '../core/lights.ts';
import { srgbToLinear } from '../core/color.ts';

describe('PTM weights', () => {
  it('are 1, lx, ly, lx², lx·ly, ly² (RELIGHT order)', () => {
    const w = new Float64Array(6);
    ptmWeights(w, [0.3, -0.4, Math.sqrt(1 - 0.25)]);
    expect(Array.from(w)).toEqual([1, 0.3, -0.4, 0.09, 0.3 * -0.4, 0.16000000000000003]);
  });
});

describe('HSH weights', () => {
  // Hand-computed from the closed forms RELIGHT and OpenLIME use (Gautron et al. 2004).
  const l = normalizeLight(0.3, 0.2, 0.9);
  const phi = Math.atan2(l[1], l[0]);
  const c = l[2];
  const s = Math.sqrt(c - c * c);
  const expected = [
    1 / Math.sqrt(2 * Math.PI),
    Math.sqrt(6 / Math.PI) * Math.cos(phi) * s,
    Math.sqrt(3 / (2 * Math.PI)) * (-1 + 2 * c),
    Math.sqrt(6 / Math.PI) * s * Math.sin(phi),
    Math.sqrt(30 / Math.PI) * Math.cos(2 * phi) * (-c + c * c),
    Math.sqrt(30 / Math.PI) * Math.cos(phi) * (-1 + 2 * c) * s,
    Math.sqrt(5 / (2 * Math.PI)) * (1 - 6 * c + 6 * c * c),
    Math.sqrt(30 / Math.PI) * (-1 + 2 * c) * s * Math.sin(phi),
    Math.sqrt(30 / Math.PI) * (-c + c * c) * Math.sin(2 * phi),
  ];
  it('match the 9 closed-form functions', () => {
    const w = new Float64Array(9);
    hshWeights(w, l, 9);
    expected.forEach((e, i) => expect(w[i]).toBeCloseTo(e, 12));
  });
  it('the 16-term basis extends the 9-term one and is orthonormal on the hemisphere', () => {
    const w = new Float64Array(16);
    hshWeights(w, l, 16);
    expected.forEach((e, i) => expect(w[i]).toBeCloseTo(e, 12));
    // numerical integration over the hemisphere
    const gram = new Float64Array(256);
    const steps = 200;
    const row = new Float64Array(16);
    for (let a = 0; a < steps; a++) {
      const theta = ((a + 0.5) / steps) * (Math.PI / 2);
      for (let b = 0; b < 2 * steps; b++) {
        const ph = ((b + 0.5) / (2 * steps)) * 2 * Math.PI;
        hshWeights(row, [Math.sin(theta) * Math.cos(ph), Math.sin(theta) * Math.sin(ph), Math.cos(theta)], 16);
        const dA = Math.sin(theta) * ((Math.PI / 2) / steps) * (Math.PI / steps);
        for (let i = 0; i < 16; i++) for (let j = 0; j < 16; j++) gram[i * 16 + j] += row[i] * row[j] * dA;
      }
    }
    for (let i = 0; i < 16; i++) for (let j = 0; j < 16; j++) expect(Math.abs(gram[i * 16 + j] - (i === j ? 1 : 0))).toBeLessThan(0.02);
  });
  it('uses the associated Legendre polynomials without the Condon–Shortley phase', () => {
    expect(associatedLegendre(2, 1, 0.5)).toBeCloseTo(3 * 0.5 * Math.sqrt(0.75), 12);
    expect(associatedLegendre(3, 0, 0.5)).toBeCloseTo(0.5 * (5 * 0.125 - 3 * 0.5), 12);
  });
});

describe('octahedral grid', () => {
  it('puts node centres where FORMAT.md says', () => {
    expect(octahedralNode(4, 4, 9)).toEqual([0, 0, 1]);
    const corner = octahedralNode(8, 4, 9); // u = 1, v = 0 → x = y = 0.5, z = 0
    expect(corner[0]).toBeCloseTo(Math.SQRT1_2);
    expect(corner[1]).toBeCloseTo(Math.SQRT1_2);
    expect(corner[2]).toBeCloseTo(0);
  });
  it('gives bilinear weights that reproduce a node exactly and sum to 1', () => {
    const w = octahedralWeights(octahedralNode(3, 5, 9), 9);
    const at = Array.from(w.index).findIndex((_, k) => w.weight[k] > 0.999);
    expect(w.index[at]).toBe(3 + 5 * 9);
    const w2 = octahedralWeights(normalizeLight(0.2, -0.3, 0.8), 8);
    expect(w2.weight.reduce((a, b) => a + b, 0)).toBeCloseTo(1, 12);
  });
  it('maps a light to u, v by hand', () => {
    // l = (0.2, 0.1, 0.7): s = 1, u = 0.3, v = -0.1 → grid (0.65·7, 0.45·7) = (4.55, 3.15)
    const w = octahedralWeights([0.2, 0.1, 0.7], 8);
    expect(Array.from(w.index)).toEqual([4 + 3 * 8, 5 + 3 * 8, 4 + 4 * 8, 5 + 4 * 8]);
    expect(w.weight[0]).toBeCloseTo(0.45 * 0.85, 9);
    expect(w.weight[3]).toBeCloseTo(0.55 * 0.15, 9);
  });
});

describe('rbf weights', () => {
  it('are normalized Gaussians with small weights dropped', () => {
    const lights = [0, 0, 1, 0.6, 0, 0.8, -0.6, 0, 0.8, 0, 0.99, 0.141];
    const { index, weight } = rbfWeights([0, 0, 1], lights, 0.3);
    const raw = [1, Math.exp(-(0.36 + 0.04) / 0.09), Math.exp(-(0.36 + 0.04) / 0.09)];
    const total = raw[0] + raw[1] + raw[2];
    expect(index).toEqual([0, 1, 2]);
    expect(weight[0]).toBeCloseTo(raw[0] / total, 9);
  });
});

describe('fit helpers', () => {
  it('leave-one-out errors from the Gram matrix equal the direct computation', async () => {
    const { leaveOneOutFromGram, leaveOneOutPerLight, gridResampling, gridHatMatrix } = await import('../core/fit.ts');
    const { domeLights } = await import('../core/lights.ts');
    const lights = domeLights(20, 15);
    const n = lights.length;
    const s = 30;
    const y = Float64Array.from({ length: n * s }, (_, i) => Math.sin(i * 0.37) * 0.5 + 0.5);
    const h = gridHatMatrix(lights, 8, gridResampling(lights, 8, { sigma: 0.4, lambda: 0.1, trendTerms: 4 }));
    const g = new Float64Array(n * n);
    for (let i = 0; i < n; i++) for (let j = 0; j < n; j++) for (let k = 0; k < s; k++) g[i * n + j] += y[i * s + k] * y[j * s + k];
    const a = leaveOneOutFromGram(h, g, n, s);
    const b = leaveOneOutPerLight(h, y, n, s);
    for (let i = 0; i < n; i++) expect(a[i]).toBeCloseTo(b[i], 10);
  });
});

describe('kernel choice (core/fit.ts chooseKernel)', () => {
  /** Samples (N × S) of a smooth function of the light plus a small pixel-dependent wiggle. */
  function samplesAt(lights: readonly (readonly number[])[], s: number, wiggle = 0.02): Float64Array {
    const y = new Float64Array(lights.length * s);
    lights.forEach((l, i) => {
      for (let j = 0; j < s; j++) y[i * s + j] = 0.4 + 0.25 * l[0] * Math.cos(j) + 0.2 * l[1] * Math.sin(0.7 * j) + 0.15 * l[2] + wiggle * Math.sin(7 * l[0] + 5 * l[1] + j);
    });
    return y;
  }

  async function bruteForceLoo(lights: import('../core/lights.ts').Vec3[], y: Float64Array, s: number, resolution: number, p: import('../core/fit.ts').KernelParameters, blocks: number[][]) {
    const { gridResampling, gridLookup } = await import('../core/fit.ts');
    const n = lights.length;
    const d = resolution * resolution;
    const errors = new Float64Array(n);
    for (let i = 0; i < n; i++) {
      const keep = lights.map((_, j) => j).filter((j) => !blocks[i].includes(j));
      const w = gridResampling(keep.map((j) => lights[j]), resolution, p); // D × |keep|
      const b = gridLookup([lights[i]], resolution); // 1 × D
      let total = 0;
      for (let c = 0; c < s; c++) {
        let v = 0;
        for (let g = 0; g < d; g++) {
          if (b[g] === 0) continue;
          for (let o = 0; o < keep.length; o++) v += b[g] * w[g * keep.length + o] * y[keep[o] * s + c];
        }
        total += (y[i * s + c] - v) ** 2;
      }
      errors[i] = total / s;
    }
    return errors;
  }

  it('scores every candidate by the leave-one-out of the full pipeline: exact refits with few lights, the hat-matrix shortcut with many', async () => {
    const { chooseKernel, gridHatMatrix, gridResampling, leaveOneOutFromGram, leaveOutBlocks, meanPsnrOfErrors } = await import('../core/fit.ts');
    const { domeLights } = await import('../core/lights.ts');
    const s = 12;
    // many lights: the shortcut on B·W of the same candidate
    const dome = domeLights(30, 10, 0.4);
    const yDome = samplesAt(dome, s);
    const many = chooseKernel(dome, 8, yDome, s);
    const g = new Float64Array(30 * 30);
    for (let i = 0; i < 30; i++) for (let j = 0; j < 30; j++) for (let k = 0; k < s; k++) g[i * 30 + j] += yDome[i * s + k] * yDome[j * s + k];
    for (const c of many.tried.filter((t) => Number.isFinite(t.lambda)).slice(0, 3)) {
      const h = gridHatMatrix(dome, 8, gridResampling(dome, 8, c));
      expect(c.looPsnr).toBeCloseTo(meanPsnrOfErrors(leaveOneOutFromGram(h, g, 30, s)), 8);
    }
    // few lights: a refit without each light's block, predicted through the grid lookup
    const few = domeLights(9, 10, 0.4);
    const yFew = samplesAt(few, s);
    const choice = chooseKernel(few, 8, yFew, s);
    const blocks = leaveOutBlocks(few, 5);
    for (const c of [choice.tried[0], ...choice.tried.filter((t) => t.trendTerms === 4 && Number.isFinite(t.lambda)).slice(0, 2)]) {
      const brute = meanPsnrOfErrors(await bruteForceLoo(few, yFew, s, 8, c, blocks));
      expect(c.looPsnr).toBeCloseTo(brute, 6);
    }
  });

  it('with 6 lights in one quadrant fits a 4-term trend and extrapolates it to the other quadrants instead of falling back to the mean', async () => {
    const { chooseKernel, kernelResampling } = await import('../core/fit.ts');
    const { domeLights } = await import('../core/lights.ts');
    const s = 16;
    const inQuadrant = (l: readonly number[]): boolean => l[0] > 0 && l[1] > 0;
    const lights = domeLights(40, 15, 0.4).filter(inQuadrant).slice(0, 6);
    const n = lights.length;
    const y = samplesAt(lights, s, 0.002);
    const choice = chooseKernel(lights, 16, y, s);
    expect(choice.trendTerms).toBe(4);
    // held out: the other three quadrants; the truth is the same smooth function
    const heldOut = domeLights(24, 15, 1.234).filter((l) => !inQuadrant(l));
    const truth = samplesAt(heldOut, s, 0.002);
    const w = kernelResampling(lights, heldOut, choice); // Q × N
    let mse = 0;
    for (let q = 0; q < heldOut.length; q++)
      for (let j = 0; j < s; j++) {
        let v = 0;
        for (let i = 0; i < n; i++) v += w[q * n + i] * y[i * s + j];
        mse += (v - truth[q * s + j]) ** 2 / (heldOut.length * s);
      }
    // a constant trend with a kernel (all the choice could use below 9 lights before) gives 18.7 dB here, the 4-term trend 25.8 dB
    expect(-10 * Math.log10(mse)).toBeGreaterThan(23);
  });

  it('turns the kernel off with λ = Infinity: the trend\'s ridge least squares alone', async () => {
    const { kernelResampling, designMatrix, ridgeProjection } = await import('../core/fit.ts');
    const { domeLights } = await import('../core/lights.ts');
    const lights = domeLights(7, 20, 0.4);
    const queries = domeLights(5, 30, 1.1);
    const w = kernelResampling(lights, queries, { sigma: 0, lambda: Infinity, trendTerms: 4, trendLambda: 0.03 });
    const p = ridgeProjection(designMatrix(lights, 'hsh', 4), 7, 4, 0.03);
    const tq = designMatrix(queries, 'hsh', 4);
    for (let q = 0; q < 5; q++)
      for (let i = 0; i < 7; i++) {
        let v = 0;
        for (let k = 0; k < 4; k++) v += tq[q * 4 + k] * p[k * 7 + i];
        expect(w[q * 7 + i]).toBeCloseTo(v, 12);
      }
  });

  it('leaves out single lights on a dense dome and neighbourhoods on a one-quadrant set, never below the minimum kept', async () => {
    const { leaveOutBlocks } = await import('../core/fit.ts');
    const { domeLights } = await import('../core/lights.ts');
    expect(leaveOutBlocks(domeLights(60, 10, 0.4), 5).every((b) => b.length === 1)).toBe(true);
    const quadrant = domeLights(60, 10, 0.4).filter((l) => l[0] > 0 && l[1] > 0);
    const blocks = leaveOutBlocks(quadrant, 5);
    blocks.forEach((b, i) => {
      expect(b[0]).toBe(i);
      expect(quadrant.length - b.length).toBeGreaterThanOrEqual(5);
    });
    expect(blocks.some((b) => b.length > 1)).toBe(true);
  });
});

describe('srgbToLinear', () => {
  it('gives the transfer formula at exact, float32-rounded and arbitrary values (its tables change no number)', () => {
    const formula = (v: number): number => (v <= 0.04045 ? v / 12.92 : ((v + 0.055) / 1.055) ** 2.4);
    const values = [0, 1, 0.5, 0.04045, 0.3, 1e-7];
    for (let i = 0; i < 256; i++) values.push(i / 255, Math.fround(i / 255));
    for (let k = 0; k < 65536; k += 97) values.push(k / 65535, Math.fround(k / 65535));
    for (const v of values) expect(srgbToLinear(v)).toBe(formula(v));
    expect(srgbToLinear(Math.fround(128 / 255))).not.toBe(srgbToLinear(128 / 255));
  });
});
