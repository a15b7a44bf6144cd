/**
 * JPEG coefficient worker (see jpeg-stack.ts): reads its files and runs one projection on
 * their coefficients (core/jpeg-dct.ts) over its rows of MCUs. Where workers share the
 * images, each hands its partial sums of every MCU row to the others and forms its own
 * columns of the planes from the sums of all; the samples go straight into the shared matrix.
 */
import { closeSync, fstatSync, openSync, readSync } from 'node:fs';
import { parentPort } from 'node:worker_threads';
import { endsWorker } from './end-worker.ts';
import { planeEncoderMessage } from './plane-encode.ts';
import { JPEG_HEADER_BYTES, JpegDataError, JpegProjection, lrgbCodes, parseJpeg, type JpegLayout, type KeptCoefficients } from '../core/jpeg-dct.ts';
import { quantileRange, type PlaneCodes, type PlaneRange } from '../core/quantize.ts';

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
  /** Shared planes (full image size): Uint16Array with `codes`. */
  planes?: (Float32Array | Uint16Array)[];
  /** The planes hold 16-bit codes (JpegProjectionJob.codes); `clamped`: per plane, 1 where a value was clamped. */
  codes?: PlaneCodes;
  clamped?: Int32Array;
  /**
   * Where several workers share the images (each its run of them): the pixel columns each
   * forms in `planes` from the sums of all (this one's: columns[worker]), and the exchange of partial sums: per
   * worker slack + 2 slots of `rowFloats` (core's ringRowFloats) for its MCU rows in
   * turn, per worker how many it has published (the last entry, set to 1, aborts), and per
   * worker how many rows it has taken the others' sums of (`whole`). A worker decodes up to
   * `slack` rows ahead of the last row whose sums it has whole (JpegProjectionJob.ringSlack).
   */
  share?: { columns: [number, number][]; slots: Float32Array; rowFloats: number; published: Int32Array; whole: Int32Array; slack: number };
  /** Fresh planes whose pages the main thread touches from the bottom up (jpeg-stack.ts touchRows): a worker takes each MCU row (3) before it stores it, or waits while it is being touched (1). */
  rowState?: Int32Array;
  /** Each plane's values at every step-th pixel, gathered as this worker forms its columns (JpegProjectionJob.strided). */
  strided?: { step: number; values: Float32Array[] };
  /** With `share`: the weights of every image of the stack (as `projection`), for the outputs' constants. */
  stackProjection?: Float32Array;
  /** This worker's place among the job's (its progress slot and its place in `share`). */
  worker?: number;
  /** Shared progress, one slot per worker: the thousandths of its MCU rows decoded (jpeg-stack.ts polls it). */
  progress?: Int32Array;
  /** Keep the decoded coefficients of these files, for the next job's `replay` (with `replay`: keep those replayed, for another). */
  keep?: boolean;
  /** Project the coefficients kept by this worker's last job where it kept these files' (else decode them again). */
  replay?: boolean;
  samplePixels?: Int32Array;
  /** N × 3S, shared: this worker's images' rows. */
  samples?: Float32Array;
  sampleLut?: Float32Array;
}

/** Quantization ranges (quantileRange over all of each array: a strided sample gathered by a projection's `strided`). */
export interface JpegRangesMessage {
  type: 'ranges';
  values: Float32Array[];
}

/** lptm's codes from a separable PTM fit's, in place, on pixels start … end − 1 (core/jpeg-dct.ts lrgbCodes; pipeline.ts jpegLrgb). */
export interface JpegLrgbMessage {
  type: 'lrgb';
  files: Uint16Array[];
  start: number;
  end: number;
  codes: { lo: number[]; step: number[] };
  transform: { terms: number; q: number[] };
  lo: number[];
  inv: number[];
}

export type JpegWorkerReply = { type: 'done'; seconds: number } | { type: 'ranges'; ranges: PlaneRange[] } | { type: 'error'; message: string; input: boolean };

