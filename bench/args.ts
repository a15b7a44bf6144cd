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
