/**
 * The JPEG coefficient path of the pipeline: a stack of baseline JPEG files fitted on
 * display values (a linear LUT) is projected on its DCT coefficients (core/jpeg-dct.ts),
 * on worker threads, without decoding any image to pixels or holding the stack.
 *
 * - The samples alone (for a fit that needs them first: pca): the workers share the
 *   images, each decoding its run of files (entropy decoding only, and the samples' pixels).
 * - Each worker can keep its files' coefficients from the samples pass (compactly, about
 *   3 bytes each: keepsCoefficients) and replay them in the planes' pass, which then
 *   decodes no file again.
 * - The planes (with the samples, where asked): again the workers share the images, and
 *   each projects its own into every row of MCUs; the first copies its rows into the
 *   shared planes, the next adds its own to a row once the one before has (in that order,
 *   whatever the timing, so the planes do not depend on it). Entropy decoding cannot start
 *   mid-file, which rules out sharing the rows instead: a lower band's worker would decode
 *   the rows above it too.
 */
import { promises as fs } from 'node:fs';
import os from 'node:os';
import { Worker } from 'node:worker_threads';
import { endWorker } from './end-worker.ts';
import { JPEG_HEADER_BYTES, keepRoom, mcuGeometry, parseJpeg, ringRowFloats, sameGeometry, type JpegLayout } from '../core/jpeg-dct.ts';
import { InputError, type Capture } from './read-stack.ts';
import { touchedOnceFloat32, touchedOnceUint16 } from './touched-once.ts';
import type { PlaneCodes, PlaneRange } from '../core/quantize.ts';
import type { JpegJobMessage, JpegLrgbMessage, JpegRangesMessage, JpegWorkerReply } from './jpeg-worker.ts';

/** How often the workers' progress is read while they decode. */
const PROGRESS_MS = 100;

/**
 * The layouts of a capture's files where its whole stack can be projected on coefficients
 * (8-bit baseline YCbCr JPEG of one geometry), else null.
 */
export async function jpegStackLayouts(capture: Capture): Promise<JpegLayout[] | null> {
  if (capture.depth !== 8 || capture.images.length === 0) return null;
  const layouts: JpegLayout[] = [];
  const head = Buffer.alloc(JPEG_HEADER_BYTES);
  for (const image of capture.images) {
    let file;
    try {
      file = await fs.open(image.absolutePath, 'r');
      const { bytesRead } = await file.read(head, 0, JPEG_HEADER_BYTES, 0);
      const layout = parseJpeg(new Uint8Array(head.buffer, head.byteOffset, bytesRead));
      if (typeof layout === 'string' || layout.width !== capture.width || layout.height !== capture.height) return null;
      layouts.push(layout);
    } catch {
      return null;
    } finally {
      await file?.close();
    }
  }
  return sameGeometry(layouts) ? layouts : null;
}

/**
 * Whether the samples pass keeps the files' coefficients for the projection pass (which then
 * decodes nothing again): where what it keeps (about 3.2 bytes per byte of the bench's
 * files; EXPECTED_KEPT_PER_BYTE here, to be safe; the room set aside per file is core's keepRoom) stays under KEEP_STACK_SHARE of the decoded stack,
 * and each worker's room under KEEP_WORKER_BYTES (a WebAssembly memory holds 4 GB at most).
 */
export async function keepsCoefficients(capture: Capture, layouts: JpegLayout[], threads: number): Promise<boolean> {
  const n = capture.images.length;
  const k = Math.min(JpegWorkers.count(threads), n);
  const sizes = await fileSizes(capture);
  let kept = 0;
  for (let j = 0; j < k; j++) {
    let room = 0;
    const [first, end] = share(j, sizes, capture.width * capture.height, k);
    for (let i = first; i < end; i++) {
      room += keepRoom(layouts[i], sizes[i]);
      kept += EXPECTED_KEPT_PER_BYTE * (sizes[i] - layouts[i].scanStart);
    }
    if (room > KEEP_WORKER_BYTES) return false;
  }
  return kept <= KEEP_STACK_SHARE * capture.width * capture.height * 3 * n;
}
const EXPECTED_KEPT_PER_BYTE = 3.5;
const KEEP_STACK_SHARE = 0.4;
const KEEP_WORKER_BYTES = 2 ** 31;

/**
 * The images [first, end) of worker j of k: consecutive runs of about equal work, the same
 * in every pass (a replay needs the files its worker kept), each at least one image. A
 * file's work is taken as its bytes plus a tenth of a byte a pixel: entropy decoding goes
 * with the compressed bytes, the samples and the blocks with the pixels (on the bench's
 * 4096² stack the first 30 files are 25 % larger than the last 30, and with 30 images
 * each their worker took 20 % longer).
 */
