/**
 * The `rti` command line: a thin layer over encodeStack / publishDataset.
 * One top-level catch prints `error: …` and exits 1; user mistakes never show a stack trace.
 */
import path from 'node:path';
import { parseArgs } from 'node:util';
import { RtiError } from '../core/errors.ts';
import type { EncodeResult, Progress } from './encode.ts';
import { BASES, DEFAULTS } from './options.ts';
import { parseBytes } from './auto.ts';
import { removeUnfinished } from './unfinished.ts';

const HELP = `rti — Reflectance Transformation Imaging for the web

Usage:
  rti encode <capture.lp | folder> [-o DIR] [options]   fit a capture, write info.json + plane_N.jpg
  rti publish <DATASET_DIR>                             add the viewer and an index.html to a dataset
  rti sample [-o DIR] [--serve] [--port N]              render the built-in synthetic capture, encode it with
                                                        each basis, and (--serve) show them side by side
  rti --help | --version

Encode options:
  -o, --output DIR      dataset folder (default: out/<capture folder name>; for RTIBuilder's
                        <project>/assembly-files/*.lp, out/<project>)
  --basis B             ${BASES.join(' | ')} | auto (default ${DEFAULTS.basis})
  --target-psnr DB      with --basis auto: the smallest dataset estimated to reach DB on unseen lights
  --max-bytes SIZE      with --basis auto: the most accurate dataset within SIZE (e.g. 2MB, 500kB)
  --max-bpp N           with --basis auto: the most accurate dataset within N bytes per pixel
  --planes N            coefficient planes as info.json counts them: ptm 18, lptm 9,
                        hsh 12 | 27 | 48, pca any 1–60 (default pca ${DEFAULTS.pcaPlanes})
  --quality Q           JPEG quality 1–100 (default ${DEFAULTS.quality})
  --file-qualities LIST JPEG quality per plane file, the last for the rest (e.g. 90,80:
                        plane_0.jpg at 90, the others at 80); overrides --quality
  --resolution R        pca: side of the octahedral light grid 2–32 (default ${DEFAULTS.resolution})
  --profile P           fit display values (srgb), linearized values (linear, colorprofile "RGB"),
                        or auto: the one a held-out estimate on image tiles prefers (default auto)
  --linear, --srgb      shorthands for --profile linear / --profile srgb
  --exact-basis         ptm/lptm/hsh: keep the basis asked for where the guard would write
                        a lower-order one (hsh 12 planes, or ptm 18): leave-one-out finds it
                        1 dB better (lptm: unless it finds lptm 0.5 dB better), or the
                        lights form a ring or leave two quadrants empty
  --skip-missing        drop .lp rows whose image is missing instead of failing
  --images DIR          look each .lp row's image up in DIR by its file name alone, whatever
                        path the .lp gives (RTIBuilder: assembly-files/*.lp lists absolute
                        paths; pass --images <project>/jpeg-exports)
  --layout L            image: one plane_k.jpg per plane file (default); deepzoom: Deep Zoom
                        pyramids (plane_k.dzi + plane_k_files/, 256-pixel tiles, levels numbered
                        as RELIGHT does) for large captures in OpenLIME
  --publish             also write the viewer and index.html into the dataset
  --force               replace an existing dataset
  --threads N           worker threads (default: all cores)
  --json                print one JSON object instead of the summary

Environment:
  RTI_MALLOC=default    on Linux, encode in this process with glibc's usual malloc: not a large
                        capture (files of 64 MB or more, or a stack that decodes to 400 MB or
                        more) in a child on transparent huge pages and two arenas, nor
                        --basis auto in one with two arenas
  RTI_JPEG=pixels       decode a large capture's JPEG files to pixels with sharp (libjpeg-turbo)
                        instead of projecting their DCT coefficients
  RTI_FROM_SOURCE=1     run the TypeScript sources through tsx instead of the bundle
`;

function fail(message: string): never {
  throw new RtiError(message);
}

function toInteger(name: string, value: string | undefined): number | undefined {
  if (value === undefined) return undefined;
  if (!/^-?\d+$/.test(value)) fail(`Expected an integer for --${name} but received "${value}"`);
  return Number(value);
}

function toNumber(name: string, value: string | undefined): number | undefined {
  if (value === undefined) return undefined;
  const v = Number(value.replace(',', '.'));
  if (!Number.isFinite(v)) fail(`Expected a number for --${name} but received "${value}"`);
  return v;
}

function toIntegers(name: string, value: string | undefined): number[] | undefined {
  if (value === undefined) return undefined;
  return value.split(',').map((v) => toInteger(name, v.trim())!);
}

function describeCandidate(c: { basis: string; planes: number; quality: number; fileQualities?: number[]; resolution: number }): string {
  return `${c.basis} ${c.planes} planes${c.basis === 'pca' ? ` grid ${c.resolution}` : ''} q${c.fileQualities ? c.fileQualities.join('/') : c.quality}`;
}

