import { describe, expect, it } from 'vitest';
import { promises as fs } from 'node:fs';
import path from 'node:path';
import sharp from 'sharp';
import { encodeStack } from '../encoder/encode.ts';
import { loadDataset } from '../encoder/evaluate.ts';
import { createSyntheticScene, renderSyntheticImage } from '../core/synthetic.ts';
import { renderImage, toBytes } from '../core/render.ts';
import { psnr } from '../core/metrics.ts';
import { parseInfo } from '../core/format.ts';
import { randomLights } from '../encoder/sample-command.ts';
import { captureFixture, hasSharedData, makeTempDir, SHARED_DATA } from './helpers.ts';
import { NOISE_VARIANCE_FRACTION, signalPlanes } from '../encoder/fits.ts';
import { decodeImage, readCapture } from '../encoder/read-stack.ts';
import { guardSamples } from '../encoder/fit-plan.ts';

const SCENE = { width: 48, height: 48, seed: 1 };

describe('round trip on a synthetic stack', () => {
  const scenePhotos = captureFixture({ ...SCENE, lights: 40 });
  const scene = createSyntheticScene(SCENE);
  const fresh = randomLights(6, 5);
  const truth = fresh.map((l) => renderSyntheticImage(scene, l));
  // Thresholds: measured PSNR minus a margin (see README "Defaults"); a broken fit, basis
  // order or quantization drops far below them.
  const cases: [string, Parameters<typeof encodeStack>[0]['basis'], number | undefined, number][] = [
    ['ptm', 'ptm', 18, 22],
    ['lptm', 'lptm', 9, 20],
    ['hsh 4 terms', 'hsh', 12, 21],
    ['hsh 9 terms', 'hsh', 27, 24],
    ['hsh 16 terms', 'hsh', 48, 24],
    ['pca 9 planes', 'pca', 9, 22],
    ['pca 18 planes', 'pca', 18, 25],
  ];
  for (const [name, basis, planes, minPsnr] of cases) {
    it(`${name}: writes a valid dataset that relights fresh lights within ${minPsnr} dB`, async () => {
      const out = path.join(scenePhotos.dir, `out-${name.replace(/ /g, '-')}`);
      const r = await encodeStack({ input: scenePhotos.lp, output: out, basis, planes, quality: 90 });
      const info = parseInfo(await fs.readFile(path.join(out, 'info.json'), 'utf8'));
      expect(info.nplanes).toBe(planes);
      const files = (await fs.readdir(out)).filter((f) => f.startsWith('plane_'));
      expect(files).toHaveLength(Math.ceil(planes! / 3));
      expect(r.bytes).toBeGreaterThan(0);
      expect(Number.isFinite(r.fitPsnr)).toBe(true);
      const ds = await loadDataset(out);
      const scores = fresh.map((l, i) => psnr(toBytes(renderImage(ds.model, ds.planes, l)), truth[i]));
      const mean = scores.reduce((a, b) => a + b, 0) / scores.length;
      expect(mean).toBeGreaterThan(minPsnr);
      // the JPEGs are 4:4:4 (no chroma subsampling)
      const meta = await sharp(path.join(out, 'plane_0.jpg')).metadata();
      expect(meta.chromaSubsampling).toBe('4:4:4');
    });
  }

  it('fileQualities: plane_0.jpg at the first quality, the rest at the last, recorded under rti', async () => {
    const a = await encodeStack({ input: scenePhotos.lp, output: path.join(scenePhotos.dir, 'fq-uniform'), basis: 'pca', planes: 9, quality: 60, colorProfile: 'sRGB' });
    const b = await encodeStack({ input: scenePhotos.lp, output: path.join(scenePhotos.dir, 'fq-mixed'), basis: 'pca', planes: 9, fileQualities: [95, 60], colorProfile: 'sRGB' });
    expect(b.quality).toBe(60);
    expect(b.fileQualities).toEqual([95, 60, 60]);
    const info = parseInfo(await fs.readFile(path.join(b.output, 'info.json'), 'utf8'));
    expect(info.rti?.fileQualities).toEqual([95, 60, 60]);
    expect(info.quality).toBe(60);
    expect(a.info.rti?.fileQualities).toBeUndefined();
    const read = (o: string, j: number): Promise<Buffer> => fs.readFile(path.join(o, `plane_${j}.jpg`));
    // the same planes (same fit): file 0 grows, files 1 and 2 are the uniform run's
    expect((await read(b.output, 0)).length).toBeGreaterThan((await read(a.output, 0)).length);
    for (const j of [1, 2]) expect((await read(b.output, j)).equals(await read(a.output, j))).toBe(true);
    // all entries equal is uniform quality; bad entries are option errors
    const c = await encodeStack({ input: scenePhotos.lp, output: path.join(scenePhotos.dir, 'fq-same'), basis: 'pca', planes: 9, fileQualities: [70, 70], colorProfile: 'sRGB' });
    expect(c.fileQualities).toBeUndefined();
    expect(c.info.quality).toBe(70);
    await expect(encodeStack({ input: scenePhotos.lp, output: path.join(scenePhotos.dir, 'fq-bad'), fileQualities: [90, 0] })).rejects.toThrow(/fileQualities\[1\]/);
    await expect(encodeStack({ input: scenePhotos.lp, output: path.join(scenePhotos.dir, 'fq-empty'), fileQualities: [] })).rejects.toThrow(/fileQualities/);
  });

  it('pca beats ptm with as many planes on held-out light (it models highlights)', async () => {
    const a = await encodeStack({ input: scenePhotos.lp, output: path.join(scenePhotos.dir, 'cmp-pca'), basis: 'pca', planes: 18, quality: 95 });
    const b = await encodeStack({ input: scenePhotos.lp, output: path.join(scenePhotos.dir, 'cmp-ptm'), basis: 'ptm', quality: 95 });
    const score = async (out: string): Promise<number> => {
      const ds = await loadDataset(out);
      return fresh.reduce((s, l, i) => s + psnr(toBytes(renderImage(ds.model, ds.planes, l)), truth[i]), 0) / fresh.length;
    };
    expect(await score(a.output)).toBeGreaterThan((await score(b.output)) + 1);
  });

  it('streams a large ptm/hsh stack (images projected as decoded) with the same result', async () => {
    for (const [basis, planes] of [['ptm', 18], ['hsh', 27]] as const) {
      const whole = await encodeStack({ input: scenePhotos.lp, output: path.join(scenePhotos.dir, `whole-${basis}`), basis, planes, colorProfile: 'sRGB' });
      const streamed = await encodeStack({ input: scenePhotos.lp, output: path.join(scenePhotos.dir, `stream-${basis}`), basis, planes, colorProfile: 'sRGB', streamAboveBytes: 0 });
      expect(Math.abs(streamed.fitPsnr - whole.fitPsnr)).toBeLessThan(0.1);
      expect(Math.abs(streamed.bytes - whole.bytes) / whole.bytes).toBeLessThan(0.02);
    }
  });

  it('streams hsh 48 planes past its pass budget in passes, spilled beside the output: the files of one pass, and no spill left', async () => {
    const common = { input: scenePhotos.lp, basis: 'hsh', planes: 48, colorProfile: 'sRGB', streamAboveBytes: 0 } as const;
    const once = await encodeStack({ ...common, output: path.join(scenePhotos.dir, 'pass-once') });
    const writes: number[] = [];
    const term = 3 * SCENE.width * SCENE.height * 4;
    const decodeTotals = new Set<number>();
    const passed = await encodeStack({
      ...common,
      output: path.join(scenePhotos.dir, 'pass-three'),
      passPlaneBytes: 6 * term,
      onProgress: (p) => (p.stage === 'write' ? writes.push(p.done) : p.stage === 'decode' && p.total > 0 && decodeTotals.add(p.total)),
    });
    expect([passed.basis, passed.planes]).toEqual(['hsh', 48]);
    // three passes over the 40 images (6, 5 and 5 terms), reported as one run
    expect([...decodeTotals]).toEqual([3 * 40]);
    for (let j = 0; j < 16; j++) {
      const [a, b] = await Promise.all([once.output, passed.output].map((d) => fs.readFile(path.join(d, `plane_${j}.jpg`))));
      expect(a.equals(b), `plane_${j}.jpg`).toBe(true);
    }
    expect(passed.info.materials[0]).toEqual(once.info.materials[0]);
    expect(passed.fitPsnr).toBe(once.fitPsnr);
    expect(Math.max(...writes)).toBe(16);
    expect((await fs.readdir(scenePhotos.dir)).filter((f) => f.includes('.spill-'))).toEqual([]);
  });

  it('writes colorprofile RGB when fitting linear values', async () => {
    const r = await encodeStack({ input: scenePhotos.lp, output: path.join(scenePhotos.dir, 'linear'), basis: 'hsh', planes: 27, colorProfile: 'RGB' });
    expect(r.info.colorprofile).toBe('RGB');
    const ds = await loadDataset(r.output);
    const scores = fresh.map((l, i) => psnr(toBytes(renderImage(ds.model, ds.planes, l)), truth[i]));
    expect(scores.reduce((a, b) => a + b, 0) / scores.length).toBeGreaterThan(20);
  });

  it('reads 16-bit PNG stacks exactly', async () => {
    const src = path.join(scenePhotos.dir, 'capture');
    const dst = path.join(scenePhotos.dir, 'capture16');
    await fs.mkdir(dst);
    const text = await fs.readFile(path.join(src, 'dirs.lp'), 'utf8');
    for (const line of text.trim().split('\n').slice(1)) {
      const file = line.split(' ')[0];
      const { data, info } = await sharp(path.join(src, file)).raw().toBuffer({ resolveWithObject: true });
      const wide = new Uint16Array(data.length);
      for (let i = 0; i < data.length; i++) wide[i] = data[i] * 257;
      await sharp(wide, { raw: { width: info.width, height: info.height, channels: 3 } })
        .toColourspace('rgb16')
        .png()
        .toFile(path.join(dst, file));
    }
    await fs.writeFile(path.join(dst, 'dirs.lp'), text);
    const a = await encodeStack({ input: src, output: path.join(scenePhotos.dir, 'from8'), basis: 'hsh', planes: 27, quality: 95 });
    const b = await encodeStack({ input: dst, output: path.join(scenePhotos.dir, 'from16'), basis: 'hsh', planes: 27, quality: 95 });
    expect(b.info.width).toBe(a.info.width);
    expect(Math.abs(a.fitPsnr - b.fitPsnr)).toBeLessThan(0.05);
  });

  it('decodes 16-bit samples without rounding them to 8 bits', async () => {
    const capture16 = path.join(scenePhotos.dir, 'ramp16');
    await fs.mkdir(capture16);
    const ramp = new Uint16Array(64 * 4 * 3);
    for (let i = 0; i < ramp.length; i++) ramp[i] = (i * 97) % 65536;
    await sharp(ramp, { raw: { width: 64, height: 4, channels: 3 } }).toColourspace('rgb16').png().toFile(path.join(capture16, 'a.png'));
    await fs.writeFile(path.join(capture16, 'dirs.lp'), '1\na.png 0 0 1\n');
    const capture = await readCapture(capture16);
    expect(capture.depth).toBe(16);
    const decoded = await decodeImage(capture.images[0], capture);
    expect(Array.from(decoded)).toEqual(Array.from(ramp));
  });
});