export function share(j: number, sizes: readonly number[], pixels: number, k: number): [number, number] {
  const n = sizes.length;
  const cum = [0];
  for (const b of sizes) cum.push(cum[cum.length - 1] + b + pixels / 10);
  const cut = (q: number): number => {
    if (q === 0) return 0;
    if (q === k) return n;
    const target = (cum[n] * q) / k;
    let m = 1;
    while (m < n && cum[m] < target) m++;
    if (target - cum[m - 1] < cum[m] - target) m--;
    return Math.min(n - (k - q), Math.max(q, m));
  };
  return [cut(j), cut(j + 1)];
}

/** The sizes of the capture's files, in bytes. */
async function fileSizes(capture: Capture): Promise<number[]> {
  return Promise.all(capture.images.map(async (im) => (await fs.stat(im.absolutePath)).size));
}

/** A LUT as a line (value of byte v = scale · v + shift), or null where it is not one. */
export function linearLut(lut: Float32Array): { scale: number; shift: number } | null {
  if (lut.length !== 256) return null;
  const shift = lut[0];
  const scale = (lut[255] - lut[0]) / 255;
  for (let v = 0; v < 256; v++) if (Math.abs(lut[v] - (shift + scale * v)) > 1e-6 * Math.max(1, Math.abs(lut[v]))) return null;
  return { scale, shift };
}

export interface JpegFit {
  mode: 'separable' | 'joint';
  projection: Float32Array;
  offset: Float32Array;
  outputs: number;
  /** Number of planes written (separable 3T, joint K). */
  planes: number;
}

/**
 * Touch every memory page of fresh planes, from the last MCU row up, one row at a time,
 * until a worker (they store every row, from the top) has taken the next one (`rowState`
 * per MCU row: 0 untouched, 1 being touched here, 2 touched, 3 a worker's; a worker waits
 * for a row in state 1). The kernel zeroes each page on its first touch: at 4096² × 18
 * planes about a second of CPU on the bench machine. This thread has nothing else to do
 * while the workers decode, and takes the time they leave when one waits for another's
 * rows. The values written are the zeros already there.
 */
export async function touchRows(planes: (Float32Array | Uint16Array)[], rowState: Int32Array, rowValues: number, planeValues: number, stop: () => boolean): Promise<void> {
  for (let r = rowState.length - 1; r >= 0 && !stop(); r--) {
    if (Atomics.compareExchange(rowState, r, 0, 1) !== 0) return;
    const end = Math.min(planeValues, (r + 1) * rowValues);
    for (const p of planes) {
      // (a value every 4 KiB page)
      const page = 4096 / p.BYTES_PER_ELEMENT;
      for (let i = r * rowValues; i < end; i += page) p[i] = 0;
    }
    Atomics.store(rowState, r, 2);
    Atomics.notify(rowState, r);
    await new Promise<void>((resolve) => setImmediate(resolve));
  }
}

/** Most MCU rows a worker decodes ahead of the last row whose sums it has whole (ringSlack). */
const MAX_RING_SLACK = 8;
/** Memory the slack's rows may take, all workers together (their rings and slots). */
const RING_SLACK_BYTES = 96e6;

/**
 * How many MCU rows each of `k` workers that share a stack's rows may decode ahead of the
 * last one it has the others' sums of (JpegProjectionJob.ringSlack): each such row takes
 * one more ring row and one more slot (`rowFloats` each) per worker. In step with no slack,
 * the workers waited for each other's rows for 0.1 s each at 4096² × 60 (ptm 18) in a quiet
 * hour, and for up to 1.1 s in a noisy one, when one core ran slower than the other for a while.
 */
export function ringSlack(k: number, rowFloats: number): number {
  return Math.max(0, Math.min(MAX_RING_SLACK, Math.floor(RING_SLACK_BYTES / (k * 2 * 4 * rowFloats))));
}

/** Worker threads lent on (JpegWorkers.lending), for their borrower to end (close(), which may be called again). */
export interface LentThreads {
  workers: readonly Worker[];
  close(): Promise<void>;
}

/** Worker threads for the coefficient path; close them when done. */
export class JpegWorkers {
  private readonly workers: Worker[];

  /** `workers`: how many (default: as many as `threads` asks for on this machine; tests ask for more than its cores). */
  constructor(threads: number, workers = JpegWorkers.count(threads)) {
    this.workers = Array.from({ length: workers }, () => new Worker(new URL('./jpeg-worker-entry.mjs', import.meta.url)));
  }

