/**
 * Writing plane files, the two ways (issue 2), on one thread, alternating: sharp with JPEG's
 * standard tables then core's optimizeHuffman (the encoder until stop 28), against core's
 * encodeJpeg (since stop 29), on the RGB of a dataset's plane files (decoded first; any
 * dataset the encoder wrote, e.g. `npx rti encode .tmp/speed/stack-4096-60-v2/dirs.lp -o
 * /tmp/h27 --basis hsh --planes 27`). Each round encodes every file both ways and checks the
 * bytes are the same; prints each round's totals and writes a CSV (round, file, pixels,
 * sharp_recode_ms, encode_jpeg_ms, bytes, same).
 *
 *   npx tsx bench/plane-write.ts DATASET [--rounds 4] [--quality Q] [--csv file]
 */
import { promises as fs } from 'node:fs';
import path from 'node:path';
import sharp from 'sharp';
import { optimizeHuffman } from '../core/jpeg-dct.ts';
import { encodeJpeg } from '../core/jpeg-encode.ts';
import { jpegTemplateFor } from '../encoder/write-planes.ts';
import { objectsToCsv, ROOT } from './args.ts';

function fail(message: string): never {
  console.error(`plane-write: ${message}`);
  process.exit(1);
}

const args = process.argv.slice(2);
const option = (name: string, fallback: string): string => {
  const i = args.indexOf(`--${name}`);
  return i >= 0 && args[i + 1] !== undefined ? args[i + 1] : fallback;
};

async function main(): Promise<void> {
  const dataset = args.find((a, i) => !a.startsWith('--') && (i === 0 || !args[i - 1].startsWith('--')));
  if (!dataset) fail('give a dataset folder (info.json and plane_*.jpg)');
  const info = JSON.parse(await fs.readFile(path.join(dataset, 'info.json'), 'utf8').catch(() => fail(`${dataset}: no info.json`))) as { quality?: number };
  const quality = Number(option('quality', String(info.quality ?? 80)));
  const rounds = Number(option('rounds', '4'));
  const csv = option('csv', path.join(ROOT, 'docs', 'bench', 'plane-write.csv'));
  const names = (await fs.readdir(dataset)).filter((n) => /^plane_\d+\.jpg$/.test(n)).sort((a, b) => Number(a.slice(6, -4)) - Number(b.slice(6, -4)));
  if (!names.length) fail(`${dataset}: no plane_*.jpg`);
  const files = await Promise.all(
    names.map(async (name) => {
      const { data, info: meta } = await sharp(path.join(dataset, name)).raw().toBuffer({ resolveWithObject: true });
      if (meta.channels !== 3) fail(`${name}: ${meta.channels} channels`);
      return { name, rgb: new Uint8Array(data), width: meta.width, height: meta.height };
    }),
  );
  const options = { quality, chromaSubsampling: '4:4:4' } as const;
  const template = (await jpegTemplateFor(quality)) ?? fail(`no template encodeJpeg can reproduce at quality ${quality}`);
  // (both ways once first: compiled and warm)
  for (const f of files.slice(0, 1)) {
    encodeJpeg(template, f.width, f.height, { rgb: f.rgb });
    optimizeHuffman(new Uint8Array(await sharp(f.rgb, { raw: { width: f.width, height: f.height, channels: 3 } }).jpeg({ ...options, optimiseCoding: false }).toBuffer()));
  }
  const rows: Record<string, number | string | boolean>[] = [];
  for (let r = 1; r <= rounds; r++) {
    let before = 0;
    let now = 0;
    for (const f of files) {
      let t = performance.now();
      const plain = await sharp(f.rgb, { raw: { width: f.width, height: f.height, channels: 3 } }).jpeg({ ...options, optimiseCoding: false }).toBuffer();
      const recoded = optimizeHuffman(new Uint8Array(plain));
      const a = performance.now() - t;
      t = performance.now();
      const ours = encodeJpeg(template, f.width, f.height, { rgb: f.rgb });
      const b = performance.now() - t;
      before += a;
      now += b;
      const same = !!recoded && !!ours && Buffer.from(recoded).equals(Buffer.from(ours.jpeg));
      if (!same) console.error(`${f.name}: the two ways wrote different bytes`);
      rows.push({ round: r, file: f.name, pixels: f.width * f.height, sharp_recode_ms: Number(a.toFixed(1)), encode_jpeg_ms: Number(b.toFixed(1)), bytes: ours?.jpeg.length ?? 0, same });
    }
    console.log(`round ${r}: ${files.length} files, sharp + optimizeHuffman ${before.toFixed(0)} ms, encodeJpeg ${now.toFixed(0)} ms (×${(now / before).toFixed(2)})`);
  }
  await fs.mkdir(path.dirname(csv), { recursive: true });
  await fs.writeFile(csv, objectsToCsv(rows));
  console.log(`wrote ${path.relative(process.cwd(), csv)}`);
}

await main();
