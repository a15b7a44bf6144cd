/** Shared bits of the bench scripts: command-line options and where things are. */
import { spawnSync } from 'node:child_process';
import path from 'node:path';

/** The value after `--name` on the command line, or the fallback. */
export function argValue(name: string, fallback: string): string {
  const args = process.argv.slice(2);
  const i = args.indexOf(`--${name}`);
  return i >= 0 && args[i + 1] ? args[i + 1] : fallback;
}

/** The repository root and the real captures beside it. */
export const ROOT = path.resolve(import.meta.dirname, '..');
export const REALRTI = path.resolve(ROOT, '../shared/data/realrti');

/** CSV of objects (the first one's keys as the header): numbers to 3 decimals (blank if not finite), strings quoted. */
export function objectsToCsv<T extends object>(rows: readonly T[]): string {
  if (rows.length === 0) return '';
  const header = Object.keys(rows[0]) as (keyof T)[];
  const cell = (v: unknown): string => (typeof v === 'number' ? (Number.isFinite(v) ? String(Number(v.toFixed(3))) : '') : `"${String(v ?? '').replace(/"/g, '""')}"`);
  return [header.join(','), ...rows.map((r) => header.map((h) => cell(r[h])).join(','))].join('\n') + '\n';
}

/**
 * Milliseconds a fresh Node process takes to write one byte in every 4 KiB page of `mb` MB,
 * in arrays of at most 1 GiB, each made by `alloc` (a JavaScript expression of `bytes`),
 * all kept until it exits (bench/first-touch.ts; encode-speed.ts --warm-gb).
 */
export function touchMemoryInChild(mb: number, alloc = 'new ArrayBuffer(bytes)', env: NodeJS.ProcessEnv = process.env): number {
  const script = `const keep = []; let ms = 0; for (let left = ${Math.round(mb)} * 1048576; left > 0; left -= 1 << 30) { const bytes = Math.min(left, 1 << 30); const b = new Uint8Array(${alloc}); const t = performance.now(); for (let i = 0; i < b.length; i += 4096) b[i] = 1; ms += performance.now() - t; keep.push(b); } console.log(ms);`;
  const run = spawnSync(process.execPath, ['-e', script], { encoding: 'utf8', env });
  if (run.status !== 0) throw new Error(`touching ${mb} MB in a child process failed (exit ${run.status}): ${run.stderr}`);
  return Number(run.stdout.trim());
}

/** Block this thread for `seconds` (between measurements that must start cold). */
export function sleepSeconds(seconds: number): void {
  if (seconds > 0) Atomics.wait(new Int32Array(new SharedArrayBuffer(4)), 0, 0, seconds * 1000);
}

/** bench/encode-child.mjs's options for a config "default" or "basis[:planes]" (memory benches). */
export function encodeChildArgs(config: string): string[] {
  if (config === 'default') return ['--default', '1'];
  if (config.startsWith('auto:')) return ['--target-psnr', config.slice(5)];
  const [basis, planes] = config.split(':');
  return ['--basis', basis, ...(planes ? ['--planes', planes] : [])];
}

/**
 * One encode in a fresh process, as the CLI runs it (bench/encode-child.mjs of checkout `tree`):
 * its seconds, peak resident set and choice; throws with the child's last line of stderr, naming `label`.
 */
export function encodeInChild(tree: string, lp: string, output: string, config: string, label: string, env: NodeJS.ProcessEnv = process.env): { seconds: number; maxRssMb: number; choice?: { colorProfile?: string } } {
  const run = spawnSync(process.execPath, [path.join(tree, 'bench', 'encode-child.mjs'), '--lp', lp, '--output', output, ...encodeChildArgs(config)], { cwd: tree, encoding: 'utf8', env });
  if (run.status !== 0) throw new Error(`${label} ${config} (${tree}): ${run.stderr.trim().split('\n').pop()}`);
  return JSON.parse(run.stdout.trim().split('\n').pop()!) as { seconds: number; maxRssMb: number; choice?: { colorProfile?: string } };
}
