/**
 * A loaded RTI model (info.json + decoded PCA basis) and the light weights the
 * renderers use. One function, `computeRenderWeights`, turns a light direction into
 * what both the WebGL shader and the CPU reference need:
 *
 *   colour = base + Σ_j M_j · ((texel_j − bias_j) · scale_j)
 *
 * where texel_j is the RGB of plane file j in 0…1 (three coefficient planes),
 * bias_j/scale_j are that file's three dequantization pairs, and M_j is a 3×3 matrix
 * (column k = RGB contribution of coefficient plane 3j + k). For `lrgb`, file 0 is
 * the albedo and the rest a luminance model: colour = albedo · Σ_{j≥1} (M_j · t_j).
 * Finally colours are clamped to 0…1 and, for colorprofile "RGB" (linear), encoded to sRGB.
 *
 * Extrapolation guard: before any basis is evaluated the light is sanitized (NaN, zero
 * length, below the horizon) and, when the capture lights are known (info.lights),
 * held inside the captured range (core/stability.ts guardLight: elevation raised to
 * the lowest capture light, pulled back towards the nearest one when far from all;
 * below the lowest capture light the weights are also scaled by a cosine falloff, so
 * the image fades towards the horizon — for lrgb only the luminance files).
 * Both renderers go through computeRenderWeights, so the viewer and the CPU reference
 * agree; non-finite weights (a corrupt dataset) become 0.
 */
import { attachBasis, basisSampleCount, needsBasis, planeFileCount, type RtiInfo } from './format.ts';
import { FormatError } from './errors.ts';
import type { Vec3 } from './lights.ts';
import { ptmWeights, PTM_TERMS } from './basis/ptm.ts';
import { hshWeights } from './basis/hsh.ts';
import { octahedralWeights } from './basis/octahedral.ts';
import { rbfWeights } from './basis/rbf.ts';
import { extrapolationDamping, guardLight, lightRange, sanitizeLight, type LightRange } from './stability.ts';

export interface RtiModel {
  info: RtiInfo;
  /** Number of plane files (JPEGs). */
  planeFiles: number;
  /** Decoded PCA basis: (nplanes + 1) × samples × 3, q = 0 the mean. Empty for ptm/hsh. */
  basis: Float32Array;
  /** Light samples the basis is defined on (grid nodes or capture lights). */
  samples: number;
  /** Per plane file: bias and scale for its 3 channels (unused channels: bias 0, scale 0). */
  bias: Float32Array;
  scale: Float32Array;
  lrgb: boolean;
  linear: boolean;
  /** Captured light range the guard holds lights in; null when unknown or the guard is off. */
  lightRange: LightRange | null;
}

export interface ModelOptions {
  /** 'clamp' (default): hold lights inside the captured range; 'none': evaluate the basis anywhere (for studies). */
  extrapolation?: 'clamp' | 'none';
}

export interface RenderWeights {
  /** RGB constant term. */
  base: Float32Array;
  /** 9 per plane file, column-major 3×3 (matches GLSL mat3 / three.js Matrix3.elements). */
  matrices: Float32Array;
}

/**
 * Build a model from a parsed info.json; `basisBytes` is materials.bin for old RELIGHT folders.
 *
 * @example
 * const model = createModel(parseInfo(json));
 * const w = computeRenderWeights(model, [0, 0, 1]);
 */
