/**
 * Held-out estimates on worker threads, so they run beside the main thread's work (the
 * fit and projection of the likely choice) and on both cores at once. The workers start
 * when the pool is created (early in an encode: their start-up overlaps decoding); the
 * estimate input is shared with them once, in shared memory.
 *
 * With one thread, or where workers cannot start, the estimates run inline.
 */
import { Worker } from 'node:worker_threads';
import { estimateFamily, type Estimate, type EstimateInput, type Family } from './estimate.ts';

interface Pending {
  family: Family;
  resolve: (e: Estimate[]) => void;
  reject: (e: Error) => void;
}

interface Slot {
  worker: Worker;
  busy: boolean;
}

export class EstimatorPool {
  private slots: Slot[] = [];
  private queue: { family: Family; id: number }[] = [];
  private pending = new Map<number, Pending>();
  private nextId = 0;
  private input: EstimateInput | null = null;
  private failed: Error | null = null;

  private closing = false;

  /** `threads` workers (none: estimates run inline on the caller's thread); `entry` is the worker script (tests). */
  constructor(threads: number, entry = new URL('./estimate-worker-entry.mjs', import.meta.url)) {
    for (let i = 0; i < threads; i++) {
      const worker = new Worker(entry);
      worker.unref();
      const slot: Slot = { worker, busy: false };
      worker.on('message', (msg: { id: number; ok: boolean; estimates?: Estimate[]; message?: string }) => {
        slot.busy = false;
        const p = this.pending.get(msg.id);
        this.pending.delete(msg.id);
        if (msg.ok) p?.resolve(msg.estimates!);
        else p?.reject(new Error(`estimate worker failed: ${msg.message}`));
        this.dispatch();
      });
      worker.on('error', (e) => this.fail(e));
      worker.on('exit', (code) => {
        if (!this.closing) this.fail(new Error(`estimate worker exited (code ${code})`));
      });
      this.slots.push(slot);
    }
  }

  /** A worker that cannot run (it failed to start, or crashed): every estimate runs inline from now on. */
  private fail(e: Error): void {
    if (this.failed) return;
    this.failed = e;
    this.queue.length = 0;
    const pending = [...this.pending.values()];
    this.pending.clear();
    for (const p of pending) this.runInline(p);
  }

  private runInline(p: Pending): void {
    estimateFamily(this.input!, p.family).then(p.resolve, p.reject);
  }

  /** Whether the estimates run on the calling thread (no workers, or a worker failed). */
  get inline(): boolean {
    return this.slots.length === 0 || this.failed !== null;
  }

  /** The samples every later estimate uses (shared with the workers, copied into shared memory unless already there). */
  setInput(input: EstimateInput): void {
    let display = input.display;
    if (!(display.buffer instanceof SharedArrayBuffer) && this.slots.length > 0) {
      display = new Float64Array(new SharedArrayBuffer(input.display.length * 8));
      display.set(input.display);
    }
    this.input = { ...input, display };
    for (const s of this.slots) s.worker.postMessage({ id: -1, input: this.input });
  }

  /** Estimates of one family (see estimateFamily), on the first free worker. */
  estimate(family: Family): Promise<Estimate[]> {
    if (!this.input) return Promise.reject(new Error('EstimatorPool: setInput first'));
    if (this.slots.length === 0 || this.failed) return estimateFamily(this.input, family);
    const id = this.nextId++;
    const promise = new Promise<Estimate[]>((resolve, reject) => this.pending.set(id, { family, resolve, reject }));
    this.queue.push({ family, id });
    this.dispatch();
    return promise;
  }

  private dispatch(): void {
    for (const slot of this.slots) {
      if (slot.busy || this.queue.length === 0) continue;
      const job = this.queue.shift()!;
      slot.busy = true;
      slot.worker.postMessage({ id: job.id, family: job.family });
    }
  }

  async close(): Promise<void> {
    this.closing = true;
    await Promise.all(this.slots.map((s) => s.worker.terminate()));
    this.slots = [];
  }
}
