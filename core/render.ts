/**
 * CPU reference renderer: exactly what the viewer's fragment shader computes
 * (see model.ts), on 8-bit plane texels, evaluated at pixel centres.
 */
import { linearToSrgb } from './color.ts';
import type { Vec3 } from './lights.ts';
import { computeRenderWeights, type RenderWeights, type RtiModel } from './model.ts';
import { psnrFromMse } from './metrics.ts';
import { scoredSquaredError } from './score-wasm.ts';

/** Decoded plane files: one interleaved RGB Uint8Array (width·height·3) per plane_j.jpg. */
export type PlaneImages = readonly Uint8Array[];

/** Evaluate one pixel from its dequantized inputs; writes display RGB (0…1) into out. */
export function shadePixel(
  out: Float32Array | Float64Array,
  model: RtiModel,
  weights: RenderWeights,
  planes: PlaneImages,
  offset: number,
): void {
  const files = model.planeFiles;
  const m = weights.matrices;
  let r = weights.base[0];
  let g = weights.base[1];
  let b = weights.base[2];
  let lr = 0;
  let lg = 0;
  let lb = 0;
  for (let j = 0; j < files; j++) {
    const px = planes[j];
    const t0 = (px[offset] / 255 - model.bias[3 * j]) * model.scale[3 * j];
    const t1 = (px[offset + 1] / 255 - model.bias[3 * j + 1]) * model.scale[3 * j + 1];
    const t2 = (px[offset + 2] / 255 - model.bias[3 * j + 2]) * model.scale[3 * j + 2];
    const o = 9 * j;
    const cr = m[o] * t0 + m[o + 3] * t1 + m[o + 6] * t2;
    const cg = m[o + 1] * t0 + m[o + 4] * t1 + m[o + 7] * t2;
    const cb = m[o + 2] * t0 + m[o + 5] * t1 + m[o + 8] * t2;
    if (model.lrgb && j > 0) {
      lr += cr;
      lg += cg;
      lb += cb;
    } else {
      r += cr;
      g += cg;
      b += cb;
    }
  }
  if (model.lrgb) {
    r *= lr;
    g *= lg;
    b *= lb;
  }
  out[0] = finishChannel(r, model.linear);
  out[1] = finishChannel(g, model.linear);
  out[2] = finishChannel(b, model.linear);
}

function finishChannel(v: number, linear: boolean): number {
  const c = v > 0 ? (v < 1 ? v : 1) : 0; // also maps NaN to 0
  return linear ? linearToSrgb(c) : c;
}

/**
 * Render the whole image at a light; returns display values 0…1, RGB interleaved.
 *
 * @example
 * const rgb = renderImage(model, planes, [0.3, 0.2, 0.93]);
 */
export function renderImage(model: RtiModel, planes: PlaneImages, light: Readonly<Vec3>): Float32Array {
  const { width, height } = model.info;
  const out = new Float32Array(width * height * 3);
  const weights = computeRenderWeights(model, light);
  const px = new Float32Array(3);
  for (let i = 0, o = 0; i < width * height; i++, o += 3) {
    shadePixel(px, model, weights, planes, o);
    out[o] = px[0];
    out[o + 1] = px[1];
    out[o + 2] = px[2];
  }
  return out;
}

/** Quantize display values 0…1 to 8-bit (round half up), as a canvas readback would. */
export function toBytes(values: Float32Array): Uint8Array {
  const out = new Uint8Array(values.length);
  for (let i = 0; i < values.length; i++) out[i] = Math.round(values[i] * 255);
  return out;
}

/**
 * PSNR (dB, 8-bit display values) of the rendering at one light against known values:
 * texel j·texelStep of `planes` against truth[truthOffset + 3·j·truthStep + c], for
 * j < count. The truth is display values 0…1, or, as a Uint8Array, those values already
 * in 8 bits (Math.round(v·255): the estimator makes them once per input instead of once
 * per candidate and light). Used to score sampled pixels (the encoder's fit check, the
 * estimator).
 */
