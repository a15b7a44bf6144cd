/**
 * Plane-file encoding in a worker thread (core/jpeg-encode.ts encodeJpeg) for writePlaneFiles'
 * PlaneEncoders: on a thread of their own (plane-encoder-worker.ts), or on the JPEG stack's
 * workers once their projection is done (jpeg-worker.ts hands such messages here), so that
 * no thread has to start for the files.
 */
import { parentPort } from 'node:worker_threads';
import { encodeJpeg, type EncodedJpeg, type JpegSource, type JpegTemplate, type MosaicRequest } from '../core/jpeg-encode.ts';

export type PlaneEncodeMessage =
  | { type: 'plane-encode'; id: number; template: JpegTemplate; width: number; height: number; source: JpegSource; mosaic?: MosaicRequest }
  | { type: 'plane-warm'; template: JpegTemplate; repeat: number };

/** The reply to a plane-encode message: the file, or null where encodeJpeg declines it (the caller encodes it another way). */
export interface PlaneEncodedReply {
  type: 'plane-encoded';
  id: number;
  out: EncodedJpeg | null;
}

/** Handles `msg` if it is a plane encoder's message (true), replying on the parent port. */
export function planeEncoderMessage(msg: unknown): boolean {
  const m = msg as PlaneEncodeMessage | null;
  if (!m || typeof m !== 'object' || (m.type !== 'plane-encode' && m.type !== 'plane-warm')) return false;
  // (PlaneEncoders.warm: encoded for the optimizing compiler's sake, no reply)
  if (m.type === 'plane-warm') {
    const side = 256;
    const noise = new Uint8Array(side * side * 3);
    for (let i = 0, x = 12345; i < noise.length; i++) noise[i] = (x = (x * 1103515245 + 12345) >>> 0) >>> 24;
    for (let i = 0; i < m.repeat; i++) encodeJpeg(m.template, side, side, { rgb: noise });
    return true;
  }
  const out = encodeJpeg(m.template, m.width, m.height, m.source, m.mosaic);
  parentPort!.postMessage({ type: 'plane-encoded', id: m.id, out } satisfies PlaneEncodedReply, out ? [out.jpeg.buffer as ArrayBuffer, ...(out.mosaic ? [out.mosaic.buffer as ArrayBuffer] : [])] : []);
  return true;
}
