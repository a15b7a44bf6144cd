/**
 * Peak memory of large captures that cannot take the coefficient path, against issue #2's
 * memory bar (1.3 × the decoded stack + 300 MB). A large stack of baseline JPEG files is
 * projected on its coefficients where it is fitted on display values; linear values, and
 * files of other kinds, cannot be: a fit the colour-profile estimate settles on linear values
 * takes a second pass over decoded pixels (ptm, hsh) or is projected from the decoded images
 * (pca), and a pca stack of PNG files is decoded; those passes are where the peaks are.
 * Captures:
 * - realrti item7 scaled 8× (2480 × 2480 × 48; ptm and hsh choose linear values) and synthrti
 *   single_object1_material1 scaled 12× (3840 × 3840 × 49; every basis does), made from
 *   ../shared/data into .tmp/memory-large (sharp, Lanczos, JPEG q90; the shared captures are
 *   not copied into the repository; skipped, with a message, without ../shared/data);
 * - png-3000x3000x20: the bench's synthetic tile repeated over 3000², lossless PNG, 20 lights
 *   (bench/big-stack.ts --format png, into .tmp/speed).
 * Each is encoded in a fresh process as the CLI runs it (bench/encode-child.mjs with the CLI's
 * malloc tunables) with ptm 18, hsh 27 and the default (pca 9), `--repeat` times; `--tree DIR`
 * times another checkout's encoder on the same captures, alternating. Writes a CSV (capture,
 * width, height, lights, tree, config, repeat, profile, seconds, peak_mb, bar_mb, under_bar).
 *
 *   npx tsx bench/memory-large.ts [--repeat 2] [--configs ptm:18,hsh:27,default] [--captures item7-x8,single1-x12,png-3000x3000x20] [--tree /tmp/old] [--csv file]
 */
import { spawnSync } from 'node:child_process';
import { existsSync, promises as fs } from 'node:fs';
import path from 'node:path';
import sharp from 'sharp';
// @ts-expect-error plain JavaScript module without types
import { tunedEnv } from '../bin/malloc-tunables.mjs';
import { readCapture } from '../encoder/read-stack.ts';
import { argValue, encodeInChild, objectsToCsv, REALRTI, ROOT } from './args.ts';

const SYNTHRTI = path.resolve(ROOT, '../shared/data/synthrti');

/** Name, source light file, scale: shared captures scaled up. */
const SCALED: [string, string, number][] = [
  ['item7-x8', path.join(REALRTI, 'item7', 'dirs.lp'), 8],
  ['single1-x12', path.join(SYNTHRTI, 'single_object1_material1', 'Dome', 'dirs.lp'), 12],
];
const PNG = 'png-3000x3000x20';
const PNG_LP = path.join(ROOT, '.tmp', 'speed', 'stack-3000x3000-20-png', 'dirs.lp');

/** The capture scaled up into `dir` (its light file copied, every listed image resized), once. */
async function scaled(lp: string, scale: number, dir: string): Promise<void> {
  if (existsSync(path.join(dir, 'complete'))) return;
  console.log(`scaling ${path.relative(ROOT, lp)} ${scale}× into ${path.relative(ROOT, dir)}…`);
  await fs.mkdir(dir, { recursive: true });
  const capture = await readCapture(lp, { skipMissing: true });
  const rows = [String(capture.images.length)];
  for (const [i, image] of capture.images.entries()) {
    const name = `image${String(i).padStart(3, '0')}.jpg`;
    await sharp(image.absolutePath)
      .resize(capture.width * scale, capture.height * scale, { kernel: 'lanczos3' })
      .jpeg({ quality: 90 })
      .toFile(path.join(dir, name));
    rows.push(`${name} ${image.light.join(' ')}`);
  }
  await fs.writeFile(path.join(dir, 'dirs.lp'), rows.join('\n') + '\n');
  await fs.writeFile(path.join(dir, 'complete'), '');
}

/** The light file of a capture, made first where it is missing; null where it cannot be (no shared data). */
async function captureLp(name: string, root: string): Promise<string | null> {
  if (name === PNG) {
    if (!existsSync(PNG_LP)) {
      const made = spawnSync(process.execPath, [path.join(ROOT, 'node_modules', 'tsx', 'dist', 'cli.mjs'), path.join(ROOT, 'bench', 'big-stack.ts'), '--width', '3000', '--height', '3000', '--lights', '20', '--format', 'png'], { cwd: ROOT, stdio: 'inherit' });
      if (made.status !== 0) throw new Error(`bench/big-stack.ts --format png failed (exit ${made.status})`);
    }
    return PNG_LP;
  }
  const scaledCapture = SCALED.find(([n]) => n === name);
  if (!scaledCapture) throw new Error(`--captures: no capture "${name}" (expected ${[...SCALED.map(([n]) => n), PNG].join(', ')})`);
  const [, lp, scale] = scaledCapture;
  if (!existsSync(lp)) {
    console.log(`bench/memory-large: ${lp} not found; ${name} skipped`);
    return null;
  }
  const dir = path.join(root, name);
  await scaled(lp, scale, dir);
  return path.join(dir, 'dirs.lp');
}

async function main(): Promise<void> {
  const repeat = Number(argValue('repeat', '2'));
  const configs = argValue('configs', 'ptm:18,hsh:27,default').split(',');
  const csv = argValue('csv', path.join(ROOT, 'docs', 'bench', 'memory-large.csv'));
  const names = argValue('captures', [...SCALED.map(([n]) => n), PNG].join(',')).split(',');
  const tree = argValue('tree', '');
  if (tree && !existsSync(path.join(tree, 'bench', 'encode-child.mjs'))) throw new Error(`--tree ${tree}: no bench/encode-child.mjs there`);
  const trees = [ROOT, ...(tree ? [path.resolve(tree)] : [])];
  const root = path.join(ROOT, '.tmp', 'memory-large');
  const env = (tunedEnv() as NodeJS.ProcessEnv | undefined) ?? process.env;
  const rows: Record<string, string | number | boolean>[] = [];
  for (const name of names) {
    const lp = await captureLp(name, root);
    if (!lp) continue;
    const { width, height, images } = await readCapture(lp);
    const lights = images.length;
    const bar = (1.3 * width * height * 3 * lights + 300e6) / 1e6;
    for (const config of configs)
      for (let r = 1; r <= repeat; r++)
        for (const t of r % 2 ? trees : [...trees].reverse()) {
          const out = path.join(root, `out-${process.pid}`);
          const result = encodeInChild(t, lp, out, config, name, env);
          const row = { capture: name, width, height, lights, tree: t === ROOT ? '.' : t, config, repeat: r, profile: result.choice?.colorProfile ?? '', seconds: Number(result.seconds.toFixed(2)), peak_mb: Number(result.maxRssMb.toFixed(1)), bar_mb: Number(bar.toFixed(1)), under_bar: result.maxRssMb <= bar };
          rows.push(row);
          console.log(`${name} ${config} ${row.tree} #${r}: ${row.profile} ${row.peak_mb} MB (bar ${row.bar_mb}) in ${row.seconds} s`);
        }
    await fs.rm(path.join(root, `out-${process.pid}`), { recursive: true, force: true });
  }
  await fs.mkdir(path.dirname(csv), { recursive: true });
  await fs.writeFile(csv, objectsToCsv(rows));
  console.log(`wrote ${path.relative(process.cwd(), csv)}`);
}

main().catch((e: Error) => {
  console.error(`memory-large: ${e.message}`);
  process.exit(1);
});
