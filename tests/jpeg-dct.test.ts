/**
 * Projection on JPEG coefficients (core/jpeg-dct.ts, encoder/jpeg-stack.ts): which files it
 * takes, and planes and samples against the same projection of the pixels libjpeg-turbo
 * (sharp) decodes, for 4:4:4, 4:2:2 and 4:2:0 files of sizes that are not whole MCUs, with
 * and without restart markers (tests/fixtures/jpeg-restart: written by Pillow, which sharp
 * cannot do), on one thread and on workers, and in a whole encode.
 */
import { promises as fs } from 'node:fs';
import path from 'node:path';
import sharp, { type JpegOptions } from 'sharp';
import { describe, expect, it, vi } from 'vitest';
import { JpegDataError, JpegProjection, optimizeHuffman, parseJpeg, sameGeometry, type JpegLayout } from '../core/jpeg-dct.ts';
import { domeLights } from '../core/lights.ts';
import { designMatrix, ridgeProjection } from '../core/fit.ts';
import { quantileRange, quantileStep } from '../core/quantize.ts';
import { createRandom } from '../core/synthetic.ts';
import { encodeStack } from '../encoder/encode.ts';
import { buildTermFit, makeLut, samplePixels } from '../encoder/fits.ts';
import { JpegWorkers, jpegStackLayouts, ringSlack, share, touchRows } from '../encoder/jpeg-stack.ts';
import { codesServe, computePlanes, termShares } from '../encoder/pipeline.ts';
import { collectGarbage } from '../encoder/gc.ts';
import { InputError, readCapture } from '../encoder/read-stack.ts';
import { setTouchedOnceMinimum, touchedOnceBuffer, TOUCHED_ONCE_MIN_BYTES } from '../encoder/touched-once.ts';
import { PlaneEncoders } from '../encoder/write-planes.ts';
import { makeCapture, makeTempDir } from './helpers.ts';

const FIXTURES = path.join(import.meta.dirname, 'fixtures', 'jpeg-restart');

/** A camera-like image: smooth shading, texture, and hard edges (where the decoder's clamping matters). */
function testImage(width: number, height: number, seed: number): Uint8Array {
  const px = new Uint8Array(width * height * 3);
  for (let y = 0; y < height; y++)
    for (let x = 0; x < width; x++) {
      const edge = (x + seed * 7) % 29 < 4 ? 200 : 0;
      const noise = ((x * 73856093) ^ (y * 19349663) ^ (seed * 83492791)) >>> 27;
      px[(y * width + x) * 3] = Math.min(255, 30 + ((x * 2 + seed * 9) % 120) + edge + noise);
      px[(y * width + x) * 3 + 1] = Math.min(255, 20 + ((y * 3 + seed * 5) % 150) + noise);
      px[(y * width + x) * 3 + 2] = Math.min(255, 10 + (((x + y) * (seed + 1)) % 160) + edge / 2);
    }
  return px;
}

async function jpeg(px: Uint8Array, width: number, height: number, chromaSubsampling: '4:2:0' | '4:4:4', extra: JpegOptions = {}): Promise<Uint8Array> {
  return new Uint8Array(await sharp(px, { raw: { width, height, channels: 3 } }).jpeg({ quality: 90, chromaSubsampling, ...extra }).toBuffer());
}

// (RGB, as the encoder decodes: a greyscale file's one channel three times)
const decode = async (bytes: Uint8Array): Promise<Uint8Array> => new Uint8Array(await sharp(bytes).toColourspace('srgb').raw().toBuffer());

/** A greyscale baseline JPEG; `factors` rewrites its component's sampling factors in the frame header (a scan of one component has MCUs of one block whatever they say). */
async function greyJpeg(px: Uint8Array, width: number, height: number, factors?: number): Promise<Uint8Array> {
  const file = new Uint8Array(await sharp(px, { raw: { width, height, channels: 3 } }).toColourspace('b-w').jpeg({ quality: 90 }).toBuffer());
  if (factors !== undefined) {
    const sof = file.findIndex((b, i) => b === 0xff && file[i + 1] === 0xc0);
    if (sof < 0 || file[sof + 9] !== 1) throw new Error('greyJpeg: no one-component frame header');
    file[sof + 11] = factors;
  }
  return file;
}

interface Projected {
  planes: Float32Array[];
  samples: Float32Array;
}

/** The planes and samples of a projection on the files' coefficients. */
function project(files: Uint8Array[], mode: 'separable' | 'joint', projection: Float32Array, offset: Float32Array, outputs: number, pixels: Int32Array): Projected {
  const layouts = files.map((f) => parseJpeg(f) as JpegLayout);
  const samples = new Float32Array(files.length * 3 * pixels.length);
  const sampleLut = Float32Array.from({ length: 256 }, (_, v) => v);
  const planes = new JpegProjection({ mode, jpegs: files, layouts, projection, offset, outputs, scale: 1 / 255, shift: 0, samplePixels: pixels, samples, sampleLut }).finish() as Float32Array[];
  return { planes, samples };
}

/** The same projection of decoded pixels (separable plane 3o + c; joint plane o). */
function projectPixels(images: Uint8Array[], mode: 'separable' | 'joint', projection: Float32Array, offset: Float32Array, outputs: number): Float32Array[] {
  const n = images.length;
  const size = images[0].length / 3;
  const planes = Array.from({ length: mode === 'separable' ? 3 * outputs : outputs }, () => new Float32Array(size));
  for (let o = 0; o < outputs; o++)
    for (let p = 0; p < size; p++)
      if (mode === 'separable')
        for (let c = 0; c < 3; c++) {
          let s = 0;
          for (let i = 0; i < n; i++) s += projection[o * n + i] * (images[i][3 * p + c] / 255);
          planes[3 * o + c][p] = s;
        }
      else {
        let s = offset[o];
        for (let i = 0; i < n; i++) for (let c = 0; c < 3; c++) s += projection[o * 3 * n + 3 * i + c] * (images[i][3 * p + c] / 255);
        planes[o][p] = s;
      }
  return planes;
}

/**
 * Mean and largest difference per plane, in 8-bit levels of an image (the difference over
 * Σ|w| / 255); the largest also where no image's decoded pixel is near 0 or 255 (`unclamped`:
 * the decoder's clamping of overshoots at hard edges is the one difference that is not small).
 */
function levels(a: Float32Array[], b: Float32Array[], weightSums: number[], images?: Uint8Array[]): { mean: number; max: number; unclamped: number } {
  let sum = 0;
  let count = 0;
  let max = 0;
  let unclamped = 0;
  const clear = (p: number): boolean => !images || images.every((im) => [0, 1, 2].every((c) => im[3 * p + c] > 2 && im[3 * p + c] < 253));
  a.forEach((plane, j) => {
    const unit = weightSums[j] / 255;
    for (let p = 0; p < plane.length; p++) {
      const d = Math.abs(plane[p] - b[j][p]) / unit;
      sum += d;
      max = Math.max(max, d);
      if (clear(p)) unclamped = Math.max(unclamped, d);
      count++;
    }
  });
  return { mean: sum / count, max, unclamped };
}

/** Separable (3 outputs: an average, a signed difference, a ramp) or joint (4 outputs mixing the channels) weights for n images. */
function weights(mode: 'separable' | 'joint', n: number): { projection: Float32Array; offset: Float32Array; outputs: number; sums: number[] } {
  const outputs = mode === 'separable' ? 3 : 4;
  const per = mode === 'separable' ? 1 : 3;
  const projection = Float32Array.from({ length: outputs * per * n }, (_, k) => {
    const o = Math.floor(k / (per * n));
    const i = k % (per * n);
    return o === 0 ? 1 / (per * n) : Math.sin(1.3 * i + 0.7 * o) * (0.5 + (i % 3) * 0.25);
  });
  const offset = Float32Array.from({ length: outputs }, (_, o) => (mode === 'joint' ? 0.1 * o - 0.15 : 0));
  const absSum = (o: number): number => projection.subarray(o * per * n, (o + 1) * per * n).reduce((s, w) => s + Math.abs(w), 0);
  const sums = Array.from({ length: outputs }, (_, o) => absSum(o));
  return { projection, offset, outputs, sums: mode === 'separable' ? sums.flatMap((s) => [s, s, s]) : sums };
}

