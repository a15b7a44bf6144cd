/**
 * The whole stack on worker threads, one run of consecutive images each: every worker
 * decodes its images with sharp and keeps sharp's buffers (no copy into shared memory:
 * decoding runs at the speed of the decode floor), writing their samples into a shared
 * matrix. The projection is linear in the images, so each worker adds its own share to
 * every band of the shared planes, in a fixed order per band (see worker.ts; lrgb hands
 * on its sums and Σ S², the last to add divides). The planes equal one thread's to
 * float32 rounding (partial sums are rounded once), whatever the timing.
 * Small images are decoded and projected on the calling thread (projectsInParallel),
 * where starting workers would cost more than it saves.
 */
import os from 'node:os';
import { Worker } from 'node:worker_threads';
import { endWorker } from './end-worker.ts';
import type { ProjectionMode } from '../core/project.ts';
import { decodeImages, gatherImageSamples, InputError, type Capture, type ImageData } from './read-stack.ts';
import type { AdoptMessage, DecodeMessage, ProjectMessage, WorkerReply } from './worker.ts';

/**
 * Images up to this size are decoded (sharp's own threads) and projected on the calling
 * thread. Measured with the default encode (pca 9), workers against none, alternating:
 * at 567×534 × 54 lights (realrti item11) 1.96–2.11 s against 1.81–1.92 and 60 MB more
 * peak memory; at 1024² × 60 2.48–2.75 s against 2.38–2.54 (+50 MB); at 2048² × 60
 * 3.72–3.87 s against 3.41–3.84 (+45 MB). At 4096², projecting on both cores pays.
 */
const INLINE_PIXELS = 4_200_000;
const BAND_ROWS = 64;

export function defaultThreads(): number {
  return Math.max(1, Math.min(8, os.availableParallelism?.() ?? os.cpus().length));
}

/** Whether an image of this many pixels is decoded and projected on worker threads. */
export function projectsInParallel(pixels: number, threads: number, fromPixels = INLINE_PIXELS): boolean {
  return threads > 1 && pixels >= fromPixels;
}

export interface StackProjection {
  mode: ProjectionMode;
  lut: Float32Array;
  projection: Float32Array;
  offset: Float32Array;
  outputs: number;
  /** Shared planes, full image size each. */
  planes: Float32Array[];
}

/**
 * Worker threads that hold a capture's stack between decoding and projection. They
 * start when created (start-up, ~0.4 s, then overlaps the caller's other work); close
 * them when done.
 */
export class StackWorkers {
  private readonly workers: Worker[];
  private readonly failures: (Error | null)[];
  /** Settles when every worker has loaded (or one failed: its next job reports it). */
  private readonly started: Promise<void>;
  private capture: Capture | null = null;

  constructor(threads: number, images: number) {
    this.workers = Array.from({ length: Math.max(1, Math.min(threads, images)) }, () => new Worker(new URL('./worker-entry.mjs', import.meta.url)));
    this.failures = this.workers.map(() => null);
    this.started = Promise.all(
      this.workers.map(
        (w, i) =>
          new Promise<void>((resolve) => {
            w.once('message', () => resolve());
            // a failure before the first job is kept for it to report
            w.on('error', (e) => resolve(void (this.failures[i] ??= e)));
            w.on('exit', (code) => resolve(void (this.failures[i] ??= new Error(`stack worker exited (code ${code})`))));
          }),
      ),
    ).then(() => undefined);
  }

