/**
 * What a first touch of memory costs on this machine (issue 2, docs/encode-speed.md stop 27):
 *
 *   npx tsx bench/first-touch.ts [--mb 906] [--rounds 3] [--pause 7] [--csv docs/bench/first-touch.csv]
 *
 * Each measurement is a fresh Node process that allocates `--mb` MB and writes one byte in
 * every 4 KiB page, timed: as a SharedArrayBuffer under the CLI's malloc tunable
 * (glibc.malloc.hugetlb=1: transparent huge pages), as a SharedArrayBuffer without it (4 KiB
 * pages), and as a shared WebAssembly.Memory (mapped by V8 itself, 4 KiB pages whatever the
 * tunable; encoder/touched-once.ts). Each starts `--pause` seconds after the last process
 * ended (memory the machine has not used lately), and the huge-page case once more right
 * after a process that freed as much memory in huge pages (memory the machine has just
 * backed). Writes round, kind, ms and MB/s to the CSV and prints the medians.
 */
import { promises as fs } from 'node:fs';
import path from 'node:path';
// @ts-expect-error plain JavaScript module without types
import { TUNABLE } from '../bin/malloc-tunables.mjs';
import { argValue, objectsToCsv, ROOT, sleepSeconds, touchMemoryInChild } from './args.ts';

interface Row {
  round: number;
  kind: string;
  ms: number;
  mb_per_s: number;
}

const KINDS = {
  'shared, huge pages (hugetlb=1)': { alloc: 'new SharedArrayBuffer(bytes)', tunable: true },
  'shared, 4 KiB pages': { alloc: 'new SharedArrayBuffer(bytes)', tunable: false },
  'WebAssembly memory (hugetlb=1)': { alloc: 'new WebAssembly.Memory({ initial: bytes / 65536, maximum: bytes / 65536, shared: true }).buffer', tunable: true },
};

/** One fresh process touching `mb` MB of `alloc`, with or without the tunable; the milliseconds its writes took. */
const touch = (mb: number, alloc: string, tunable: boolean): number => touchMemoryInChild(mb, alloc, { ...process.env, GLIBC_TUNABLES: tunable ? TUNABLE : '' });
const median = (v: number[]): number => [...v].sort((a, b) => a - b)[Math.floor((v.length - 1) / 2)];

async function main(): Promise<void> {
  const mb = Math.ceil(Number(argValue('mb', '906')) / 64) * 64;
  const rounds = Number(argValue('rounds', '3'));
  const pause = Number(argValue('pause', '7'));
  const csv = argValue('csv', path.join(ROOT, 'docs/bench/first-touch.csv'));
  const rows: Row[] = [];
  const add = (round: number, kind: string, ms: number): void => {
    rows.push({ round, kind, ms, mb_per_s: (mb * 1000) / ms });
    console.log(`round ${round}: ${kind}: ${ms.toFixed(0)} ms (${((mb * 1000) / ms).toFixed(0)} MB/s)`);
  };
  for (let r = 1; r <= rounds; r++) {
    for (const [kind, k] of Object.entries(KINDS)) {
      sleepSeconds(pause);
      add(r, kind, touch(mb, k.alloc, k.tunable));
    }
    // right after a process freed as much in huge pages
    touch(mb, KINDS['shared, huge pages (hugetlb=1)'].alloc, true);
    add(r, 'shared, huge pages (hugetlb=1), right after another process freed as much', touch(mb, KINDS['shared, huge pages (hugetlb=1)'].alloc, true));
  }
  for (const kind of new Set(rows.map((row) => row.kind))) console.log(`${kind}: median ${median(rows.filter((row) => row.kind === kind).map((row) => row.ms)).toFixed(0)} ms for ${mb} MB`);
  await fs.mkdir(path.dirname(csv), { recursive: true });
  await fs.writeFile(csv, objectsToCsv(rows));
  console.log(`wrote ${path.relative(process.cwd(), csv)}`);
}

await main();
