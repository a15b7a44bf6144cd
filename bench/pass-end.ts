/**
 * What runs after the single pass of a ptm/hsh encode on a large stack, timed piece by
 * piece against another checkout in the same run (issue 2, docs/encode-speed.md stop 28):
 *
 *   npx tsx bench/pass-end.ts --old /tmp/old [--rounds 3] [--csv docs/bench/pass-end.csv]
 *
 * `--old` is a `git worktree add /tmp/old <commit>` with node_modules linked into it. The
 * pieces, each in a fresh process per checkout (its first call is what an encode pays,
 * then the median of three more), the checkouts alternating from round to round:
 * - `guard hsh 27`, `guard ptm 18`: the basis guard's fit (encoder/fits.ts termFitWithNote)
 *   on samples of the shape an encode at 4096² × 60 lights gathers (12 tiles of 48², 20 000
 *   random pixels), a Lambertian scene with albedo and noise under 60 lights (core/lights.ts
 *   domeLights, down to 10°);
 * - `ranges 14 planes`: quantileRange of 14 planes of 1 M strided values (what one of the
 *   two JPEG workers takes after an hsh 27 pass);
 * - `estimate fold sRGB`, `estimate fold RGB`: the colour-profile estimate's fold of hsh 27
 *   (encoder/estimate.ts estimateFold) on those samples, display then linear values.
 * Writes round, tree, piece, first_ms, warm_ms to the CSV and prints each piece's medians
 * and the ratio of this checkout's to the other's.
 */
import { spawnSync } from 'node:child_process';
import { promises as fs } from 'node:fs';
import path from 'node:path';
import { argValue, objectsToCsv, ROOT } from './args.ts';
import { domeLights, type Vec3 } from '../core/lights.ts';

const PIECES = ['guard hsh 27', 'guard ptm 18', 'ranges 14 planes', 'estimate fold sRGB', 'estimate fold RGB'] as const;
type Piece = (typeof PIECES)[number];

interface Row {
  round: number;
  tree: string;
  piece: Piece;
  first_ms: number;
  warm_ms: number;
}

const median = (v: number[]): number => [...v].sort((a, b) => a - b)[Math.floor((v.length - 1) / 2)];


/** Display values (N × 3S, 0…1) of a Lambertian scene with albedo and a little noise. */
function scene(lights: readonly Vec3[], pixels: number): Float32Array {
  let seed = 1;
  const random = (): number => (seed = (seed * 1103515245 + 12345) >>> 0) / 2 ** 32;
  const columns = 3 * pixels;
  const y = new Float32Array(lights.length * columns);
  for (let p = 0; p < pixels; p++) {
    const nx = random() - 0.5;
    const ny = random() - 0.5;
    const len = Math.hypot(nx, ny, 1);
    const albedo = [random(), random(), random()];
    for (let i = 0; i < lights.length; i++) {
      const d = Math.max(0, (lights[i][0] * nx + lights[i][1] * ny + lights[i][2]) / len);
      for (let c = 0; c < 3; c++) y[i * columns + 3 * p + c] = Math.min(1, albedo[c] * d + 0.01 * random());
    }
  }
  return y;
}

/** In a child: the piece from the checkout at `tree`, its first call and the median of three more (ms). */
async function child(tree: string, piece: Piece): Promise<void> {
  const from = (file: string) => import(path.join(tree, file));
  const lights = domeLights(60, 10);
  const { encoderSample, estimateInput, estimateFold, candidateFamily, PROFILE_TILES, TERM_SAMPLE_PIXELS, ESTIMATE_RANDOM_PIXELS, DEFAULT_FOLDS } = await from('encoder/estimate.ts');
  const { layout, sample } = encoderSample(4096, 4096, PROFILE_TILES, TERM_SAMPLE_PIXELS);
  const samples = sample.length;
  let run: () => Promise<unknown> | unknown;
  if (piece.startsWith('guard')) {
    const { termFitWithNote } = await from('encoder/fits.ts');
    const y = scene(lights, samples);
    const [basis, planes] = piece === 'guard hsh 27' ? ['hsh', 27] : ['ptm', 18];
    run = () => termFitWithNote(basis, planes, lights, { y, columns: 3 * samples }, () => undefined);
  } else if (piece.startsWith('ranges')) {
    const { quantileRange } = await from('core/quantize.ts');
    const count = 1 << 20;
    const planes = Array.from({ length: 14 }, (_, k) => Float32Array.from({ length: count }, (_, i) => Math.sin(i * 0.001 + k) * 3 + ((i * 7919) % 1000) / 1000));
    run = () => planes.map((p) => quantileRange(p, undefined, count));
  } else {
    const input = estimateInput(lights, scene(lights, samples), samples, layout, ESTIMATE_RANDOM_PIXELS, DEFAULT_FOLDS, true);
    const family = candidateFamily({ basis: 'hsh', planes: 27, quality: 80, resolution: 16, colorProfile: piece === 'estimate fold RGB' ? 'RGB' : 'sRGB' });
    run = () => estimateFold(input, family, 4);
  }
  const timed = async (): Promise<number> => {
    const t = performance.now();
    await run();
    return performance.now() - t;
  };
  const first = await timed();
  const warm = [await timed(), await timed(), await timed()];
  console.log(JSON.stringify({ first, warm: median(warm) }));
}

async function main(): Promise<void> {
  const old = argValue('old', '');
  if (!old) throw new Error('--old DIR: the checkout to compare with (git worktree add /tmp/old <commit>)');
  const rounds = Number(argValue('rounds', '3'));
  const csv = argValue('csv', path.join(ROOT, 'docs/bench/pass-end.csv'));
  const trees = { now: ROOT, old: path.resolve(old) };
  const rows: Row[] = [];
  for (let round = 1; round <= rounds; round++) {
    const order = round % 2 ? (['old', 'now'] as const) : (['now', 'old'] as const);
    for (const piece of PIECES)
      for (const tree of order) {
        const r = spawnSync(process.execPath, ['--import', 'tsx', import.meta.filename, '--child', piece, '--tree', trees[tree]], { cwd: ROOT, encoding: 'utf8' });
        const line = r.stdout.trim().split('\n').pop() ?? '';
        if (r.status !== 0 || !line.startsWith('{')) throw new Error(`${piece} in ${trees[tree]} failed: ${r.stderr.trim().split('\n').slice(-3).join(' ')}`);
        const { first, warm } = JSON.parse(line) as { first: number; warm: number };
        rows.push({ round, tree, piece, first_ms: Number(first.toFixed(1)), warm_ms: Number(warm.toFixed(1)) });
        console.log(`round ${round} ${tree} ${piece}: first ${first.toFixed(0)} ms, warm ${warm.toFixed(0)} ms`);
      }
  }
  for (const piece of PIECES) {
    const of = (tree: string, key: 'first_ms' | 'warm_ms') => median(rows.filter((r) => r.piece === piece && r.tree === tree).map((r) => r[key]));
    console.log(`${piece}: first ${of('old', 'first_ms')} → ${of('now', 'first_ms')} ms (×${(of('now', 'first_ms') / of('old', 'first_ms')).toFixed(2)}), warm ${of('old', 'warm_ms')} → ${of('now', 'warm_ms')} ms (×${(of('now', 'warm_ms') / of('old', 'warm_ms')).toFixed(2)})`);
  }
  await fs.writeFile(csv, objectsToCsv(rows));
  console.log(`wrote ${path.relative(ROOT, csv)}`);
}

const piece = argValue('child', '');
if (piece) await child(argValue('tree', ROOT), piece as Piece);
else await main();
