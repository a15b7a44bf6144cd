/**
 * The coefficient path's projection alone (issue 2): the two JPEG workers sharing the
 * 4096² × 60 bench stack's images (bench/encode-speed.ts renders it into .tmp/speed), float
 * planes, timed in one process; for changes to how the workers share their sums, which whole
 * encodes on a noisy host do not show. The first repeat (which faults the planes' pages in)
 * is reported but left out of the summary.
 *
 *   npx tsx bench/projection-share.ts [--outputs 16] [--repeat 4] [--tree <checkout>] [--lp stack.lp]
 *
 * --tree times another checkout's encoder/jpeg-stack.ts (a `git worktree add` with node_modules
 * linked); run it in turn with this one's to compare.
 */
import path from 'node:path';
import { argValue, ROOT } from './args.ts';

const tree = path.resolve(argValue('tree', ROOT));
const outputs = Number(argValue('outputs', '16'));
const repeat = Math.max(2, Number(argValue('repeat', '4')));
const lp = path.resolve(argValue('lp', path.join(ROOT, '.tmp/speed/stack-4096-60-v2/dirs.lp')));
const { JpegWorkers, jpegStackLayouts } = await import(path.join(tree, 'encoder/jpeg-stack.ts'));
const { readCapture } = await import(path.join(tree, 'encoder/read-stack.ts'));
const capture = await readCapture(lp);
const layouts = await jpegStackLayouts(capture);
if (!layouts) throw new Error(`${lp}: not a stack the coefficient path takes`);
const n = capture.images.length;
const fit = { mode: 'separable' as const, projection: Float32Array.from({ length: outputs * n }, (_, i) => (Math.cos(i * 0.9) * 0.4) / n), offset: new Float32Array(outputs), outputs, planes: 3 * outputs };
const into = Array.from({ length: 3 * outputs }, () => new Float32Array(new SharedArrayBuffer(capture.width * capture.height * 4)));
const workers = new JpegWorkers(2, 2);
const runs: { wall: number; cpu: number }[] = [];
try {
  for (let r = 0; r < repeat; r++) {
    const c0 = process.cpuUsage();
    const t0 = performance.now();
    await workers.project(capture, layouts, fit, { scale: 1 / 255, shift: 0 }, undefined, undefined, false, { into });
    const wall = (performance.now() - t0) / 1000;
    const c = process.cpuUsage(c0);
    runs.push({ wall, cpu: (c.user + c.system) / 1e6 });
    console.log(`${path.basename(tree)} ${outputs} outputs, repeat ${r + 1}: ${wall.toFixed(2)} s, ${runs[r].cpu.toFixed(2)} CPU s`);
  }
} finally {
  await workers.close();
}
const kept = runs.slice(1);
const median = (v: number[]): number => [...v].sort((a, b) => a - b)[Math.floor(v.length / 2)];
console.log(`${tree}: ${outputs} outputs, repeats 2–${repeat}: median ${median(kept.map((r) => r.wall)).toFixed(2)} s, ${median(kept.map((r) => r.cpu)).toFixed(2)} CPU s (fastest ${Math.min(...kept.map((r) => r.wall)).toFixed(2)} s)`);
