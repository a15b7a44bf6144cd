/**
 * JPEG coefficient worker (see jpeg-stack.ts): reads its files, runs one projection on
 * their coefficients (core/jpeg-dct.ts) over its rows of MCUs, and copies its part of the
 * planes into the shared planes; the samples go straight into the shared matrix.
 */
import { promises as fs } from 'node:fs';
import { parentPort } from 'node:worker_threads';
import { endsWorker } from './end-worker.ts';
import { JpegDataError, JpegProjection, parseJpeg, type JpegLayout, type KeptCoefficients } from '../core/jpeg-dct.ts';

export interface JpegJobMessage {
  type: 'jpeg';
  /** The images this worker decodes (absolute paths), capture images first … first + files.length − 1. */
  files: string[];
  first: number;
  /** Outputs to project (0: the samples only). */
  mode: 'separable' | 'joint';
  outputs: number;
  /** For these files: T × files (separable) or K × 3·files (joint). */
  projection: Float32Array;
  offset: Float32Array;
  scale: number;
  shift: number;
  /** Shared planes (full image size). */
  planes?: Float32Array[];
  /**
   * This worker's place among those projecting shares of the images into `planes`: the
   * first stores its rows, each next one adds its own once the one before has (`rowsDone`:
   * per MCU row, how many workers have added; the last entry, set to 1, aborts).
   */
  link?: number;
  rowsDone?: Int32Array;
  /** Fresh planes whose pages the main thread touches from the bottom up (jpeg-stack.ts touchRows): the first worker takes each row (3) before it stores it, or waits while it is being touched (1). */
  rowState?: Int32Array;
  /** Keep the decoded coefficients of these files, for the next job's `replay` (with `replay`: keep those replayed, for another). */
  keep?: boolean;
  /** Project the coefficients kept by this worker's last job where it kept these files' (else decode them again). */
  replay?: boolean;
  /** Shared progress, one slot per worker: the thousandths of its MCU rows decoded (jpeg-stack.ts polls it). */
  progress?: Int32Array;
  samplePixels?: Int32Array;
  /** N × 3S, shared: this worker's images' rows. */
  samples?: Float32Array;
  sampleLut?: Float32Array;
}

export type JpegWorkerReply = { type: 'done'; seconds: number } | { type: 'error'; message: string; input: boolean };

/** What this worker's last job kept (JpegJobMessage.keep), until the next job. */
let kept: { files: string[]; layouts: JpegLayout[]; coefficients: KeptCoefficients } | null = null;

async function run(job: JpegJobMessage): Promise<void> {
  const t0 = performance.now();
  const replay = job.replay && kept && kept.files.length === job.files.length && kept.files.every((f, i) => f === job.files[i]) ? kept : null;
  kept = null;
  const jpegs: Uint8Array[] = [];
  const layouts: JpegLayout[] = replay ? replay.layouts : [];
  // (a replay reads no file: its coefficients are in memory)
  for (const file of replay ? [] : job.files) {
    let bytes: Uint8Array;
    try {
      bytes = new Uint8Array(await fs.readFile(file));
    } catch (e) {
      throw Object.assign(new Error(`${file}: cannot read the image (${(e as NodeJS.ErrnoException).code ?? (e as Error).message})`), { input: true });
    }
    const layout = parseJpeg(bytes);
    if (typeof layout === 'string') throw Object.assign(new Error(`${file}: cannot decode the image (${layout})`), { input: true });
    jpegs.push(bytes);
    layouts.push(layout);
  }
  const samples = job.samples && job.samplePixels ? job.samples.subarray(job.first * 3 * job.samplePixels.length) : undefined;
  const { planes, rowsDone, rowState, link = 0 } = job;
  const width = layouts[0]?.width ?? 0;
  const mcuHeight = 8 * (layouts[0]?.components[0].v ?? 1);
  const onRows =
    planes && rowsDone
      ? (row0: number, row1: number, rows: Float32Array[]): void => {
          const r = row0 / mcuHeight;
          // wait for the workers before this one (in order: the sums do not depend on timing)
          while (Atomics.load(rowsDone, r) < link) {
            if (Atomics.load(rowsDone, rowsDone.length - 1) !== 0) throw new Error('stopped: another JPEG worker failed');
            Atomics.wait(rowsDone, r, Atomics.load(rowsDone, r), 200);
          }
          const at = row0 * width;
          if (link === 0 && rowState && Atomics.compareExchange(rowState, r, 0, 3) === 1) while (Atomics.load(rowState, r) === 1) Atomics.wait(rowState, r, 1, 200);
          if (link === 0) rows.forEach((src, k) => planes[k].set(src, at));
          else projection.addInto(planes, at, rows);
          Atomics.add(rowsDone, r, 1);
          Atomics.notify(rowsDone, r);
        }
      : undefined;
  const projection = new JpegProjection({
    ...job,
    jpegs: replay ? layouts.map(() => new Uint8Array(0)) : jpegs,
    layouts,
    samples,
    onRows,
    planes: onRows ? undefined : planes,
    keep: job.keep && !replay,
    replay: replay?.coefficients,
  });
  jpegs.length = 0;
  try {
    const { progress } = job;
    if (progress)
      while (projection.step()) {
        const p = projection.progress;
        Atomics.store(progress, link, Math.floor((1000 * p.done) / Math.max(1, p.rows)));
      }
    projection.finish();
    // (a replay leaves the kept coefficients as they were: they serve the next one too)
    const coefficients = job.keep ? (replay ? replay.coefficients : projection.kept()) : null;
    if (coefficients) kept = { files: job.files, layouts, coefficients };
  } catch (e) {
    if (e instanceof JpegDataError) throw Object.assign(new Error(`${job.files[e.image]}: cannot decode the image (${e.message})`), { input: true });
    throw e;
  }
  parentPort?.postMessage({ type: 'done', seconds: (performance.now() - t0) / 1000 } satisfies JpegWorkerReply);
}

parentPort?.on('message', (job: JpegJobMessage) => {
  if (endsWorker(job)) return;
  run(job).catch((e: Error & { input?: boolean }) => parentPort?.postMessage({ type: 'error', message: e.message, input: e.input === true } satisfies JpegWorkerReply));
});
