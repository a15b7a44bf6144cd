/** Shared bits of the bench scripts: command-line options and where things are. */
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
