/** Worker thread of PlaneEncoders' own: encodes plane files (plane-encode.ts). */
import { parentPort } from 'node:worker_threads';
import { endsWorker } from './end-worker.ts';
import { planeEncoderMessage } from './plane-encode.ts';

parentPort!.on('message', (msg: unknown) => {
  if (endsWorker(msg)) return;
  planeEncoderMessage(msg);
});