describe('parseJpeg', () => {
  it('reads the layout of baseline 4:4:4 and 4:2:0 files and names what it cannot project', async () => {
    const px = testImage(37, 21, 1);
    const l420 = parseJpeg(await jpeg(px, 37, 21, '4:2:0'));
    const l444 = parseJpeg(await jpeg(px, 37, 21, '4:4:4'));
    if (typeof l420 === 'string' || typeof l444 === 'string') throw new Error(`unexpected: ${String(l420)} ${String(l444)}`);
    expect([l420.width, l420.height, l420.restart]).toEqual([37, 21, 0]);
    expect(l420.components.map((c) => [c.h, c.v])).toEqual([[2, 2], [1, 1], [1, 1]]);
    expect(l444.components.map((c) => [c.h, c.v])).toEqual([[1, 1], [1, 1], [1, 1]]);
    const restart = parseJpeg(new Uint8Array(await fs.readFile(path.join(FIXTURES, 'i0-420.jpg'))));
    expect(typeof restart === 'string' ? restart : restart.restart).toBe(5);
    expect(parseJpeg(await jpeg(px, 37, 21, '4:2:0', { progressive: true }))).toMatch(/progressive/);
    // greyscale: Y, and neutral chroma of the same tables (never decoded)
    const grey = parseJpeg(await greyJpeg(px, 37, 21, 0x22));
    if (typeof grey === 'string') throw new Error(`unexpected: ${grey}`);
    expect(grey.gray).toBe(true);
    expect(grey.components.map((c) => [c.h, c.v])).toEqual([[1, 1], [1, 1], [1, 1]]);
    expect(sameGeometry([l444, grey])).toBe(false);
    const cmyk = new Uint8Array(await sharp(px, { raw: { width: 37, height: 21, channels: 3 } }).toColourspace('cmyk').jpeg().toBuffer());
    expect(parseJpeg(cmyk)).toMatch(/4 components/);
    const png = new Uint8Array(await sharp(px, { raw: { width: 37, height: 21, channels: 3 } }).png().toBuffer());
    expect(parseJpeg(png)).toBe('not a JPEG file');
    expect(parseJpeg(new Uint8Array([0xff, 0xd8, 0xff]))).toMatch(/JPEG/);
  });
});

describe('JpegProjection', () => {
  const cases: [string, () => Promise<Uint8Array[]>][] = [
    ['4:2:0, 61 × 45', () => Promise.all([0, 1, 2, 3, 4].map((s) => jpeg(testImage(61, 45, s), 61, 45, '4:2:0')))],
    ['4:4:4, 61 × 45', () => Promise.all([0, 1, 2, 3, 4].map((s) => jpeg(testImage(61, 45, s), 61, 45, '4:4:4')))],
    ['4:2:0 with restart markers every 5 MCUs (Pillow), 77 × 53', () => fixtures('420')],
    ['4:2:2 with restart markers every MCU row (Pillow), 77 × 53', () => fixtures('422')],
    ['greyscale, 61 × 45', () => Promise.all([0, 1, 2, 3, 4].map((s) => greyJpeg(testImage(61, 45, s), 61, 45)))],
    ['greyscale whose frame header says 2 × 2 sampling, 61 × 45', () => Promise.all([0, 1, 2, 3, 4].map((s) => greyJpeg(testImage(61, 45, s), 61, 45, 0x22)))],
  ];
  const fixtures = (kind: string): Promise<Uint8Array[]> => Promise.all([0, 1, 2].map(async (i) => new Uint8Array(await fs.readFile(path.join(FIXTURES, `i${i}-${kind}.jpg`)))));

  for (const [name, make] of cases)
    it(`projects ${name} to the planes and samples of the decoded pixels`, async () => {
      const files = await make();
      const images = await Promise.all(files.map(decode));
      const layout = parseJpeg(files[0]) as JpegLayout;
      const size = layout.width * layout.height;
      // every pixel of a corner, the last row and column, and a spread
      const pixels = Int32Array.from(new Set([0, 1, layout.width - 1, size - 1, size - layout.width, ...Array.from({ length: 150 }, (_, k) => (k * 7919) % size)]));
      for (const mode of ['separable', 'joint'] as const) {
        const w = weights(mode, files.length);
        const got = project(files, mode, w.projection, w.offset, w.outputs, pixels);
        const want = projectPixels(images, mode, w.projection, w.offset, w.outputs);
        expect(got.planes.length).toBe(want.length);
        const d = levels(got.planes, want, w.sums, images);
        // rounding to 8 bits averages out; clamping differs only at overshooting edges
        expect(d.mean).toBeLessThan(0.6);
        // (elsewhere: libjpeg-turbo's fixed-point inverse DCT and rounding, a level or two of one image at worst)
        expect(d.unclamped).toBeLessThan(2.5);
        // the samples: 8-bit values as a decoder writes them (libjpeg-turbo's fixed-point
        // arithmetic against float here: within a level or two)
        let worst = 0;
        files.forEach((_, i) =>
          pixels.forEach((p, s) => {
            for (let c = 0; c < 3; c++) worst = Math.max(worst, Math.abs(got.samples[i * 3 * pixels.length + 3 * s + c] - images[i][3 * p + c]));
          }),
        );
        expect(worst).toBeLessThanOrEqual(2);
      }
    });

  it('keeps in its rings the coefficients of every MCU a sample reads: a few samples at MCU edges get the values they get among samples of every pixel', async () => {
    for (const sub of ['4:2:0', '4:4:4'] as const) {
      const [width, height] = [67, 50];
      const files = await Promise.all([0, 1].map((s) => jpeg(testImage(width, height, s), width, height, sub)));
      const size = width * height;
      // (the first pixels of MCUs, whose chroma upsampling's taps are in the MCUs before, left alone there; and the last pixel)
      const edges = [16, 48].flatMap((x) => [16, 32].map((y) => y * width + x)).concat([size - 1]);
      const few = project(files, 'separable', new Float32Array(0), new Float32Array(0), 0, Int32Array.from(edges));
      const all = project(files, 'separable', new Float32Array(0), new Float32Array(0), 0, Int32Array.from({ length: size }, (_, p) => p));
      files.forEach((_, i) =>
        edges.forEach((p, s) => {
          for (let c = 0; c < 3; c++) expect(few.samples[i * 3 * edges.length + 3 * s + c]).toBe(all.samples[i * 3 * size + 3 * p + c]);
        }),
      );
    }
  });

  it('gives planes a decoded-pixel projection would not have for other weights (the comparison above can fail)', async () => {
    const files = await fixtures('420');
    const images = await Promise.all(files.map(decode));
    const w = weights('separable', files.length);
    const got = project(files, 'separable', w.projection, w.offset, w.outputs, new Int32Array(0));
    const swapped = projectPixels([images[1], images[0], images[2]], 'separable', w.projection, w.offset, w.outputs);
    expect(levels(got.planes, swapped, w.sums).mean).toBeGreaterThan(3);
  });

  it('keeps the coefficients in a samples pass and replays them to the planes of decoding the files again, bit for bit', async () => {
    for (const kind of ['420', '422'] as const) {
      const files = await fixtures(kind);
      const layouts = files.map((f) => parseJpeg(f) as JpegLayout);
      const size = layouts[0].width * layouts[0].height;
      const pixels = Int32Array.from({ length: 60 }, (_, k) => (k * 131) % size);
      const keeper = new JpegProjection({ mode: 'joint', jpegs: files, layouts, projection: new Float32Array(0), offset: new Float32Array(0), outputs: 0, scale: 1 / 255, shift: 0, samplePixels: pixels, samples: new Float32Array(3 * 3 * pixels.length), sampleLut: makeLut(8, 'sRGB'), keep: true });
      expect(keeper.kept()).toBeNull();
      keeper.finish();
      const kept = keeper.kept();
      expect(kept).not.toBeNull();
      // about 3 bytes per coefficient: more than the entropy-coded data, less than the pixels
      expect(kept!.bytes).toBeGreaterThan(files.reduce((t, f, i) => t + f.length - layouts[i].scanStart, 0));
      expect(kept!.bytes).toBeLessThan(3 * size * files.length);
      for (const mode of ['separable', 'joint'] as const) {
        const w = weights(mode, files.length);
        const job = { mode, layouts, projection: w.projection, offset: w.offset, outputs: w.outputs, scale: 1 / 255, shift: 0.1 };
        const decoded = new JpegProjection({ ...job, jpegs: files }).finish();
        // (the files' bytes are not read: their coefficients are in memory)
        const replayed = new JpegProjection({ ...job, jpegs: files.map(() => new Uint8Array(0)), replay: kept! }).finish();
        expect(replayed.length).toBe(decoded.length);
        expect(replayed.every((p, k) => p.every((v, i) => v === decoded[k][i]))).toBe(true);
      }
      // a replay takes no samples, and every row
      expect(() => new JpegProjection({ mode: 'joint', jpegs: files, layouts, ...weights('joint', 3), scale: 1, shift: 0, replay: kept!, samplePixels: pixels, samples: new Float32Array(9 * pixels.length), sampleLut: makeLut(8, 'sRGB') })).toThrow(/no samples/);
    }
  });

  it('throws a JpegDataError naming the image whose data is cut short', async () => {
    const files = await fixtures('420');
    const cut = files.map((f, i) => (i === 1 ? f.subarray(0, Math.floor(f.length * 0.6)) : f));
    const layouts = files.map((f) => parseJpeg(f) as JpegLayout);
    const w = weights('joint', 3);
    const run = (): Float32Array[] => new JpegProjection({ mode: 'joint', jpegs: cut, layouts, ...w, scale: 1 / 255, shift: 0 }).finish() as Float32Array[];
    expect(run).toThrow(JpegDataError);
    try {
      run();
    } catch (e) {
      expect((e as JpegDataError).image).toBe(1);
    }
  });
});

