// Large captures: every decoded image (48 MiB at 4096², RGB) and every buffer libjpeg's
// Huffman optimisation holds (about 200 MiB a plane file at 4096²) is malloc'd and freed
// image after image. glibc serves each from a fresh mapping, which the kernel then faults in
// 4 KiB at a time: decoding a 60-light 4096² stack took 1.06 million page faults and spent
// 3.2–3.4 of its 7.4–7.7 CPU s in the kernel. With glibc.malloc.hugetlb=1 malloc asks for
// transparent huge pages (madvise), and the same decode took 73 000 faults, 1.3–1.7 s of
// kernel time and 22–25 % less wall time; a ptm encode of it about 10 % less, the default pca
// encode about the same (`npx tsx bench/encode-speed.ts --compare-malloc`, docs/encode-speed.md). A tunable is
// read when the process starts, so the CLI starts the encode again in a child process with
// it set (bin/rti.mjs); only for inputs large enough to gain, because the waiting parent
// costs about 40 MB, a lot beside a small capture's 300 MB peak. Elsewhere than glibc on
// Linux the variable does nothing, and where the kernel's transparent huge pages are off
// neither does the tunable. glibc.malloc.arena_max=2 keeps glibc to two arenas: with one
// per thread (libuv's, libvips', the workers'), an image freed in one arena is not reused
// by a decode in another, and a 2048² × 60 hsh 48 encode (12 MB images) peaked at
// 1.38–1.49 GB, against 1.25–1.30 GB with two (same time, alternating); at 4096² (50 MB
// images, each its own mapping) no clear difference.
import { readdirSync, statSync } from 'node:fs';
import path from 'node:path';

export const TUNABLE = 'glibc.malloc.hugetlb=1:glibc.malloc.arena_max=2';
/** Inputs whose files (the .lp's folder) add up to at least this many bytes are encoded with the tunable. */
export const LARGE_INPUT_BYTES = 64 * 1024 * 1024;

/**
 * The environment to run a large encode in, or undefined where it is already set, where it
 * would do nothing (not Linux), or where turned off with RTI_MALLOC=default. RTI_MALLOC=hugetlb
 * asks for it whatever the input's size (tests).
 */
export function tunedEnv(env = process.env, platform = process.platform) {
  if (platform !== 'linux' || env.RTI_MALLOC === 'default') return undefined;
  const current = env.GLIBC_TUNABLES ?? '';
  if (/(^|:)glibc\.malloc\.hugetlb=/.test(current)) return undefined;
  return { ...env, GLIBC_TUNABLES: current ? `${current}:${TUNABLE}` : TUNABLE };
}

/**
 * Bytes of the capture an `encode` command line names: the files in the folder of its .lp
 * (the argument that is an .lp file, or a folder holding one). 0 when none is found; the
 * encoder itself then reports what is wrong.
 */
export function inputBytes(args) {
  for (const arg of args) {
    if (arg.startsWith('-')) continue;
    let folder;
    try {
      if (arg.toLowerCase().endsWith('.lp') && statSync(arg).isFile()) folder = path.dirname(arg);
      else if (statSync(arg).isDirectory() && readdirSync(arg).some((f) => f.toLowerCase().endsWith('.lp'))) folder = arg;
    } catch {
      continue;
    }
    if (!folder) continue;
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
  return 0;
}

/** The environment to encode this command line in (see tunedEnv), or undefined to encode in this process. */
export function encodeEnv(args, env = process.env, platform = process.platform) {
  const tuned = tunedEnv(env, platform);
  if (!tuned) return undefined;
  if (env.RTI_MALLOC === 'hugetlb') return tuned;
  return inputBytes(args) >= LARGE_INPUT_BYTES ? tuned : undefined;
}