/** What this worker's last job kept (JpegJobMessage.keep), until the next job. */
let kept: { files: string[]; layouts: JpegLayout[]; coefficients: KeptCoefficients } | null = null;

/**
 * The instance of this worker's last projection that kept nothing, for its next projection to
 * work in (JpegProjectionJob.reuse) rather than allocate a fresh memory beside it; let go
 * when the worker is lent to the plane writer.
 */
let spare: unknown = null;

/** A file this worker cannot read: the user's error, naming it. */
function cannotRead(file: string, e: unknown): Error {
  return Object.assign(new Error(`${file}: cannot read the image (${(e as NodeJS.ErrnoException).code ?? (e as Error).message})`), { input: true });
}

async function run(job: JpegJobMessage): Promise<void> {
  const replay = job.replay && kept && kept.files.length === job.files.length && kept.files.every((f, i) => f === job.files[i]) ? kept : null;
  kept = null;
  const layouts: JpegLayout[] = replay ? replay.layouts : [];
  // (each file's headers read first; its entropy-coded data then straight into the projection's memory, below)
  const opened: { fd: number; bytes: number }[] = [];
  try {
    for (const file of replay ? [] : job.files) {
      let fd: number;
      let head: Buffer;
      let bytes: number;
      try {
        fd = openSync(file, 'r');
        opened.push({ fd, bytes: 0 });
        bytes = fstatSync(fd).size;
        head = Buffer.alloc(Math.min(bytes, JPEG_HEADER_BYTES));
        readSync(fd, head, 0, head.length, 0);
      } catch (e) {
        throw cannotRead(file, e);
      }
      opened[opened.length - 1].bytes = bytes;
      const layout = parseJpeg(new Uint8Array(head.buffer, head.byteOffset, head.length));
      if (typeof layout === 'string') throw Object.assign(new Error(`${file}: cannot decode the image (${layout})`), { input: true });
      layouts.push(layout);
    }
    await project(job, replay, layouts, opened);
  } finally {
    for (const { fd } of opened) closeSync(fd);
  }
}

