/** Worker thread: optimizes the Huffman tables of plane files (core/jpeg-dct.ts optimizeHuffman) for writePlaneFiles. */
import { parentPort } from 'node:worker_threads';
import { optimizeHuffman } from '../core/jpeg-dct.ts';
import { endsWorker } from './end-worker.ts';

parentPort!.on('message', (msg: { id: number; jpeg: Uint8Array }) => {
  if (endsWorker(msg)) return;
  // (null where it declines the file: the caller keeps libjpeg's encoding)
  const out = optimizeHuffman(msg.jpeg);
  parentPort!.postMessage({ id: msg.id, out }, out ? [out.buffer as ArrayBuffer] : []);
});