describe('the sampled pixels of a large ptm/hsh encode', () => {
  // 256² (65 536 pixels): held on one thread, the encoder samples 60 000 random pixels
  // besides the tiles; projected on worker threads (as from 4.2 MP), 5 000
  const large = captureFixture({ width: 256, height: 256, seed: 3, lights: 30 });
  it('fewer on worker threads: the same fit, and a fit check on the random pixels that agrees', async () => {
    const inline = await encodeStack({ input: large.lp, output: path.join(large.dir, 'inline'), basis: 'ptm', colorProfile: 'sRGB', threads: 1 });
    const workers = await encodeStack({ input: large.lp, output: path.join(large.dir, 'workers'), basis: 'ptm', colorProfile: 'sRGB', threads: 2, parallelFromPixels: 1 });
    expect([workers.basis, workers.planes]).toEqual([inline.basis, inline.planes]);
    // (the ranges come from the planes, not the samples: the same but for the float32 rounding of the workers' sums)
    workers.info.materials[0].scale.forEach((v, k) => expect(v).toBeCloseTo(inline.info.materials[0].scale[k], 5));
    expect(Math.abs(workers.bytes - inline.bytes) / inline.bytes).toBeLessThan(0.002);
    // both scores are of random pixels (a third of them against most of the image)
    expect(Math.abs(workers.fitPsnr - inline.fitPsnr)).toBeLessThan(0.1);
  }, 60_000);

  it("gives the basis guard every step-th tile pixel and every random one, each pixel's three values, light by light", () => {
    // 2 lights, 5 tile pixels then 3 random ones; value = 100·light + 10·pixel + channel
    const n = 2;
    const samples = 8;
    const display = Float32Array.from({ length: n * 3 * samples }, (_, k) => 100 * Math.floor(k / (3 * samples)) + 10 * Math.floor((k % (3 * samples)) / 3) + (k % 3));
    expect(guardSamples(display, n, samples, 5, 1)).toEqual({ y: display, columns: 3 * samples });
    const { y, columns } = guardSamples(display, n, samples, 5, 2);
    // tile pixels 0, 2, 4 and random pixels 5, 6, 7
    const kept = [0, 2, 4, 5, 6, 7];
    expect(columns).toBe(3 * kept.length);
    expect(Array.from(y)).toEqual([0, 1].flatMap((i) => kept.flatMap((p) => [0, 1, 2].map((c) => 100 * i + 10 * p + c))));
  });
});