async function project(job: JpegJobMessage, replay: typeof kept, layouts: JpegLayout[], opened: { fd: number; bytes: number }[]): Promise<void> {
  const t0 = performance.now();
  const samples = job.samples && job.samplePixels ? job.samples.subarray(job.first * 3 * job.samplePixels.length) : undefined;
  const { planes, share, worker: index = 0, rowState } = job;
  const beforeStore = rowState
    ? (row: number): void => {
        if (Atomics.compareExchange(rowState, row, 0, 3) === 1) while (Atomics.load(rowState, row) === 1) Atomics.wait(rowState, row, 1, 200);
      }
    : undefined;
  const onRingRow = share
    ? (row: number, last: boolean): number => {
        const { slots, rowFloats, published, columns, whole, slack } = share;
        const k = published.length - 1;
        const count = slack + 2;
        // the MCUs each worker forms its pixels from; with two, each sends the other just its MCUs' sums (with more, all)
        const need = columns.map(([x0, x1]) => projection.ringColumns(x0, x1));
        const all = projection.ringColumns(0, columns[k - 1][1]);
        const sent = (w: number) => (k === 2 ? need[1 - w] : all);
        const slot = (w: number, r: number): number => (count * w + (r % count)) * rowFloats;
        const waitFor = (counts: Int32Array, w: number, value: number): void => {
          while (Atomics.load(counts, w) < value) {
            if (Atomics.load(published, k) !== 0) throw new Error('stopped: another JPEG worker failed');
            Atomics.wait(counts, w, Atomics.load(counts, w), 200);
          }
        };
        // this row goes into the slot of row − count, once every other worker has taken that row
        for (let w = 0; w < k; w++) if (w !== index) waitFor(whole, w, row - count + 1);
        projection.publishRingRow(row, slots, slot(index, row), sent(index));
        Atomics.store(published, index, row + 1);
        Atomics.notify(published, index);
        // the others' partial sums of each row in turn, in worker order (the sums do not depend
        // on timing): waiting only for a row this worker is more than `slack` rows ahead of, or at the last
        const allPublished = (r: number): boolean => {
          for (let w = 0; w < k; w++) if (w !== index && Atomics.load(published, w) <= r) return false;
          return true;
        };
        let done = Atomics.load(whole, index);
        while (done <= row) {
          if (!(last || row - done >= slack) && !allPublished(done)) break;
          for (let w = 0; w < k; w++) {
            if (w === index) continue;
            waitFor(published, w, done + 1);
            projection.addRingRow(done, slots.subarray(slot(w, done), slot(w, done) + rowFloats), sent(w), need[index]);
          }
          done++;
          Atomics.store(whole, index, done);
          Atomics.notify(whole, index);
        }
        return done;
      }
    : undefined;
  const projection = new JpegProjection({
    ...job,
    jpegs: layouts.map(() => new Uint8Array(0)),
    ...(replay ? {} : { fileBytes: opened.map((o) => o.bytes) }),
    layouts,
    samples,
    planes,
    ...(share ? { columns: share.columns[index], onRingRow, ringSlack: share.slack } : {}),
    ...(beforeStore ? { beforeStore } : {}),
    keep: job.keep && !replay,
    replay: replay?.coefficients,
    ...(replay || !spare ? {} : { reuse: spare }),
  });
  spare = null;
  layouts.forEach((l, i) => {
    if (replay) return;
    const region = projection.fileRegion(i);
    for (let at = 0; at < region.length; ) {
      let got: number;
      try {
        got = readSync(opened[i].fd, region, at, region.length - at, l.scanStart + at);
      } catch (e) {
        throw cannotRead(job.files[i], e);
      }
      if (got === 0) throw Object.assign(new Error(`${job.files[i]}: cannot decode the image (the file changed while it was read)`), { input: true });
      at += got;
    }
  });
  try {
    const { progress } = job;
    if (progress)
      while (projection.step()) {
        const p = projection.progress;
        Atomics.store(progress, index, Math.floor((1000 * p.done) / Math.max(1, p.rows)));
      }
    projection.finish();
    // (a replay leaves the kept coefficients as they were: they serve the next one too)
    const coefficients = job.keep ? (replay ? replay.coefficients : projection.kept()) : null;
    if (coefficients) kept = { files: job.files, layouts, coefficients };
    else if (!replay) spare = projection.instance;
  } catch (e) {
    if (e instanceof JpegDataError) throw Object.assign(new Error(`${job.files[e.image]}: cannot decode the image (${e.message})`), { input: true });
    throw e;
  }
  parentPort?.postMessage({ type: 'done', seconds: (performance.now() - t0) / 1000 } satisfies JpegWorkerReply);
}

parentPort?.on('message', (job: JpegJobMessage | JpegRangesMessage | JpegLrgbMessage) => {
  if (endsWorker(job)) return;
  // (lent to the plane writer once the projection is done: JpegWorkers.lend)
  if (planeEncoderMessage(job)) {
    spare = null;
    return;
  }
  if (job.type === 'ranges') {
    parentPort?.postMessage({ type: 'ranges', ranges: job.values.map((v) => quantileRange(v, undefined, v.length)) } satisfies JpegWorkerReply);
    return;
  }
  if (job.type === 'lrgb') {
    try {
      lrgbCodes(job.files, job.start, job.end, job.codes, job.transform, job.lo, job.inv);
      parentPort?.postMessage({ type: 'done', seconds: 0 } satisfies JpegWorkerReply);
    } catch (e) {
      parentPort?.postMessage({ type: 'error', message: (e as Error).message, input: false } satisfies JpegWorkerReply);
    }
    return;
  }
  run(job).catch((e: Error & { input?: boolean }) => parentPort?.postMessage({ type: 'error', message: e.message, input: e.input === true } satisfies JpegWorkerReply));
});
