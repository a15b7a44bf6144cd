/**
 * Encode speed against the decode floor (issue 2).
 *
 *   npx tsx bench/encode-speed.ts [--size 4096] [--lights 60] [--repeat 2] [--bases ptm:sRGB,hsh:sRGB,pca,ptm,hsh,hsh48]
 *       [--no-real] [--no-synthetic] [--variants grey,tiff] [--csv file] [--encoder module] [--warm-gb N]
 *
 * `--variants`: the synthetic stack also as greyscale JPEG files (q90) and as uncompressed TIFF
 * files (made from it once, into .tmp/speed), each measured as its own dataset
 * (synthetic-4096-grey, synthetic-4096-tiff) against its own floor.
 *
 * A config is basis[planes][:colour profile] (hsh48: 48 planes; without a number ptm 18, hsh 27,
 * pca 9); without a profile the encoder's default. --encoder
 * times another module exporting encodeStack (e.g. a patched copy); by default each encode
 * runs in plain Node from the encoder's bundle, as the CLI does (bench/encode-child.mjs).
 *
 *   npx tsx bench/encode-speed.ts --compare-malloc [--size 4096] [--lights 60] [--repeat 3] [--csv file]
 *
 * alternates ptm, hsh 27 and the default encode with and without the CLI's malloc tunable, and
 * the floor both ways (docs/bench/malloc.csv by default).
 *
 *   npx tsx bench/encode-speed.ts --auto 33 [--size 4096] [--lights 60] [--repeat 3] [--csv file]
 *
 * times `--basis auto --target-psnr 33` on the synthetic stack against a fixed encode of
 * the configuration auto chose (the same basis, planes, qualities, grid and profile) and
 * the default encode, in alternating order over the rounds (issue 6: auto at most 1.5× a
 * single fixed encode); docs/bench/auto-speed.csv by default.
 *
 * The floor is the time to decode every image of the stack with sharp to raw RGB and
 * nothing else, two decodes in flight (both cores); the single-stream floor (one at a
 * time) is reported beside it. Every measurement runs in a fresh child process, so its
 * peak resident set (process.resourceUsage().maxRSS, which includes Node and worker
 * threads) is its own; within one repeat the floor and the encodes run back to back, so
 * their ratio is measured under the same machine load.
 *
 * Encodes run in the environment the CLI gives them (bin/malloc-tunables.mjs: glibc's malloc
 * on transparent huge pages for large inputs; RTI_MALLOC=default turns it off). Where that is
 * set, the floor is measured twice: as defined (plain sharp, `floor2`, `ratio`) and in the same
 * environment as the encode (`floorTuned`, `ratioTuned`), which gains from it as well.
 *
 * --warm-gb N touches N GB of memory in a child process right before every measurement (floor or
 * encode), for machines that hand freed memory back to their host: there a page's next first touch
 * is slow (about 2.6 s per GB on the stop 18 machine), which the floor, holding two images, hardly
 * meets and an encode holding 3–4 GB does (docs/encode-speed.md, stop 18). Off by default: the
 * issue's bar is measured on the machine as it is.
 *
 * The synthetic stack (cached under .tmp/speed/) is the core synthetic scene rendered by
 * writeSampleCapture at 1024² (PNG), tiled to the requested size and written as camera-like
 * JPEGs (quality 90, 4:2:0 like the real captures) with a fixed surface texture and sensor
 * noise added (see addTexture).
 */
import { spawnSync } from 'node:child_process';
import { existsSync, promises as fs } from 'node:fs';
import path from 'node:path';
import sharp from 'sharp';
import { writeSampleCapture } from '../encoder/sample.ts';
import { argValue, objectsToCsv, REALRTI, ROOT, touchMemoryInChild } from './args.ts';
import { choiceId } from './grid.ts';
import type { BasisName } from '../encoder/options.ts';
// @ts-expect-error plain JavaScript module without types
import { encodeEnv, tunedEnv } from '../bin/malloc-tunables.mjs';

