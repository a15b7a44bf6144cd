/**
 * Every `--basis auto` family's held-out estimate of one capture, on this thread, and the CPU
 * time it took (issue 6: what the walk costs, and a check that a change to the estimator keeps
 * its estimates):
 *
 *   npx tsx bench/estimate-walk.ts ../shared/data/realrti/item1 [--out estimates.json]
 *
 * Writes the estimates as JSON (to --out, or stdout) and prints the CPU seconds to stderr. Run
 * it in two checkouts (a `git worktree add /tmp/old <commit>`, this file copied into it if it
 * predates it) and `cmp` the two files: the same bytes mean the same estimates, and so the
 * same choices.
 */
import { promises as fs } from 'node:fs';
import { AUTO_TILES, captureEstimateInput, estimateFamily } from '../encoder/estimate.ts';
import { autoFamilies } from '../encoder/auto.ts';
import { argValue } from './args.ts';

const capture = process.argv[2];
if (!capture || capture.startsWith('--')) {
  console.error('usage: npx tsx bench/estimate-walk.ts CAPTURE [--out FILE]');
  process.exit(2);
}
const { input, pixels } = await captureEstimateInput(capture, {}, AUTO_TILES);
const families = autoFamilies(input.lights.length, 'sRGB', pixels, input.lights);
const before = process.cpuUsage();
const estimates: unknown[] = [];
for (const family of families) estimates.push(await estimateFamily(input, family));
const cpu = process.cpuUsage(before);
console.error(`${families.length} families: ${((cpu.user + cpu.system) / 1e6).toFixed(2)} CPU s`);
const json = JSON.stringify(estimates);
const out = argValue('out', '');
if (out) await fs.writeFile(out, `${json}\n`);
else console.log(json);
