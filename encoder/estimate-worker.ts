/** Worker thread: runs folds of held-out estimates (encoder/estimate.ts) for the estimator pool. */
import { parentPort } from 'node:worker_threads';
import { estimateFold, type EstimateInput, type Family } from './estimate.ts';

let input: EstimateInput | null = null;

parentPort!.on('message', async (msg: { id: number; input?: EstimateInput; family?: Family; fold?: number }) => {
  if (msg.input) {
    input = msg.input;
    return;
  }
  try {
    if (!input || !msg.family || msg.fold === undefined) throw new Error('estimate worker: no input');
    parentPort!.postMessage({ id: msg.id, ok: true, fold: await estimateFold(input, msg.family, msg.fold) });
  } catch (e) {
    parentPort!.postMessage({ id: msg.id, ok: false, message: (e as Error).message });
  }
});
