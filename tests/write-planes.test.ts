/** encoder/write-planes.ts gives the same bytes, scales, biases and JPEG files as a straightforward reference. */
import { mkdir, mkdtemp, readFile, rm, writeFile } from 'node:fs/promises';
import { pathToFileURL } from 'node:url';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { describe, expect, it } from 'vitest';
import sharp from 'sharp';
import type { RtiInfo } from '../core/format.ts';
import { quantizeValue, rangeToScaleBias } from '../core/quantize.ts';
import { datasetInfo } from '../encoder/fits.ts';
import { checkMosaic, encodePlaneFiles, expandFileQualities, fileTable, jpegTemplateFor, PlaneEncoders, planeQuantization, quantizeFile, quantizePlanes, writePlaneFiles } from '../encoder/write-planes.ts';
import { encodeJpeg } from '../core/jpeg-encode.ts';
import { encodeStack } from '../encoder/encode.ts';
import { makeCapture } from './helpers.ts';
import { hasQuantizeKernel } from '../encoder/quantize-wasm.ts';
import { quantileRange, widenRange, type PlaneRange } from '../core/quantize.ts';
import { createRandom } from '../core/synthetic.ts';

/* Quantile range by a full sort of the same strided sample. */
function sortedQuantileRange(values: ArrayLike<number>, quantile = 0.0025, maxSamples = 1 << 20): PlaneRange {
  const n = values.length;
  const step = Math.max(1, Math.floor(n / maxSamples));
  const sample = new Float64Array(Math.ceil(n / step));
  let k = 0;
  for (let i = 0; i < n; i += step) sample[k++] = values[i];
  const sorted = sample.subarray(0, k).sort();
  return widenRange(sorted[Math.min(k - 1, Math.floor(quantile * (k - 1)))], sorted[Math.max(0, Math.ceil((1 - quantile) * (k - 1)))]);
}

/* The straightforward implementations (sort-based quantiles, one JPEG at a time) the fast ones must match. */
/**
 * Quantize float coefficient planes to bytes, filling info.materials[0].scale/bias.
 * With `shared`, every plane gets the same step (the widest plane's quantile range),
 * centred on its own range: equal error per plane, so low-variance planes become
 * low-contrast images that JPEG stores almost for free. lrgb albedo planes keep
 * scale 1, bias 0 (FORMAT.md).
 */
function quantizeReference(planeData: Float32Array[], info: RtiInfo, shared: boolean): { bytes: Uint8Array[] } {
  const fixed = (p: number): boolean => info.colorspace === 'lrgb' && p < 3;
  const ranges = planeData.map((plane, p) => (fixed(p) ? { min: 0, max: 1 } : sortedQuantileRange(plane)));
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
    for (let i = 0; i < plane.length; i++) out[i] = quantizeValue(plane[i], scale, bias);
    return out;
  });
  return { bytes };
}

/** JPEG files (4:4:4) of byte planes, three planes per file as R, G, B. */
async function encodeReference(bytes: Uint8Array[], width: number, height: number, quality: number, mozjpeg: boolean): Promise<Buffer[]> {
  const pixels = width * height;
  const files = Math.ceil(bytes.length / 3);
  const out: Buffer[] = [];
  for (let j = 0; j < files; j++) {
    const rgb = new Uint8Array(pixels * 3);
    for (let c = 0; c < 3; c++) {
      const src = bytes[3 * j + c];
      if (!src) continue;
      for (let i = 0; i < pixels; i++) rgb[3 * i + c] = src[i];
    }
    out.push(await sharp(rgb, { raw: { width, height, channels: 3 } }).jpeg({ quality, chromaSubsampling: '4:4:4', mozjpeg }).toBuffer());
  }
  return out;
}

