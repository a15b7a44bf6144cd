/**
 * What an encode in flight has on disk that is not its result yet: the temporary folder it
 * writes into, and an existing dataset that --force moved aside. The CLI calls
 * removeUnfinished when it is interrupted (SIGINT, SIGTERM, SIGHUP), so that an encode cut
 * off while writing leaves neither a half-written folder nor, with --force, no dataset where
 * the old one was.
 */
import { existsSync, renameSync, rmSync } from 'node:fs';

/** folder → where it goes back to if its replacement is not in place (undefined: removed) */
const unfinished = new Map<string, string | undefined>();

/** Record a folder in flight (`restoreTo`: the output a moved-aside dataset came from); returns the function that forgets it. */
export function trackUnfinished(folder: string, restoreTo?: string): () => void {
  unfinished.set(folder, restoreTo);
  return () => unfinished.delete(folder);
}

/** Remove every temporary folder in flight and put back any dataset moved aside whose replacement is not in place. Synchronous: it runs in a signal handler just before the process ends. */
export function removeUnfinished(): void {
  for (const [folder, restoreTo] of unfinished) {
    if (restoreTo !== undefined && !existsSync(restoreTo)) renameSync(folder, restoreTo);
    else rmSync(folder, { recursive: true, force: true });
  }
  unfinished.clear();
}