function autoSummary(r: EncodeResult): string {
  const a = r.auto!;
  const rows = a.pareto.map(
    (p) => `  ${p === a.chosen ? '→' : ' '} ${describeCandidate(p.candidate).padEnd(28)} ${p.psnr.toFixed(2).padStart(6)} dB  ${formatBytes(p.bytes).padStart(9)}`,
  );
  const screened = a.screenedOut.length ? ` (and ${a.screenedOut.length} screened out on one fold)` : '';
  return [`auto       ${a.message}; ${a.curve.length} candidates measured${screened}, the Pareto front:`, ...rows].join('\n');
}

class ProgressBar {
  private lastStage = '';
  private readonly tty: boolean;
  constructor(private readonly quiet: boolean) {
    this.tty = Boolean(process.stderr.isTTY);
  }
  update(p: Progress): void {
    if (this.quiet) return;
    if (this.tty) {
      const width = 30;
      const filled = p.total > 0 ? Math.round((p.done / p.total) * width) : 0;
      process.stderr.write(`\r${p.stage.padEnd(8)} [${'#'.repeat(filled)}${'.'.repeat(width - filled)}] ${p.done}/${p.total}   `);
      if (p.done >= p.total) process.stderr.write('\n');
    } else if (p.stage !== this.lastStage && p.done >= p.total) {
      process.stderr.write(`${p.stage}: done (${p.total})\n`);
    }
    if (p.done >= p.total) this.lastStage = p.stage;
  }
}

function formatBytes(n: number): string {
  return n > 1e6 ? `${(n / 1e6).toFixed(2)} MB` : `${(n / 1e3).toFixed(1)} kB`;
}

export function summary(r: EncodeResult): string {
  const lines = [
    `dataset    ${r.output}`,
    `model      ${r.basis}${r.basis === 'pca' ? ` (bilinear/mrgb, grid ${r.resolution}×${r.resolution})` : ''}, ${r.planes} planes, JPEG quality ${r.fileQualities ? `${r.fileQualities.join('/')} (per file)` : r.quality}, fitted on ${r.colorProfile === 'sRGB' ? 'display (sRGB)' : 'linear'} values${r.estimates ? ` (chosen${r.auto ? ` before the walk, on ${r.estimates[0].basis} ${r.estimates[0].planes} planes q${r.estimates[0].quality}` : ''}: display ${r.estimates[0].psnr.toFixed(2)} dB vs linear ${r.estimates[1].psnr.toFixed(2)} dB estimated)` : ''}`,
    `input      ${r.lights} lights, ${r.width}×${r.height}`,
    `size       ${formatBytes(r.bytes)}, ${r.bpp.toFixed(3)} bytes per pixel${r.layout === 'deepzoom' ? ' (Deep Zoom pyramids: plane_k.dzi + plane_k_files/)' : ''}`,
    `fit error  ${r.fitPsnr.toFixed(2)} dB PSNR at the capture lights${r.estimatedPsnr !== undefined ? `; ${r.estimatedPsnr.toFixed(2)} dB estimated for unseen lights (cross-validation on tiles${r.auto ? '' : ', one fold: a tenth of the lights left out'})` : ''}`,
    `time       ${r.seconds.toFixed(2)} s`,
  ];
  return lines.join('\n');
}

function profileFrom(values: { linear?: boolean; srgb?: boolean; profile?: string }): 'sRGB' | 'RGB' | 'auto' {
  const chosen = [values.linear && 'linear', values.srgb && 'srgb', values.profile].filter(Boolean) as string[];
  if (new Set(chosen).size > 1) fail(`Expected one colour profile but received ${chosen.join(' and ')}`);
  const p = chosen[0] ?? 'auto';
  if (p === 'linear') return 'RGB';
  if (p === 'srgb') return 'sRGB';
  if (p === 'auto') return 'auto';
  return fail(`Expected srgb, linear or auto for --profile but received "${p}"`);
}