describe('planes that carry no signal', () => {
  it('signalPlanes keeps whole files up to the last component above the storage noise', () => {
    const l1 = 0.5;
    const noise = l1 * NOISE_VARIANCE_FRACTION;
    expect(signalPlanes([l1, 0.1, 0.01, 0.001, 0.0001, 2 * noise, noise / 2, 0, 0], 9)).toBe(6);
    expect(signalPlanes([l1, noise / 2, 0, 0, 0, 0], 6)).toBe(3);
    expect(signalPlanes([l1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1], 9)).toBe(9);
    expect(signalPlanes([0, 0, 0], 3)).toBe(3);
  });

  it('a matte flat surface asked for 18 pca planes gets only the files that carry signal', async () => {
    // a Lambertian plane tilted toward +x: across pixels only the albedo varies, so a few
    // components (the albedo and the storable-mean correction) carry all the signal
    const dir = await makeTempDir();
    const lights = randomLights(30, 3);
    const normal = [0.3, 0, Math.sqrt(1 - 0.09)];
    const w = 32;
    const lines = [String(lights.length)];
    for (let i = 0; i < lights.length; i++) {
      const l = lights[i];
      const shade = Math.max(0, l[0] * normal[0] + l[1] * normal[1] + l[2] * normal[2]);
      const rgb = new Uint8Array(w * w * 3);
      for (let p = 0; p < w * w; p++) {
        const albedo = 0.5 + 0.4 * ((p % w) / w);
        rgb[3 * p] = Math.round(255 * albedo * shade);
        rgb[3 * p + 1] = Math.round(200 * albedo * shade);
        rgb[3 * p + 2] = Math.round(120 * shade);
      }
      await sharp(rgb, { raw: { width: w, height: w, channels: 3 } }).png().toFile(path.join(dir, `l${i}.png`));
      lines.push(`l${i}.png ${l.join(' ')}`);
    }
    await fs.writeFile(path.join(dir, 'dirs.lp'), lines.join('\n'));
    const r = await encodeStack({ input: path.join(dir, 'dirs.lp'), output: path.join(dir, 'out'), basis: 'pca', planes: 18, quality: 90, colorProfile: 'sRGB' });
    expect(r.planes).toBeLessThanOrEqual(9);
    expect(r.info.nplanes).toBe(r.planes);
    expect((await fs.readdir(path.join(dir, 'out'))).filter((f) => f.endsWith('.jpg'))).toHaveLength(r.planes / 3);
    expect(r.warnings.some((m) => m.includes(`writing ${r.planes} planes instead of 18`))).toBe(true);
    expect(r.fitPsnr).toBeGreaterThan(38);
  });
});

