/** Worker thread: encodes plane files (core/jpeg-encode.ts encodeJpeg) for writePlaneFiles' PlaneEncoders. */
import { parentPort } from 'node:worker_threads';
import { encodeJpeg, type JpegSource, type JpegTemplate, type MosaicRequest } from '../core/jpeg-encode.ts';
import { endsWorker } from './end-worker.ts';

type Message = { id: number; template: JpegTemplate; width: number; height: number; source: JpegSource; mosaic?: MosaicRequest } | { warm: JpegTemplate; repeat: number };

parentPort!.on('message', (msg: Message) => {
  if (endsWorker(msg)) return;
  // (PlaneEncoders.warm: encoded for the optimizing compiler's sake, no reply)
  if ('warm' in msg) {
    const side = 256;
    const noise = new Uint8Array(side * side * 3);
    for (let i = 0, x = 12345; i < noise.length; i++) noise[i] = (x = (x * 1103515245 + 12345) >>> 0) >>> 24;
    for (let i = 0; i < msg.repeat; i++) encodeJpeg(msg.warm, side, side, { rgb: noise });
    return;
  }
  // (null where it declines the file: the caller encodes it another way)
  const out = encodeJpeg(msg.template, msg.width, msg.height, msg.source, msg.mosaic);
  parentPort!.postMessage({ id: msg.id, out }, out ? [out.jpeg.buffer as ArrayBuffer, ...(out.mosaic ? [out.mosaic.buffer as ArrayBuffer] : [])] : []);
});
