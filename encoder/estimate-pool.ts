/**
 * Held-out estimates on worker threads, so they run beside the main thread's work (the
 * fit and projection of the likely choice) and on both cores at once. The workers start
 * when the pool is created (early in an encode: their start-up overlaps decoding); the
 * estimate input is shared with them once, in shared memory. Each fold of a family is a
 * job of its own, so a caller with nothing else to do can take queued folds itself
 * (`helpInline`); so is a PCA model built ahead for --basis auto (`buildPca`).
 *
 * With one thread, or where workers cannot start, the estimates run inline.
 */
import { Worker } from 'node:worker_threads';
import { endWorker } from './end-worker.ts';
import { estimateFold, estimateFolds, foldCost, mergeFolds, type Estimate, type EstimateInput, type Family, type FoldSums } from './estimate.ts';
import { buildPcaModel, type PcaModel } from './fits.ts';
import { srgbToLinear } from '../core/color.ts';
import type { Vec3 } from '../core/lights.ts';
import type { SampleMatrix } from '../core/fit.ts';

/** A copy of a sample matrix in shared memory, of the same element type. */
function sharedCopy(y: SampleMatrix): SampleMatrix {
  const copy = y instanceof Float32Array ? new Float32Array(new SharedArrayBuffer(y.length * 4)) : new Float64Array(new SharedArrayBuffer(y.length * 8));
  copy.set(y);
  return copy;
}

/** A PCA model to build on a worker (buildPcaModel's arguments; linear: on srgbToLinear of the values). */
export interface PcaRequest {
  maxPlanes: number;
  resolution: number;
  lights: Vec3[];
  /** N × 3S values, in shared memory (copied there otherwise). */
  y: SampleMatrix;
  samples: number;
  linear: boolean;
}

type Work = { kind: 'fold'; family: Family; fold: number } | { kind: 'pca'; request: PcaRequest };

interface Job {
  id: number;
  work: Work;
  /** The input set when the job was asked for (what a job run on this thread reads; workers have it already). */
  input: EstimateInput | null;
  /** Jobs of higher priority are handed out first (ties in the order queued). */
  priority: number;
  /** Checked when the job's turn comes: a job no longer wanted resolves to undefined without running. */
  wanted?: () => boolean;
  resolve: (v: unknown) => void;
  reject: (e: Error) => void;
}

interface Slot {
  worker: Worker;
  /** The job it runs, if any. */
  job: Job | null;
}

export class EstimatorPool {
  private slots: Slot[] = [];
  private queue: Job[] = [];
  private nextId = 0;
  private input: EstimateInput | null = null;
  private failed: Error | null = null;
  private closing = false;
  /** Every fold asked for since the input was set, by family and fold. */
  private folds = new Map<string, Promise<FoldSums>>();

  /**
   * `threads` workers (none: estimates run inline on the caller's thread); `entry` is the
   * worker script (tests). `lazy`: the workers start when the input is set, not now (a
   * streamed encode asks for estimates only once its last image is decoded, and an idle
   * worker holds about 40 MB meanwhile).
   */
  constructor(
    private readonly threads: number,
    private readonly entry = new URL('./estimate-worker-entry.mjs', import.meta.url),
    lazy = false,
    /**
     * Workers collect their garbage after each job (autoWalkRoom's tight walks): V8 lets a
     * worker's freed arrays pile up for a while before it collects, and on realrti item3 (one
     * worker, 60 000 random pixels) the walk peaked 9–14 MB lower with it.
     */
    private readonly collect = false,
  ) {
    if (!lazy) this.start();
  }

  private started = false;