  /**
   * Decode every image, gathering samples (N × 3S, column 3s + c) of `samplePixels` in
   * fitting units of `lut`. Until the workers have loaded, this thread decodes the first
   * images itself (two at a time, at most a quarter of the stack) and hands them to the
   * first worker; the workers share the rest equally, each a run of consecutive images.
   */
  async decode(capture: Capture, lut: Float32Array, samplePixels: Int32Array, onDecode?: (done: number, total: number) => void): Promise<Float32Array> {
    this.capture = capture;
    const n = capture.images.length;
    const s = samplePixels.length;
    const samples = new Float32Array(new SharedArrayBuffer(n * 3 * s * 4));
    const links = this.workers.length;
    let done = 0;
    // the head start
    let loaded = false;
    const loadedAll = this.started.then(() => void (loaded = true));
    const early: ImageData[] = [];
    let started = 0;
    const cap = Math.floor(n / 4);
    const headStart = decodeImages(
      capture,
      2,
      (i, data) => {
        gatherImageSamples(samples, i, s, data, lut, samplePixels);
        early[i] = data;
        onDecode?.(++done, n);
      },
      () => {
        if (loaded || started >= cap) return false;
        started++;
        return true;
      },
    );
    await Promise.race([loadedAll, headStart]);
    await loadedAll;
    // (no decode starts once the workers have loaded)
    const adopt = started;
    const jobs = this.workers.map((w, link) => {
      const first = link === 0 ? 0 : adopt + Math.round((link * (n - adopt)) / links);
      const end = adopt + Math.round(((link + 1) * (n - adopt)) / links);
      const message: DecodeMessage = {
        type: 'decode',
        capture: { width: capture.width, height: capture.height, depth: capture.depth },
        images: capture.images.slice(first, end),
        first,
        adopt: link === 0 ? adopt : 0,
        lut,
        samplePixels,
        samples,
      };
      return this.run(link, message, (reply) => {
        if (reply.type === 'decoded') onDecode?.(++done, n);
      });
    });
    const handOver = headStart.then(() => {
      if (adopt === 0) return;
      // into shared memory, for the first worker to keep; each of sharp's buffers is let go
      // as soon as it is copied (held to the end of the decode, these 6 images at 4096²
      // could still be in memory when the planes are allocated: +300 MB on the peak)
      const images = early.map((data, i) => {
        const copy = data instanceof Uint16Array ? new Uint16Array(new SharedArrayBuffer(data.byteLength)) : new Uint8Array(new SharedArrayBuffer(data.byteLength));
        copy.set(data);
        delete early[i];
        return copy;
      });
      this.workers[0].postMessage({ type: 'adopt', images } satisfies AdoptMessage);
    });
    await Promise.all([...jobs, handOver]);
    return samples;
  }

  /** Project the decoded stack into `job.planes`, reporting progress in rows (each worker's share of a band counting for its part). */
  async project(job: StackProjection, onRows?: (rows: number) => void): Promise<void> {
    const capture = this.capture;
    if (!capture) throw new Error('StackWorkers: decode first');
    const links = this.workers.length;
    const done = new Int32Array(new SharedArrayBuffer(4 * (Math.ceil(capture.height / BAND_ROWS) + 1)));
    const sumSquares = job.mode === 'lrgb' && links > 1 ? new Float32Array(new SharedArrayBuffer(4 * capture.width * capture.height)) : undefined;
    const base = { type: 'project' as const, ...job, width: capture.width, height: capture.height, n: capture.images.length, sumSquares, links, done, bandRows: BAND_ROWS };
    let added = 0;
    try {
      await Promise.all(
        this.workers.map((_, link) =>
          this.run(link, { ...base, link } satisfies ProjectMessage, (reply) => {
            if (reply.type === 'rows') onRows?.(Math.floor((added += reply.rows) / links));
          }),
        ),
      );
    } catch (e) {
      // the others stop at their next band
      Atomics.store(done, done.length - 1, 1);
      throw e;
    }
  }

  /** Send one job to worker `i`, resolving on its 'done' (user errors in the images come back as InputError). */
  private run(i: number, message: DecodeMessage | ProjectMessage, onReply: (r: WorkerReply) => void): Promise<void> {
    const worker = this.workers[i];
    return new Promise<void>((resolve, reject) => {
      const failed = this.failures[i];
      if (failed) {
        reject(failed);
        return;
      }
      const cleanup = (): void => {
        worker.off('message', onMessage);
        worker.off('error', onError);
        worker.off('exit', onExit);
      };
      const onMessage = (reply: WorkerReply): void => {
        if (reply.type === 'done') {
          cleanup();
          resolve();
        } else if (reply.type === 'error') {
          cleanup();
          reject(reply.input ? new InputError(reply.message) : new Error(`stack worker failed: ${reply.message}`));
        } else onReply(reply);
      };
      const onError = (e: Error): void => {
        cleanup();
        reject(e);
      };
      const onExit = (): void => {
        cleanup();
        reject(this.failures[i] ?? new Error('stack worker exited'));
      };
      worker.on('message', onMessage);
      worker.on('error', onError);
      worker.on('exit', onExit);
      worker.postMessage(message);
    });
  }

  async close(): Promise<void> {
    await Promise.all(this.workers.map((w) => endWorker(w)));
  }
}
