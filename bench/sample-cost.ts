/**
 * What the sampled pixels cost the coefficient path (issue 2): the decode of a few of a
 * stack's baseline JPEG files on this thread (core's JpegProjection, no outputs), without
 * samples, with the estimator's 12 tiles only, with the random pixels only, and with both,
 * in turns, each run several times (after one run not counted). Prints the milliseconds of
 * each run and the medians' differences from the run without samples.
 *
 *   npx tsx bench/sample-cost.ts [--lp .tmp/speed/stack-4096-60-v2/dirs.lp] [--images 6] [--random 5000] [--rounds 6]
 *
 * (The bench stack is written by `npx tsx bench/encode-speed.ts`, into .tmp/speed.)
 */
import { promises as fs } from 'node:fs';
import path from 'node:path';
import { JpegProjection, parseJpeg, type JpegLayout } from '../core/jpeg-dct.ts';
import { encoderSample, PROFILE_TILES, TERM_SAMPLE_PIXELS } from '../encoder/estimate.ts';
import { readCapture } from '../encoder/read-stack.ts';
import { argValue, ROOT } from './args.ts';

const lp = path.resolve(argValue('lp', path.join(ROOT, '.tmp/speed/stack-4096-60-v2/dirs.lp')));
const count = Number(argValue('images', '6'));
const random = Number(argValue('random', String(TERM_SAMPLE_PIXELS)));
const rounds = Number(argValue('rounds', '6'));

const capture = await readCapture(lp);
const jpegs = await Promise.all(capture.images.slice(0, count).map(async (im) => new Uint8Array(await fs.readFile(im.absolutePath))));
const layouts = jpegs.map((j, i) => {
  const l = parseJpeg(j);
  if (typeof l === 'string') throw new Error(`${capture.images[i].absolutePath}: ${l}`);
  return l as JpegLayout;
});
const { layout, sample } = encoderSample(capture.width, capture.height, PROFILE_TILES, random);
const tiles = layout.pixels.length;
const sets: Record<string, Int32Array> = { none: new Int32Array(0), tiles: sample.subarray(0, tiles), random: sample.subarray(tiles), all: sample };
const lut = Float32Array.from({ length: 256 }, (_, v) => v);

const decode = (pixels: Int32Array): number => {
  const samples = new Float32Array(jpegs.length * 3 * pixels.length);
  const t = performance.now();
  new JpegProjection({ mode: 'separable', jpegs, layouts, projection: new Float32Array(0), offset: new Float32Array(0), outputs: 0, scale: 1, shift: 0, samplePixels: pixels, samples, sampleLut: lut }).finish();
  return performance.now() - t;
};
// (one run first, not counted: the code's first calls run before V8 has optimized it)
decode(sample);
const times: Record<string, number[]> = Object.fromEntries(Object.keys(sets).map((k) => [k, []]));
for (let r = 0; r < rounds; r++) for (const [name, pixels] of Object.entries(sets)) times[name].push(decode(pixels));
const median = (v: number[]): number => [...v].sort((a, b) => a - b)[Math.floor(v.length / 2)];
console.log(`${jpegs.length} images of ${capture.width} × ${capture.height}; ${tiles} tile pixels, ${sample.length - tiles} random`);
for (const [name, t] of Object.entries(times))
  console.log(`${name.padEnd(7)} ${t.map((ms) => ms.toFixed(0)).join(' ')} ms; median ${median(t).toFixed(0)}${name === 'none' ? '' : `, +${(median(t) - median(times.none)).toFixed(0)} over none`}`);