const TMP = path.join(ROOT, '.tmp', 'speed');
const TILE = 1024;

interface ChildResult {
  seconds: number;
  /** CPU seconds of the whole process (all threads) over the measurement: robust to other load on the machine. */
  cpuSeconds: number;
  maxRssMb: number;
  /** Stage → [first, last] progress event, seconds from the start. */
  stages?: Record<string, [number, number]>;
  /** What the encode wrote (to repeat an auto choice as a fixed encode). */
  choice?: Choice;
}

interface Choice {
  basis: BasisName;
  planes: number;
  quality: number;
  fileQualities?: number[];
  resolution?: number;
  colorProfile: 'sRGB' | 'RGB';
}

/** Child arguments that encode exactly `c`. */
function choiceArgs(c: Choice): string[] {
  return [
    '--basis',
    c.basis,
    '--planes',
    String(c.planes),
    '--quality',
    String(c.quality),
    '--profile',
    c.colorProfile,
    ...(c.fileQualities ? ['--file-qualities', c.fileQualities.join(',')] : []),
    ...(c.resolution ? ['--resolution', String(c.resolution)] : []),
  ];
}

interface Row {
  dataset: string;
  width: number;
  height: number;
  lights: number;
  repeat: number;
  basis: string;
  planes: number;
  floor2: number;
  floor1: number;
  seconds: number;
  ratio: number;
  /** GLIBC_TUNABLES the encode ran with ('' for none) */
  tunables: string;
  floorTuned: number | '';
  ratioTuned: number | '';
  floorCpu: number;
  cpu: number;
  cpuRatio: number;
  peakMb: number;
  stackMb: number;
  memoryRatio: number;
  memoryBarMb: number;
  stages: string;
}

/** The stack at `lp` as greyscale JPEG files (q90) or uncompressed TIFF files, made once beside it. */
async function variantStack(lp: string, kind: 'grey' | 'tiff'): Promise<string> {
  const dir = `${path.dirname(lp)}-${kind}`;
  const out = path.join(dir, 'dirs.lp');
  if (existsSync(path.join(dir, 'complete'))) return out;
  console.log(`converting ${path.relative(ROOT, path.dirname(lp))} to ${kind === 'grey' ? 'greyscale JPEG files' : 'TIFF files'}…`);
  await fs.mkdir(dir, { recursive: true });
  const rows = (await fs.readFile(lp, 'utf8')).trim().split('\n');
  const lines = [rows[0]];
  for (const row of rows.slice(1)) {
    const [name, ...rest] = row.split(/\s+/);
    const image = sharp(path.join(path.dirname(lp), name));
    const file = kind === 'grey' ? name : name.replace(/\.jpg$/, '.tif');
    await (kind === 'grey' ? image.toColourspace('b-w').jpeg({ quality: 90 }) : image.tiff({ compression: 'none' })).toFile(path.join(dir, file));
    lines.push([file, ...rest].join(' '));
  }
  await fs.writeFile(out, lines.join('\n') + '\n');
  await fs.writeFile(path.join(dir, 'complete'), '');
  return out;
}

