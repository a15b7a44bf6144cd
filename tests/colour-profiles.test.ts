import { promises as fs } from 'node:fs';
import path from 'node:path';
import sharp, { type Sharp } from 'sharp';
import { describe, expect, it, vi } from 'vitest';
import { iccProfileName, isSrgbProfile } from '../core/color.ts';
import { parseJpeg } from '../core/jpeg-dct.ts';
import { encodeStack } from '../encoder/encode.ts';
import { JpegWorkers } from '../encoder/jpeg-stack.ts';
import { decodeImage, readCapture } from '../encoder/read-stack.ts';
import { makeCapture, makeTempDir } from './helpers.ts';

/** A flat image in sRGB (200, 60, 40), stored in profile `icc` (sharp converts the values into it and embeds it). */
const flat = (icc?: string): Sharp => {
  const w = 16;
  const raw = Buffer.alloc(w * w * 3);
  for (let i = 0; i < w * w; i++) raw.set([200, 60, 40], 3 * i);
  const img = sharp(raw, { raw: { width: w, height: w, channels: 3 } });
  return icc ? img.withIccProfile(icc) : img;
};

/** An ICC v2 profile with only a `desc` tag (text description type) naming it. */
function v2Profile(name: string): Uint8Array {
  const text = new TextEncoder().encode(`${name}\0`);
  const p = new Uint8Array(144 + 12 + text.length + 67);
  const view = new DataView(p.buffer);
  view.setUint32(128, 1);
  p.set(new TextEncoder().encode('desc'), 132);
  view.setUint32(136, 144);
  view.setUint32(140, 12 + text.length);
  p.set(new TextEncoder().encode('desc'), 144);
  view.setUint32(152, text.length);
  p.set(text, 156);
  return p;
}

describe('embedded colour profiles', () => {
  it("names a profile by its description (v2 text, v4 mluc), and tells sRGB's", async () => {
    expect(iccProfileName(v2Profile('Adobe RGB (1998)'))).toBe('Adobe RGB (1998)');
    expect(isSrgbProfile(v2Profile('Adobe RGB (1998)'))).toBe(false);
    expect(isSrgbProfile(v2Profile('sRGB IEC61966-2.1'))).toBe(true);
    const meta = async (icc: string) => (await sharp(await flat(icc).jpeg().toBuffer()).metadata()).icc as Uint8Array;
    expect(iccProfileName(await meta('srgb'))).toBe('sRGB');
    expect(iccProfileName(await meta('p3'))).toBe('sP3C');
    expect(iccProfileName(new Uint8Array(100))).toBeNull();
  });

  it('keeps a JPEG with a profile other than sRGB off the coefficient path (sharp converts its colours; the coefficients are the file’s own)', async () => {
    const layout = async (icc?: string) => parseJpeg(new Uint8Array(await flat(icc).jpeg({ chromaSubsampling: '4:4:4' }).toBuffer()));
    expect(await layout('p3')).toBe('an embedded colour profile other than sRGB (sP3C)');
    expect(typeof (await layout('srgb'))).toBe('object');
    expect(typeof (await layout())).toBe('object');
    // what the coefficients would have given: the stored values, not sRGB
    const file = await flat('p3').jpeg({ quality: 95 }).toBuffer();
    const stored = await sharp(file, { ignoreIcc: true }).raw().toBuffer();
    const read = await sharp(file).raw().toBuffer();
    expect(Math.abs(stored[0] - 200)).toBeGreaterThan(5);
    expect(Math.abs(read[0] - 200)).toBeLessThanOrEqual(2);
  });

  it('decodes 16-bit images with a profile to sRGB too (sharp does so on its own only for 8-bit output)', async () => {
    const dir = await makeTempDir();
    const file = path.join(dir, 'p3.png');
    await flat('p3').toColourspace('rgb16').png().toFile(file);
    const capture = { width: 16, height: 16, depth: 16 as const };
    const image = { file: 'p3.png', absolutePath: file, light: [0, 0, 1] as [number, number, number], line: 2 };
    const converted = await decodeImage({ ...image, foreignProfile: true }, capture);
    const asStored = await decodeImage(image, capture);
    expect(Math.abs(converted[0] / 257 - 200)).toBeLessThanOrEqual(1.5);
    expect(Math.abs(converted[1] / 257 - 60)).toBeLessThanOrEqual(1.5);
    expect(Math.abs(asStored[0] / 257 - 200)).toBeGreaterThan(5);
    await fs.rm(dir, { recursive: true, force: true });
  });

  it('encodes a capture of Display P3 JPEG files through sharp, with a warning, as the pixel path does', async () => {
    const { dir, lp } = await makeCapture({ width: 64, height: 48, lights: 16, format: 'jpg' });
    const folder = path.dirname(lp);
    for (const f of await fs.readdir(folder)) {
      if (!f.endsWith('.jpg')) continue;
      const p = path.join(folder, f);
      const converted = await sharp(await fs.readFile(p)).withIccProfile('p3').jpeg({ quality: 95, chromaSubsampling: '4:4:4' }).toBuffer();
      await fs.writeFile(p, converted);
    }
    const capture = await readCapture(lp);
    expect(capture.images.every((im) => im.foreignProfile)).toBe(true);
    expect(capture.warnings.join('\n')).toMatch(/16 of the 16 images \(image00\.jpg first\) carry the colour profile "sP3C"; their colours are converted to sRGB/);
    const project = vi.spyOn(JpegWorkers.prototype, 'project');
    const projectCodes = vi.spyOn(JpegWorkers.prototype, 'projectCodes');
    const encode = (jpegCoefficients: boolean) =>
      encodeStack({ input: lp, output: path.join(dir, `out-${jpegCoefficients}`), basis: 'ptm', colorProfile: 'sRGB', exactBasis: true, parallelFromPixels: 1, threads: 2, jpegCoefficients });
    const asked = await encode(true);
    expect(project).not.toHaveBeenCalled();
    expect(projectCodes).not.toHaveBeenCalled();
    project.mockRestore();
    projectCodes.mockRestore();
    expect(asked.warnings.join('\n')).toMatch(/colour profile "sP3C"/);
    const pixels = await encode(false);
    expect(asked.fitPsnr).toBeCloseTo(pixels.fitPsnr, 6);
    for (const f of ['plane_0.jpg', 'plane_5.jpg'])
      expect(await fs.readFile(path.join(dir, 'out-true', f))).toEqual(await fs.readFile(path.join(dir, 'out-false', f)));
    await fs.rm(dir, { recursive: true, force: true });
  });
});
