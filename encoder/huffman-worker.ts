/** Worker thread: optimizes the Huffman tables of plane files (core/jpeg-dct.ts optimizeHuffman) for writePlaneFiles. */
import { parentPort } from 'node:worker_threads';
import { optimizeHuffman } from '../core/jpeg-dct.ts';
import { endsWorker } from './end-worker.ts';

parentPort!.on('message', (msg: { id: number; jpeg: Uint8Array; repeat?: number }) => {
  if (endsWorker(msg)) return;
  // (HuffmanWorker.warm: re-coded for the optimizing compiler's sake, no reply)
  if (msg.id < 0) {
    for (let i = 0; i < (msg.repeat ?? 1); i++) optimizeHuffman(msg.jpeg);
    return;
  }
  // (null where it declines the file: the caller keeps libjpeg's encoding)
  const out = optimizeHuffman(msg.jpeg);
  parentPort!.postMessage({ id: msg.id, out }, out ? [out.buffer as ArrayBuffer] : []);
});