/** Render (once) the synthetic stack of `size`² under `lights` lights; returns its .lp. */
async function ensureStack(size: number, lights: number): Promise<string> {
  const dir = path.join(TMP, `stack-${size}-${lights}-v2`);
  const lp = path.join(dir, 'dirs.lp');
  if (existsSync(path.join(dir, 'complete'))) return lp;
  const tileDir = path.join(TMP, `tile-${Math.min(size, TILE)}-${lights}`);
  if (!existsSync(path.join(tileDir, 'complete'))) {
    console.log(`rendering the ${Math.min(size, TILE)}² synthetic scene under ${lights} lights…`);
    await writeSampleCapture(tileDir, { width: Math.min(size, TILE), height: Math.min(size, TILE), lights, format: 'png', seed: 3 });
    await fs.writeFile(path.join(tileDir, 'complete'), '');
  }
  console.log(`tiling to ${size}² JPEGs (q90)…`);
  await fs.mkdir(dir, { recursive: true });
  const rows = (await fs.readFile(path.join(tileDir, 'dirs.lp'), 'utf8')).trim().split('\n');
  const out = [rows[0]];
  for (const row of rows.slice(1)) {
    const [name, ...rest] = row.split(/\s+/);
    const { data, info } = await sharp(path.join(tileDir, name)).raw().toBuffer({ resolveWithObject: true });
    const big = Buffer.alloc(size * size * 3);
    for (let y = 0; y < size; y++) {
      const src = (y % info.height) * info.width * 3;
      for (let x = 0; x < size; x += info.width) {
        const w = Math.min(info.width, size - x);
        data.copy(big, (y * size + x) * 3, src, src + w * 3);
      }
    }
    addTexture(big, size, Number(name.replace(/\D/g, '')));
    const jpg = name.replace(/\.png$/, '.jpg');
    await sharp(big, { raw: { width: size, height: size, channels: 3 } }).jpeg({ quality: 90 }).toFile(path.join(dir, jpg));
    out.push([jpg, ...rest].join(' '));
  }
  await fs.writeFile(lp, out.join('\n') + '\n');
  // (on disk before anything is timed: the kernel writing them back would slow the first measurements)
  await Promise.all(
    (await fs.readdir(dir)).map(async (f) => {
      const h = await fs.open(path.join(dir, f), 'r+');
      await h.sync().finally(() => h.close());
    }),
  );
  await fs.writeFile(path.join(dir, 'complete'), '');
  return lp;
}

/**
 * Give the tiled renders a camera photo's entropy: a fixed fine surface texture
 * (±5 %, the same under every light, so it is relightable detail) and sensor noise
 * (about ±2 levels, new in every image). Without them the smooth synthetic scene
 * compresses to 0.7 bit/pixel, below every real capture (0.75–2.8), and decodes
 * faster than a photograph would.
 */
function addTexture(rgb: Buffer, size: number, image: number): void {
  let noise = (image + 1) * 0x9e3779b1;
  for (let p = 0; p < size * size; p++) {
    let h = Math.imul(p ^ (p >>> 13), 0x85ebca6b);
    h = Math.imul(h ^ (h >>> 16), 0xc2b2ae35);
    const texture = 1 + 0.05 * (((h >>> 8) & 0xffff) / 32768 - 1);
    for (let c = 0; c < 3; c++) {
      noise = Math.imul(noise ^ (noise >>> 15), 0x2c1b3c6d) + 0x6d2b79f5;
      const sensor = ((noise >>> 24) & 3) - 1.5;
      const v = rgb[3 * p + c] * texture + sensor;
      rgb[3 * p + c] = v < 0 ? 0 : v > 255 ? 255 : Math.round(v);
    }
  }
}

/** Run one measurement in a fresh Node process (an encode in plain Node from the encoder's bundle, as the CLI runs: bench/encode-child.mjs). */
function runChild(kind: 'floor' | 'encode', args: string[], env?: NodeJS.ProcessEnv): ChildResult {
  warmMemory();
  const command = kind === 'encode' ? [path.join(ROOT, 'bench', 'encode-child.mjs'), ...args] : ['--import', 'tsx', import.meta.filename, '--child', kind, ...args];
  const r = spawnSync(process.execPath, command, { cwd: ROOT, encoding: 'utf8', maxBuffer: 1 << 24, env: env ?? process.env });
  if (r.status !== 0) throw new Error(`child ${args.join(' ')} failed (${r.status}):\n${r.stderr}`);
  const line = r.stdout.trim().split('\n').pop()!;
  return JSON.parse(line) as ChildResult;
}

/** With --warm-gb N: touch N GB (1 GiB arrays, a byte every 4 KiB) in a child process, then free it. */
function warmMemory(): void {
  const gb = Number(argValue('warm-gb', '0'));
  if (!(gb > 0)) return;
  touchMemoryInChild(Math.ceil(gb) * 1024);
}

