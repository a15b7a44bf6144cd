/**
 * Ending our worker threads: the parent posts END, the worker closes its port and exits once
 * its event loop is idle. `worker.terminate()` stops a thread wherever it is, and in Node 20
 * that can abort the whole process when V8 is compiling for the worker at that moment
 * (seen once in CI: "Assertion failed: (data.first) != nullptr" in NodePlatform::ForIsolate,
 * from a concurrent compile job; nodejs/node has several such terminate races). A worker
 * that has not ended after `timeoutMs` is terminated all the same.
 */
import { parentPort, type Worker } from 'node:worker_threads';

export const END = 'rti:end';

/** End `worker` (see above); resolves once it has exited. */
export async function endWorker(worker: Worker, timeoutMs = 5000): Promise<void> {
  // (threadId is -1 once the thread has stopped: its exit event has been and gone)
  if (worker.threadId < 0) return;
  const exited = new Promise<void>((resolve) => worker.once('exit', () => resolve()));
  worker.postMessage(END);
  const timer = setTimeout(() => void worker.terminate(), timeoutMs);
  try {
    await exited;
  } finally {
    clearTimeout(timer);
  }
}

/** In a worker's message handler: whether `message` is END (the port is then closed, and the thread exits once idle). */
export function endsWorker(message: unknown): boolean {
  if (message !== END) return false;
  parentPort?.close();
  return true;
}