export function createModel(info: RtiInfo, basisBytes?: Uint8Array, options: ModelOptions = {}): RtiModel {
  let full = info;
  if (needsBasis(info) && !info.basis) {
    if (!basisBytes) throw new FormatError('basis', `type "${info.type}" needs a basis: add "basis" to info.json or provide materials.bin`);
    full = attachBasis(info, basisBytes);
  }
  const planeFiles = planeFileCount(full.nplanes);
  const bias = new Float32Array(planeFiles * 3);
  const scale = new Float32Array(planeFiles * 3);
  const m = full.materials[0];
  for (let p = 0; p < full.nplanes; p++) {
    bias[p] = m.bias[p];
    scale[p] = m.scale[p];
  }
  const samples = basisSampleCount(full);
  let basis = new Float32Array(0);
  if (needsBasis(full)) {
    const bytes = full.basis!;
    const range = m.range!;
    basis = new Float32Array((full.nplanes + 1) * samples * 3);
    for (let q = 0; q <= full.nplanes; q++) {
      for (let i = 0; i < samples * 3; i++) {
        const o = q * samples * 3 + i;
        basis[o] = q === 0 ? bytes[o] / 255 : (bytes[o] - 127) / range[q - 1];
      }
    }
  }
  return {
    info: full,
    planeFiles,
    basis,
    samples,
    bias,
    scale,
    lrgb: full.colorspace === 'lrgb',
    linear: full.colorprofile === 'RGB',
    lightRange: options.extrapolation === 'none' ? null : lightRange(full.lights),
  };
}

/** Per-term scalar weights of a light for ptm/hsh (length = terms). */
export function termWeights(info: RtiInfo, light: Readonly<Vec3>, out?: Float64Array): Float64Array {
  const terms = termCount(info);
  const w = out ?? new Float64Array(terms);
  if (info.type === 'ptm') ptmWeights(w, light);
  else if (info.type === 'hsh') hshWeights(w, light, terms);
  else throw new FormatError('type', `type "${info.type}" has no per-term weights`);
  return w;
}

/** Number of basis terms of a ptm/hsh model (per colour channel). */
export function termCount(info: RtiInfo): number {
  if (info.type === 'ptm') return PTM_TERMS;
  const planes = info.colorspace === 'lrgb' ? info.nplanes - 3 : info.nplanes / 3;
  return planes;
}

/** Interpolation weights over the basis samples (grid nodes or capture lights) at a light. */
export function sampleWeights(model: RtiModel, light: Readonly<Vec3>): { index: ArrayLike<number>; weight: ArrayLike<number> } {
  const info = model.info;
  if (info.type === 'bilinear') return octahedralWeights(light, info.resolution!);
  return rbfWeights(light, info.lights!, info.sigma!);
}

/** The light a model is evaluated at for a requested light (the extrapolation guard, see the file comment). */
export function effectiveLight(model: RtiModel, light: Readonly<Vec3>): Vec3 {
  return model.lightRange ? guardLight(model.lightRange, light) : sanitizeLight(light);
}

/** The light weights both renderers use (see the file comment). */
export function computeRenderWeights(model: RtiModel, light: Readonly<Vec3>, out?: RenderWeights): RenderWeights {
  const result = computeBasisWeights(model, effectiveLight(model, light), out);
  const damping = model.lightRange ? extrapolationDamping(model.lightRange, light, model.linear) : 1;
  if (damping !== 1) {
    if (!model.lrgb) for (let i = 0; i < 3; i++) result.base[i] *= damping;
    for (let i = model.lrgb ? 9 : 0; i < result.matrices.length; i++) result.matrices[i] *= damping;
  }
  for (const a of [result.base, result.matrices]) for (let i = 0; i < a.length; i++) if (!Number.isFinite(a[i])) a[i] = 0;
  return result;
}