  private start(): void {
    if (this.started) return;
    this.started = true;
    const { threads, entry } = this;
    for (let i = 0; i < threads; i++) {
      const worker = new Worker(entry, { workerData: { collect: this.collect } });
      worker.unref();
      const slot: Slot = { worker, job: null };
      worker.on('message', (msg: { id: number; ok: boolean; result?: unknown; message?: string }) => {
        const job = slot.job;
        slot.job = null;
        if (job && job.id === msg.id) {
          if (msg.ok) job.resolve(msg.result);
          else job.reject(new Error(`estimate worker failed: ${msg.message}`));
        }
        this.dispatch();
      });
      worker.on('error', (e) => this.fail(e));
      worker.on('exit', (code) => {
        if (!this.closing) this.fail(new Error(`estimate worker exited (code ${code})`));
      });
      this.slots.push(slot);
    }
  }

  /** Whether the estimates run on the calling thread (no workers, or a worker failed). */
  get inline(): boolean {
    return this.threads === 0 || this.failed !== null || this.closing;
  }

  /** The samples every later estimate uses (shared with the workers, copied into shared memory unless already there). */
  setInput(input: EstimateInput): void {
    if (!this.closing) this.start();
    let display = input.display;
    if (!(display.buffer instanceof SharedArrayBuffer) && this.slots.length > 0) {
      display = sharedCopy(input.display);
    }
    this.input = { ...input, display };
    this.folds.clear();
    for (const s of this.slots) s.worker.postMessage({ id: -1, input: this.input });
  }

  /**
   * Estimates of one family (see estimateFamily) on the input's folds or the ones given:
   * each fold queued for the workers, merged in fold order. Queued folds are handed out
   * by `priority`, by default the family's expected cost (foldCost), so that the longest
   * jobs start first and the last ones to finish are short: queued in the order asked, a
   * walk ended with one pca fold running alone for 2 s at 4096² while the other core
   * waited.
   */
  async estimate(family: Family, foldsOf?: readonly number[], priority = foldCost(family)): Promise<Estimate[]> {
    const input = this.input;
    if (!input) throw new Error('EstimatorPool: setInput first');
    const folds = (foldsOf ?? estimateFolds(input)).map((fold) => this.fold(family, fold, priority));
    this.dispatch();
    return mergeFolds(input, family, await Promise.all(folds));
  }

  /** How many distinct (family, fold) jobs were asked for since the input was set. */
  get foldsAsked(): number {
    return this.folds.size;
  }

  /**
   * One fold of a family, queued once: asked again (another estimate of the same family),
   * the same result. A family cut down to some of its candidates (Family.only) takes the
   * whole family's fold where that was asked for (it holds the same estimates of them).
   */
  private fold(family: Family, fold: number, priority: number): Promise<FoldSums> {
    const key = `${familyKey(family)}#${fold}`;
    const { only, ...whole } = family;
    let result = this.folds.get(key) ?? (only ? this.folds.get(`${familyKey(whole)}#${fold}`) : undefined);
    if (!result) {
      result = this.submit<FoldSums>({ kind: 'fold', family, fold }, priority);
      this.folds.set(key, result);
    }
    return result;
  }

  /**
   * Build a PCA model on a worker, handed out by `priority` among the folds (undefined if
   * `wanted` says no when its turn comes). It runs beside the folds rather than on the
   * caller's thread, whose handing out of folds a long synchronous build would hold up.
   */
  buildPca(request: PcaRequest, priority: number, wanted?: () => boolean): Promise<PcaModel | undefined> {
    let y = request.y;
    if (!(y.buffer instanceof SharedArrayBuffer) && !this.inline) {
      y = sharedCopy(request.y);
    }
    const result = this.submit<PcaModel | undefined>({ kind: 'pca', request: { ...request, y } }, priority, wanted);
    this.dispatch();
    return result;
  }

  private submit<T>(work: Work, priority: number, wanted?: () => boolean): Promise<T> {
    return new Promise<T>((resolve, reject) => {
      const job: Job = { id: this.nextId++, work, input: this.input, priority, wanted, resolve: resolve as (v: unknown) => void, reject };
      if (this.inline) this.runHere([job]);
      else {
        this.start();
        this.enqueue(job);
      }
    });
  }

  private draining: Promise<void> | null = null;

