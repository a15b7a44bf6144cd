/**
 * The WebAssembly JPEG encoder (core/jpeg-encode.ts, wasm/jpeg-dct/src/encode.rs) against
 * sharp's own encoder with optimal Huffman tables: the same bytes, for images of every
 * kind (noise, gradients, flat), sizes that are not whole blocks, qualities 1–100, the
 * standard and mozjpeg's table set 3, from RGB bytes and from 16-bit codes; and the
 * templates it declines.
 */
import sharp, { type JpegOptions } from 'sharp';
import { describe, expect, it } from 'vitest';
import { quantizeCodesRgb } from '../core/jpeg-dct.ts';
import { encodeJpeg, encodeJpegWithRoom, jpegTemplate, type JpegTemplate } from '../core/jpeg-encode.ts';
import { createRandom } from '../core/synthetic.ts';
import { jpegTemplateFor } from '../encoder/write-planes.ts';

type Kind = 'noise' | 'gradient' | 'waves' | 'flat';

function image(width: number, height: number, kind: Kind, seed: number): Uint8Array {
  const random = createRandom(seed);
  const px = new Uint8Array(width * height * 3);
  for (let y = 0; y < height; y++)
    for (let x = 0; x < width; x++)
      for (let c = 0; c < 3; c++) {
        const i = (y * width + x) * 3 + c;
        if (kind === 'noise') px[i] = Math.floor(random() * 256);
        else if (kind === 'gradient') px[i] = (x * (c + 1) + 3 * y) & 255;
        else if (kind === 'waves') px[i] = Math.max(0, Math.min(255, Math.round(128 + 100 * Math.sin(x / 5 + c) * Math.cos(y / 3) + (random() - 0.5) * 30)));
        else px[i] = 77 + 50 * c;
      }
  return px;
}

function sharpJpeg(px: Uint8Array, width: number, height: number, options: JpegOptions): Promise<Buffer> {
  return sharp(px, { raw: { width, height, channels: 3 } }).jpeg(options).toBuffer();
}

/** The template the encoder takes for these options (encoder/write-planes.ts: an 8×8 file sharp writes with them). */
async function template(options: JpegOptions): Promise<JpegTemplate> {
  const t = await jpegTemplateFor(options.quality ?? 80, options.quantisationTable);
  if (!t) throw new Error(`no template for ${JSON.stringify(options)}`);
  return t;
}