/** The decode floor, in a child process: every image decoded with sharp to raw RGB, `--in-flight` at a time. */
async function childMain(): Promise<void> {
  const cpuBefore = (process.cpuUsage().user + process.cpuUsage().system) / 1e6;
  const kind = argValue('child', '');
  if (kind !== 'floor') throw new Error(`unknown child ${kind}`);
  const lp = argValue('lp', '');
  const inFlight = Number(argValue('in-flight', '2'));
  const folder = path.dirname(lp);
  const files = (await fs.readFile(lp, 'utf8')).trim().split('\n').slice(1).map((r) => path.join(folder, r.split(/\s+/)[0]));
  const t = performance.now();
  let next = 0;
  const work = async (): Promise<void> => {
    while (next < files.length) await sharp(files[next++]).raw().toBuffer();
  };
  await Promise.all(Array.from({ length: inFlight }, work));
  const seconds = (performance.now() - t) / 1000;
  const u = process.resourceUsage();
  console.log(JSON.stringify({ seconds, cpuSeconds: (u.userCPUTime + u.systemCPUTime) / 1e6 - cpuBefore, maxRssMb: (u.maxRSS * 1024) / 1e6 }));
}

/** "decode 0.10-5.20; fit …": first and last progress event of each stage, seconds from the start of the encode. */
function formatStages(stages: Record<string, [number, number]> | undefined): string {
  if (!stages) return '';
  return Object.entries(stages)
    .map(([k, [a, b]]) => `${k} ${a.toFixed(2)}-${b.toFixed(2)}`)
    .join('; ');
}

const BASES: Record<string, number> = { ptm: 18, lptm: 9, hsh: 27, pca: 9 };

async function measureDataset(name: string, lp: string, bases: string[], repeats: number, rows: Row[]): Promise<void> {
  const meta = await sharp(path.join(path.dirname(lp), (await fs.readFile(lp, 'utf8')).trim().split('\n')[1].split(/\s+/)[0])).metadata();
  const lights = Number((await fs.readFile(lp, 'utf8')).trim().split('\n')[0]);
  const stackMb = (lights * meta.width! * meta.height! * 3) / 1e6;
  const tuned: NodeJS.ProcessEnv | undefined = encodeEnv([lp]);
  for (let repeat = 1; repeat <= repeats; repeat++) {
    const floorRun = runChild('floor', ['--lp', lp, '--in-flight', '2']);
    const floor2 = floorRun.seconds;
    const floor1 = runChild('floor', ['--lp', lp, '--in-flight', '1']).seconds;
    const tunedBefore = tuned ? runChild('floor', ['--lp', lp, '--in-flight', '2'], tuned).seconds : 0;
    for (const config of bases) {
      // (basis[planes][:profile]: hsh48 for 48 planes; without a number, BASES' count)
      const [spec, profile] = config.split(':');
      const [, basis, count] = /^([a-z]+)(\d*)$/.exec(spec) ?? [spec, spec, ''];
      const planes = count ? Number(count) : BASES[basis];
      const extra = [...(profile ? ['--profile', profile] : []), ...(argValue('encoder', '') ? ['--encoder', argValue('encoder', '')] : [])];
      const r = runChild('encode', ['--lp', lp, '--basis', basis, '--planes', String(planes), '--output', path.join(TMP, `out-${name}-${basis}`), ...extra], tuned);
      // the floor again right after, so a change of load shows up in the ratio's spread
      const afterRun = runChild('floor', ['--lp', lp, '--in-flight', '2']);
      const floor = Math.min(floor2, afterRun.seconds);
      const floorTuned = tuned ? Math.min(tunedBefore, runChild('floor', ['--lp', lp, '--in-flight', '2'], tuned).seconds) : 0;
      const floorCpu = Math.min(floorRun.cpuSeconds, afterRun.cpuSeconds);
      const row: Row = {
        dataset: name,
        width: meta.width!,
        height: meta.height!,
        lights,
        repeat,
        basis: config,
        planes,
        floor2: floor,
        floor1,
        seconds: r.seconds,
        ratio: r.seconds / floor,
        tunables: tuned?.GLIBC_TUNABLES ?? '',
        floorTuned: tuned ? floorTuned : '',
        ratioTuned: tuned ? r.seconds / floorTuned : '',
        floorCpu,
        cpu: r.cpuSeconds,
        cpuRatio: r.cpuSeconds / floorCpu,
        peakMb: r.maxRssMb,
        stackMb,
        memoryRatio: (r.maxRssMb) / stackMb,
        memoryBarMb: 1.3 * stackMb + 300,
        stages: formatStages(r.stages),
      };
      rows.push(row);
      console.log(
        `${name.padEnd(14)} ${config.padEnd(9)} r${repeat}  floor ${floor.toFixed(2)} s (1-stream ${floor1.toFixed(2)})  encode ${r.seconds.toFixed(2)} s  ×${row.ratio.toFixed(2)}${tuned ? ` (×${(row.ratioTuned as number).toFixed(2)} against a floor of ${floorTuned.toFixed(2)} s with ${tuned.GLIBC_TUNABLES})` : ''}  cpu ${r.cpuSeconds.toFixed(1)}/${floorCpu.toFixed(1)} s ×${row.cpuRatio.toFixed(2)}  peak ${row.peakMb.toFixed(0)} MB (${row.memoryRatio.toFixed(2)}× stack, bar ${row.memoryBarMb.toFixed(0)})  ${row.stages}`,
      );
    }
  }
}