describe('the coefficient path of the encoder', () => {
  /** A 4:2:0 JPEG capture of 9 images (a size that is not whole MCUs). */
  async function jpegCapture(width: number, height: number): Promise<string> {
    const dir = await makeTempDir();
    const rows = ['9'];
    for (const [i, l] of domeLights(9, 20).entries()) {
      await fs.writeFile(path.join(dir, `i${i}.jpg`), await jpeg(testImage(width, height, i), width, height, '4:2:0'));
      rows.push(`i${i}.jpg ${l.join(' ')}`);
    }
    await fs.writeFile(path.join(dir, 'dirs.lp'), rows.join('\n') + '\n');
    return path.join(dir, 'dirs.lp');
  }

  it('gives workers that decode ahead of each other the planes of workers in step, bit for bit (two and three workers)', async () => {
    // (tall: 25 rows of MCUs, more than the rows a worker may run ahead)
    const lp = await jpegCapture(40, 397);
    const capture = await readCapture(lp);
    const layouts = (await jpegStackLayouts(capture))!;
    const n = capture.images.length;
    const fit = { mode: 'separable' as const, projection: Float32Array.from({ length: 4 * n }, (_, i) => Math.cos(i * 0.9) * 0.4), offset: new Float32Array(0), outputs: 4, planes: 12 };
    const line = { scale: 1 / 255, shift: 0 };
    const planes = async (workers: number, slack?: number): Promise<Float32Array[]> => {
      const w = new JpegWorkers(2, workers);
      try {
        return await w.project(capture, layouts, fit, line, undefined, undefined, false, slack === undefined ? {} : { slack });
      } finally {
        await w.close();
      }
    };
    expect(ringSlack(2, 100)).toBe(8);
    // (each worker sums its own images first: the sums of two or three differ from one's in rounding, so each count against itself in step)
    for (const workers of [2, 3]) {
      const inStep = await planes(workers, 0);
      expect(inStep.length).toBe(12);
      for (const slack of [1, 3, undefined]) {
        const got = await planes(workers, slack);
        got.forEach((p, j) => expect(p.every((v, i) => v === inStep[j][i]), `${workers} workers, slack ${slack}, plane ${j}`).toBe(true));
      }
    }
  });

  it('projects on workers to the planes and samples of the pixel path, and names a file it cannot decode', async () => {
    const lp = await jpegCapture(203, 77);
    const capture = await readCapture(lp);
    const n = 9;
    const lut = makeLut(8, 'sRGB');
    const base = { capture, lut, samplePixels: samplePixels(203 * 77, 400, 3), parallelFromPixels: 1 };
    const k = 5;
    const projection = Float32Array.from({ length: k * 3 * n }, (_, i) => Math.sin(i * 1.7) * 0.3);
    const joint = { mode: 'joint' as const, projection, offset: Float32Array.from({ length: k }, (_, i) => i * 0.1 - 0.2), outputs: k, planes: k };
    const pixels = await computePlanes({ ...base, threads: 2, jpegCoefficients: false }, () => joint);
    const sums = Array.from({ length: k }, (_, o) => projection.subarray(o * 3 * n, (o + 1) * 3 * n).reduce((s, w) => s + Math.abs(w), 0));
    for (const threads of [1, 2, 3]) {
      const reports: Record<string, [number, number][]> = { decode: [], project: [] };
      const coefficients = await computePlanes({ ...base, threads, jpegCoefficients: true, onDecode: (d, t) => reports.decode.push([d, t]), onProject: (d, t) => reports.project.push([d, t]) }, () => joint);
      // progress: rising, short of the total until the one last report of it
      for (const [stage, total] of [['decode', n], ['project', 77]] as const) {
        const got = reports[stage];
        expect(got.at(-1)).toEqual([total, total]);
        got.slice(0, -1).forEach(([d, t], i) => {
          expect(t).toBe(total);
          expect(d).toBeLessThan(total);
          if (i > 0) expect(d).toBeGreaterThan(got[i - 1][0]);
        });
      }
      expect(coefficients.planes.length).toBe(k);
      expect(levels(coefficients.planes, pixels.planes, sums).mean).toBeLessThan(0.6);
      // the samples are the fit's input: within 2 levels of libjpeg-turbo's (in display units, of 1)
      let worst = 0;
      coefficients.samples.forEach((v, i) => (worst = Math.max(worst, Math.abs(v - pixels.samples[i]))));
      expect(worst).toBeLessThanOrEqual(2.5 / 255);
    }
    // the sums do not depend on timing: each worker adds its images in turn
    const again = await computePlanes({ ...base, threads: 3 }, () => joint);
    const thrice = await computePlanes({ ...base, threads: 3 }, () => joint);
    expect(again.planes.every((p, j) => p.every((v, i) => v === thrice.planes[j][i]))).toBe(true);
    // a file cut short: the user's error, naming it
    const bytes = await fs.readFile(path.join(path.dirname(lp), 'i6.jpg'));
    await fs.writeFile(path.join(path.dirname(lp), 'i6.jpg'), bytes.subarray(0, Math.floor(bytes.length / 2)));
    const failing = computePlanes({ ...base, threads: 2 }, () => joint);
    await expect(failing).rejects.toBeInstanceOf(InputError);
    await expect(computePlanes({ ...base, threads: 2 }, () => joint)).rejects.toThrow(/i6\.jpg: cannot decode the image/);
    await fs.rm(path.dirname(lp), { recursive: true, force: true });
  });

  /** A 9-image 203 × 77 capture and a joint fit of k outputs with weights w(i), for computePlanes on two threads. */
  async function jointCase(k: number, w: (i: number) => number, sampleSeed: number) {
    const lp = await jpegCapture(203, 77);
    const capture = await readCapture(lp);
    const projection = Float32Array.from({ length: k * 3 * 9 }, (_, i) => w(i));
    const joint = { mode: 'joint' as const, projection, offset: new Float32Array(k), outputs: k, planes: k };
    return { lp, capture, projection, joint, base: { capture, lut: makeLut(8, 'sRGB'), samplePixels: samplePixels(203 * 77, 250, sampleSeed), threads: 2 } };
  }

  it('keeps the coefficients on the workers between the two passes where asked to: the planes of decoding again, without reading a file', async () => {
    const { lp, capture, joint, base: common } = await jointCase(3, (i) => Math.sin(i * 0.7) * 0.2, 3);
    const base = { ...common, parallelFromPixels: 1 };
    const decoded = await computePlanes({ ...base, keepCoefficients: false }, () => joint);
    // the files cut short between the two passes: only a projection that reads none of them again gets through
    const files = capture.images.map((im) => im.absolutePath);
    const originals = await Promise.all(files.map((f) => fs.readFile(f)));
    const cutting = async (): Promise<typeof joint> => {
      await Promise.all(files.map((f, i) => fs.writeFile(f, originals[i].subarray(0, originals[i].length >> 1))));
      return joint;
    };
    const kept = await computePlanes({ ...base, keepCoefficients: true }, cutting);
    expect(kept.planes.every((p, j) => p.every((v, i) => v === decoded.planes[j][i]))).toBe(true);
    expect(kept.samples).toEqual(decoded.samples);
    await Promise.all(files.map((f, i) => fs.writeFile(f, originals[i])));
    await expect(computePlanes({ ...base, keepCoefficients: false }, cutting)).rejects.toThrow(/cannot decode the image/);
    await fs.rm(path.dirname(lp), { recursive: true, force: true });
  });

  it('projects a separable fit past its pass budget on the kept coefficients in passes of whole files: the planes of one pass, and no file read after the samples', async () => {
    const { lp, capture, base: common } = await jointCase(1, () => 0, 3);
    const base = { ...common, parallelFromPixels: 1 };
    const t = 5;
    const fit = { mode: 'separable' as const, projection: Float32Array.from({ length: t * 9 }, (_, i) => Math.sin(i * 0.37) * 0.3), offset: new Float32Array(0), outputs: t, planes: 3 * t };
    const bits = (p: Float32Array): Buffer => Buffer.from(p.buffer, p.byteOffset, p.byteLength);
    const one = await computePlanes({ ...base, keepCoefficients: true }, () => fit);
    expect(one.spilled).toBeUndefined();
    // the files cut short once the samples are in: every pass replays the kept coefficients
    const files = capture.images.map((im) => im.absolutePath);
    const originals = await Promise.all(files.map((f) => fs.readFile(f)));
    const cutting = async (): Promise<typeof fit> => {
      await Promise.all(files.map((f, i) => fs.writeFile(f, originals[i].subarray(0, originals[i].length >> 1))));
      return fit;
    };
    const spillFolder = path.join(path.dirname(lp), 'spill');
    const project = vi.spyOn(JpegWorkers.prototype, 'project');
    const passing = { ...base, keepCoefficients: true, passPlaneBytes: 2 * 3 * 203 * 77 * 4, spillFolder };
    const passed = await computePlanes(passing, cutting);
    expect(project).toHaveBeenCalledTimes(3);
    const spilled = passed.spilled!;
    expect(spilled.count).toBe(12);
    passed.planes.slice(12).forEach((p, j) => expect(bits(p).equals(bits(one.planes[12 + j]))).toBe(true));
    const back = new Float32Array(203 * 77);
    for (let j = 0; j < 12; j++) {
      await spilled.read(j, back);
      expect(bits(back).equals(bits(one.planes[j]))).toBe(true);
    }
    await spilled.remove();
    await Promise.all(files.map((f, i) => fs.writeFile(f, originals[i])));
    // a fit known up front whose planes pass the budget takes this path too, rather than streaming the decoded images in passes
    project.mockClear();
    const known = await computePlanes(passing, fit);
    expect(project).toHaveBeenCalledTimes(3);
    known.planes.slice(12).forEach((p, j) => expect(bits(p).equals(bits(one.planes[12 + j]))).toBe(true));
    await known.spilled?.remove();
    project.mockRestore();
    await fs.rm(path.dirname(lp), { recursive: true, force: true });
  });

  it('streams a guess that its pass on codes settles on linear values from the decoded pixels, the first pass\'s memory collected first (or counted as held): the planes of the linear fit', async () => {
    const lp = await jpegCapture(203, 77);
    const capture = await readCapture(lp);
    const lights = capture.images.map((im) => im.light);
    const lut = makeLut(8, 'sRGB');
    const fit = { ...buildTermFit('hsh', 27, lights), lut };
    const linear = { ...buildTermFit('hsh', 27, lights), lut: makeLut(8, 'RGB') };
    const base = { capture, lut, samplePixels: samplePixels(203 * 77, 300, 5), parallelFromPixels: 1, threads: 2, planeCodes: true };
    // (V8's collector is reachable through its flag, set at run time: what the encoder relies on)
    expect(collectGarbage()).toBe(true);
    const direct = await computePlanes(base, linear);
    const coded = vi.spyOn(JpegWorkers.prototype, 'projectCodes');
    const collected = await computePlanes(base, { guess: fit, settle: () => linear });
    expect(coded).toHaveBeenCalledTimes(1);
    process.env.RTI_NO_GC = '1';
    let counted: Awaited<ReturnType<typeof computePlanes>>;
    try {
      expect(collectGarbage()).toBe(false);
      counted = await computePlanes({ ...base, streamBytes: 64e6 }, { guess: fit, settle: () => linear });
    } finally {
      delete process.env.RTI_NO_GC;
    }
    expect(coded).toHaveBeenCalledTimes(2);
    coded.mockRestore();
    for (const r of [collected, counted]) {
      expect(r.fit.lut).toBe(linear.lut);
      expect(r.coded).toBeUndefined();
      expect(r.planes).toHaveLength(27);
      let worst = 0;
      r.planes.forEach((p, k) => p.forEach((v, i) => (worst = Math.max(worst, Math.abs(v - direct.planes[k][i])))));
      expect(worst).toBeLessThan(1e-4);
    }
  });

  it('streams a joint fit on linear values (pca), which the coefficients cannot give, from the decoded images in groups after the samples pass: the planes of holding the stack', async () => {
    const lp = await jpegCapture(203, 77);
    const capture = await readCapture(lp);
    const n = 9;
    const lut = makeLut(8, 'sRGB');
    const k = 5;
    const projection = Float32Array.from({ length: k * 3 * n }, (_, i) => Math.sin(i * 1.7) * 0.3);
    const joint = { mode: 'joint' as const, projection, offset: Float32Array.from({ length: k }, (_, i) => i * 0.1 - 0.2), outputs: k, planes: k, lut: makeLut(8, 'RGB') };
    const base = { capture, lut, samplePixels: samplePixels(203 * 77, 400, 3), parallelFromPixels: 1, threads: 2 };
    const held = await computePlanes({ ...base, jpegCoefficients: false }, () => joint);
    const samplesPass = vi.spyOn(JpegWorkers.prototype, 'samples');
    // (groups of 2 images: the planes summed over five groups, the offset added once)
    const streamed = await computePlanes({ ...base, groupImages: 2 }, () => joint);
    expect(samplesPass).toHaveBeenCalledTimes(1);
    samplesPass.mockRestore();
    expect(streamed.fit).toBe(joint);
    // (streamed, not held: a stream's result comes with its accumulator)
    expect((streamed as { accumulator?: unknown }).accumulator).toBeDefined();
    expect((held as { accumulator?: unknown }).accumulator).toBeUndefined();
    // (the samples pass's, from the coefficients: within a level or two of the decoder's)
    expect((streamed.samples as Float32Array).every((v, i) => Math.abs(v - (held.samples as Float32Array)[i]) < 2.5 / 255)).toBe(true);
    expect(streamed.planes).toHaveLength(k);
    let worst = 0;
    let largest = 0;
    streamed.planes.forEach((p, o) => p.forEach((v, i) => ((worst = Math.max(worst, Math.abs(v - held.planes[o][i]))), (largest = Math.max(largest, Math.abs(held.planes[o][i]))))));
    expect(largest).toBeGreaterThan(0.1);
    expect(worst).toBeLessThan(1e-5);
  });

  it('samples a stack too large to hold with its planes (streamPastBar) in a pass of its own, then streams a joint fit to the planes of holding it, building the fit once', async () => {
    const lp = await jpegCapture(203, 77);
    const capture = await readCapture(lp);
    const n = 9;
    const lut = makeLut(8, 'sRGB');
    const k = 4;
    const projection = Float32Array.from({ length: k * 3 * n }, (_, i) => Math.cos(i * 0.9) * 0.25);
    const joint = { mode: 'joint' as const, projection, offset: Float32Array.from({ length: k }, (_, i) => 0.05 * i), outputs: k, planes: k };
    // (decoded pixels, as a PNG or TIFF stack would be)
    const base = { capture, lut, samplePixels: samplePixels(203 * 77, 400, 3), parallelFromPixels: 1, threads: 2, jpegCoefficients: false };
    const held = await computePlanes(base, () => joint);
    let built = 0;
    const streamed = await computePlanes({ ...base, streamPastBar: true, groupImages: 4 }, (samples) => {
      built++;
      expect(samples).toEqual(held.samples);
      return joint;
    });
    expect(built).toBe(1);
    expect((streamed as { accumulator?: unknown }).accumulator).toBeDefined();
    expect((held as { accumulator?: unknown }).accumulator).toBeUndefined();
    expect(streamed.samples).toEqual(held.samples);
    let worst = 0;
    streamed.planes.forEach((p, o) => p.forEach((v, i) => (worst = Math.max(worst, Math.abs(v - held.planes[o][i])))));
    expect(worst).toBeLessThan(1e-5);
  });

  it('takes small images to the coefficient path only when asked to (coefficientsAnySize), with the same planes', async () => {
    const k = 4;
    const n = 9;
    const { lp, projection, joint, base } = await jointCase(k, (i) => Math.cos(i * 0.9) * 0.3, 5);
    const project = vi.spyOn(JpegWorkers.prototype, 'project');
    const held = await computePlanes(base, () => joint);
    expect(project).not.toHaveBeenCalled();
    const onCoefficients = await computePlanes({ ...base, coefficientsAnySize: true }, () => joint);
    expect(project).toHaveBeenCalledTimes(1);
    // not where the caller turned coefficients off
    await computePlanes({ ...base, coefficientsAnySize: true, jpegCoefficients: false }, () => joint);
    expect(project).toHaveBeenCalledTimes(1);
    project.mockRestore();
    const sums = Array.from({ length: k }, (_, o) => projection.subarray(o * 3 * n, (o + 1) * 3 * n).reduce((s, w) => s + Math.abs(w), 0));
    expect(levels(onCoefficients.planes, held.planes, sums).mean).toBeLessThan(0.6);
    await fs.rm(path.dirname(lp), { recursive: true, force: true });
  });

  it('encodes the synthetic scene (pca) to the fit of the pixel path, within 0.15 dB', async () => {
    const { dir, lp } = await makeCapture({ width: 100, height: 76, lights: 30, format: 'jpg' });
    const out = await makeTempDir();
    const encode = (jpegCoefficients: boolean) =>
      encodeStack({ input: lp, output: path.join(out, String(jpegCoefficients)), basis: 'pca', planes: 6, colorProfile: 'sRGB', parallelFromPixels: 1, threads: 2, jpegCoefficients });
    // (the coefficient path taken with it, not without)
    const project = vi.spyOn(JpegWorkers.prototype, 'project');
    const on = await encode(true);
    expect(project).toHaveBeenCalledTimes(1);
    const off = await encode(false);
    expect(project).toHaveBeenCalledTimes(1);
    project.mockRestore();
    expect(on.planes).toBe(6);
    // (each checked against its own samples, which differ by libjpeg-turbo's rounding)
    expect(on.fitPsnr).toBeGreaterThan(20);
    expect(Math.abs(on.fitPsnr - off.fitPsnr)).toBeLessThan(0.15);
    await fs.rm(out, { recursive: true, force: true });
    await fs.rm(dir, { recursive: true, force: true });
  });

  it('encodes a greyscale capture (pca, hsh) on the coefficient path to the fit of the pixel path, within 0.15 dB', async () => {
    const { dir, lp } = await makeCapture({ width: 100, height: 76, lights: 30, format: 'jpg' });
    // the same capture as one-component JPEG files
    const folder = path.dirname(lp);
    const names = (await fs.readdir(folder)).filter((f) => f.endsWith('.jpg'));
    for (const name of names) {
      const file = path.join(folder, name);
      await fs.writeFile(file, await sharp(await fs.readFile(file)).toColourspace('b-w').jpeg({ quality: 90 }).toBuffer());
    }
    expect(names.length).toBe(30);
    expect((await sharp(path.join(folder, names[0])).metadata()).channels).toBe(1);
    const out = await makeTempDir();
    for (const [basis, planes] of [['pca', 6], ['hsh', 27]] as const) {
      const encode = (jpegCoefficients: boolean) =>
        encodeStack({ input: lp, output: path.join(out, `${basis}-${jpegCoefficients}`), basis, planes, colorProfile: 'sRGB', parallelFromPixels: 1, streamAboveBytes: 0, threads: 2, jpegCoefficients });
      const project = vi.spyOn(JpegWorkers.prototype, 'project');
      const coded = vi.spyOn(JpegWorkers.prototype, 'projectCodes');
      const on = await encode(true);
      // (on coefficients: pca projects, hsh streams its codes)
      expect(project.mock.calls.length + coded.mock.calls.length).toBe(1);
      const off = await encode(false);
      expect(project.mock.calls.length + coded.mock.calls.length).toBe(1);
      project.mockRestore();
      coded.mockRestore();
      expect(on.fitPsnr).toBeGreaterThan(20);
      expect(Math.abs(on.fitPsnr - off.fitPsnr)).toBeLessThan(0.15);
    }
    await fs.rm(out, { recursive: true, force: true });
    await fs.rm(dir, { recursive: true, force: true });
  });

  it('streams ptm and hsh on coefficients in one pass (planes and samples), to the fit of the pixel path, within 0.15 dB; a fixed sRGB fit and a settled guess alike', async () => {
    const { dir, lp } = await makeCapture({ width: 100, height: 76, lights: 30, format: 'jpg' });
    const out = await makeTempDir();
    for (const [basis, planes, colorProfile] of [['ptm', 18, 'sRGB'], ['hsh', 27, 'auto'], ['ptm', 18, 'auto']] as const) {
      const encode = (jpegCoefficients: boolean) =>
        encodeStack({ input: lp, output: path.join(out, `${basis}-${colorProfile}-${jpegCoefficients}`), basis, planes, colorProfile, streamAboveBytes: 0, parallelFromPixels: 1, threads: 2, jpegCoefficients });
      const project = vi.spyOn(JpegWorkers.prototype, 'project');
      const coded = vi.spyOn(JpegWorkers.prototype, 'projectCodes');
      const samples = vi.spyOn(JpegWorkers.prototype, 'samples');
      const on = await encode(true);
      // display values kept: one pass (the planes as codes), no separate sampling
      expect(on.colorProfile).toBe('sRGB');
      expect(coded).toHaveBeenCalledTimes(1);
      expect(project).not.toHaveBeenCalled();
      expect(samples).not.toHaveBeenCalled();
      const off = await encode(false);
      expect(coded).toHaveBeenCalledTimes(1);
      expect(project).not.toHaveBeenCalled();
      project.mockRestore();
      coded.mockRestore();
      samples.mockRestore();
      expect([on.basis, on.planes]).toEqual([basis, planes]);
      expect(off.colorProfile).toBe(on.colorProfile);
      expect(on.fitPsnr).toBeGreaterThan(20);
      expect(Math.abs(on.fitPsnr - off.fitPsnr)).toBeLessThan(0.15);
    }
    await fs.rm(out, { recursive: true, force: true });
    await fs.rm(dir, { recursive: true, force: true });
  });

  it('writes the plane files on the stack\'s workers once the planes are made (lent, not new threads), the same files as on this thread, and ends them after', async () => {
    const { dir, lp } = await makeCapture({ width: 100, height: 76, lights: 30, format: 'jpg' });
    const out = await makeTempDir();
    for (const [basis, planes, colorProfile] of [['hsh', 27, 'auto'], ['ptm', 18, 'sRGB'], ['pca', 6, 'sRGB']] as const) {
      const encode = (name: string, encodeWorkersFrom: number) =>
        encodeStack({ input: lp, output: path.join(out, `${basis}-${name}`), basis, planes, colorProfile, exactBasis: true, streamAboveBytes: 0, parallelFromPixels: 1, threads: 2, encodeWorkersFrom });
      const on = vi.spyOn(PlaneEncoders, 'on');
      const own = vi.spyOn(PlaneEncoders.prototype, 'end');
      await encode('lent', 1);
      expect(on, basis).toHaveBeenCalledTimes(1);
      const lent = on.mock.calls[0][0];
      expect(lent).toHaveLength(2);
      // (ended with the encode: no thread left running)
      expect(lent.map((w) => w.threadId)).toEqual([-1, -1]);
      expect(own).toHaveBeenCalledTimes(1);
      on.mockRestore();
      own.mockRestore();
      await encode('here', Infinity);
      const files = (await fs.readdir(path.join(out, `${basis}-here`))).filter((f) => f.endsWith('.jpg'));
      expect(files.length).toBeGreaterThan(1);
      for (const f of files) expect((await fs.readFile(path.join(out, `${basis}-lent`, f))).equals(await fs.readFile(path.join(out, `${basis}-here`, f))), `${basis} ${f}`).toBe(true);
    }
    await fs.rm(out, { recursive: true, force: true });
    await fs.rm(dir, { recursive: true, force: true });
  });

  it('keeps arrays written once in WebAssembly memory (whole 64 KiB pages) from 16 MiB, and the workers fill them as they fill plain shared buffers', async () => {
    // (a WebAssembly memory's buffer holds whole pages; a SharedArrayBuffer the bytes asked for)
    const big = touchedOnceBuffer(TOUCHED_ONCE_MIN_BYTES + 6);
    expect(big).toBeInstanceOf(SharedArrayBuffer);
    expect(big.byteLength).toBe(TOUCHED_ONCE_MIN_BYTES + 65536);
    expect(new Uint8Array(big).every((v) => v === 0)).toBe(true);
    expect(touchedOnceBuffer(1000).byteLength).toBe(1000);
    const lp = await jpegCapture(203, 77);
    const capture = await readCapture(lp);
    const lights = capture.images.map((im) => im.light);
    const lut = makeLut(8, 'sRGB');
    const base = { capture, lut, samplePixels: samplePixels(203 * 77, 300, 5), parallelFromPixels: 1, threads: 2 };
    for (const [basis, planes, codes] of [['hsh', 27, true], ['ptm', 18, false]] as const) {
      const fit = { ...buildTermFit(basis, planes, lights), lut };
      const plain = await computePlanes({ ...base, planeCodes: codes }, fit);
      const previous = setTouchedOnceMinimum(0);
      let wasm: Awaited<ReturnType<typeof computePlanes>>;
      try {
        wasm = await computePlanes({ ...base, planeCodes: codes }, fit);
      } finally {
        setTouchedOnceMinimum(previous);
      }
      const arrays = codes ? wasm.coded!.files : wasm.planes;
      const plainArrays = codes ? plain.coded!.files : plain.planes;
      expect(arrays).toHaveLength(codes ? planes / 3 : planes);
      arrays.forEach((a, j) => {
        expect(a.buffer.byteLength % 65536, `${basis}: array ${j} in WebAssembly memory`).toBe(0);
        expect(a.buffer.byteLength).toBeGreaterThan(a.byteLength);
        expect(a.every((v, i) => v === plainArrays[j][i]), `${basis}: array ${j}`).toBe(true);
      });
      expect(wasm.samples).toEqual(plain.samples);
      expect(wasm.ranges).toEqual(plain.ranges);
    }
    // at most 40 such memories at once (each reserves address space), then plain buffers
    const previousMinimum = setTouchedOnceMinimum(0);
    try {
      const held = Array.from({ length: 41 }, () => touchedOnceBuffer(1000));
      expect(held.filter((b) => b.byteLength === 65536).length).toBeLessThanOrEqual(40);
      expect(held.at(-1)!.byteLength).toBe(1000);
    } finally {
      setTouchedOnceMinimum(previousMinimum);
    }
  });

  it('holds ptm and hsh planes as 16-bit codes within half a code step of the float planes, the same ranges; floats again where the codes would not serve', async () => {
    const lp = await jpegCapture(203, 77);
    const capture = await readCapture(lp);
    const lights = capture.images.map((im) => im.light);
    const lut = makeLut(8, 'sRGB');
    for (const [basis, planes] of [['ptm', 18], ['hsh', 27]] as const) {
      const fit = { ...buildTermFit(basis, planes, lights), lut };
      const base = { capture, lut, samplePixels: samplePixels(203 * 77, 300, 5), parallelFromPixels: 1, threads: 2 };
      const floats = await computePlanes(base, fit);
      const codes = await computePlanes({ ...base, planeCodes: true }, fit);
      expect(floats.coded).toBeUndefined();
      expect(codes.coded).toBeDefined();
      expect(codes.planes).toEqual([]);
      expect(codes.ranges).toEqual(floats.ranges);
      expect(codes.samples).toEqual(floats.samples);
      // (a file's three planes interleaved)
      const { files, codes: map } = codes.coded!;
      expect(files).toHaveLength(planes / 3);
      for (let p = 0; p < planes; p++) {
        const file = files[Math.floor(p / 3)];
        expect(file).toBeInstanceOf(Uint16Array);
        expect(file).toHaveLength(3 * 203 * 77);
        let worst = 0;
        for (let i = 0; i < 203 * 77; i++) worst = Math.max(worst, Math.abs(map.lo[p] + file[3 * i + (p % 3)] * map.step[p] - floats.planes[p][i]));
        // (half a step, and float32 rounding of values of a few units)
        expect(worst).toBeLessThanOrEqual(map.step[p] / 2 + 1e-5);
      }
    }
    // a flat stack: every plane one value, no quantization step for the codes to serve (zero width): floats
    const flat = await makeTempDir();
    const rows = ['9'];
    for (const [i, l] of domeLights(9, 20).entries()) {
      await fs.writeFile(path.join(flat, `i${i}.jpg`), await jpeg(new Uint8Array(64 * 48 * 3).fill(120), 64, 48, '4:2:0'));
      rows.push(`i${i}.jpg ${l.join(' ')}`);
    }
    await fs.writeFile(path.join(flat, 'dirs.lp'), rows.join('\n') + '\n');
    const flatCapture = await readCapture(path.join(flat, 'dirs.lp'));
    const flatFit = { ...buildTermFit('ptm', 18, flatCapture.images.map((im) => im.light)), lut };
    const fallback = await computePlanes({ capture: flatCapture, lut, samplePixels: samplePixels(64 * 48, 100, 5), parallelFromPixels: 1, threads: 2, planeCodes: true }, flatFit);
    expect(fallback.coded).toBeUndefined();
    expect(fallback.planes).toHaveLength(18);
    expect(fallback.planes[0]).toBeInstanceOf(Float32Array);
    // where the float planes would take passes and the codes one (hsh 48 at 4096² × 60), with the strided values
    // the ranges are read from counted beside the codes (at 1800², every 3rd pixel: 3.33 bytes a value against the
    // floats' 4): one pass on codes, for a guess too (settled otherwise, it is projected again into the same memory:
    // below); where the codes do not serve, the floats in passes (spilled)
    const side = 1800;
    const big = await readCapture(await jpegCapture(side, side));
    const bigFlat = await makeTempDir();
    const flatRows = ['9'];
    const flatJpeg = await jpeg(new Uint8Array(side * side * 3).fill(120), side, side, '4:2:0');
    for (const [i, l] of domeLights(9, 20).entries()) {
      await fs.writeFile(path.join(bigFlat, `i${i}.jpg`), flatJpeg);
      flatRows.push(`i${i}.jpg ${l.join(' ')}`);
    }
    await fs.writeFile(path.join(bigFlat, 'dirs.lp'), flatRows.join('\n') + '\n');
    const bigFlatCapture = await readCapture(path.join(bigFlat, 'dirs.lp'));
    const spillFolder = path.join(flat, 'spill');
    // (ptm 18: 6 terms of 3 planes; 66 bytes a pixel lies between the codes' 60 and the floats' 72)
    const budget = 66 * side * side;
    const bigBase = { lut, samplePixels: samplePixels(side * side, 300, 5), parallelFromPixels: 1, threads: 2, planeCodes: true, passPlaneBytes: budget, spillFolder };
    const project = vi.spyOn(JpegWorkers.prototype, 'project');
    const coded = vi.spyOn(JpegWorkers.prototype, 'projectCodes');
    const bigFit = { ...buildTermFit('ptm', 18, big.images.map((im) => im.light)), lut };
    expect(termShares({ ...bigBase, capture: big }, bigFit)).toHaveLength(2);
    const one = await computePlanes({ ...bigBase, capture: big }, bigFit);
    expect(coded).toHaveBeenCalledTimes(1);
    expect(project).not.toHaveBeenCalled();
    expect(one.coded).toBeDefined();
    expect(one.spilled).toBeUndefined();
    const guessed = await computePlanes({ ...bigBase, capture: big }, { guess: bigFit, settle: () => bigFit });
    expect(coded).toHaveBeenCalledTimes(2);
    expect(project).not.toHaveBeenCalled();
    const fileBytes = (f: Uint16Array): Buffer => Buffer.from(f.buffer, f.byteOffset, f.byteLength);
    expect(guessed.coded!.files.every((f, j) => fileBytes(f).equals(fileBytes(one.coded!.files[j])))).toBe(true);
    // (with a budget under the codes' 60 bytes a pixel, no pass on codes: the floats in passes)
    const under = await computePlanes({ ...bigBase, capture: big, passPlaneBytes: 58 * side * side }, bigFit);
    expect(coded).toHaveBeenCalledTimes(2);
    expect(under.coded).toBeUndefined();
    expect(under.spilled).toBeDefined();
    await under.spilled!.remove();
    // a stream's budget of planes and images (passStreamBytes): one pass on codes holds no decoded image, so the two
    // groups of 4 images a stream of pixels keeps are not counted against its codes (termShares with holdsImages false): 66
    // bytes a pixel hold the codes' 60, not the floats' 72, nor the codes beside the 24 of those images
    const streamed = await computePlanes({ ...bigBase, capture: big, passPlaneBytes: undefined, passStreamBytes: 66 * side * side }, bigFit);
    expect(coded).toHaveBeenCalledTimes(3);
    expect(streamed.coded).toBeDefined();
    expect(streamed.spilled).toBeUndefined();
    expect(streamed.coded!.files.every((f, j) => fileBytes(f).equals(fileBytes(one.coded!.files[j])))).toBe(true);
    const bigFlatFit = { ...buildTermFit('ptm', 18, bigFlatCapture.images.map((im) => im.light)), lut };
    const passes = await computePlanes({ ...bigBase, capture: bigFlatCapture }, bigFlatFit);
    expect(coded).toHaveBeenCalledTimes(4);
    expect(passes.coded).toBeUndefined();
    expect(passes.spilled).toBeDefined();
    expect(passes.planes).toHaveLength(18);
    await passes.spilled!.remove();
    project.mockRestore();
    coded.mockRestore();
    await fs.rm(bigFlat, { recursive: true, force: true });
    // a guess settled otherwise: projected again into the first projection's memory, to the planes of the settled fit
    const fit = { ...buildTermFit('ptm', 18, lights), lut };
    const other = { ...fit, projection: fit.projection.map((w) => w * 0.9) };
    const settledBase = { capture, lut, samplePixels: samplePixels(203 * 77, 300, 5), parallelFromPixels: 1, threads: 2 };
    for (const planeCodes of [true, false]) {
      const spy = vi.spyOn(JpegWorkers.prototype, planeCodes ? 'projectCodes' : 'project');
      const twice = await computePlanes({ ...settledBase, planeCodes }, { guess: fit, settle: () => other });
      expect(spy).toHaveBeenCalledTimes(2);
      const [a, b] = (await Promise.all(spy.mock.results.map((r) => r.value))) as (Float32Array | Uint16Array)[][];
      // (the second projection's arrays are the first's)
      expect(b[0]).toBe(a[0]);
      spy.mockRestore();
      const direct = await computePlanes({ ...settledBase, planeCodes }, other);
      const bytes = (x: Float32Array | Uint16Array): Buffer => Buffer.from(x.buffer, x.byteOffset, x.byteLength);
      if (planeCodes) twice.coded!.files.forEach((f, j) => expect(bytes(f).equals(bytes(direct.coded!.files[j]))).toBe(true));
      else twice.planes.forEach((p, k) => expect(bytes(p).equals(bytes(direct.planes[k]))).toBe(true));
    }
    await fs.rm(flat, { recursive: true, force: true });
  });

  it('projects lptm as the separable PTM fit of its luminance projection and turns its codes into lptm\'s (pipeline.ts jpegLrgb): the luminance terms the channels\' sums, the albedo against the luminance\'s least-squares fit, within a few code steps of the same made from float planes', async () => {
    const lp = await jpegCapture(203, 77);
    const capture = await readCapture(lp);
    const lights = capture.images.map((im) => im.light);
    const n = lights.length;
    const lut = makeLut(8, 'sRGB');
    const lrgb = { ...buildTermFit('lptm', 9, lights), lut };
    expect(lrgb.mode).toBe('lrgb');
    const separable = { ...lrgb, mode: 'separable' as const, planes: 18 };
    const base = { capture, lut, samplePixels: samplePixels(203 * 77, 300, 5), parallelFromPixels: 1, threads: 2 };
    const floats = await computePlanes(base, separable);
    const spy = vi.spyOn(JpegWorkers.prototype, 'lrgbCodes');
    const coded = await computePlanes({ ...base, planeCodes: true }, { guess: lrgb, settle: () => lrgb });
    expect(spy).toHaveBeenCalledTimes(1);
    spy.mockRestore();
    expect(coded.fit).toBe(lrgb);
    expect(coded.samples).toEqual(floats.samples);
    const { files, codes } = coded.coded!;
    expect(files).toHaveLength(3);
    // the reference: lptm from float planes, the luminance terms the fit's, the albedo Σ C·L̃ ÷ Σ L̃² against the
    // luminance's least-squares fit L̃ = B·c̃ (c̃ from float planes of the unregularized projection): Σᵢ Cᵢ·L̃ᵢ = (Bᵀ C)·c̃ = (G·c̃_C)·c̃
    const b = designMatrix(lights, 'ptm', 6);
    const g = Array.from({ length: 36 }, (_, rc) => {
      let v = 0;
      for (let i = 0; i < n; i++) v += b[i * 6 + Math.floor(rc / 6)] * b[i * 6 + (rc % 6)];
      return v;
    });
    for (let k = 0; k < 6; k++) expect(Array.from(lrgb.projection.subarray(k * n, (k + 1) * n)).some((v) => v !== 0)).toBe(true);
    const ols = await computePlanes(base, { ...separable, projection: Float32Array.from(ridgeProjection(b, n, 6, 0)) });
    const pixels = 203 * 77;
    const want = Array.from({ length: 9 }, () => new Float64Array(pixels));
    for (let x = 0; x < pixels; x++) {
      const coef = Array.from({ length: 6 }, (_, k) => floats.planes[3 * k][x] + floats.planes[3 * k + 1][x] + floats.planes[3 * k + 2][x]);
      const fitted = (c: number) => Array.from({ length: 6 }, (_, k) => ols.planes[3 * k + c][x]);
      const channels = [fitted(0), fitted(1), fitted(2)];
      const s = channels[0].map((v, k) => v + channels[1][k] + channels[2][k]);
      const form = (u: number[], v: number[]) => u.reduce((sum, ur, r) => sum + ur * v.reduce((t, vc, c) => t + g[r * 6 + c] * vc, 0), 0);
      const den = form(s, s);
      for (let c = 0; c < 3; c++) want[c][x] = den > 1e-9 ? form(channels[c], s) / den : 1 / 3;
      coef.forEach((v, k) => (want[3 + k][x] = v));
    }
    // the luminance terms' ranges: their own quantile ranges; the albedo's lptm's fixed 0…1
    expect(coded.ranges!.slice(0, 3)).toEqual([{ min: 0, max: 1 }, { min: 0, max: 1 }, { min: 0, max: 1 }]);
    for (let k = 0; k < 6; k++) {
      const r = quantileRange(want[3 + k]);
      const got = coded.ranges![3 + k];
      expect(Math.abs(got.min - r.min) + Math.abs(got.max - r.max)).toBeLessThan(0.01 * (r.max - r.min));
    }
    let worst = 0;
    let lit = 0;
    for (let p = 0; p < 9; p++) {
      const file = files[Math.floor(p / 3)];
      const range = coded.ranges![p];
      for (let x = 0; x < pixels; x++) {
        const w = want[p][x];
        // (values past the range are clamped to it, as quantization would)
        if (w < range.min || w > range.max) continue;
        const v = codes.lo[p] + file[3 * x + (p % 3)] * codes.step[p];
        worst = Math.max(worst, Math.abs(v - w) / (range.max - range.min));
        if (p < 3) lit++;
      }
    }
    expect(lit).toBeGreaterThan(pixels);
    // (within a thousandth of each plane's range: a quarter of an 8-bit level)
    expect(worst).toBeLessThan(1e-3);
  });

  it('projects lptm on coefficients only where its guess stands: settled on linear values, the planes of the linear fit from the decoded pixels; on another basis or another lptm fit, those planes on coefficients', async () => {
    const lp = await jpegCapture(203, 77);
    const capture = await readCapture(lp);
    const lights = capture.images.map((im) => im.light);
    const lut = makeLut(8, 'sRGB');
    const lrgb = { ...buildTermFit('lptm', 9, lights), lut };
    const linear = { ...buildTermFit('lptm', 9, lights), lut: makeLut(8, 'RGB') };
    const base = { capture, lut, samplePixels: samplePixels(203 * 77, 300, 5), parallelFromPixels: 1, threads: 2, planeCodes: true };
    const direct = await computePlanes(base, linear);
    const spy = vi.spyOn(JpegWorkers.prototype, 'lrgbCodes');
    const settled = await computePlanes(base, { guess: lrgb, settle: () => linear });
    expect(spy).not.toHaveBeenCalled();
    spy.mockRestore();
    expect(settled.fit).toBe(linear);
    expect(settled.coded).toBeUndefined();
    settled.planes.forEach((p, j) => expect(p).toEqual(direct.planes[j]));
    // settled on another basis (the guard's hsh 12 planes, say): that one on coefficients, as a fixed encode of it
    const hsh = { ...buildTermFit('hsh', 12, lights), lut };
    const fixed = await computePlanes(base, hsh);
    const swapped = await computePlanes(base, { guess: lrgb, settle: () => hsh });
    expect(swapped.fit).toBe(hsh);
    expect(swapped.coded!.files).toEqual(fixed.coded!.files);
    expect(swapped.ranges).toEqual(fixed.ranges);
    // settled on lptm with another ridge (the guard's choice): a second pass on coefficients, as a fixed encode of it
    const b = designMatrix(lights, 'ptm', 6);
    const ridged = { ...lrgb, projection: Float32Array.from(ridgeProjection(b, lights.length, 6, 0.1)) };
    const once = vi.spyOn(JpegWorkers.prototype, 'lrgbCodes');
    const again = await computePlanes(base, { guess: lrgb, settle: () => ridged });
    expect(once).toHaveBeenCalledTimes(1);
    once.mockRestore();
    const known = await computePlanes(base, ridged);
    expect(again.fit).toBe(ridged);
    expect(again.coded!.files).toEqual(known.coded!.files);
    expect(again.ranges).toEqual(known.ranges);
  });

  it('judges codes by clamping and by their step against the bytes\' quantum (codesServe), and flags a clamped value (to_u16)', async () => {
    const codes = { lo: [0, 0], step: [0.0001, 0.0001] };
    const ranges = [
      { min: 0, max: 1 },
      { min: 0.2, max: 0.3 },
    ];
    // a step of at most a tenth of the bytes' quantum: shared, the widest range's (1/255: 0.0001 is finer than
    // 0.00039); the 0.1 range's own quantum (0.1/255: a tenth of it is 0.000039) is too fine for it
    expect(codesServe(codes, new Int32Array(2), ranges, true)).toBe(true);
    expect(codesServe(codes, new Int32Array(2), ranges, false)).toBe(false);
    expect(codesServe(codes, Int32Array.from([0, 1]), ranges, true)).toBe(false);
    expect(codesServe(codes, new Int32Array(2), [ranges[1], ranges[1]], true)).toBe(false);
    expect(codesServe({ lo: [0, 0], step: [0.00003, 0.00003] }, new Int32Array(2), [ranges[1], ranges[1]], true)).toBe(true);
    expect(codesServe(codes, new Int32Array(2), [{ min: 0.5, max: 0.5 }, { min: 0.5, max: 0.5 }], true)).toBe(false);
    // a projection given too narrow codes for its values: clamped flagged, codes at the ends (4:2:0 and 4:2:2 files)
    for (const kind of ['420', '422']) {
      const files = await Promise.all([0, 1, 2].map(async (i) => new Uint8Array(await fs.readFile(path.join(FIXTURES, `i${i}-${kind}.jpg`)))));
      const layouts = files.map((f) => parseJpeg(f) as JpegLayout);
      const n = files.length;
      const projection = Float32Array.from({ length: n }, () => 1 / n);
      const job = { mode: 'separable' as const, jpegs: files, layouts, projection, offset: new Float32Array(0), outputs: 1, scale: 1 / 255, shift: 0 };
      const floats = new JpegProjection(job).finish() as Float32Array[];
      const narrow = { lo: Float32Array.from([0.2, 0.2, 0.2]), step: Float32Array.from([0.3 / 65535, 0.3 / 65535, 0.3 / 65535]) };
      const clamped = new Int32Array(3);
      const coded = new JpegProjection({ ...job, codes: narrow, clamped }).finish() as Uint16Array[];
      expect(Array.from(clamped)).toEqual([1, 1, 1]);
      // (one output: its file's three planes interleaved)
      expect(coded).toHaveLength(1);
      for (let c = 0; c < 3; c++)
        for (let i = 0; i < floats[c].length; i++) {
          const v = floats[c][i];
          const expected = v < 0.2 ? 0 : v > 0.5 ? 65535 : Math.round((v - 0.2) / narrow.step[0]);
          expect(Math.abs(coded[0][3 * i + c] - expected)).toBeLessThanOrEqual(v > 0.2 && v < 0.5 ? 2 : 0);
        }
      const wide = { lo: Float32Array.from([-1, -1, -1]), step: Float32Array.from([3 / 65535, 3 / 65535, 3 / 65535]) };
      const none = new Int32Array(3);
      new JpegProjection({ ...job, codes: wide, clamped: none }).finish();
      expect(Array.from(none)).toEqual([0, 0, 0]);
    }
  });

  it('takes each plane\'s quantization range as its rows are made (one pass): the range quantileRange takes of the finished plane', async () => {
    const lp = await jpegCapture(203, 77);
    const capture = await readCapture(lp);
    const lights = capture.images.map((im) => im.light);
    const fit = { ...buildTermFit('ptm', 18, lights), lut: makeLut(8, 'sRGB') };
    // (two workers, each forming its columns; one thread takes the pixel path, which takes the ranges after)
    for (const threads of [2, 1]) {
      const result = await computePlanes({ capture, lut: makeLut(8, 'sRGB'), samplePixels: samplePixels(203 * 77, 300, 5), parallelFromPixels: 1, threads }, fit);
      if (threads === 1) {
        expect(result.ranges).toBeUndefined();
        continue;
      }
      expect(result.ranges).toBeDefined();
      // (the sample of every plane is its whole 15631 pixels here: quantileRange's step is 1)
      expect(result.ranges).toEqual(result.planes.map((p) => quantileRange(p)));
    }
    // a 4096-wide stack's step is not 1: the same sample as quantileRange's, gathered
    const wide = new Float32Array(4096 * 800).map((_, i) => Math.sin(i * 0.37) * (i % 7));
    const step = quantileStep(wide.length);
    expect(step).toBeGreaterThan(1);
    const gathered = Float32Array.from({ length: Math.ceil(wide.length / step) }, (_, j) => wide[j * step]);
    expect(quantileRange(gathered, undefined, gathered.length)).toEqual(quantileRange(wide));
    await fs.rm(path.dirname(lp), { recursive: true, force: true });
  });

  it('gives the same planes on one to three workers (each forming its columns from the sums of all), into fresh planes or planes to overwrite', async () => {
    const lp = await jpegCapture(203, 77);
    const capture = await readCapture(lp);
    const layouts = (await jpegStackLayouts(capture))!;
    const t = 4;
    const fit = { mode: 'separable' as const, projection: Float32Array.from({ length: t * 9 }, (_, i) => Math.cos(i * 0.9) * 0.4), offset: new Float32Array(t), outputs: t, planes: 3 * t };
    const byCount: Float32Array[][] = [];
    for (const threads of [1, 2, 3]) {
      // (three workers even on two cores: with more than two, each sends the others all its columns)
      const workers = new JpegWorkers(threads, threads);
      try {
        const fresh = await workers.project(capture, layouts, fit, { scale: 1 / 255, shift: 0 });
        const reused = fresh.map((p) => new Float32Array(new SharedArrayBuffer(p.byteLength)).fill(7));
        await workers.project(capture, layouts, fit, { scale: 1 / 255, shift: 0 }, undefined, undefined, false, { into: reused });
        expect(fresh.every((p, j) => p.every((v, i) => v === reused[j][i]))).toBe(true);
        expect(fresh[0].some((v) => v !== 0)).toBe(true);
        byCount.push(fresh);
      } finally {
        await workers.close();
      }
    }
    // the same sums whatever the split (up to float32 rounding in another order)
    for (const planes of byCount.slice(1)) {
      let worst = 0;
      planes.forEach((p, j) => p.forEach((v, i) => (worst = Math.max(worst, Math.abs(v - byCount[0][j][i])))));
      expect(worst).toBeLessThan(1e-4);
    }
    await fs.rm(path.dirname(lp), { recursive: true, force: true });
  });
});