function computeBasisWeights(model: RtiModel, light: Readonly<Vec3>, out?: RenderWeights): RenderWeights {
  const info = model.info;
  const files = model.planeFiles;
  const result = out ?? { base: new Float32Array(3), matrices: new Float32Array(9 * files) };
  result.base.fill(0);
  result.matrices.fill(0);
  const mats = result.matrices;
  if (info.type === 'ptm' || info.type === 'hsh') {
    const w = termWeights(info, light);
    if (model.lrgb) {
      mats[0] = mats[4] = mats[8] = 1; // albedo file: identity
      for (let k = 0; k < w.length; k++) {
        const p = 3 + k;
        const j = Math.floor(p / 3);
        const c = p % 3;
        // luminance term contributes equally to the three rows of column c
        mats[9 * j + 3 * c] = mats[9 * j + 3 * c + 1] = mats[9 * j + 3 * c + 2] = w[k];
      }
    } else {
      for (let k = 0; k < w.length; k++) {
        mats[9 * k] = mats[9 * k + 4] = mats[9 * k + 8] = w[k];
      }
    }
    return result;
  }
  // PCA (bilinear, rbf): interpolate B_q(l) for q = 0…nplanes over the samples.
  const { index, weight } = sampleWeights(model, light);
  const samples = model.samples;
  const basis = model.basis;
  const stride = samples * 3;
  if (info.colorspace === 'mycc') return computeYccWeights(model, index, weight, result);
  for (let q = 0; q <= info.nplanes; q++) {
    let r = 0;
    let g = 0;
    let b = 0;
    for (let s = 0; s < index.length; s++) {
      const o = q * stride + index[s] * 3;
      const ws = weight[s];
      r += ws * basis[o];
      g += ws * basis[o + 1];
      b += ws * basis[o + 2];
    }
    if (q === 0) {
      result.base[0] = r;
      result.base[1] = g;
      result.base[2] = b;
    } else {
      const p = q - 1;
      const j = Math.floor(p / 3);
      const c = p % 3;
      mats[9 * j + 3 * c] = r;
      mats[9 * j + 3 * c + 1] = g;
      mats[9 * j + 3 * c + 2] = b;
    }
  }
  return result;
}

/**
 * mycc (RELIGHT): PCA in YCoCg with yccplanes = [nY, nCo, nCg] components (RELIGHT
 * assumes nCo = nCg). Layout, as RELIGHT's relight.js `myccFrag` reads it: the first
 * nCo plane files each hold one (Y, Co, Cg) component triple — channel R is a Y
 * component weighted by basis channel 0, G a Co component weighted by channel 1, B a
 * Cg component weighted by channel 2 — and the remaining files hold only Y components
 * (all three channels weighted by basis channel 0). The mean is a YCoCg triple stored
 * like any PCA mean (b/255, no chroma offset). YCoCg → RGB (relight.js `toRgb`):
 * G = Y + Cg/2, B = Y − Co/2 − Cg/2, R = B + Co. Checked on the ycc1044 sample against
 * rbf27 (same coin, same lights): 29–31 dB PSNR (the earlier guessed layout gave 6–7 dB).
 * The transform is linear, so it is folded into the matrices here.
 */
function computeYccWeights(
  model: RtiModel,
  index: ArrayLike<number>,
  weight: ArrayLike<number>,
  result: RenderWeights,
): RenderWeights {
  const info = model.info;
  const chromaFiles = info.yccplanes![1];
  const stride = model.samples * 3;
  const basis = model.basis;
  const ycc = (q: number, ch: number): number => {
    let v = 0;
    for (let s = 0; s < index.length; s++) v += weight[s] * basis[q * stride + index[s] * 3 + ch];
    return v;
  };
  const toRgb = (y: number, co: number, cg: number): [number, number, number] => [y + co / 2 - cg / 2, y + cg / 2, y - co / 2 - cg / 2];
  result.base.set(toRgb(ycc(0, 0), ycc(0, 1), ycc(0, 2)));
  for (let p = 0; p < info.nplanes; p++) {
    const j = Math.floor(p / 3);
    const c = p % 3;
    const channel = j < chromaFiles ? c : 0;
    const v = ycc(p + 1, channel);
    const rgb = channel === 0 ? toRgb(v, 0, 0) : channel === 1 ? toRgb(0, v, 0) : toRgb(0, 0, v);
    result.matrices[9 * j + 3 * c] = rgb[0];
    result.matrices[9 * j + 3 * c + 1] = rgb[1];
    result.matrices[9 * j + 3 * c + 2] = rgb[2];
  }
  return result;
}