interface AutoRow {
  dataset: string;
  round: number;
  target: number;
  order: string;
  choice: string;
  auto_s: number;
  fixed_s: number;
  default_s: number;
  auto_over_fixed: number;
  auto_over_default: number;
  auto_cpu_s: number;
  fixed_cpu_s: number;
  auto_peak_mb: number;
  auto_stages: string;
}

/**
 * --basis auto against a fixed encode of its choice and the default encode, in turn, in
 * fresh processes, after one unrecorded default encode (a warm-up): round 1 runs auto first
 * (to learn the choice), later rounds alternate which of auto and the fixed encode goes first.
 */
async function measureAuto(name: string, lp: string, target: number, rounds: number): Promise<AutoRow[]> {
  const rows: AutoRow[] = [];
  const out = (k: string): string => path.join(TMP, `out-${name}-${k}`);
  let choice: Choice | undefined;
  const tuned: NodeJS.ProcessEnv | undefined = encodeEnv([lp]);
  // one default encode first, not recorded: the first process to read the stack after it
  // was written (or after other work) paid for it in every earlier run (round 1's decode
  // took 6.2 s against 4.1–4.4 in the later rounds, and 12 CPU s more)
  runChild('encode', ['--lp', lp, '--default', '1', '--output', out('warm-up')], tuned);
  for (let round = 1; round <= rounds; round++) {
    const autoFirst = round % 2 === 1;
    const runAuto = (): ChildResult => runChild('encode', ['--lp', lp, '--target-psnr', String(target), '--output', out('auto')], tuned);
    let auto: ChildResult;
    let fixed: ChildResult;
    if (autoFirst || !choice) {
      auto = runAuto();
      choice ??= auto.choice!;
      fixed = runChild('encode', ['--lp', lp, ...choiceArgs(choice), '--output', out('fixed')], tuned);
    } else {
      fixed = runChild('encode', ['--lp', lp, ...choiceArgs(choice), '--output', out('fixed')], tuned);
      auto = runAuto();
    }
    if (choiceId(auto.choice!) !== choiceId(choice)) console.log(`round ${round}: auto chose ${choiceId(auto.choice!)}, round 1 ${choiceId(choice)}`);
    const def = runChild('encode', ['--lp', lp, '--default', '1', '--output', out('default')], tuned);
    const row: AutoRow = {
      dataset: name,
      round,
      target,
      order: autoFirst ? 'auto, fixed, default' : 'fixed, auto, default',
      choice: choiceId(auto.choice!),
      auto_s: auto.seconds,
      fixed_s: fixed.seconds,
      default_s: def.seconds,
      auto_over_fixed: auto.seconds / fixed.seconds,
      auto_over_default: auto.seconds / def.seconds,
      auto_cpu_s: auto.cpuSeconds,
      fixed_cpu_s: fixed.cpuSeconds,
      auto_peak_mb: auto.maxRssMb,
      auto_stages: formatStages(auto.stages),
    };
    rows.push(row);
    console.log(
      `${name} round ${round} (${row.order}): auto ${row.auto_s.toFixed(1)} s (${row.choice}), fixed ${row.fixed_s.toFixed(1)} s, default ${row.default_s.toFixed(1)} s: auto ÷ fixed ${row.auto_over_fixed.toFixed(2)}, ÷ default ${row.auto_over_default.toFixed(2)}; cpu ${row.auto_cpu_s.toFixed(1)}/${row.fixed_cpu_s.toFixed(1)} s; peak ${row.auto_peak_mb.toFixed(0)} MB  ${row.auto_stages}`,
    );
  }
  return rows;
}

