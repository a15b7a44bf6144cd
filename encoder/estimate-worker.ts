/** Worker thread: runs the estimator pool's jobs (folds of held-out estimates, PCA models; estimate-pool.ts runWork). */
import { parentPort, workerData } from 'node:worker_threads';
import { collectGarbage } from './gc.ts';
import { endsWorker } from './end-worker.ts';
import type { EstimateInput } from './estimate.ts';
import { runWork } from './estimate-pool.ts';

let input: EstimateInput | null = null;

parentPort!.on('message', async (msg: { id: number; input?: EstimateInput; work?: Parameters<typeof runWork>[1] }) => {
  if (endsWorker(msg)) return;
  if (msg.input) {
    input = msg.input;
    return;
  }
  try {
    if (!msg.work) throw new Error('estimate worker: no job');
    const result = await runWork(input, msg.work);
    if ((workerData as { collect?: boolean } | undefined)?.collect) collectGarbage();
    parentPort!.postMessage({ id: msg.id, ok: true, result });
  } catch (e) {
    parentPort!.postMessage({ id: msg.id, ok: false, message: (e as Error).message });
  }
});