  /** How many workers `threads` asks for. */
  static count(threads: number): number {
    return Math.max(1, Math.min(threads, os.availableParallelism?.() ?? threads));
  }

  /**
   * The samples (N × 3S) of `samplePixels` through `lut`, the images shared among the
   * workers; with `keep`, each worker keeps its files' coefficients for project()'s `replay`
   * (keepsCoefficients says where that fits).
   */
  async samples(capture: Capture, lut: Float32Array, samplePixels: Int32Array, onDecode?: (done: number, total: number) => void, keep = false): Promise<Float32Array> {
    const n = capture.images.length;
    const samples = touchedOnceFloat32(n * 3 * samplePixels.length);
    const k = Math.min(this.workers.length, n);
    const progress = new Int32Array(new SharedArrayBuffer(4 * k));
    const sizes = await fileSizes(capture);
    await this.reporting(progress, n, onDecode, () =>
      Promise.all(
        Array.from({ length: k }, (_, j) => {
          const [first, end] = share(j, sizes, capture.width * capture.height, k);
          return this.run(j, { ...this.base(capture, first, end), mode: 'separable', outputs: 0, projection: new Float32Array(0), offset: new Float32Array(0), scale: 1, shift: 0, samplePixels, samples, sampleLut: lut, worker: j, progress, keep });
        }),
      ),
    );
    return samples;
  }

  /**
   * The planes of `fit` (shared memory, full size), the images shared among the workers:
   * each hands its partial sums of every row of MCUs to the others and forms its own run of
   * MCU columns from the sums of all (JpegJobMessage.share), while this thread touches the
   * fresh planes' pages (touchRows); with `sampling`, the samples too. `replay`: from the coefficients the workers kept;
   * `keepAfter`: they keep them for another replay; `into`: the planes of an earlier job to
   * project into (overwritten); `strided`: each plane's values at every step-th pixel
   * gathered into `values` as they are formed (JpegProjectionJob.strided); `slack`: the rows
   * a worker may decode ahead of the others' sums (default ringSlack's; the planes are the same for any).
   */
  async project(
    capture: Capture,
    layouts: JpegLayout[],
    fit: JpegFit,
    line: { scale: number; shift: number },
    sampling?: { samplePixels: Int32Array; samples: Float32Array; lut: Float32Array },
    onRows?: (rows: number, total: number) => void,
    replay = false,
    more: { keepAfter?: boolean; into?: Float32Array[]; strided?: { step: number; values: Float32Array[] }; slack?: number } = {},
  ): Promise<Float32Array[]> {
    return (await this.projectPlanes(capture, layouts, fit, line, sampling, onRows, replay, more)) as Float32Array[];
  }

  /**
   * project() of a separable fit, the planes held as 16-bit codes (`codes`; half the memory:
   * at 4096² with 18 planes 0.6 GB less to allocate and fill), one array a plane file (its
   * three planes interleaved, 3 codes a pixel); `clamped` (one per plane) is set to 1 for a
   * plane where a value fell outside its codes' range. `into`: an earlier job's code files to
   * overwrite (a second projection takes no more memory than the first).
   */
  async projectCodes(
    capture: Capture,
    layouts: JpegLayout[],
    fit: JpegFit,
    line: { scale: number; shift: number },
    codes: { codes: PlaneCodes; clamped: Int32Array },
    sampling?: { samplePixels: Int32Array; samples: Float32Array; lut: Float32Array },
    onRows?: (rows: number, total: number) => void,
    more: { strided?: { step: number; values: Float32Array[] }; into?: Uint16Array[] } = {},
  ): Promise<Uint16Array[]> {
    return (await this.projectPlanes(capture, layouts, fit, line, sampling, onRows, false, { ...more, ...codes })) as Uint16Array[];
  }

