// One timed encode for bench/encode-speed.ts, in plain Node as the CLI runs it: the
// encoder's bundle (bin/cli-bundle.mjs), or --encoder MODULE (a TypeScript module is
// loaded through tsx). Prints one JSON line: seconds, CPU seconds, peak resident set,
// the first and last progress event of each stage, and what the encode wrote.
import { promises as fs } from 'node:fs';
import { cliModule } from '../bin/cli-bundle.mjs';

const args = process.argv.slice(2);
const argValue = (name, fallback) => {
  const i = args.indexOf(`--${name}`);
  return i >= 0 && args[i + 1] ? args[i + 1] : fallback;
};
const cpuBefore = (process.cpuUsage().user + process.cpuUsage().system) / 1e6;
let module = argValue('encoder', '');
if (module.endsWith('.ts')) (await import('tsx/esm/api')).register();
else if (!module) module = (await cliModule('encode.mjs')) ?? (((await import('tsx/esm/api')).register(), '../encoder/encode.ts'));
const { encodeStack } = await import(module.startsWith('file:') || module.startsWith('.') ? module : new URL(module, `file://${process.cwd()}/`).href);
const target = Number(argValue('target-psnr', '0'));
const number = (name) => Number(argValue(name, '0')) || undefined;
const fileQualities = argValue('file-qualities', '') ? argValue('file-qualities', '').split(',').map(Number) : undefined;
const output = argValue('output', '');
const t = performance.now();
const firstAt = {};
const lastAt = {};
const result = await encodeStack({
  input: argValue('lp', ''),
  output,
  force: true,
  ...(target ? { basis: 'auto', targetPsnr: target } : argValue('default', '') ? {} : { basis: argValue('basis', 'ptm'), planes: number('planes'), exactBasis: true }),
  ...(number('quality') ? { quality: number('quality') } : {}),
  ...(number('resolution') ? { resolution: number('resolution') } : {}),
  ...(fileQualities ? { fileQualities } : {}),
  ...(argValue('profile', '') ? { colorProfile: argValue('profile', '') } : {}),
  onProgress: (p) => {
    firstAt[p.stage] ??= (performance.now() - t) / 1000;
    lastAt[p.stage] = (performance.now() - t) / 1000;
  },
});
const seconds = (performance.now() - t) / 1000;
const stages = Object.fromEntries(Object.entries(firstAt).map(([k, v]) => [k, [v, lastAt[k]]]));
const choice = { basis: result.basis, planes: result.planes, quality: result.quality, fileQualities: result.fileQualities, resolution: result.basis === 'pca' ? result.resolution : undefined, colorProfile: result.colorProfile };
await fs.rm(output, { recursive: true, force: true });
const u = process.resourceUsage();
console.log(JSON.stringify({ seconds, cpuSeconds: (u.userCPUTime + u.systemCPUTime) / 1e6 - cpuBefore, maxRssMb: (u.maxRSS * 1024) / 1e6, stages, choice, ...(result.estimates ? { estimates: result.estimates.map((e) => ({ colorProfile: e.colorProfile, psnr: e.psnr })) } : {}) }));