describe('colour-profile choice of a ptm/hsh encode on a real capture', async () => {
  const have = await hasSharedData();
  it.skipIf(!have)('a linear choice writes what --profile linear writes: the basis guard starts again from the basis asked for, and says so when it swaps', async () => {
    const lp = path.join(SHARED_DATA, 'realrti', 'item7', 'dirs.lp');
    const dir = await makeTempDir('rti-profile-');
    for (const [basis, planes] of [['lptm', 9], ['ptm', 18]] as const) {
      const chosen = await encodeStack({ input: lp, output: path.join(dir, `${basis}-auto`), basis, planes, threads: 1 });
      const linear = await encodeStack({ input: lp, output: path.join(dir, `${basis}-linear`), basis, planes, colorProfile: 'RGB', threads: 1 });
      // item7 fits better on linear values (the estimate says so by about 3 dB)
      expect(chosen.colorProfile, basis).toBe('RGB');
      expect([chosen.basis, chosen.planes], basis).toEqual([linear.basis, linear.planes]);
      // the same plane files (info.json differs: the chosen one records the profile estimate)
      for (let j = 0; j < Math.ceil(chosen.planes / 3); j++) {
        const [a, b] = await Promise.all([`${basis}-auto`, `${basis}-linear`].map((d) => fs.readFile(path.join(dir, d, `plane_${j}.jpg`))));
        expect(a.equals(b), `${basis} plane_${j}.jpg`).toBe(true);
      }
      if (chosen.basis !== basis) expect(chosen.warnings.join('\n'), basis).toMatch(/instead/);
    }
  }, 120_000);

  it.skipIf(!have)('a stack too large to hold gets the same choice: it streams on display values, and again on linear values where the estimate prefers them', async () => {
    const lp = path.join(SHARED_DATA, 'realrti', 'item7', 'dirs.lp');
    const dir = await makeTempDir('rti-profile-stream-');
    for (const [basis, planes, passes] of [['ptm', 18, 2], ['lptm', 9, 2], ['hsh', 27, 1]] as const) {
      const held = await encodeStack({ input: lp, output: path.join(dir, `${basis}-held`), basis, planes });
      let decoded = 0;
      const streamed = await encodeStack({ input: lp, output: path.join(dir, `${basis}-streamed`), basis, planes, streamAboveBytes: 0, onProgress: (p) => p.stage === 'decode' && p.total > 0 && p.done === p.total && decoded++ });
      // ptm and lptm fit item7 better on linear values (as above), hsh 27 on display values
      expect(streamed.colorProfile, basis).toBe(held.colorProfile);
      expect(streamed.colorProfile, basis).toBe(passes === 2 ? 'RGB' : 'sRGB');
      expect(decoded, basis).toBe(passes);
      expect([streamed.basis, streamed.planes], basis).toEqual([held.basis, held.planes]);
      // the estimate rests on the same samples; the planes differ by the float32 rounding of the streamed sums
      expect(streamed.estimatedPsnr, basis).toBe(held.estimatedPsnr);
      expect(Math.abs(streamed.fitPsnr - held.fitPsnr), basis).toBeLessThan(0.02);
      expect(Math.abs(streamed.bytes - held.bytes) / held.bytes, basis).toBeLessThan(0.005);
    }
  }, 120_000);
});