describe('write-planes', () => {
  it('quantile ranges by selection equal the sorted ones', () => {
    const random = createRandom(4);
    for (const n of [1, 2, 7, 1000, 5000]) {
      const v = Float32Array.from({ length: n }, () => (random() - 0.3) ** 3);
      expect(quantileRange(v, 0.0025, 1024)).toEqual(sortedQuantileRange(v, 0.0025, 1024));
    }
    // large samples take the threshold path (core/quantize.ts tailQuantiles): skewed, tied, constant, with NaN
    const big = 200_000;
    const cases = [
      Float32Array.from({ length: big }, () => (random() - 0.3) ** 3),
      Float32Array.from({ length: big }, () => Math.round(random() * 4) / 4),
      Float32Array.from({ length: big }, (_, i) => (i % 1000 === 0 ? 10 * random() : 0.5)),
      new Float32Array(big),
      Float32Array.from({ length: big }, (_, i) => (i === 77_777 ? NaN : random())),
    ];
    for (const v of cases) for (const max of [1 << 20, 50_000]) for (const q of [0.0025, 0.1]) expect(quantileRange(v, q, max)).toEqual(sortedQuantileRange(v, q, max));
    const withNaN = Float32Array.from([3, NaN, 1, 2, 5, NaN, 0]);
    expect(quantileRange(withNaN, 0.2)).toEqual(sortedQuantileRange(withNaN, 0.2));
  });

  it('quantizes and writes planes exactly like the reference', async () => {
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
      const [x, y] = [await encodeReference(ref.bytes, w, h, 85, false), await encodePlaneFiles(ours.bytes, w, h, { quality: 85 })];
      y.forEach((jpeg, j) => expect(jpeg.equals(x[j])).toBe(true));
    }
  });

  it('the SIMD quantizer gives the scalar bytes, edge values included', () => {
    expect(hasQuantizeKernel()).toBe(true);
    const random = createRandom(5);
    const edge = [NaN, Infinity, -Infinity, -1e30, 1e30, -0.6, -0.5, -0.4, 0, 0.5, 254.5, 255.4, 255.6, 256, 300];
    for (const n of [1, 15, 16, 17, 16384 + 21, 40000]) {
      const planes = Array.from({ length: 8 }, (_, p) =>
        Float32Array.from({ length: n }, (_, i) => (p === 0 && i < edge.length ? edge[i] / 255 : (random() - 0.5) * 1.3 + 0.05 * p)),
      );
      const { scale, bias } = { scale: planes.map((_, p) => 0.9 + 0.1 * p), bias: planes.map((_, p) => 0.4 + 0.01 * p) };
      // 8 planes: the last file has two (its third channel stays 0)
      for (let j = 0; j < 3; j++) {
        const simd = quantizeFile(planes, scale, bias, j, n, true);
        const scalar = quantizeFile(planes, scale, bias, j, n, false);
        expect(Buffer.compare(Buffer.from(simd), Buffer.from(scalar))).toBe(0);
        // the reference's rounding (a division, Math.round); a missing plane gives 0s
        const expected = new Uint8Array(3 * n);
        for (let c = 0; c < 3; c++) {
          const p = planes[3 * j + c];
          if (p) for (let i = 0; i < n; i++) expected[3 * i + c] = quantizeValue(p[i], scale[3 * j + c], bias[3 * j + c]);
        }
        expect(Buffer.compare(Buffer.from(simd), Buffer.from(expected))).toBe(0);
      }
    }
  });

  it('quantizes planes held as 16-bit codes: WebAssembly and scalar loop alike, the bytes of their values as floats give or take the rounding of a code', () => {
    const random = createRandom(6);
    for (const n of [1, 17, 32768 + 5, 70000]) {
      const lo = Array.from({ length: 9 }, (_, p) => -1.5 + 0.1 * p);
      const step = Array.from({ length: 9 }, (_, p) => (3 + p * 0.2) / 65535);
      const planes = Array.from({ length: 9 }, (_, p) => Uint16Array.from({ length: n }, (_, i) => (p === 0 && i < 2 ? [0, 65535][i] : Math.floor(random() * 65536))));
      // (a file's three planes interleaved)
      const files = [0, 1, 2].map((j) => Uint16Array.from({ length: 3 * n }, (_, i) => planes[3 * j + (i % 3)][Math.floor(i / 3)]));
      const floats = planes.map((c, p) => Float32Array.from(c, (v) => lo[p] + v * step[p]));
      const { scale, bias } = { scale: planes.map((_, p) => 1.1 + 0.1 * p), bias: planes.map((_, p) => 0.45 + 0.01 * p) };
      const coded = { files, codes: { lo, step } };
      for (let j = 0; j < 3; j++) {
        const simd = quantizeFile([], scale, bias, j, n, true, undefined, coded);
        const scalar = quantizeFile([], scale, bias, j, n, false, undefined, coded);
        // in place: the file's own memory (its bytes over its codes)
        const copy = files[j].slice();
        const inPlace = quantizeFile([], scale, bias, j, n, true, new Uint8Array(copy.buffer, 0, 3 * n), { files: files.map((f, i) => (i === j ? copy : f)), codes: { lo, step } });
        expect(Buffer.compare(Buffer.from(inPlace), Buffer.from(simd))).toBe(0);
        expect(Buffer.compare(Buffer.from(simd), Buffer.from(scalar))).toBe(0);
        const reference = quantizeFile(floats, scale, bias, j, n, false);
        let worst = 0;
        for (let i = 0; i < 3 * n; i++) worst = Math.max(worst, Math.abs(simd[i] - reference[i]));
        expect(worst).toBeLessThanOrEqual(1);
      }
    }
  });

  it('per-file qualities: each file is the uniform-quality file of its own quality, the last entry for the rest', async () => {
    expect(expandFileQualities(80, 3)).toEqual([80, 80, 80]);
    expect(expandFileQualities([90, 70], 4)).toEqual([90, 70, 70, 70]);
    expect(expandFileQualities([90, 80, 70, 60], 2)).toEqual([90, 80]);
    const random = createRandom(12);
    const [w, h] = [40, 24];
    const planes = Array.from({ length: 9 }, (_, j) => Float32Array.from({ length: w * h }, () => (random() - 0.5) / (j + 1)));
    const info = datasetInfo({ width: w, height: h, basis: 'hsh', planes: 9, quality: 80, resolution: 12, colorProfile: 'sRGB', lights: [[0, 0, 1]] });
    const quantization = planeQuantization(planes, info, true);
    const { bytes } = quantizePlanes(planes, structuredClone(info), true);
    const at = async (q: number): Promise<Buffer[]> => encodePlaneFiles(bytes, w, h, { quality: q });
    const [q90, q60] = [await at(90), await at(60)];
    const mixed = await encodePlaneFiles(bytes, w, h, { quality: [90, 60] });
    expect(mixed.map((b, j) => b.equals(j === 0 ? q90[j] : q60[j]))).toEqual([true, true, true]);
    const dir = await mkdtemp(path.join(tmpdir(), 'write-planes-q-'));
    try {
      const written = await writePlaneFiles({ folder: dir, planeData: planes, quantization, width: w, height: h, quality: [90, 60], mozjpeg: false });
      expect(written.bytes).toBe(mixed.reduce((t, b) => t + b.length, 0));
      for (let j = 0; j < 3; j++) expect((await readFile(path.join(dir, `plane_${j}.jpg`))).equals(mixed[j])).toBe(true);
    } finally {
      await rm(dir, { recursive: true, force: true });
    }
  });

  it('writePlaneFiles writes the reference files and returns their decoded texels at the check pixels', async () => {
    const random = createRandom(11);
    const [w, h] = [37, 29];
    const dir = await mkdtemp(path.join(tmpdir(), 'write-planes-'));
    try {
      for (const nplanes of [9, 8]) {
        const planes = Array.from({ length: nplanes }, (_, j) => Float32Array.from({ length: w * h }, () => (random() - 0.5) * (j + 1)));
        const describe = { width: w, height: h, basis: 'pca' as const, planes: nplanes, quality: 80, resolution: 12, colorProfile: 'sRGB' as const, lights: [[0, 0, 1] as [number, number, number]] };
        const info = { ...datasetInfo({ ...describe, basis: 'hsh', planes: 9 }), nplanes };
        const ref = quantizeReference(planes, { ...info, materials: [{ scale: [], bias: [] }] }, true);
        const jpegs = await encodeReference(ref.bytes, w, h, 80, false);
        const checkPixels = Int32Array.from([0, 5, 17, w * h - 1, 300]);
        const quantization = planeQuantization(planes, info, true);
        const done: number[] = [];
        const written = await writePlaneFiles({ folder: dir, planeData: planes, quantization, width: w, height: h, quality: 80, mozjpeg: false, checkPixels, onFile: (d) => done.push(d) });
        expect(done).toEqual([0, 1, 2, 3]);
        expect(written.bytes).toBe(jpegs.reduce((t, j) => t + j.length, 0));
        for (let j = 0; j < jpegs.length; j++) {
          expect((await readFile(path.join(dir, `plane_${j}.jpg`))).equals(jpegs[j])).toBe(true);
          const decoded = await sharp(jpegs[j]).raw().toBuffer();
          checkPixels.forEach((px, m) => {
            for (let c = 0; c < 3; c++) expect(written.texels[j][3 * m + c]).toBe(decoded[3 * px + c]);
          });
        }
      }
    } finally {
      await rm(dir, { recursive: true, force: true });
    }
  });

  it('writePlaneFiles on a large image (encoded on the plane encoders, worker threads) writes the files libjpeg writes with optimized tables', async () => {
    const random = createRandom(5);
    const [w, h] = [2048, 2048]; // from 4 MP: the workers
    const dir = await mkdtemp(path.join(tmpdir(), 'write-planes-'));
    try {
      const planes = Array.from({ length: 6 }, (_, j) => Float32Array.from({ length: w * h }, (_, i) => Math.sin((i % w) / (20 + j)) + Math.cos(i / w / 30) + (random() - 0.5) * 0.2));
      const info = { ...datasetInfo({ width: w, height: h, basis: 'hsh', planes: 6, quality: 80, resolution: 12, colorProfile: 'sRGB', lights: [[0, 0, 1]] }), nplanes: 6 };
      const ref = quantizeReference(planes, { ...info, materials: [{ scale: [], bias: [] }] }, true);
      const jpegs = await encodeReference(ref.bytes, w, h, 80, false);
      const written = await writePlaneFiles({ folder: dir, planeData: planes, quantization: planeQuantization(planes, info, true), width: w, height: h, quality: 80, checkPixels: Int32Array.from([0, w * h - 1]) });
      expect(written.bytes).toBe(jpegs.reduce((t, j) => t + j.length, 0));
      for (let j = 0; j < jpegs.length; j++) expect((await readFile(path.join(dir, `plane_${j}.jpg`))).equals(jpegs[j]), `plane_${j}.jpg`).toBe(true);
    } finally {
      await rm(dir, { recursive: true, force: true });
    }
  });

  it('the plane encoders encode as this thread does, and where they fail (a script that throws, or exits) they hand the files back', async () => {
    const px = new Uint8Array(new SharedArrayBuffer(96 * 64 * 3)).map((_, i) => (i * 31) % 253);
    const template = (await jpegTemplateFor(80))!;
    const expected = Buffer.from(encodeJpeg(template, 96, 64, { rgb: px })!.jpeg);
    expect(expected.equals(await sharp(px, { raw: { width: 96, height: 64, channels: 3 } }).jpeg({ quality: 80, chromaSubsampling: '4:4:4', optimiseCoding: true }).toBuffer())).toBe(true);
    const dir = await mkdtemp(path.join(tmpdir(), 'plane-encoders-'));
    try {
      const failing = path.join(dir, 'fails.mjs');
      const exiting = path.join(dir, 'exits.mjs');
      await writeFile(failing, "throw new Error('no worker here');\n");
      await writeFile(exiting, "import { parentPort } from 'node:worker_threads';\nparentPort.on('message', () => process.exit(3));\n");
      const pool = new PlaneEncoders();
      try {
        pool.warm(template);
        // (more files than workers: they queue)
        const outs = await Promise.all([0, 1, 2, 3, 4].map(() => pool.encode(template, 96, 64, { rgb: px })));
        for (const out of outs) expect(Buffer.from(out!.jpeg).equals(expected)).toBe(true);
      } finally {
        await pool.end();
      }
      for (const entry of [pathToFileURL(failing), pathToFileURL(exiting)]) {
        const broken = new PlaneEncoders(2, entry);
        try {
          expect(await Promise.all([0, 1, 2].map(() => broken.encode(template, 96, 64, { rgb: px }))), String(entry)).toEqual([undefined, undefined, undefined]);
          // and after a failure, later files too
          expect(await broken.encode(template, 96, 64, { rgb: px }), String(entry)).toBeUndefined();
        } finally {
          await broken.end();
        }
      }
    } finally {
      await rm(dir, { recursive: true, force: true });
    }
  });

  it('writePlaneFiles writes the same files and texels from codes or floats, on workers or this thread, as sharp and optimizeHuffman did (RTI_WRITE=sharp)', async () => {
    const [w, h] = [77, 45];
    const n = w * h;
    const random = createRandom(11);
    const root = await mkdtemp(path.join(tmpdir(), 'write-fused-'));
    try {
      const planes = Array.from({ length: 9 }, (_, j) => Float32Array.from({ length: n }, (_, i) => Math.sin((i % w) / (3 + j)) * Math.cos(i / w / (2 + j)) + (random() - 0.5) * 0.3));
      const info = { ...datasetInfo({ width: w, height: h, basis: 'hsh', planes: 9, quality: 80, resolution: 12, colorProfile: 'sRGB', lights: [[0, 0, 1]] }), nplanes: 9 };
      const quantization = planeQuantization(planes, info, true);
      // the same planes as 16-bit codes: value = lo + code · step
      const lo = planes.map((p) => Math.min(...p) - 0.01);
      const step = planes.map((p, k) => (Math.max(...p) + 0.01 - lo[k]) / 65535);
      const files = [0, 1, 2].map((j) => {
        const f = new Uint16Array(new SharedArrayBuffer(3 * n * 2));
        for (let i = 0; i < n; i++) for (let c = 0; c < 3; c++) f[3 * i + c] = Math.round((planes[3 * j + c][i] - lo[3 * j + c]) / step[3 * j + c]);
        return f;
      });
      const coded = { files, codes: { lo, step } };
      const checkPixels = Int32Array.from({ length: 40 }, (_, m) => (m * 977) % n);
      const run = async (name: string, options: Partial<Parameters<typeof writePlaneFiles>[0]>, env?: string): Promise<{ files: Buffer[]; texels: Uint8Array[] }> => {
        const folder = path.join(root, name);
        await mkdir(folder);
        const before = process.env.RTI_WRITE;
        if (env) process.env.RTI_WRITE = env;
        try {
          const written = await writePlaneFiles({ folder, planeData: planes, quantization, width: w, height: h, quality: [90, 75], checkPixels, ...options });
          return { files: await Promise.all([0, 1, 2].map((j) => readFile(path.join(folder, `plane_${j}.jpg`)))), texels: written.texels };
        } finally {
          if (env) process.env.RTI_WRITE = before;
        }
      };
      const placeholders = Array.from({ length: 9 }, () => new Float32Array(0));
      const results = {
        floatsHere: await run('floats-here', {}),
        floatsWorkers: await run('floats-workers', { encodeWorkersFrom: 0 }),
        floatsSharp: await run('floats-sharp', {}, 'sharp'),
        codesHere: await run('codes-here', { planeData: placeholders, coded }),
        codesWorkers: await run('codes-workers', { planeData: placeholders, coded, encodeWorkersFrom: 0 }),
        codesSharp: await run('codes-sharp', { planeData: placeholders, coded }, 'sharp'),
        codesByDecode: await run('codes-decode', { planeData: placeholders, coded, checkByDecode: true }),
      };
      for (const [name, r] of Object.entries(results)) {
        const ref = name.startsWith('floats') ? results.floatsSharp : results.codesSharp;
        for (let j = 0; j < 3; j++) {
          expect(r.files[j].equals(ref.files[j]), `${name} plane_${j}.jpg`).toBe(true);
          expect(Array.from(r.texels[j]), `${name} texels of plane_${j}.jpg`).toEqual(Array.from(ref.texels[j]));
        }
      }
      // (the codes' bytes are not the floats' exactly: rounded to a code first)
      expect(results.codesSharp.files.some((f, j) => !f.equals(results.floatsSharp.files[j]))).toBe(true);
    } finally {
      await rm(root, { recursive: true, force: true });
    }
  });

  it('writePlaneFiles with consumePlanes writes the same files and texels, in the memory of each file\'s first plane where that is its own', async () => {
    const [w, h] = [61, 33];
    const n = w * h;
    const root = await mkdtemp(path.join(tmpdir(), 'write-consume-'));
    try {
      for (const layout of ['separate', 'one buffer', 'a plane in two files', 'a short last file'] as const) {
        const count = layout === 'a short last file' ? 8 : 9;
        const make = (): Float32Array[] => {
          const big = new SharedArrayBuffer(count * n * 4);
          const planes = Array.from({ length: count }, (_, j) => (layout === 'one buffer' ? new Float32Array(big, j * n * 4, n) : new Float32Array(n)));
          planes.forEach((p, j) => p.set(Float32Array.from({ length: n }, (_, i) => Math.sin(i * (j + 1) * 0.37) * (j + 1))));
          if (layout === 'a plane in two files') planes[6] = planes[3];
          return planes;
        };
        const info = { ...datasetInfo({ width: w, height: h, basis: 'hsh', planes: 9, quality: 80, resolution: 12, colorProfile: 'sRGB', lights: [[0, 0, 1]] }), nplanes: count };
        const quantization = planeQuantization(make(), info, true);
        const base = { quantization, width: w, height: h, quality: 80, mozjpeg: false, checkPixels: Int32Array.from([0, 7, 100, n - 1]) };
        const [a, b] = [path.join(root, `${layout}-kept`), path.join(root, `${layout}-consumed`)];
        await Promise.all([a, b].map((d) => mkdir(d)));
        const kept = await writePlaneFiles({ ...base, folder: a, planeData: make() });
        const planes = make();
        const consumed = await writePlaneFiles({ ...base, folder: b, planeData: planes, consumePlanes: true });
        expect(consumed.bytes).toBe(kept.bytes);
        for (let j = 0; j < 3; j++) {
          expect((await readFile(path.join(b, `plane_${j}.jpg`))).equals(await readFile(path.join(a, `plane_${j}.jpg`))), `${layout}: plane_${j}.jpg`).toBe(true);
          expect(Buffer.from(consumed.texels[j]).equals(Buffer.from(kept.texels[j]))).toBe(true);
        }
        const fresh = make();
        const used = planes.map((p, k) => p.some((v, i) => v !== fresh[k][i]));
        // file 0's first plane held its bytes; a plane two files read, and a file short of a plane, kept their floats
        expect(used[0]).toBe(true);
        expect(used[3]).toBe(layout !== 'a plane in two files');
        expect(used[6]).toBe(layout !== 'a plane in two files' && layout !== 'a short last file');
        expect(used.filter((u, k) => k % 3 !== 0 && u)).toEqual([]);
      }
    } finally {
      await rm(root, { recursive: true, force: true });
    }
  });

  it('reads the check pixels from a mosaic of their JPEG blocks: the texels of the whole files, edge blocks, per-file qualities and the lrgb table included', async () => {
    const random = createRandom(12);
    const [w, h] = [1003, 517];
    const dir = await mkdtemp(path.join(tmpdir(), 'write-mosaic-'));
    try {
      const planes = Array.from({ length: 9 }, (_, j) => Float32Array.from({ length: w * h }, (_, i) => Math.sin((i % w) / (7 + j)) * Math.cos(Math.floor(i / w) / 9) + 0.3 * (random() - 0.5)));
      const info = datasetInfo({ width: w, height: h, basis: 'lptm', planes: 9, quality: 80, resolution: 12, colorProfile: 'sRGB', lights: [[0, 0, 1]] });
      const checkPixels = Int32Array.from({ length: 1500 }, (_, k) => (k < 4 ? [0, w - 1, (h - 1) * w, w * h - 1][k] : Math.floor(random() * w * h)));
      expect(checkMosaic(w, h, checkPixels)).not.toBeNull();
      expect(checkMosaic(37, 29, checkPixels.map((p) => p % (37 * 29)))).toBeNull();
      const quantization = planeQuantization(planes, info, true);
      const base = { planeData: planes, quantization, width: w, height: h, quality: [90, 55], mozjpeg: false, colorspace: 'lrgb', checkPixels };
      const written = await writePlaneFiles({ ...base, folder: dir });
      const decodedWhole = await writePlaneFiles({ ...base, folder: dir, checkByDecode: true });
      for (let j = 0; j < 3; j++) {
        const decoded = await sharp(await readFile(path.join(dir, `plane_${j}.jpg`))).raw().toBuffer();
        let differing = 0;
        checkPixels.forEach((px, m) => {
          for (let c = 0; c < 3; c++) if (written.texels[j][3 * m + c] !== decoded[3 * px + c]) differing++;
        });
        expect(differing, `plane_${j}.jpg`).toBe(0);
        expect(Buffer.from(written.texels[j]).equals(Buffer.from(decodedWhole.texels[j]))).toBe(true);
      }
    } finally {
      await rm(dir, { recursive: true, force: true });
    }
  });

  it('lrgb luminance files quantize Cb and Cr with the same table as Y; rgb files and the albedo keep the standard tables', async () => {
    /** The quantization tables (DQT segments) of a baseline JPEG, by table id. */
    const tables = (jpeg: Buffer): Map<number, number[]> => {
      const out = new Map<number, number[]>();
      for (let i = 2; i + 4 < jpeg.length && jpeg[i] === 0xff; i += 2 + jpeg.readUInt16BE(i + 2)) {
        if (jpeg[i + 1] !== 0xdb) continue;
        const end = i + 2 + jpeg.readUInt16BE(i + 2);
        for (let p = i + 4; p < end; p += 65) out.set(jpeg[p] & 15, [...jpeg.subarray(p + 1, p + 65)]);
      }
      return out;
    };
    const sameForChroma = (file: string, t: Map<number, number[]>): boolean => {
      expect(t.size, file).toBe(2);
      return t.get(0)!.join() === t.get(1)!.join();
    };
    expect([0, 1, 2].map((j) => fileTable('lrgb', j))).toEqual([undefined, 3, 3]);
    expect(fileTable('rgb', 1)).toBeUndefined();
    // the estimator's round trips (encodePlaneFiles) use the dataset's tables too
    const random = createRandom(3);
    const bytes = Array.from({ length: 9 }, () => Uint8Array.from({ length: 16 * 16 }, () => Math.floor(random() * 256)));
    const trips = await encodePlaneFiles(bytes, 16, 16, { quality: 80, colorspace: 'lrgb' });
    expect(trips.map((jpeg, j) => sameForChroma(`round trip ${j}`, tables(jpeg)))).toEqual([false, true, true]);
    const { dir, lp } = await makeCapture({ width: 24, height: 24, lights: 16 });
    try {
      for (const [basis, planes] of [['lptm', 9], ['ptm', 18]] as const) {
        const out = path.join(dir, `out-${basis}`);
        await encodeStack({ input: lp, output: out, basis, planes, quality: 80, colorProfile: 'sRGB', exactBasis: true });
        for (let j = 0; j < planes / 3; j++) {
          const file = `${basis} plane_${j}.jpg`;
          expect(sameForChroma(file, tables(await readFile(path.join(out, `plane_${j}.jpg`)))), file).toBe(basis === 'lptm' && j > 0);
        }
      }
    } finally {
      await rm(dir, { recursive: true, force: true });
    }
  });
});
