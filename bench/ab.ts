/**
 * Alternating A/B runs of encoders against the decode floor (issue 2): for changes too small
 * for a full bench to show on a machine whose speed moves by a third from hour to hour.
 *
 *   npx tsx bench/ab.ts --variant new=. --variant old=/tmp/old [--variant float=.:RTI_PLANES=float]
 *       [--args "--basis ptm --profile srgb"] [--rounds 6] [--lp stack.lp] [--csv file] [--pause S]
 *
 * A variant is NAME=TREE[:VAR=VALUE,…]: a checkout of this repository (this one, or a `git
 * worktree add /tmp/old <commit>` with node_modules linked into it) whose CLI (bin/rti.mjs, as a
 * user runs it) encodes the stack, with those environment variables set. Every round measures
 * the floor (bench/encode-speed.ts's: sharp decoding every image, two in flight) and then each
 * variant once, the variants' order rotated from round to round; the ratio is each encode's
 * wall time over that round's floor. Prints each round, then each variant's median ratio, and
 * writes a CSV (round, variant, floor, seconds, ratio). The stack defaults to the one
 * bench/encode-speed.ts renders (.tmp/speed, 4096² × 60): run that once first.
 *
 * --pause S waits S seconds before the floor and before each encode, so that each starts as
 * a lone encode does: without the memory the run before it has just freed, which the next
 * process gets back quickly (and much faster than memory the machine has not used lately).
 *
 * --stages runs each variant's bench/encode-child.mjs instead of its CLI (the encode in one
 * process, with the malloc tunables the CLI sets for large inputs, and `--args` in its
 * options: --basis, --planes, --profile, …) and adds its CPU seconds and the stages' times
 * to the CSV: `write_s` (writing the plane files), `after_pass_s` (from the end of the pass to
 * the end), for changes that shorten one part of an encode by less than the noise of the whole.
 */
import { spawnSync } from 'node:child_process';
import { existsSync, promises as fs } from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { objectsToCsv, ROOT, sleepSeconds } from './args.ts';
// (the CLI's malloc tunables for large inputs, which encode-child does not set itself)
// @ts-expect-error plain JavaScript module without types
import { TUNABLE } from '../bin/malloc-tunables.mjs';

interface Variant {
  name: string;
  tree: string;
  env: Record<string, string>;
}

interface Row {
  round: number;
  variant: string;
  floor: number;
  seconds: number;
  ratio: number;
  cpu_s?: number;
  write_s?: number;
  after_pass_s?: number;
}


/** What --stages takes from encode-child's JSON line. */
function stageColumns(stdout: string): Pick<Row, 'cpu_s' | 'write_s' | 'after_pass_s'> {
  const r = JSON.parse(stdout.trim().split('\n').pop()!) as { seconds: number; cpuSeconds: number; stages: Record<string, [number, number]> };
  const passEnd = Math.max(r.stages.project?.[1] ?? 0, r.stages.decode?.[1] ?? 0);
  const write = r.stages.write;
  return { cpu_s: r.cpuSeconds, ...(write ? { write_s: write[1] - write[0] } : {}), after_pass_s: r.seconds - passEnd };
}

/** Every value of a repeated `--name value` option. */
function argValues(name: string): string[] {
  const args = process.argv.slice(2);
  return args.flatMap((a, i) => (a === `--${name}` && args[i + 1] !== undefined ? [args[i + 1]] : []));
}

function fail(message: string): never {
  console.error(`bench/ab.ts: ${message}`);
  process.exit(2);
}

/** NAME=TREE[:VAR=VALUE,…] (see the header). */
export function parseVariant(spec: string): Variant {
  const m = /^([A-Za-z0-9_-]+)=([^:]+)(?::(.*))?$/.exec(spec);
  if (!m) fail(`--variant ${spec}: expected NAME=TREE[:VAR=VALUE,…]`);
  const env: Record<string, string> = {};
  for (const pair of (m[3] ?? '').split(',').filter(Boolean)) {
    const eq = pair.indexOf('=');
    if (eq <= 0) fail(`--variant ${spec}: expected VAR=VALUE, got "${pair}"`);
    env[pair.slice(0, eq)] = pair.slice(eq + 1);
  }
  return { name: m[1], tree: path.resolve(m[2]), env };
}

const median = (v: number[]): number => {
  const s = [...v].sort((a, b) => a - b);
  return s.length % 2 ? s[(s.length - 1) / 2] : (s[s.length / 2 - 1] + s[s.length / 2]) / 2;
};

