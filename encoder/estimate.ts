/**
 * Honest, cheap held-out estimates: cross-validation over lights on a few image tiles,
 * through the whole pipeline — fit on the training lights, quantize, JPEG at the
 * candidate's quality, decode, render the left-out lights with the CPU reference — so
 * the estimate includes what PCA truncation, 8-bit storage and JPEG cost, not only the
 * model. Tiles (not scattered pixels) because JPEG needs real neighbourhoods.
 *
 * Used to choose the colour profile by default, and by `--basis auto`.
 */
import sharp from 'sharp';
import type { Vec3 } from '../core/lights.ts';
import { srgbToLinear } from '../core/color.ts';
import { projectBand } from '../core/project.ts';
import { createModel, computeRenderWeights } from '../core/model.ts';
import { shadePixel } from '../core/render.ts';
import { psnrFromMse } from '../core/metrics.ts';
import { createRandom } from '../core/synthetic.ts';
import { buildPcaFit, buildTermFit, datasetInfo, encodePlaneFiles, makeLut, quantizePlanes, type PcaFit } from './fits.ts';
import type { BasisName } from './options.ts';

export interface Candidate {
  basis: BasisName;
  planes: number;
  quality: number;
  resolution: number;
  colorProfile: 'sRGB' | 'RGB';
}

export interface TileLayout {
  /** Side of a square tile in pixels. */
  size: number;
  /** Tiles across the mosaic. */
  columns: number;
  rows: number;
  /** Image pixel index of each mosaic pixel, mosaic raster order. */
  pixels: Int32Array;
}

/**
 * Tiles spread over the image (a jittered grid), as a mosaic whose raster order is the
 * sample order. Small images get fewer/smaller tiles.
 */
export function tileLayout(width: number, height: number, count = 12, size = 48, seed = 5): TileLayout {
  const side = Math.max(8, Math.min(size, Math.floor(Math.min(width, height) / 2) & ~7));
  const columns = Math.ceil(Math.sqrt(count));
  const rows = Math.ceil(count / columns);
  const random = createRandom(seed);
  const origins: [number, number][] = [];
  for (let r = 0; r < rows; r++) {
    for (let c = 0; c < columns; c++) {
      const cellW = width / columns;
      const cellH = height / rows;
      const x = Math.min(width - side, Math.max(0, Math.floor(c * cellW + random() * Math.max(0, cellW - side))));
      const y = Math.min(height - side, Math.max(0, Math.floor(r * cellH + random() * Math.max(0, cellH - side))));
      origins.push([x, y]);
    }
  }
  const mw = columns * side;
  const mh = rows * side;
  const pixels = new Int32Array(mw * mh);
  for (let my = 0; my < mh; my++) {
    for (let mx = 0; mx < mw; mx++) {
      const t = Math.floor(my / side) * columns + Math.floor(mx / side);
      const [ox, oy] = origins[t];
      pixels[my * mw + mx] = (oy + (my % side)) * width + ox + (mx % side);
    }
  }
  return { size: side, columns, rows, pixels };
}

export interface EstimateInput {
  lights: Vec3[];
  /** Display values (0…1) of the sampled pixels: N × 3S, column 3s + c. */
  display: Float64Array;
  /** Number of sampled pixels S. */
  samples: number;
  /** The first layout.pixels.length samples are the tile mosaic, in raster order. */
  layout: TileLayout;
  /** Light folds to leave out: fold f holds out lights with index mod 5 = f. */
  folds?: number[];
}

export interface Estimate {
  candidate: Candidate;
  /** Mean held-out PSNR (dB) over the left-out lights of all folds. */
  psnr: number;
  /** Bytes per pixel of the planes on the tiles (JPEG), excluding info.json. */
  bpp: number;
  /** Bytes of info.json's basis (pca), which does not scale with the image. */
  basisBytes: number;
}

const DEFAULT_FOLDS = [1, 3];

/**
 * Estimator input from the encoder's gathered samples (tiles first, then random pixels),
 * keeping the tiles and the first `randomPixels` random ones.
 */
