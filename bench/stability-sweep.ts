/**
 * The viewer's safety sweep: render a dataset with the CPU reference (the same weights
 * the WebGL viewer uploads) at many light directions over the whole upper hemisphere —
 * the horizon, the pole, a zero-length and a NaN light included — and check that every
 * weight is finite and every pixel in 0…1; also how bright the guarded render can get
 * compared with the brightest training-range render (a blow-up shows as a jump).
 */
import type { Vec3 } from '../core/lights.ts';
import { computeRenderWeights, type RtiModel } from '../core/model.ts';
import { shadePixel } from '../core/render.ts';

/** Directions of the sweep: rings from the horizon to the pole plus degenerate lights. */
export function sweepDirections(rings = 7, perRing = 24): Vec3[] {
  const out: Vec3[] = [[0, 0, 1], [0, 0, 0], [Number.NaN, 0, 1], [1, 0, -0.2]];
  for (let r = 0; r < rings; r++) {
    const e = ((r / (rings - 1)) * 80 * Math.PI) / 180; // 0° … 80°
    for (let k = 0; k < perRing; k++) {
      const a = (2 * Math.PI * (k + 0.5 * (r % 2))) / perRing;
      out.push([Math.cos(e) * Math.cos(a), Math.cos(e) * Math.sin(a), Math.sin(e)]);
    }
  }
  return out;
}

export interface SweepResult {
  directions: number;
  nonFiniteWeights: number;
  outOfRange: number;
  /** Largest mean image value over the sweep / over the capture lights. */
  brightnessRatio: number;
}

function meanValue(img: Float32Array): number {
  let s = 0;
  for (let i = 0; i < img.length; i++) s += img[i];
  return s / img.length;
}

/** Every `step`-th pixel rendered exactly as renderImage does (shadePixel). */
function renderPixels(model: RtiModel, planes: readonly Uint8Array[], light: Readonly<Vec3>, step: number): Float32Array {
  const pixels = model.info.width * model.info.height;
  const count = Math.ceil(pixels / step);
  const out = new Float32Array(count * 3);
  const weights = computeRenderWeights(model, light);
  const px = new Float32Array(3);
  for (let k = 0; k < count; k++) {
    shadePixel(px, model, weights, planes, k * step * 3);
    out.set(px, 3 * k);
  }
  return out;
}

/** Sweep a loaded model (pixels subsampled by `step` for the brightness statistic). */
export function sweepModel(model: RtiModel, planes: readonly Uint8Array[], directions = sweepDirections(), step = 5): SweepResult {
  let nonFiniteWeights = 0;
  let outOfRange = 0;
  let brightest = 0;
  for (const d of directions) {
    const w = computeRenderWeights(model, d);
    for (const a of [w.base, w.matrices]) for (let i = 0; i < a.length; i++) if (!Number.isFinite(a[i])) nonFiniteWeights++;
    const img = renderPixels(model, planes, d, step);
    for (let i = 0; i < img.length; i++) if (!(img[i] >= 0 && img[i] <= 1)) outOfRange++;
    brightest = Math.max(brightest, meanValue(img));
  }
  const lights = model.info.lights ?? [];
  let captured = 0;
  for (let i = 0; i + 2 < lights.length; i += 3 * Math.max(1, Math.floor(lights.length / 3 / 16)))
    captured = Math.max(captured, meanValue(renderPixels(model, planes, [lights[i], lights[i + 1], lights[i + 2]], step)));
  return { directions: directions.length, nonFiniteWeights, outOfRange, brightnessRatio: captured > 0 ? brightest / captured : Number.NaN };
}