  private async projectPlanes(
    capture: Capture,
    layouts: JpegLayout[],
    fit: JpegFit,
    line: { scale: number; shift: number },
    sampling: { samplePixels: Int32Array; samples: Float32Array; lut: Float32Array } | undefined,
    onRows: ((rows: number, total: number) => void) | undefined,
    replay: boolean,
    more: { keepAfter?: boolean; into?: (Float32Array | Uint16Array)[]; strided?: { step: number; values: Float32Array[] }; codes?: PlaneCodes; clamped?: Int32Array; slack?: number },
  ): Promise<(Float32Array | Uint16Array)[]> {
    const { width, height } = capture;
    const n = capture.images.length;
    // (into: the shared planes of an earlier job, overwritten: each worker stores its columns of every row)
    // (codes: one array a plane file, its three planes' codes interleaved)
    const perPixel = more.codes ? 3 : 1;
    const count = more.codes ? fit.outputs : fit.planes;
    const fresh = (): Float32Array | Uint16Array => (more.codes ? touchedOnceUint16(3 * width * height) : touchedOnceFloat32(width * height));
    const planes: (Float32Array | Uint16Array)[] = more.into ? more.into.slice(0, count) : Array.from({ length: count }, fresh);
    const kind = more.codes ? Uint16Array : Float32Array;
    if (planes.length < count || planes.some((p) => !(p instanceof kind) || p.length !== perPixel * width * height || !(p.buffer instanceof SharedArrayBuffer))) throw new Error('JpegWorkers.project: the planes to reuse are too few, of another size or kind, or not shared');
    const g = mcuGeometry(layouts[0]);
    const k = Math.min(this.workers.length, n);
    // each worker forms a run of whole MCU columns from the sums of all (JpegJobMessage.share)
    const mcuWidth = 8 * g.hmax;
    const columns = (j: number): [number, number] => [Math.min(width, Math.round((j * g.mcux) / k) * mcuWidth), Math.min(width, Math.round(((j + 1) * g.mcux) / k) * mcuWidth)];
    const t = fit.outputs;
    const rowFloats = ringRowFloats(layouts[0], t);
    const published = new Int32Array(new SharedArrayBuffer(4 * (k + 1)));
    const slack = k > 1 && t > 0 ? (more.slack ?? ringSlack(k, rowFloats)) : 0;
    const slots = k > 1 && t > 0 ? touchedOnceFloat32((slack + 2) * k * rowFloats) : null;
    const whole = new Int32Array(new SharedArrayBuffer(4 * k));
    // fresh planes: their pages touched here from the last MCU row up while the workers decode (see touchRows)
    const rowState = more.into || t === 0 ? undefined : new Int32Array(new SharedArrayBuffer(4 * g.mcuy));
    const per = fit.mode === 'separable' ? 1 : 3;
    const progress = new Int32Array(new SharedArrayBuffer(4 * k));
    const sizes = await fileSizes(capture);
    const job = (j: number): JpegJobMessage => {
      const [first, end] = share(j, sizes, width * height, k);
      const m = end - first;
      const projection = new Float32Array(fit.outputs * per * m);
      for (let o = 0; o < fit.outputs; o++) projection.set(fit.projection.subarray(o * per * n + per * first, o * per * n + per * end), o * per * m);
      return {
        ...this.base(capture, first, end),
        mode: fit.mode,
        outputs: fit.outputs,
        projection,
        // (sharing: each worker forms whole sums, the offset and the constants of all images in them)
        offset: j === 0 || slots ? fit.offset : new Float32Array(fit.offset.length),
        ...line,
        planes,
        worker: j,
        ...(slots ? { share: { columns: Array.from({ length: k }, (_, w) => columns(w)), slots, rowFloats, published, whole, slack }, stackProjection: fit.projection } : {}),
        ...(rowState ? { rowState } : {}),
        ...(more.strided ? { strided: more.strided } : {}),
        ...(more.codes ? { codes: more.codes, clamped: more.clamped } : {}),
        progress,
        replay,
        ...(replay && more.keepAfter ? { keep: true } : {}),
        ...(sampling ? { samplePixels: sampling.samplePixels, samples: sampling.samples, sampleLut: sampling.lut } : {}),
      };
    };
    let failed = false;
    try {
      // (once every worker decodes: before that their start, reading the files, is what the others wait for)
      const decoding = (): boolean => progress.every((p) => p > 0);
      const touching = rowState
        ? (async () => {
            while (!failed && !decoding()) await new Promise((resolve) => setTimeout(resolve, 5));
            await touchRows(planes, rowState, perPixel * 8 * g.vmax * width, perPixel * width * height, () => failed);
          })()
        : undefined;
      await this.reporting(progress, height, onRows, () =>
        Promise.all([
          ...Array.from({ length: k }, (_, j) =>
            this.run(j, job(j)).catch((e: unknown) => {
              failed = true;
              throw e;
            }),
          ),
          touching,
        ]),
      );
    } catch (e) {
      failed = true;
      // the others stop at their next row
      Atomics.store(published, k, 1);
      Atomics.notify(published, k);
      for (let j = 0; j < k; j++) {
        Atomics.notify(published, j);
        Atomics.notify(whole, j);
      }
      throw e;
    }
    return planes;
  }

