/**
 * What an encode in flight has on disk that is not its result yet: the temporary folder it
 * writes into, and an existing dataset that --force moved aside. The CLI calls
 * removeUnfinished when it is interrupted (SIGINT, SIGTERM, SIGHUP), so that an encode cut
 * off while writing leaves neither a half-written folder nor, with --force, no dataset where
 * the old one was.
 */
import { existsSync, renameSync, rmSync } from 'node:fs';

const temporaries = new Set<string>();
/** moved-aside folder → the output it was moved from */
const setAside = new Map<string, string>();

export function trackTemporary(folder: string): void {
  temporaries.add(folder);
}

export function untrackTemporary(folder: string): void {
  temporaries.delete(folder);
}

export function trackSetAside(old: string, output: string): void {
  setAside.set(old, output);
}

export function untrackSetAside(old: string): void {
  setAside.delete(old);
}

/** Remove every temporary folder in flight and put back any dataset moved aside whose replacement is not in place. Synchronous: it runs in a signal handler just before the process ends. */
export function removeUnfinished(): void {
  for (const folder of temporaries) rmSync(folder, { recursive: true, force: true });
  temporaries.clear();
  for (const [old, output] of setAside) {
    if (existsSync(output)) rmSync(old, { recursive: true, force: true });
    else renameSync(old, output);
  }
  setAside.clear();
}