async function main(): Promise<void> {
  const variants = argValues('variant').map(parseVariant);
  if (variants.length === 0) fail('give at least one --variant NAME=TREE');
  for (const v of variants) if (!existsSync(path.join(v.tree, 'bin', 'rti.mjs'))) fail(`--variant ${v.name}: ${v.tree} has no bin/rti.mjs (a checkout of this repository?)`);
  const rounds = Number(argValues('rounds')[0] ?? '6');
  if (!Number.isInteger(rounds) || rounds < 1) fail('--rounds: expected a whole number from 1');
  const lp = path.resolve(argValues('lp')[0] ?? path.join(ROOT, '.tmp', 'speed', 'stack-4096-60-v2', 'dirs.lp'));
  if (!existsSync(lp)) fail(`${lp}: no such stack (npx tsx bench/encode-speed.ts --no-real --bases ptm:sRGB --repeat 1 renders the default one)`);
  const extra = (argValues('args')[0] ?? '--basis ptm --profile srgb').split(/\s+/).filter(Boolean);
  const csv = argValues('csv')[0] ?? path.join(ROOT, 'docs', 'bench', 'ab.csv');
  const pause = Number(argValues('pause')[0] ?? '0');
  const stages = process.argv.includes('--stages');
  if (stages) for (const v of variants) if (!existsSync(path.join(v.tree, 'bench', 'encode-child.mjs'))) fail(`--variant ${v.name}: ${v.tree} has no bench/encode-child.mjs`);
  if (!(pause >= 0)) fail('--pause: expected a number of seconds from 0');
  const out = await fs.mkdtemp(path.join(os.tmpdir(), 'rti-ab-'));
  const rows: Row[] = [];
  try {
    for (let r = 1; r <= rounds; r++) {
      sleepSeconds(pause);
      const floorRun = spawnSync(process.execPath, ['--import', 'tsx', path.join(ROOT, 'bench', 'encode-speed.ts'), '--child', 'floor', '--lp', lp, '--in-flight', '2'], { cwd: ROOT, encoding: 'utf8' });
      if (floorRun.status !== 0) fail(`the floor failed: ${floorRun.stderr}`);
      const floor = (JSON.parse(floorRun.stdout.trim().split('\n').pop()!) as { seconds: number }).seconds;
      const order = variants.map((_, k) => variants[(k + r - 1) % variants.length]);
      const line: string[] = [`round ${r}: floor ${floor.toFixed(2)} s`];
      for (const v of order) {
        sleepSeconds(pause);
        const t = performance.now();
        const run = stages
          ? spawnSync(process.execPath, [path.join(v.tree, 'bench', 'encode-child.mjs'), '--lp', lp, '--output', path.join(out, v.name), ...extra], { cwd: v.tree, encoding: 'utf8', env: { ...process.env, GLIBC_TUNABLES: TUNABLE, ...v.env } })
          : spawnSync(process.execPath, [path.join(v.tree, 'bin', 'rti.mjs'), 'encode', lp, '-o', path.join(out, v.name), '--force', ...extra], { cwd: v.tree, encoding: 'utf8', env: { ...process.env, ...v.env } });
        const seconds = (performance.now() - t) / 1000;
        if (run.status !== 0) fail(`${v.name} failed (exit ${run.status}):\n${run.stderr}`);
        const more = stages ? stageColumns(run.stdout) : {};
        rows.push({ round: r, variant: v.name, floor, seconds, ratio: seconds / floor, ...more });
        line.push(`${v.name} ${seconds.toFixed(2)} s ×${(seconds / floor).toFixed(2)}${more.write_s === undefined ? '' : ` (write ${more.write_s.toFixed(2)} s, after the pass ${more.after_pass_s!.toFixed(2)} s, ${more.cpu_s!.toFixed(1)} CPU s)`}`);
      }
      console.log(line.join('  '));
    }
  } finally {
    await fs.rm(out, { recursive: true, force: true });
  }
  for (const v of variants) {
    const mine = rows.filter((row) => row.variant === v.name);
    const extraMedians = stages ? `; write ${median(mine.map((row) => row.write_s ?? 0)).toFixed(2)} s, after the pass ${median(mine.map((row) => row.after_pass_s ?? 0)).toFixed(2)} s, ${median(mine.map((row) => row.cpu_s ?? 0)).toFixed(1)} CPU s` : '';
    console.log(`${v.name}: median ×${median(mine.map((row) => row.ratio)).toFixed(2)} (×${Math.min(...mine.map((row) => row.ratio)).toFixed(2)}–${Math.max(...mine.map((row) => row.ratio)).toFixed(2)}), ${median(mine.map((row) => row.seconds)).toFixed(2)} s${extraMedians}`);
  }
  await fs.mkdir(path.dirname(csv), { recursive: true });
  await fs.writeFile(csv, objectsToCsv(rows));
  console.log(`wrote ${path.relative(process.cwd(), csv)}`);
}

if (process.argv[1] === import.meta.filename) await main();
