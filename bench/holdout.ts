/**
 * Held-out accuracy of encoder configurations on ../shared/data (realrti: every fifth
 * light held out; synthrti: fit Dome/, score Test/). Prints one line per run.
 * Usage: npx tsx bench/holdout.ts [--basis pca --planes 9 --quality 80 --resolution 12 --profile sRGB] [--items item1,item3] [--synth]
 *        [--file-qualities 90,80]  (per-file JPEG quality, overriding the configs' quality; issue #6)
 *        [--stream]  (ptm/hsh/lptm: stream every stack, as large captures do, instead of holding small ones whole)
 *        [--parallel-from PIXELS]  (images of at least this many pixels are projected on worker threads, as 4.2 MP and larger
 *                                   ones are: with --stream, ptm/hsh/lptm on display values take the JPEG coefficient path)
 *        [--basis-guard]  (let ptm/lptm/hsh fall back to the lower-order basis leave-one-out prefers; default: the basis as asked)
 */
import path from 'node:path';
import { promises as fs } from 'node:fs';
import { encodeStack } from '../encoder/encode.ts';
import { holdOutSplit, loadDataset, scoreDataset, testSet } from '../encoder/evaluate.ts';
import type { BasisName } from '../encoder/options.ts';

const args = process.argv.slice(2);
const get = (name: string, fallback?: string): string | undefined => {
  const i = args.indexOf(`--${name}`);
  return i >= 0 ? args[i + 1] : fallback;
};
const data = path.resolve(import.meta.dirname, '../../shared/data');
const scratch = path.resolve(import.meta.dirname, '../.tmp/holdout');

const configs = (get('configs') ?? `${get('basis', 'pca')}:${get('planes', '')}:${get('quality', '')}:${get('resolution', '')}:${get('profile', 'sRGB')}`).split(',');
const synth = args.includes('--synth');
const items = synth
  ? (await fs.readdir(path.join(data, 'synthrti'))).sort()
  : (get('items') ?? 'item1,item3,item5,item7,item9,item11').split(',');

for (const config of configs) {
  const [basis, planes, quality, resolution, profile] = config.split(':');
  const rows: { psnr: number; ssim: number; bpp: number }[] = [];
  for (const item of items) {
    const lp = synth ? path.join(data, 'synthrti', item, 'Dome', 'dirs.lp') : path.join(data, 'realrti', item, 'dirs.lp');
    const split = synth ? { exclude: [], heldOut: await testSet(path.join(data, 'synthrti', item, 'Test', 'dirs.lp')) } : await holdOutSplit(lp);
    const out = path.join(scratch, `${item}-${config.replace(/:/g, '_')}`);
    const t0 = performance.now();
    const r = await encodeStack({
      input: lp,
      output: out,
      force: true,
      skipMissing: true,
      exclude: split.exclude,
      basis: basis as BasisName | 'auto',
      ...(basis === 'auto' ? { targetPsnr: Number(planes) } : {}),
      planes: planes && basis !== 'auto' ? Number(planes) : undefined,
      quality: quality ? Number(quality) : undefined,
      fileQualities: get('file-qualities')?.split(',').map(Number),
      resolution: resolution ? Number(resolution) : undefined,
      colorProfile: (profile || 'auto') as 'sRGB' | 'RGB' | 'auto',
      sharedScale: !args.includes('--per-plane'),
      mozjpeg: args.includes('--mozjpeg'),
      exactBasis: !args.includes('--basis-guard'),
      ...(args.includes('--stream') ? { streamAboveBytes: 0 } : {}),
      ...(get('parallel-from') ? { parallelFromPixels: Number(get('parallel-from')) } : {}),
    });
    const score = await scoreDataset(await loadDataset(out), split.heldOut, !args.includes('--no-ssim'));
    rows.push({ psnr: score.psnr, ssim: score.ssim, bpp: r.bpp });
    const chosen = r.auto ? ` chose ${r.basis} ${r.planes}p q${r.quality} r${r.resolution ?? '-'} ${r.colorProfile}` : '';
    console.log(`${config} ${item}: psnr ${score.psnr.toFixed(2)} ssim ${score.ssim.toFixed(4)} bpp ${r.bpp.toFixed(3)} bytes ${r.bytes} fit ${r.fitPsnr.toFixed(2)}${r.looPsnr ? ` loo ${r.looPsnr.toFixed(2)}` : ''}${r.estimatedPsnr !== undefined ? ` est ${r.estimatedPsnr.toFixed(2)}` : ''}${chosen} ${((performance.now() - t0) / 1000).toFixed(1)}s`);
  }
  const mean = (k: 'psnr' | 'ssim' | 'bpp'): number => rows.reduce((s, r) => s + r[k], 0) / rows.length;
  console.log(`== ${config}: mean psnr ${mean('psnr').toFixed(2)} ssim ${mean('ssim').toFixed(4)} bpp ${mean('bpp').toFixed(3)}`);
}