/**
 * The encoder with and without the CLI's malloc tunable (bin/malloc-tunables.mjs), alternating
 * in fresh processes on one stack, and the floor both ways after each round.
 */
async function measureMalloc(name: string, lp: string, rounds: number): Promise<Record<string, string | number>[]> {
  const tuned = tunedEnv({ ...process.env, RTI_MALLOC: '', GLIBC_TUNABLES: '' }) as NodeJS.ProcessEnv | undefined;
  if (!tuned) throw new Error('the malloc tunable applies on Linux only');
  const plain = { ...process.env, GLIBC_TUNABLES: '' };
  const rows: Record<string, string | number>[] = [];
  const configs: [string, string[]][] = [
    ['ptm', ['--basis', 'ptm']],
    ['hsh', ['--basis', 'hsh', '--planes', '27']],
    ['default (pca)', ['--default', '1']],
  ];
  for (let round = 1; round <= rounds; round++) {
    // which goes first alternates with the round
    const order: [string, NodeJS.ProcessEnv][] = round % 2 ? [['default', plain], ['hugetlb', tuned]] : [['hugetlb', tuned], ['default', plain]];
    for (const [config, args] of configs) {
      for (const [malloc, env] of order) {
        const r = runChild('encode', ['--lp', lp, ...args, '--output', path.join(TMP, `out-${name}-malloc`)], env);
        rows.push({ dataset: name, round, config, malloc, seconds: r.seconds, cpuSeconds: r.cpuSeconds, peakMb: r.maxRssMb });
        console.log(`${name} round ${round} ${config.padEnd(13)} ${malloc.padEnd(8)} ${r.seconds.toFixed(2)} s  cpu ${r.cpuSeconds.toFixed(1)} s  peak ${r.maxRssMb.toFixed(0)} MB`);
      }
    }
    for (const [malloc, env] of order) {
      const r = runChild('floor', ['--lp', lp, '--in-flight', '2'], env);
      rows.push({ dataset: name, round, config: 'floor', malloc, seconds: r.seconds, cpuSeconds: r.cpuSeconds, peakMb: r.maxRssMb });
      console.log(`${name} round ${round} ${'floor'.padEnd(13)} ${malloc.padEnd(8)} ${r.seconds.toFixed(2)} s  cpu ${r.cpuSeconds.toFixed(1)} s`);
    }
  }
  return rows;
}

