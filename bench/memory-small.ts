/**
 * Peak memory of small captures with many lights against issue #2's memory bar (1.3 × the
 * decoded stack + 300 MB), where the process's fixed costs, the sample matrix (1.05 MB a
 * light) and the colour-profile estimate weigh more than the stack. Renders synthetic
 * captures (encoder/sample.ts writeSampleCapture, 8-bit JPEG) into .tmp/memory-small, then
 * encodes each in a fresh process (bench/encode-child.mjs, as the CLI runs it: `auto:T` with
 * glibc kept to two arenas, arenaEnv, as bin/rti.mjs's child has it, whose waiting parent holds
 * 44 MB besides; `--plain-malloc` without it) with the default options, or the bases given (`auto:T`: `--basis auto --target-psnr T`), `--repeat` times; `--tree DIR` times another checkout's
 * encoder on the same captures (a `git worktree add` with node_modules linked), alternating.
 * The real captures' peaks are in bench/encode-speed.ts's CSV. Writes a CSV (capture, width,
 * height, lights, tree, config, repeat, seconds, peak_mb, bar_mb, under_bar).
 *
 *   npx tsx bench/memory-small.ts [--repeat 2] [--configs default,hsh:27,ptm:18,auto:33] [--tree /tmp/old] [--csv file] [--plain-malloc]
 *       [--captures 200x150x40,600x450x60]   (width x height x lights; these five by default)
 */
import { existsSync, promises as fs } from 'node:fs';
import path from 'node:path';
import { writeSampleCapture } from '../encoder/sample.ts';
import { argValue, encodeInChild, objectsToCsv, ROOT } from './args.ts';
// @ts-expect-error plain JavaScript module without types
import { arenaEnv } from '../bin/malloc-tunables.mjs';

/** Width, height, lights: domes of 60–150 lights on images of 0.03–0.27 megapixels. */
const CAPTURES: [number, number, number][] = [
  [200, 150, 40],
  [600, 450, 60],
  [400, 300, 90],
  [600, 450, 120],
  [200, 150, 150],
];

function parseCapture(text: string): [number, number, number] {
  const parts = text.split('x').map(Number);
  if (parts.length !== 3 || !parts.every((n) => Number.isInteger(n) && n > 0)) throw new Error(`--captures: "${text}" is not WIDTHxHEIGHTxLIGHTS (three positive integers)`);
  return parts as [number, number, number];
}

async function main(): Promise<void> {
  const repeat = Number(argValue('repeat', '2'));
  const configs = argValue('configs', 'default').split(',');
  const csv = argValue('csv', path.join(ROOT, 'docs', 'bench', 'memory-small.csv'));
  const tree = argValue('tree', '');
  const listed = argValue('captures', '');
  const captures = listed ? listed.split(',').map(parseCapture) : CAPTURES;
  if (tree && !existsSync(path.join(tree, 'bench', 'encode-child.mjs'))) throw new Error(`--tree ${tree}: no bench/encode-child.mjs there`);
  const trees = [ROOT, ...(tree ? [path.resolve(tree)] : [])];
  const plain = process.argv.includes('--plain-malloc');
  const envFor = (config: string): NodeJS.ProcessEnv => (!plain && config.startsWith('auto') ? ((arenaEnv() as NodeJS.ProcessEnv | undefined) ?? process.env) : process.env);
  const root = path.join(ROOT, '.tmp', 'memory-small');
  const rows: Record<string, string | number | boolean>[] = [];
  for (const [width, height, lights] of captures) {
    const name = `${width}x${height}x${lights}`;
    const dir = path.join(root, name);
    if (!existsSync(path.join(dir, 'dirs.lp'))) await writeSampleCapture(dir, { width, height, lights, format: 'jpg' });
    const bar = (1.3 * width * height * 3 * lights + 300e6) / 1e6;
    for (const config of configs)
      for (let r = 1; r <= repeat; r++)
        for (const t of r % 2 ? trees : [...trees].reverse()) {
          const out = path.join(root, `out-${process.pid}`);
          const result = encodeInChild(t, path.join(dir, 'dirs.lp'), out, config, name, envFor(config));
          const row = { capture: name, width, height, lights, tree: t === ROOT ? '.' : t, config, repeat: r, seconds: Number(result.seconds.toFixed(2)), peak_mb: Number(result.maxRssMb.toFixed(1)), bar_mb: Number(bar.toFixed(1)), under_bar: result.maxRssMb <= bar };
          rows.push(row);
          console.log(`${name} ${config} ${row.tree} #${r}: ${row.peak_mb} MB (bar ${row.bar_mb}) in ${row.seconds} s`);
        }
  }
  await fs.mkdir(path.dirname(csv), { recursive: true });
  await fs.writeFile(csv, objectsToCsv(rows));
  console.log(`wrote ${path.relative(process.cwd(), csv)}`);
}

main().catch((e: Error) => {
  console.error(`memory-small: ${e.message}`);
  process.exit(1);
});
