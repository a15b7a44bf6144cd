/**
 * Stack worker thread (see parallel.ts): decodes its share of the images (a run of
 * consecutive lights) and keeps them, gathering their samples into shared memory; then
 * projects its images into every band of the shared planes, one of `links` workers
 * adding to each band in turn.
 */
import { parentPort } from 'node:worker_threads';
import { endsWorker } from './end-worker.ts';
import { groupColumns, integerSteps, projectBand, type ProjectionMode } from '../core/project.ts';
import { RtiError } from '../core/errors.ts';
import { decodeImage, gatherImageSamples, type Capture, type CaptureImage, type ImageData } from './read-stack.ts';
import type { SampleMatrix } from '../core/fit.ts';

export interface DecodeMessage {
  type: 'decode';
  capture: Pick<Capture, 'width' | 'height' | 'depth'>;
  /** This worker's images: capture images first … first + images.length − 1. */
  images: CaptureImage[];
  first: number;
  /** How many of them the main thread decoded (they follow in an AdoptMessage); this worker decodes the rest. */
  adopt: number;
  lut: Float32Array;
  samplePixels: Int32Array;
  /** N × 3S, shared. */
  samples: SampleMatrix;
}

/** Images the main thread decoded while the workers started (shared memory; their samples are gathered). */
export interface AdoptMessage {
  type: 'adopt';
  images: ImageData[];
}

export interface ProjectMessage {
  type: 'project';
  mode: ProjectionMode;
  lut: Float32Array;
  width: number;
  height: number;
  /** The whole fit's P (every image's columns) and offset. */
  projection: Float32Array;
  offset: Float32Array;
  outputs: number;
  /** Number of images in the whole stack. */
  n: number;
  planes: Float32Array[];
  /** lrgb: Σ S² handed down the chain. */
  sumSquares?: Float32Array;
  /** This worker's link in the chain and the number of links. */
  link: number;
  links: number;
  /** Per band of rows, how many links have added to it; then an abort flag (shared). */
  done: Int32Array;
  bandRows: number;
}

export type WorkerReply =
  | { type: 'ready' }
  | { type: 'decoded' }
  | { type: 'rows'; rows: number }
  | { type: 'done' }
  | { type: 'error'; message: string; input: boolean };

let images: ImageData[] = [];
let first = 0;
let adopted: ((images: ImageData[]) => void) | null = null;

const post = (m: WorkerReply): void => parentPort!.postMessage(m);

async function decode(m: DecodeMessage): Promise<void> {
  first = m.first;
  const s = m.samplePixels.length;
  const handedOver = m.adopt > 0 ? new Promise<ImageData[]>((resolve) => (adopted = resolve)) : Promise.resolve([]);
  const own: ImageData[] = [];
  for (const image of m.images.slice(m.adopt)) {
    const data = await decodeImage(image, m.capture);
    gatherImageSamples(m.samples, first + m.adopt + own.length, s, data, m.lut, m.samplePixels);
    own.push(data);
    post({ type: 'decoded' });
  }
  images = [...(await handedOver), ...own];
}

/** Wait until `pos` links have added to band b (done[b] = pos); throws if the projection was aborted (flag after the bands). */
function waitForTurn(done: Int32Array, b: number, pos: number): void {
  for (;;) {
    if (Atomics.load(done, done.length - 1) !== 0) throw new Error('aborted');
    const have = Atomics.load(done, b);
    if (have === pos) return;
    Atomics.wait(done, b, have, 250);
  }
}

/**
 * The bands are split into one segment per link; link w starts with its own segment,
 * where it writes first, then goes round the others (w + 1, w + 2, …). In segment s the
 * links add in the order s, s − 1, s − 2, …: each link adds to its k-th segment k-th,
 * after links that came to it k − 1 segments into their round, so there is no waiting
 * (unless the links run at very different speeds) and no cycle, and the order of the
 * sums is fixed, so the planes do not depend on timing.
 */
function project(m: ProjectMessage): void {
  const { link, links, done } = m;
  const bands = done.length - 1;
  const projection = groupColumns(m.mode, m.projection, m.outputs, m.n, first, images.length);
  // (every link rounds the integer kernel's coefficients as one job of all the images would)
  const steps = integerSteps(m.mode, m.projection, m.outputs, m.n, m.lut);
  const job = { mode: m.mode, images, lut: m.lut, width: m.width, projection, offset: m.offset, outputs: m.outputs, planes: m.planes, sumSquares: m.sumSquares, integerSteps: steps };
  const start = Math.ceil((link * bands) / links);
  for (let j = 0; j < bands; j++) {
    const b = (start + j) % bands;
    const pos = (Math.floor((b * links) / bands) - link + links) % links;
    waitForTurn(done, b, pos);
    const rowStart = b * m.bandRows;
    const rowEnd = Math.min(m.height, rowStart + m.bandRows);
    projectBand({ ...job, rowStart, rowEnd, accumulate: pos > 0, addOffset: false, partial: m.mode === 'lrgb' && pos < links - 1 });
    Atomics.store(done, b, pos + 1);
    Atomics.notify(done, b);
    post({ type: 'rows', rows: rowEnd - rowStart });
  }
}

parentPort!.on('message', (m: DecodeMessage | AdoptMessage | ProjectMessage) => {
  if (endsWorker(m)) return;
  if (m.type === 'adopt') {
    adopted?.(m.images);
    adopted = null;
    return;
  }
  (async () => {
    if (m.type === 'decode') await decode(m);
    else project(m);
    post({ type: 'done' });
  })().catch((e: Error) => {
    if (m.type === 'project') {
      Atomics.store(m.done, m.done.length - 1, 1);
      for (let b = 0; b < m.done.length - 1; b++) Atomics.notify(m.done, b);
    }
    post({ type: 'error', message: e.message, input: e instanceof RtiError });
  });
});

post({ type: 'ready' });