describe('sharing the files among the coefficient workers', () => {
  it('splits consecutive runs of about equal bytes (plus a tenth of a byte a pixel), at least one image each', () => {
    const even = Array.from({ length: 60 }, () => 1000);
    expect([0, 1].map((j) => share(j, even, 100, 2))).toEqual([[0, 30], [30, 60]]);
    // the first half of the files twice as large: fewer of them to the first worker
    const skewed = Array.from({ length: 60 }, (_, i) => (i < 30 ? 2000 : 1000));
    const [a, b] = [share(0, skewed, 0, 2), share(1, skewed, 0, 2)];
    expect(a[1]).toBe(b[0]);
    expect(a).toEqual([0, 23]);
    expect(b[1]).toBe(60);
    // the pixels' part evens it out again
    expect(share(0, skewed, 1e9, 2)).toEqual([0, 30]);
    // one huge file: still an image for every worker
    const huge = [1e9, 1, 1];
    expect([0, 1, 2].map((j) => share(j, huge, 0, 3))).toEqual([[0, 1], [1, 2], [2, 3]]);
    expect(share(0, [5], 0, 1)).toEqual([0, 1]);
  });

  it('touches fresh planes from the last row up until a row a worker took, and stops when told to', async () => {
    const planes = [new Float32Array(new SharedArrayBuffer(4 * 10 * 4096))];
    const rowState = new Int32Array(new SharedArrayBuffer(4 * 10));
    rowState[3] = 3; // a worker's
    await touchRows(planes, rowState, 4096, 10 * 4096, () => false);
    expect(Array.from(rowState)).toEqual([0, 0, 0, 3, 2, 2, 2, 2, 2, 2]);
    expect(planes[0].every((v) => v === 0)).toBe(true);
    const stopped = new Int32Array(new SharedArrayBuffer(4 * 10));
    await touchRows(planes, stopped, 4096, 10 * 4096, () => true);
    expect(stopped.every((v) => v === 0)).toBe(true);
  });
});

