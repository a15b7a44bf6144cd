/**
 * The coefficient path's row forming against its entropy decoding, inside one CPU profile
 * (issue 2, docs/encode-speed.md stop 41): a ratio the host's speed does not move, where
 * wall-clock pairs on this shared machine differ by more than a change of a few percent.
 *
 *   npx tsx bench/profile-ratio.ts [--lp .tmp/speed/stack-4096-60-v2/dirs.lp] [--basis hsh] [--planes 27]
 *                                  [--profile sRGB] [--trees DIR,DIR] [--rounds 2]
 *
 * Each round encodes once with each checkout in `--trees` (default: this one; alternating
 * order), in a fresh process under `node --cpu-prof` (bench/encode-child.mjs, the CLI's
 * malloc tunables), and prints per worker thread the self time of decode_block (the wasm
 * entropy decoder, with its multiply–adds), of the row forming (combineRow and its gathering,
 * to_u16_rgb, combine_rgb, combine_sum, upsample_row) and their ratio. The stack is the
 * speed bench's (made by `npx tsx bench/encode-speed.ts`).
 */
import { spawnSync } from 'node:child_process';
import { mkdtempSync, readdirSync, readFileSync, rmSync } from 'node:fs';
import os from 'node:os';
import path from 'node:path';
// @ts-expect-error plain JavaScript module without types
import { TUNABLE } from '../bin/malloc-tunables.mjs';
import { argValue, ROOT } from './args.ts';

interface ProfileNode {
  id: number;
  callFrame: { functionName: string };
}
interface CpuProfile {
  nodes: ProfileNode[];
  samples: number[];
  timeDeltas: number[];
}

const FORMING = new Set(['combineRow', 'gather', 'to_u16_rgb', 'combine_rgb', 'combine_sum']);

/** Per profile with any entropy decoding (the workers'): seconds in decode_block and in the row forming. */
function formingShares(dir: string): { decode: number; forming: number }[] {
  const out: { decode: number; forming: number }[] = [];
  for (const file of readdirSync(dir).sort()) {
    const p = JSON.parse(readFileSync(path.join(dir, file), 'utf8')) as CpuProfile;
    const names = new Map(p.nodes.map((n) => [n.id, n.callFrame.functionName]));
    let decode = 0;
    let forming = 0;
    p.samples.forEach((id, i) => {
      const name = names.get(id) ?? '';
      const dt = (p.timeDeltas[i] ?? 0) / 1e6;
      if (name.includes('decode_block')) decode += dt;
      else if (FORMING.has(name) || name.includes('upsample_row')) forming += dt;
    });
    if (decode > 0) out.push({ decode, forming });
  }
  return out;
}

function main(): void {
  const lp = path.resolve(argValue('lp', path.join(ROOT, '.tmp', 'speed', 'stack-4096-60-v2', 'dirs.lp')));
  const basis = argValue('basis', 'hsh');
  const planes = argValue('planes', '27');
  const profile = argValue('profile', 'sRGB');
  const trees = argValue('trees', ROOT).split(',').map((t) => path.resolve(t));
  const rounds = Number(argValue('rounds', '2'));
  for (let r = 0; r < rounds; r++) {
    const order = r % 2 === 0 ? trees : [...trees].reverse();
    for (const tree of order) {
      const dir = mkdtempSync(path.join(os.tmpdir(), 'rti-prof-'));
      try {
        const args = ['--cpu-prof', `--cpu-prof-dir=${dir}`, path.join(tree, 'bench', 'encode-child.mjs'), '--lp', lp, '--output', path.join(dir, 'out'), '--basis', basis, '--planes', planes, '--profile', profile];
        const run = spawnSync(process.execPath, args, { cwd: tree, encoding: 'utf8', env: { ...process.env, GLIBC_TUNABLES: TUNABLE } });
        if (run.status !== 0) throw new Error(`${tree}: the encode failed: ${run.stderr.trim().split('\n').pop()}`);
        const seconds = (JSON.parse(run.stdout.trim().split('\n').pop() as string) as { seconds: number }).seconds;
        const shares = formingShares(dir)
          .map((s) => `decode_block ${s.decode.toFixed(2)} s, forming ${s.forming.toFixed(2)} s, ratio ${(s.forming / s.decode).toFixed(3)}`)
          .join('; ');
        console.log(`round ${r + 1} ${tree} (${basis} ${planes} ${profile}, ${seconds.toFixed(2)} s with the profiler): ${shares || 'no worker decoded on coefficients'}`);
      } finally {
        rmSync(dir, { recursive: true, force: true });
      }
    }
  }
}

main();