export function shadedPsnr(
  model: RtiModel,
  weights: RenderWeights,
  planes: PlaneImages,
  truth: ArrayLike<number> | Uint8Array,
  truthOffset: number,
  count: number,
  texelStep: number,
  truthStep: number,
): number {
  if (model.lrgb || model.planeFiles > MAX_FOLDED_FILES) {
    const px = new Float32Array(3);
    const scale = truth instanceof Uint8Array ? 1 : 255;
    let se = 0;
    for (let j = 0; j < count; j++) {
      shadePixel(px, model, weights, planes, 3 * j * texelStep);
      const o = truthOffset + 3 * j * truthStep;
      for (let c = 0; c < 3; c++) {
        const d = Math.round(px[c] * 255) - Math.round(truth[o + c] * scale);
        se += d * d;
      }
    }
    return psnrFromMse(se / (3 * count));
  }
  let bytes: Uint8Array;
  let offset = truthOffset;
  let step = truthStep;
  if (truth instanceof Uint8Array) bytes = truth;
  else {
    // the values scored, in 8 bits, packed (one typed loop below for both kinds of truth)
    if (truthScratch.length < 3 * count) truthScratch = new Uint8Array(3 * count);
    bytes = truthScratch;
    for (let j = 0; j < count; j++) {
      const o = truthOffset + 3 * j * truthStep;
      for (let c = 0; c < 3; c++) bytes[3 * j + c] = Math.round(truth[o + c] * 255);
    }
    offset = 0;
    step = 1;
  }
  // the hot loop of the estimator: dequantization folded into the weights once per light
  // (colour_c = base'_c + Σ w'·byte), the same sum as shadePixel up to float rounding
  const files = model.planeFiles;
  const m = weights.matrices;
  const w = folded.subarray(0, 9 * files);
  let b0 = weights.base[0];
  let b1 = weights.base[1];
  let b2 = weights.base[2];
  for (let j = 0; j < files; j++)
    for (let t = 0; t < 3; t++) {
      const s = model.scale[3 * j + t];
      const bias = model.bias[3 * j + t];
      for (let c = 0; c < 3; c++) {
        const k = m[9 * j + 3 * t + c] * s;
        w[9 * j + 3 * t + c] = k / 255;
        if (c === 0) b0 -= k * bias;
        else if (c === 1) b1 -= k * bias;
        else b2 -= k * bias;
      }
    }
  const linear = model.linear;
  if (!linear) {
    const wasm = scoredSquaredError(planes, w, [b0, b1, b2], bytes, offset, count, texelStep, step);
    if (wasm !== null) return psnrFromMse(wasm / (3 * count));
  }
  let se = 0;
  for (let j = 0; j < count; j++) {
    const p = 3 * j * texelStep;
    let r = b0;
    let g = b1;
    let b = b2;
    for (let f = 0, o = 0; f < files; f++, o += 9) {
      const px = planes[f];
      const t0 = px[p];
      const t1 = px[p + 1];
      const t2 = px[p + 2];
      r += w[o] * t0 + w[o + 3] * t1 + w[o + 6] * t2;
      g += w[o + 1] * t0 + w[o + 4] * t1 + w[o + 7] * t2;
      b += w[o + 2] * t0 + w[o + 5] * t1 + w[o + 8] * t2;
    }
    const o = offset + 3 * j * step;
    // Math.floor(x + 0.5) is Math.round(x) for the x ≥ 0 here
    const dr = Math.floor(finishChannel(r, linear) * 255 + 0.5) - bytes[o];
    const dg = Math.floor(finishChannel(g, linear) * 255 + 0.5) - bytes[o + 1];
    const db = Math.floor(finishChannel(b, linear) * 255 + 0.5) - bytes[o + 2];
    se += dr * dr + dg * dg + db * db;
  }
  return psnrFromMse(se / (3 * count));
}

let truthScratch = new Uint8Array(0);

/** Plane files the folded scoring loop handles (its weights live in one scratch array). */
const MAX_FOLDED_FILES = 32;
const folded = new Float64Array(9 * MAX_FOLDED_FILES);
