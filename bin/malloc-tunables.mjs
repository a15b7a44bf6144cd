// Large captures: every decoded image (48 MiB at 4096², RGB) and every buffer libjpeg's
// Huffman optimisation holds (about 200 MiB a plane file at 4096²) is malloc'd and freed
// image after image. glibc serves each from a fresh mapping, which the kernel then faults in
// 4 KiB at a time: decoding a 60-light 4096² stack took 1.06 million page faults and spent
// 3.2–3.4 of its 7.4–7.7 CPU s in the kernel. With glibc.malloc.hugetlb=1 malloc asks for
// transparent huge pages (madvise), and the same decode took 73 000 faults, 1.3–1.7 s of
// kernel time and 22–25 % less wall time; a ptm encode of it about 10 % less, the default pca
// encode about the same (`npx tsx bench/encode-speed.ts --compare-malloc`, docs/encode-speed.md). A tunable is
// read when the process starts, so the CLI starts the encode again in a child process with
// it set (bin/rti.mjs); only for inputs large enough to gain (files of 64 MB or more, or a
// stack that decodes to 400 MB or more), because the waiting parent costs about 40 MB, a lot
// beside a small capture's 300 MB peak. Elsewhere than glibc on
// Linux the variable does nothing, and where the kernel's transparent huge pages are off
// neither does the tunable. glibc.malloc.arena_max=2 keeps glibc to two arenas: with one
// per thread (libuv's, libvips', the workers'), an image freed in one arena is not reused
// by a decode in another, and a 2048² × 60 hsh 48 encode (12 MB images) peaked at
// 1.38–1.49 GB, against 1.25–1.30 GB with two (same time, alternating); at 4096² (50 MB
// images, each its own mapping) no clear difference.
import { closeSync, openSync, readdirSync, readFileSync, readSync, statSync } from 'node:fs';
import path from 'node:path';

export const TUNABLE = 'glibc.malloc.hugetlb=1:glibc.malloc.arena_max=2';
/**
 * `--basis auto` encodes of any size run in a child with glibc.malloc.arena_max=2 alone (large
 * inputs get TUNABLE): glibc gives each thread that allocates its own arena, and the memory
 * of the walk's estimate worker, freed in its arena when it ends, was not reused by the main
 * thread's planes after it. `--target-psnr 33` peaked at 336–347 MB against 395–435 on a
 * 600 × 450 × 120 capture (bar 426), realrti item3 and item11 at 248 and 305 against 285 and 342
 * (`/usr/bin/time`, stop 37); the waiting parent holds 44 MB, so other small encodes, which
 * gain 10–20 MB (item1's default 258–259 against 274–280), stay in one process. Huge pages stay
 * for large inputs (a small stack's pages are not worth one each).
 */
export const ARENA_TUNABLE = 'glibc.malloc.arena_max=2';

/** `env` with ARENA_TUNABLE added to GLIBC_TUNABLES, or undefined where it sets arena_max already (benches run auto encodes in it). */
export function arenaEnv(env = process.env) {
  return withTunables(env, ARENA_TUNABLE, 'glibc.malloc.arena_max');
}

/**
 * `env` with those of `tunables` that GLIBC_TUNABLES does not set yet added to it (a tunable
 * the environment sets keeps its value), or undefined where it sets `guard` already: the
 * child a re-exec starts has it, and encodes in its own process.
 */
function withTunables(env, tunables, guard) {
  const current = env.GLIBC_TUNABLES ?? '';
  const set = new Set(current.split(':').map((t) => t.split('=')[0]));
  if (set.has(guard)) return undefined;
  const added = tunables.split(':').filter((t) => !set.has(t.split('=')[0]));
  return { ...env, GLIBC_TUNABLES: [...(current ? [current] : []), ...added].join(':') };
}

/** Whether an `encode` command line asks for --basis auto. */
export function asksAuto(args) {
  return args.some((a, i) => a === '--basis=auto' || (a === '--basis' && args[i + 1] === 'auto'));
}
/** Inputs whose files (the .lp's folder) add up to at least this many bytes are encoded with the tunable. */
export const LARGE_INPUT_BYTES = 64 * 1024 * 1024;

/**
 * The environment to run a large encode in, or undefined where it is already set, where it
 * would do nothing (not Linux), or where turned off with RTI_MALLOC=default. RTI_MALLOC=hugetlb
 * asks for it whatever the input's size (tests).
 */