async function encodeCommand(argv: string[]): Promise<void> {
  const { values, positionals } = parseArgs({
    args: argv,
    allowPositionals: true,
    options: {
      output: { type: 'string', short: 'o' },
      basis: { type: 'string' },
      'target-psnr': { type: 'string' },
      'max-bytes': { type: 'string' },
      'max-bpp': { type: 'string' },
      planes: { type: 'string' },
      quality: { type: 'string' },
      'file-qualities': { type: 'string' },
      resolution: { type: 'string' },
      linear: { type: 'boolean' },
      srgb: { type: 'boolean' },
      profile: { type: 'string' },
      'skip-missing': { type: 'boolean' },
      images: { type: 'string' },
      layout: { type: 'string' },
      'exact-basis': { type: 'boolean' },
      publish: { type: 'boolean' },
      force: { type: 'boolean' },
      threads: { type: 'string' },
      json: { type: 'boolean' },
    },
  });
  if (positionals.length !== 1) fail(`Expected one capture (an .lp file or a folder) for encode but received ${positionals.length}; see rti --help`);
  const input = positionals[0];
  // (the capture's folder name; for RTIBuilder's layout, its project's: <project>/assembly-files/*.lp)
  const inputFolder = input.toLowerCase().endsWith('.lp') ? path.dirname(path.resolve(input)) : path.resolve(input);
  const inputName = path.basename(path.basename(inputFolder).toLowerCase() === 'assembly-files' ? path.dirname(inputFolder) : inputFolder);
  const output = values.output ?? path.join('out', inputName);
  const { encodeStack } = await import('./encode.ts');
  const bar = new ProgressBar(Boolean(values.json));
  const warnings: string[] = [];
  const result = await encodeStack({
    input,
    output,
    basis: values.basis as EncodeResult['basis'] | undefined,
    targetPsnr: toNumber('target-psnr', values['target-psnr']),
    maxBytes: values['max-bytes'] === undefined ? undefined : parseBytes(values['max-bytes']),
    maxBpp: toNumber('max-bpp', values['max-bpp']),
    planes: toInteger('planes', values.planes),
    quality: toInteger('quality', values.quality),
    fileQualities: toIntegers('file-qualities', values['file-qualities']),
    resolution: toInteger('resolution', values.resolution),
    colorProfile: profileFrom(values),
    force: values.force,
    skipMissing: values['skip-missing'],
    images: values.images,
    layout: values.layout as 'image' | 'deepzoom' | undefined,
    exactBasis: values['exact-basis'],
    threads: toInteger('threads', values.threads),
    onProgress: (p) => bar.update(p),
    onWarning: (w) => warnings.push(w),
  });
  if (values.publish) {
    const { publishDataset } = await import('./publish.ts');
    await publishDataset(result.output);
  }
  if (values.json) {
    const { info: _info, auto, ...rest } = result;
    void _info;
    const autoJson = auto && { chosen: auto.chosen, met: auto.met, message: auto.message, pareto: auto.pareto };
    process.stdout.write(JSON.stringify({ ...rest, ...(autoJson ? { auto: autoJson } : {}), published: Boolean(values.publish) }) + '\n');
  } else {
    if (result.auto) process.stdout.write(autoSummary(result) + '\n');
    process.stdout.write(summary(result) + '\n');
    if (values.publish) process.stdout.write(`published  ${path.join(result.output, 'index.html')}\n`);
  }
  if (warnings.length > 0) process.stderr.write(`${warnings.length} warning${warnings.length > 1 ? 's' : ''}:\n${warnings.map((w) => `  - ${w}`).join('\n')}\n`);
}

async function publishCommand(argv: string[]): Promise<void> {
  const { positionals } = parseArgs({ args: argv, allowPositionals: true, options: {} });
  if (positionals.length !== 1) fail('Expected one dataset folder for publish; see rti --help');
  const { publishDataset } = await import('./publish.ts');
  await publishDataset(positionals[0]);
  process.stdout.write(`published ${path.join(positionals[0], 'index.html')}\n`);
}

async function sampleCommand(argv: string[]): Promise<void> {
  const { values } = parseArgs({ args: argv, options: { output: { type: 'string', short: 'o' }, serve: { type: 'boolean' }, port: { type: 'string' } } });
  const { runSample } = await import('./sample-command.ts');
  await runSample({ output: values.output ?? 'out/sample', serve: Boolean(values.serve), port: toInteger('port', values.port) });
}

/** On an interrupt, remove what an encode in flight has half written (encoder/unfinished.ts), then end by the same signal. */
function cleanUpOnSignals(): void {
  const signals = ['SIGINT', 'SIGTERM', 'SIGHUP'] as const;
  // the listeners stay until the clean-up is done, so a second Ctrl-C (a terminal's reaches
  // this process and the CLI's waiting parent, which passes it on) cannot end it half way
  const handler = (signal: NodeJS.Signals): void => {
    removeUnfinished();
    for (const s of signals) process.removeListener(s, handler);
    // with no listener left, the signal's default action ends the process
    process.kill(process.pid, signal);
  };
  for (const s of signals) process.on(s, handler);
}

export async function main(argv: string[]): Promise<number> {
  try {
    const [command, ...rest] = argv;
    if (command === 'encode' || command === 'sample') cleanUpOnSignals();
    if (!command || command === '--help' || command === '-h' || command === 'help') {
      process.stdout.write(HELP);
      return command ? 0 : 1;
    }
    if (command === '--version') {
      process.stdout.write('0.1.0\n');
      return 0;
    }
    if (command === 'encode') await encodeCommand(rest);
    else if (command === 'publish') await publishCommand(rest);
    else if (command === 'sample') await sampleCommand(rest);
    else fail(`unknown command "${command}"; expected encode, publish or sample (see rti --help)`);
    return 0;
  } catch (e) {
    const err = e as Error & { code?: string };
    if (err instanceof RtiError || err.code?.startsWith('ERR_PARSE_ARGS')) {
      process.stderr.write(`error: ${err.message}\n`);
      return 1;
    }
    process.stderr.write(`error: unexpected failure: ${err.stack ?? err.message}\n`);
    return 2;
  }
}