  /**
   * Jobs run on this thread (a pool without workers, or whose workers failed or went): one
   * at a time, highest priority first (the order they are handed out to workers). Started
   * all at once, their arrays were all held together: `--basis auto --threads 1` on a 300 ×
   * 220 × 50 capture peaked at 363 MB (bar 313).
   */
  private runHere(jobs: readonly Job[]): void {
    for (const job of jobs) this.enqueue(job);
    void this.drainInline();
  }

  private drainInline(): Promise<void> {
    this.draining ??= (async () => {
      try {
        // (what the caller asks for in the same turn is queued first, and taken by priority)
        await new Promise((resolve) => setImmediate(resolve));
        for (let job = this.queue.shift(); job; job = this.queue.shift()) await this.runInline(job);
      } finally {
        this.draining = null;
      }
    })();
    return this.draining;
  }

  /** Run the queued folds on the calling thread (it has nothing else to do); resolves when the queue is empty. */
  async helpInline(): Promise<void> {
    // (without workers the queue is already being run here: wait for it)
    if (this.inline) return this.drainInline();
    for (let job = this.queue.shift(); job; job = this.queue.shift()) await this.runInline(job);
  }

  private runInline(job: Job): Promise<void> {
    if (job.wanted && !job.wanted()) {
      job.resolve(undefined);
      return Promise.resolve();
    }
    return runWork(job.input, job.work).then(job.resolve, job.reject);
  }

  /** Into the queue after every job of at least its priority. */
  private enqueue(job: Job): void {
    const at = this.queue.findIndex((j) => j.priority < job.priority);
    if (at < 0) this.queue.push(job);
    else this.queue.splice(at, 0, job);
  }

  private dispatch(): void {
    if (this.failed) return;
    for (const slot of this.slots) {
      let job: Job | undefined;
      while (!slot.job && (job = this.queue.shift())) {
        if (job.wanted && !job.wanted()) job.resolve(undefined);
        else {
          slot.job = job;
          slot.worker.postMessage({ id: job.id, work: job.work });
        }
      }
    }
  }

  /** A worker that cannot run (it failed to start, or crashed): every estimate runs inline from now on. */
  private fail(e: Error): void {
    if (this.failed) return;
    this.failed = e;
    this.runHere(this.strand());
  }

  /** Take every job off the workers and the queue (to run inline). */
  private strand(): Job[] {
    const stranded = [...this.slots.map((s) => s.job).filter((j): j is Job => j !== null), ...this.queue.splice(0)];
    for (const s of this.slots) s.job = null;
    return stranded;
  }

  /**
   * The caller will ask for nothing more (a fixed encode, once its colour profile is
   * chosen): the workers go now, with their memory (about 150 MB at 4096², each with
   * its copy of the samples), not when the pool's owner closes it after the projection.
   * A fold still queued or running (none, in that use) and any asked for later run inline.
   */
  release(): void {
    const stranded = this.strand();
    void this.close();
    this.runHere(stranded);
  }

  /** End the pool (its owner, when the encode is done). */
  async close(): Promise<void> {
    this.closing = true;
    const slots = this.slots.splice(0);
    // (a slot still running a job is stopped where it is: its result is no longer wanted)
    await Promise.all(slots.map((s) => (s.job ? s.worker.terminate() : endWorker(s.worker))));
  }
}

/** A family's identity for the fold cache: its fields in name order (the order they were written in does not matter). */
function familyKey(f: Family): string {
  return JSON.stringify(Object.keys(f).sort().map((k) => [k, f[k as keyof Family]]));
}

/** What a job computes, on whichever thread runs it (a worker, or the caller's when inline). */
export async function runWork(input: EstimateInput | null, work: Work): Promise<unknown> {
  if (work.kind === 'pca') {
    const r = work.request;
    return buildPcaModel(r.maxPlanes, r.resolution, r.lights, r.y, r.samples, undefined, r.linear ? srgbToLinear : undefined);
  }
  if (!input) throw new Error('estimate worker: no input');
  return estimateFold(input, work.family, work.fold);
}