  /**
   * Runs `work`, reporting its progress as `total` times the workers' mean share of rows
   * decoded (polled from `progress`), short of `total` until the work is done, then `total` once.
   */
  private async reporting(progress: Int32Array, total: number, report: ((done: number, total: number) => void) | undefined, work: () => Promise<unknown>): Promise<void> {
    if (!report) {
      await work();
      return;
    }
    let last = -1;
    const poll = (): void => {
      let sum = 0;
      for (let j = 0; j < progress.length; j++) sum += Atomics.load(progress, j);
      const done = Math.min(total - 1, Math.floor((total * sum) / (1000 * progress.length)));
      if (done > last) report((last = done), total);
    };
    const timer = setInterval(poll, PROGRESS_MS);
    try {
      await work();
    } finally {
      clearInterval(timer);
    }
    report(total, total);
  }

  /**
   * quantileRange of each of `values` (over all of it: a projection's `strided` sample), the
   * arrays shared among the workers (at 4096² with 27 planes 0.2 s on one thread, which the
   * main thread would spend after the projection instead of settling the fit).
   */
  async ranges(values: Float32Array[]): Promise<PlaneRange[]> {
    const k = Math.min(this.workers.length, values.length);
    const out: PlaneRange[] = new Array(values.length);
    await Promise.all(
      Array.from({ length: k }, async (_, j) => {
        const mine = values.map((_, p) => p).filter((p) => p % k === j);
        const got = await this.run(j, { type: 'ranges', values: mine.map((p) => values[p]) });
        if (!got || got.length !== mine.length) throw new Error('JPEG worker failed: no quantization ranges');
        mine.forEach((p, m) => (out[p] = got[m]));
      }),
    );
    return out;
  }

  /**
   * lptm's codes from a separable PTM fit's, in place (core/jpeg-dct.ts lrgbCodes), the pixels
   * split among the workers (idle once the planes are made).
   */
  async lrgbCodes(files: Uint16Array[], pixels: number, codes: PlaneCodes, transform: { terms: number; q: ArrayLike<number> }, lo: number[], inv: number[]): Promise<void> {
    const k = this.workers.length;
    const part = Math.ceil(pixels / k / 4) * 4;
    const message = { type: 'lrgb' as const, files, codes: { lo: Array.from(codes.lo), step: Array.from(codes.step) }, transform: { terms: transform.terms, q: Array.from(transform.q) }, lo, inv };
    await Promise.all(Array.from({ length: k }, (_, j) => this.run(j, { ...message, start: Math.min(pixels, j * part), end: Math.min(pixels, (j + 1) * part) })));
  }

  async close(): Promise<void> {
    await Promise.all(this.workers.map((w) => endWorker(w)));
  }

  /**
   * The workers' end, for a function that may lend them on with its result (lend: the
   * result's caller then closes them, PipelineResult.lent) or not (closeUnlent, in its
   * `finally`, closes them unless they were lent).
   */
  lending(): { lend<T extends object>(result: T): T & { lent: LentThreads }; closeUnlent(): Promise<void> } {
    let lent = false;
    let closing: Promise<void> | undefined;
    return {
      lend: (result) => {
        lent = true;
        // (once: the borrower may end them as soon as it is done, and again in its finally)
        return { ...result, lent: { workers: this.workers, close: () => (closing ??= this.close()) } };
      },
      closeUnlent: async () => {
        if (!lent) await this.close();
      },
    };
  }

  private base(capture: Capture, first: number, end: number): Pick<JpegJobMessage, 'type' | 'files' | 'first'> {
    return { type: 'jpeg', files: capture.images.slice(first, end).map((im) => im.absolutePath), first };
  }

  /** Runs one job on worker i: a projection resolves with nothing, a ranges job with its ranges. */
  private run(i: number, job: JpegJobMessage | JpegRangesMessage | JpegLrgbMessage): Promise<PlaneRange[] | undefined> {
    const worker = this.workers[i];
    return new Promise<PlaneRange[] | undefined>((resolve, reject) => {
      const cleanup = (): void => {
        worker.off('message', onMessage);
        worker.off('error', onError);
        worker.off('exit', onExit);
      };
      const onMessage = (reply: JpegWorkerReply): void => {
        cleanup();
        if (reply.type === 'done') resolve(undefined);
        else if (reply.type === 'ranges') resolve(reply.ranges);
        else reject(reply.input ? new InputError(reply.message) : new Error(`JPEG worker failed: ${reply.message}`));
      };
      const onError = (e: Error): void => {
        cleanup();
        reject(e);
      };
      const onExit = (code: number): void => {
        cleanup();
        reject(new Error(`JPEG worker exited (code ${code})`));
      };
      worker.on('message', onMessage);
      worker.on('error', onError);
      worker.on('exit', onExit);
      worker.postMessage(job);
    });
  }
}