export function tunedEnv(env = process.env, platform = process.platform) {
  if (platform !== 'linux' || env.RTI_MALLOC === 'default') return undefined;
  return withTunables(env, TUNABLE, 'glibc.malloc.hugetlb');
}

/**
 * Bytes of the capture an `encode` command line names: the files in the folder of its .lp
 * (the argument that is an .lp file, or a folder holding one). 0 when none is found; the
 * encoder itself then reports what is wrong.
 */
export function inputBytes(args) {
  const lp = lpOf(args);
  if (!lp) return 0;
  const folder = path.dirname(lp);
  let bytes = 0;
  for (const entry of readdirSync(folder, { withFileTypes: true })) {
    if (!entry.isFile()) continue;
    try {
      bytes += statSync(path.join(folder, entry.name)).size;
    } catch {
      // a file gone meanwhile
    }
  }
  return bytes;
}

/** The .lp file an `encode` command line names (the argument that is one, or the first in a folder argument), or undefined. */
function lpOf(args) {
  for (const arg of args) {
    if (arg.startsWith('-')) continue;
    try {
      if (arg.toLowerCase().endsWith('.lp') && statSync(arg).isFile()) return arg;
      if (statSync(arg).isDirectory()) {
        const lp = readdirSync(arg).find((f) => f.toLowerCase().endsWith('.lp'));
        if (lp) return path.join(arg, lp);
      }
    } catch {
      // not a path
    }
  }
  return undefined;
}

/** Stacks that decode to at least this many bytes are encoded with the tunable, whatever their files weigh. */
export const LARGE_STACK_BYTES = 400e6;

/**
 * Bytes of the decoded stack an `encode` command line names, from its .lp's rows and the
 * header of its first image (JPEG or PNG, read here without sharp: the waiting parent stays
 * light). 0 where they cannot be read (the encoder itself then says what is wrong).
 */
export function decodedBytes(args) {
  const lp = lpOf(args);
  if (!lp) return 0;
  try {
    const rows = readFileSync(lp, 'utf8').split(/\r?\n/).slice(1).map((l) => l.trim()).filter((l) => l && !l.startsWith('#'));
    if (!rows.length) return 0;
    const first = path.join(path.dirname(lp), rows[0].split(/\s+/)[0]);
    const fd = openSync(first, 'r');
    const head = Buffer.alloc(256 * 1024);
    const length = readSync(fd, head, 0, head.length, 0);
    closeSync(fd);
    const size = imageSize(head.subarray(0, length));
    return size ? size.width * size.height * 3 * (size.bits > 8 ? 2 : 1) * rows.length : 0;
  } catch {
    return 0;
  }
}

/** Width, height and bits per sample from the start of a JPEG (its frame header) or PNG (IHDR); undefined otherwise. */
export function imageSize(b) {
  if (b.length >= 26 && b.readUInt32BE(0) === 0x89504e47) return { width: b.readUInt32BE(16), height: b.readUInt32BE(20), bits: b[24] };
  if (b.length < 4 || b[0] !== 0xff || b[1] !== 0xd8) return undefined;
  for (let i = 2; i + 9 < b.length; ) {
    if (b[i] !== 0xff) return undefined;
    const marker = b[i + 1];
    if (marker === 0xff) {
      i++; // fill byte
      continue;
    }
    // start of frame (baseline, progressive, …; not DHT, JPG, DAC)
    if (marker >= 0xc0 && marker <= 0xcf && marker !== 0xc4 && marker !== 0xc8 && marker !== 0xcc) return { width: b.readUInt16BE(i + 7), height: b.readUInt16BE(i + 5), bits: b[i + 4] };
    if (marker === 0xd8 || marker === 0x01 || (marker >= 0xd0 && marker <= 0xd7)) {
      i += 2;
      continue;
    }
    if (marker === 0xda || marker === 0xd9) return undefined; // scan data before any frame header
    i += 2 + b.readUInt16BE(i + 2);
  }
  return undefined;
}

/** The environment to encode this command line in (see tunedEnv), or undefined to encode in this process. */
export function encodeEnv(args, env = process.env, platform = process.platform) {
  if (platform !== 'linux' || env.RTI_MALLOC === 'default') return undefined;
  if (env.RTI_MALLOC === 'hugetlb' || inputBytes(args) >= LARGE_INPUT_BYTES || decodedBytes(args) >= LARGE_STACK_BYTES) return tunedEnv(env, platform);
  return asksAuto(args) ? arenaEnv(env) : undefined;
}