async function main(): Promise<void> {
  const size = Number(argValue('size', '4096'));
  const lights = Number(argValue('lights', '60'));
  const repeats = Number(argValue('repeat', '2'));
  // basis[:colour profile]; without a profile the encoder's default ("auto")
  const bases = argValue('bases', 'ptm:sRGB,hsh:sRGB,pca,ptm,hsh,hsh48').split(',');
  if (process.argv.includes('--compare-malloc')) {
    const csv = argValue('csv', path.join(ROOT, 'docs/bench/malloc.csv'));
    const rows = await measureMalloc(`synthetic-${size}`, await ensureStack(size, lights), Number(argValue('repeat', '3')));
    await fs.mkdir(path.dirname(csv), { recursive: true });
    await fs.writeFile(csv, objectsToCsv(rows));
    for (const config of [...new Set(rows.map((r) => r.config))]) {
      const of = (m: string): string => rows.filter((r) => r.config === config && r.malloc === m).map((r) => (r.seconds as number).toFixed(2)).join(', ');
      console.log(`${String(config).padEnd(13)} default malloc ${of('default')} s; hugetlb ${of('hugetlb')} s`);
    }
    console.log(`wrote ${path.relative(ROOT, csv)}`);
    return;
  }
  const autoTarget = Number(argValue('auto', '0'));
  if (autoTarget) {
    const csv = argValue('csv', path.join(ROOT, 'docs/bench/auto-speed.csv'));
    const rows = await measureAuto(`synthetic-${size}`, await ensureStack(size, lights), autoTarget, Number(argValue('repeat', '3')));
    await fs.mkdir(path.dirname(csv), { recursive: true });
    await fs.writeFile(csv, objectsToCsv(rows));
    const ratios = rows.map((r) => r.auto_over_fixed);
    console.log(`\nwrote ${path.relative(ROOT, csv)}; auto ÷ fixed encode of its choice: ${ratios.map((v) => v.toFixed(2)).join(', ')} (${ratios.filter((v) => v <= 1.5).length} of ${ratios.length} at most 1.5)`);
    return;
  }
  const csv = argValue('csv', path.join(ROOT, 'docs/bench/encode-speed.csv'));
  const rows: Row[] = [];
  if (!process.argv.includes('--no-synthetic')) {
    const lp = await ensureStack(size, lights);
    await measureDataset(`synthetic-${size}`, lp, bases, repeats, rows);
    for (const kind of argValue('variants', '').split(',').filter(Boolean)) {
      if (kind !== 'grey' && kind !== 'tiff') throw new Error(`--variants: expected grey and/or tiff, found "${kind}"`);
      await measureDataset(`synthetic-${size}-${kind}`, await variantStack(lp, kind), bases, repeats, rows);
    }
  }
  if (!process.argv.includes('--no-real') && existsSync(REALRTI)) {
    const items = (await fs.readdir(REALRTI)).filter((d) => /^item\d+$/.test(d)).sort((a, b) => Number(a.slice(4)) - Number(b.slice(4)));
    for (const item of items) await measureDataset(`realrti-${item}`, path.join(REALRTI, item, 'dirs.lp'), bases, Math.min(repeats, 2), rows);
  }
  await fs.mkdir(path.dirname(csv), { recursive: true });
  await fs.writeFile(csv, objectsToCsv(rows));
  console.log(`\nwrote ${path.relative(ROOT, csv)}`);
  console.log('\ndataset         config    floor2 s  floor1 s  encode s  ratio  cpu ratio  peak MB  peak/stack');
  const groups = new Map<string, Row[]>();
  for (const r of rows) groups.set(`${r.dataset} ${r.basis}`, [...(groups.get(`${r.dataset} ${r.basis}`) ?? []), r]);
  for (const [, g] of groups) {
    const m = (f: (r: Row) => number): string => g.map(f).map((v) => v.toFixed(2)).join('/');
    const cell = (v: string, w: number): string => v.padEnd(Math.max(w, v.length + 1));
    console.log(`${cell(g[0].dataset, 16)}${cell(g[0].basis, 10)}${cell(m((r) => r.floor2), 10)}${cell(m((r) => r.floor1), 10)}${cell(m((r) => r.seconds), 10)}${cell(m((r) => r.ratio), 7)}${cell(m((r) => r.cpuRatio), 11)}${cell(g.map((r) => r.peakMb.toFixed(0)).join('/'), 9)}${m((r) => r.memoryRatio)}`);
  }
}

if (process.argv.includes('--child')) await childMain();
else await main();