describe('optimizeHuffman', () => {
  const encode = async (px: Uint8Array, width: number, height: number, channels: 1 | 3, options: JpegOptions): Promise<Buffer> =>
    sharp(px, { raw: { width, height, channels } }).jpeg(options).toBuffer();

  it("gives the file libjpeg writes with optimized tables, byte for byte, from the one it writes with the standard tables", async () => {
    const cases: [number, number, '4:4:4' | '4:2:0', number][] = [
      [64, 48, '4:4:4', 80],
      [37, 29, '4:4:4', 95], // not whole blocks
      [101, 67, '4:2:0', 60], // two-by-two luma blocks per MCU, partial MCUs
      [256, 128, '4:4:4', 30],
      [9, 9, '4:4:4', 100], // long codes: every coefficient kept
    ];
    for (const [w, h, chromaSubsampling, quality] of cases) {
      const px = testImage(w, h, w + quality);
      const plain = await encode(px, w, h, 3, { quality, chromaSubsampling, optimiseCoding: false });
      const optimized = await encode(px, w, h, 3, { quality, chromaSubsampling, optimiseCoding: true });
      expect(Buffer.compare(plain, optimized)).not.toBe(0);
      const ours = optimizeHuffman(plain);
      expect(ours, `${w}×${h} ${chromaSubsampling} q${quality}`).not.toBeNull();
      expect(Buffer.from(ours!).equals(optimized), `${w}×${h} ${chromaSubsampling} q${quality}`).toBe(true);
    }
    // one component (grey)
    const grey = testImage(40, 24, 3).filter((_, i) => i % 3 === 0);
    const plainGrey = await encode(grey, 40, 24, 1, { quality: 85, optimiseCoding: false });
    expect(Buffer.from(optimizeHuffman(plainGrey)!).equals(await encode(grey, 40, 24, 1, { quality: 85 }))).toBe(true);
    // a flat image: 6 symbols in 14 bits an MCU (each of its three blocks a DC of size 0 and
    // an end of block), past the two records a byte the re-coder once made room for
    const flat = new Uint8Array(256 * 192 * 3).fill(128);
    const plainFlat = await encode(flat, 256, 192, 3, { quality: 80, chromaSubsampling: '4:4:4', optimiseCoding: false });
    expect(Buffer.from(optimizeHuffman(plainFlat)!).equals(await encode(flat, 256, 192, 3, { quality: 80, chromaSubsampling: '4:4:4', optimiseCoding: true }))).toBe(true);
    // an already optimized file stays as it is
    const optimized = await encode(testImage(64, 64, 1), 64, 64, 3, { quality: 75, chromaSubsampling: '4:4:4' });
    expect(Buffer.from(optimizeHuffman(optimized)!).equals(optimized)).toBe(true);
  });

  it('declines what it does not handle (progressive, restart markers) and corrupt data, so the caller keeps another encoding', async () => {
    const px = testImage(64, 48, 2);
    expect(optimizeHuffman(await encode(px, 64, 48, 3, { quality: 80, progressive: true }))).toBeNull();
    const restart = new Uint8Array(await fs.readFile(path.join(FIXTURES, (await fs.readdir(FIXTURES)).find((f) => f.endsWith('.jpg'))!)));
    expect(optimizeHuffman(restart)).toBeNull();
    const plain = await encode(px, 64, 48, 3, { quality: 80, chromaSubsampling: '4:4:4', optimiseCoding: false });
    expect(optimizeHuffman(plain.subarray(0, plain.length >> 1))).toBeNull();
    expect(optimizeHuffman(new Uint8Array([1, 2, 3, 4, 5]))).toBeNull();
    // damaged scans: declined, or re-coded to a file that decodes; never an exception
    const random = createRandom(9);
    const scanStart = plain.length >> 2;
    for (let trial = 0; trial < 60; trial++) {
      const damaged = Uint8Array.from(plain);
      for (let k = 0; k < 1 + trial % 4; k++) damaged[scanStart + Math.floor(random() * (plain.length - scanStart - 2))] = Math.floor(random() * 256);
      const out = optimizeHuffman(damaged);
      if (out) expect((await sharp(Buffer.from(out), { failOn: 'none' }).raw().toBuffer()).length).toBe(64 * 48 * 3);
    }
    // and it still takes the whole file afterwards (the instance is reused)
    expect(Buffer.from(optimizeHuffman(plain)!).equals(await encode(px, 64, 48, 3, { quality: 80, chromaSubsampling: '4:4:4' }))).toBe(true);
  });
});