export function estimateInput(lights: Vec3[], display: Float64Array, samples: number, layout: TileLayout, randomPixels: number): EstimateInput {
  const keep = Math.min(samples, layout.pixels.length + randomPixels);
  const n = lights.length;
  const out = new Float64Array(n * 3 * keep);
  for (let i = 0; i < n; i++) out.set(display.subarray(i * 3 * samples, i * 3 * samples + 3 * keep), i * 3 * keep);
  return { lights, display: out, samples: keep, layout };
}

/** Columns of an N × 3S matrix restricted to the given rows (lights). */
function selectRows(y: Float64Array, cols: number, rows: number[]): Float64Array {
  const out = new Float64Array(rows.length * cols);
  rows.forEach((r, i) => out.set(y.subarray(r * cols, (r + 1) * cols), i * cols));
  return out;
}

/** Estimate held-out PSNR and size of one candidate. */
export async function estimateCandidate(input: EstimateInput, candidate: Candidate): Promise<Estimate> {
  const { lights, display, samples: s, layout } = input;
  const n = lights.length;
  const cols = 3 * s;
  const linear = candidate.colorProfile === 'RGB';
  const fitValues = linear ? display.map(srgbToLinear) : display;
  const mosaicW = layout.columns * layout.size;
  const mosaicH = layout.rows * layout.size;
  const tilePixels = mosaicW * mosaicH;
  const lut = makeLut(16, candidate.colorProfile);
  let psnrTotal = 0;
  let psnrCount = 0;
  let bytes = 0;
  let basisBytes = 0;
  const folds = input.folds ?? DEFAULT_FOLDS;
  for (const fold of folds) {
    const train: number[] = [];
    const test: number[] = [];
    for (let i = 0; i < n; i++) (i % 5 === fold ? test : train).push(i);
    if (test.length === 0 || train.length < 4) continue;
    const trainLights = train.map((i) => lights[i]);
    const y = selectRows(fitValues, cols, train);
    let pca: PcaFit | undefined;
    const fit = candidate.basis === 'pca' ? (pca = buildPcaFit(candidate.planes, candidate.resolution, trainLights, y, s)) : buildTermFit(candidate.basis, candidate.planes, trainLights);
    // the tile mosaic as 16-bit "images" (display ×65535 is exact for 8-bit input)
    const images = train.map((i) => {
      const img = new Uint16Array(tilePixels * 3);
      for (let k = 0; k < tilePixels * 3; k++) img[k] = Math.round(display[i * cols + k] * 65535);
      return img;
    });
    const planes = Array.from({ length: fit.planes }, () => new Float32Array(tilePixels));
    projectBand({ mode: fit.mode, images, lut, width: tilePixels, rowStart: 0, rowEnd: 1, projection: fit.projection, offset: fit.offset, outputs: fit.outputs, planes });
    const info = datasetInfo({ width: mosaicW, height: mosaicH, ...candidate, lights: trainLights, pca });
    const { bytes: planeBytes } = quantizePlanes(planes, info, true);
    const jpegs = await encodePlaneFiles(planeBytes, mosaicW, mosaicH, candidate.quality, false);
    bytes += jpegs.reduce((a, b) => a + b.length, 0);
    basisBytes = pca ? pca.basisBytes.length * 4 : 0; // JSON text: ~4 characters per byte
    const decoded: Uint8Array[] = [];
    for (const jpeg of jpegs) {
      const { data } = await sharp(jpeg).raw().toBuffer({ resolveWithObject: true });
      decoded.push(new Uint8Array(data.buffer, data.byteOffset, data.length));
    }
    const model = createModel(info);
    const px = new Float32Array(3);
    for (const t of test) {
      const weights = computeRenderWeights(model, lights[t]);
      let se = 0;
      for (let k = 0; k < tilePixels; k++) {
        shadePixel(px, model, weights, decoded, k * 3);
        for (let c = 0; c < 3; c++) {
          const d = Math.round(px[c] * 255) - Math.round(display[t * cols + 3 * k + c] * 255);
          se += d * d;
        }
      }
      psnrTotal += psnrFromMse(se / (3 * tilePixels));
      psnrCount++;
    }
  }
  return { candidate, psnr: psnrCount ? psnrTotal / psnrCount : 0, bpp: bytes / (tilePixels * Math.max(1, folds.length)), basisBytes };
}
