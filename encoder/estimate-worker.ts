/** Worker thread: runs held-out estimates (encoder/estimate.ts) for the estimator pool. */
import { parentPort } from 'node:worker_threads';
import { estimateFamily, type EstimateInput, type Family } from './estimate.ts';

let input: EstimateInput | null = null;

parentPort!.on('message', async (msg: { id: number; input?: EstimateInput; family?: Family }) => {
  if (msg.input) {
    input = msg.input;
    return;
  }
  try {
    if (!input || !msg.family) throw new Error('estimate worker: no input');
    parentPort!.postMessage({ id: msg.id, ok: true, estimates: await estimateFamily(input, msg.family) });
  } catch (e) {
    parentPort!.postMessage({ id: msg.id, ok: false, message: (e as Error).message });
  }
});
