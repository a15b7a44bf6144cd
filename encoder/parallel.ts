/**
 * Runs projection jobs on both cores: the image is split into bands of rows and
 * each band goes to a worker thread over shared memory. Small images run inline,
 * where starting workers would cost more than it saves.
 */
import os from 'node:os';
import { Worker } from 'node:worker_threads';
import { projectBand, type ProjectionJob } from '../core/project.ts';

const INLINE_PIXELS = 300_000;
const BAND_ROWS = 64;

export function defaultThreads(): number {
  return Math.max(1, Math.min(8, os.availableParallelism?.() ?? os.cpus().length));
}

/** Project every row of the image, reporting progress in rows. */
export async function runProjection(
  job: Omit<ProjectionJob, 'rowStart' | 'rowEnd'>,
  height: number,
  threads: number,
  onRows?: (done: number) => void,
): Promise<void> {
  const pixels = job.width * height;
  if (threads <= 1 || pixels < INLINE_PIXELS) {
    for (let r = 0; r < height; r += BAND_ROWS) {
      projectBand({ ...job, rowStart: r, rowEnd: Math.min(height, r + BAND_ROWS) });
      onRows?.(Math.min(height, r + BAND_ROWS));
    }
    return;
  }
  const workers = Array.from({ length: threads }, () => new Worker(new URL('./worker-entry.mjs', import.meta.url)));
  let nextRow = 0;
  let done = 0;
  let id = 0;
  try {
    await Promise.all(
      workers.map(
        (worker) =>
          new Promise<void>((resolve, reject) => {
            const send = (): void => {
              if (nextRow >= height) {
                resolve();
                return;
              }
              const rowStart = nextRow;
              const rowEnd = Math.min(height, rowStart + BAND_ROWS);
              nextRow = rowEnd;
              worker.postMessage({ ...job, rowStart, rowEnd, id: id++ });
            };
            worker.on('message', (msg: { ok: boolean; message?: string }) => {
              if (!msg.ok) {
                reject(new Error(`worker failed: ${msg.message}`));
                return;
              }
              done += BAND_ROWS;
              onRows?.(Math.min(height, done));
              send();
            });
            worker.on('error', reject);
            send();
          }),
      ),
    );
  } finally {
    await Promise.all(workers.map((w) => w.terminate()));
  }
}