describe('encodeJpeg', () => {
  it('writes the bytes sharp writes with optimiseCoding, for every kind of image, size, quality and table set', async () => {
    const sizes: [number, number][] = [[1, 1], [8, 8], [37, 21], [17, 64], [200, 131]];
    const kinds: Kind[] = ['noise', 'gradient', 'waves', 'flat'];
    let cases = 0;
    for (const [width, height] of sizes)
      for (const [k, kind] of kinds.entries())
        for (const quality of [1, 35, 80, 95, 100])
          for (const quantisationTable of [undefined, 3]) {
            const options: JpegOptions = { quality, chromaSubsampling: '4:4:4', ...(quantisationTable === undefined ? {} : { quantisationTable }) };
            const px = image(width, height, kind, 10 * k + quality);
            const ours = encodeJpeg(await template(options), width, height, { rgb: px });
            const theirs = await sharpJpeg(px, width, height, { ...options, optimiseCoding: true });
            expect(ours, `${kind} ${width}×${height} q${quality} table ${quantisationTable ?? 0}`).not.toBeNull();
            expect(Buffer.from(ours!.jpeg).equals(theirs), `${kind} ${width}×${height} q${quality} table ${quantisationTable ?? 0}`).toBe(true);
            cases++;
          }
    expect(cases).toBe(200);
  });

  it('grows its room for symbols past what it starts with (a noise image at quality 100)', async () => {
    // (512² × 3 blocks of up to 64 symbols: more than the 2^18 records it starts with)
    const px = image(512, 512, 'noise', 5);
    const options: JpegOptions = { quality: 100, chromaSubsampling: '4:4:4' };
    const ours = encodeJpeg(await template(options), 512, 512, { rgb: px });
    expect(Buffer.from(ours!.jpeg).equals(await sharpJpeg(px, 512, 512, { ...options, optimiseCoding: true }))).toBe(true);
  });

  it('where its first room runs out (the byte stuffing), tries again with room for every byte stuffed', async () => {
    const px = image(512, 512, 'noise', 8);
    const options: JpegOptions = { quality: 100, chromaSubsampling: '4:4:4' };
    // first try with no room for stuffing at all
    const ours = encodeJpegWithRoom(await template(options), 512, 512, { rgb: px }, undefined, 0);
    expect(Buffer.from(ours!.jpeg).equals(await sharpJpeg(px, 512, 512, { ...options, optimiseCoding: true }))).toBe(true);
    // (its stuffed bytes are more than the first try's slack, at most 4 tables' worth and 16, so that try ran out)
    let stuffed = 0;
    for (let i = 0; i + 1 < ours!.jpeg.length; i++) if (ours!.jpeg[i] === 0xff && ours!.jpeg[i + 1] === 0) stuffed++;
    expect(stuffed).toBeGreaterThan(4 * (5 + 16 + 256) + 16);
  });

  it('from 16-bit codes writes the file of their bytes (quantizeCodesRgb)', async () => {
    const width = 45;
    const height = 29;
    const random = createRandom(3);
    const codes = Uint16Array.from({ length: 3 * width * height }, () => Math.floor(random() * 65536));
    const k = [0.0041, 0.0037, 0.005];
    const c0 = [-10.2, 3.5, -40.7];
    const rgb = new Uint8Array(3 * width * height);
    quantizeCodesRgb(codes, width * height, k, c0, rgb);
    const t = await template({ quality: 70, chromaSubsampling: '4:4:4' });
    const fromCodes = encodeJpeg(t, width, height, { codes, k, c0 });
    expect(Buffer.from(fromCodes!.jpeg).equals(Buffer.from(encodeJpeg(t, width, height, { rgb })!.jpeg))).toBe(true);
    expect(Buffer.from(fromCodes!.jpeg).equals(await sharpJpeg(rgb, width, height, { quality: 70, chromaSubsampling: '4:4:4', optimiseCoding: true }))).toBe(true);
  });

  it('copies the blocks asked for into a mosaic as it encodes, edge blocks padded with the last column and row, from RGB and from codes', async () => {
    const [width, height] = [45, 29];
    const across = Math.ceil(width / 8);
    const blocks = Int32Array.from([0, 4, 5, across + 2, 3 * across + 1, 3 * across + 5]); // (5: the right edge; row 3: the bottom)
    const perRow = 4;
    const mosaic = { blocks, width: 8 * perRow, height: 8 * Math.ceil(blocks.length / perRow) };
    const random = createRandom(9);
    const codes = Uint16Array.from({ length: 3 * width * height }, () => Math.floor(random() * 65536));
    const k = [0.0039, 0.0039, 0.0039];
    const c0 = [0.5, 0.5, 0.5];
    const rgb = new Uint8Array(3 * width * height);
    quantizeCodesRgb(codes, width * height, k, c0, rgb);
    const expected = new Uint8Array(3 * mosaic.width * mosaic.height);
    blocks.forEach((b, n) => {
      for (let dy = 0; dy < 8; dy++)
        for (let dx = 0; dx < 8; dx++) {
          const sx = Math.min(width - 1, (b % across) * 8 + dx);
          const sy = Math.min(height - 1, Math.floor(b / across) * 8 + dy);
          const d = ((Math.floor(n / perRow) * 8 + dy) * mosaic.width + (n % perRow) * 8 + dx) * 3;
          for (let c = 0; c < 3; c++) expected[d + c] = rgb[(sy * width + sx) * 3 + c];
        }
    });
    const t = await template({ quality: 80, chromaSubsampling: '4:4:4' });
    for (const source of [{ rgb }, { codes, k, c0 }]) {
      const out = encodeJpeg(t, width, height, source, mosaic);
      expect(Array.from(out!.mosaic!)).toEqual(Array.from(expected));
      expect(Buffer.from(out!.jpeg).equals(Buffer.from(encodeJpeg(t, width, height, { rgb })!.jpeg))).toBe(true);
    }
  });

  it('declines templates it cannot reproduce: subsampled chroma, progressive, restart markers, not a JPEG', async () => {
    const px = new Uint8Array(16 * 16 * 3);
    expect(jpegTemplate(new Uint8Array(await sharpJpeg(px, 16, 16, { chromaSubsampling: '4:2:0' })))).toMatch(/4:4:4/);
    expect(jpegTemplate(new Uint8Array(await sharpJpeg(px, 16, 16, { chromaSubsampling: '4:4:4', progressive: true })))).toMatch(/baseline/);
    const plain = new Uint8Array(await sharpJpeg(px, 16, 16, { chromaSubsampling: '4:4:4' }));
    // a DRI segment (restart every MCU) inserted after SOI
    const restart = new Uint8Array([0xff, 0xd8, 0xff, 0xdd, 0, 4, 0, 1, ...plain.subarray(2)]);
    expect(jpegTemplate(restart)).toMatch(/restart/);
    expect(jpegTemplate(new Uint8Array([1, 2, 3, 4]))).toMatch(/not a JPEG/);
    expect(encodeJpeg(await template({ quality: 80, chromaSubsampling: '4:4:4' }), 0, 5, { rgb: px })).toBeNull();
  });
});
