/** A small concurrency runner shared by the decoders and the plane writer. */

/**
 * Run `task(j)` for j = 0…count−1 in order of start, at most `limit` (≥ 1) at a time; the
 * synchronous part of each task (before its first await) runs on the caller's thread.
 * `proceed` is asked before each start, once a slot is free (it may wait, e.g. for
 * memory); false stops the starts. A failure stops them too: the running tasks are
 * awaited and the first failure is thrown. Returns how many tasks were started.
 */
export async function inOrder(
  count: number,
  limit: number,
  task: (j: number) => Promise<void>,
  proceed: () => boolean | Promise<boolean> = () => true,
): Promise<number> {
  const running = new Set<Promise<void>>();
  const slots = Math.max(1, limit);
  let failure: { error: unknown } | undefined;
  let started = 0;
  while (started < count && !failure) {
    while (running.size >= slots && !failure) await Promise.race(running);
    if (failure || !(await proceed()) || failure) break;
    const p: Promise<void> = task(started++).then(
      () => void running.delete(p),
      (error) => {
        running.delete(p);
        failure ??= { error };
      },
    );
    running.add(p);
  }
  await Promise.all(running);
  if (failure) throw failure.error;
  return started;
}
