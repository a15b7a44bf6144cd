/**
 * Runs projection jobs on both cores: the image is split into bands of rows and
 * each band goes to a worker thread over shared memory. Small images are projected
 * on the calling thread (projectsInParallel), where starting workers would cost more
 * than it saves.
 */
import os from 'node:os';
import { Worker } from 'node:worker_threads';
import type { ProjectionJob } from '../core/project.ts';

const INLINE_PIXELS = 300_000;
const BAND_ROWS = 64;

export function defaultThreads(): number {
  return Math.max(1, Math.min(8, os.availableParallelism?.() ?? os.cpus().length));
}

/** Whether runProjection uses worker threads for an image of this many pixels. */
export function projectsInParallel(pixels: number, threads: number): boolean {
  return threads > 1 && pixels >= INLINE_PIXELS;
}

/**
 * Projection workers started ahead of their first job (their start-up, ~0.4 s, then
 * overlaps decoding); pass them to runProjection and terminate them when done.
 */
export function startProjectionWorkers(threads: number): Worker[] {
  return Array.from({ length: threads }, () => {
    const worker = new Worker(new URL('./worker-entry.mjs', import.meta.url));
    // a failure before the first job is kept for runProjection to report
    worker.on('error', (e) => failures.set(worker, e));
    worker.on('exit', (code) => failures.set(worker, failures.get(worker) ?? new Error(`projection worker exited (code ${code})`)));
    return worker;
  });
}

const failures = new WeakMap<Worker, Error>();

/**
 * Project every row of the image on the started `workers` (shared-memory images and
 * planes), reporting progress in rows; the workers are left running for the next job.
 */
export async function runProjection(job: Omit<ProjectionJob, 'rowStart' | 'rowEnd'>, height: number, workers: Worker[], onRows?: (done: number) => void): Promise<void> {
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
            const failed = failures.get(worker);
            if (failed) {
              reject(failed);
              return;
            }
            worker.on('message', (msg: { ok: boolean; message?: string }) => {
              if (!msg.ok) {
                reject(new Error(`worker failed: ${msg.message}`));
                return;
              }
              done += BAND_ROWS;
              onRows?.(Math.min(height, done));
              send();
            });
            worker.once('error', reject);
            worker.once('exit', () => reject(failures.get(worker) ?? new Error('projection worker exited')));
            send();
          }),
      ),
    );
  } finally {
    for (const w of workers) w.removeAllListeners('message');
  }
}
