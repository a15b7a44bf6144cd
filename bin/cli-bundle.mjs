// The encoder as plain JavaScript: core/ and encoder/ bundled by esbuild into dist/cli/
// (the CLI, the library API and both worker scripts), made on `npm ci` (the prepare
// script) and again whenever a source file changes. Run from the bundle, the CLI and each
// of its worker threads skip tsx's loader: on the small realrti captures a default encode
// peaked 42–100 MB lower and finished 0.3–0.6 s sooner (docs/bench/encode-speed.csv).
// Where the bundle cannot be made (no esbuild, a read-only folder), callers fall back to
// running the TypeScript sources through tsx.
import { createHash } from 'node:crypto';
import { existsSync, promises as fs, readdirSync, readFileSync } from 'node:fs';
import path from 'node:path';
import { fileURLToPath, pathToFileURL } from 'node:url';

const ROOT = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '..');
/** Where the bundles live (dist/cli/, or RTI_BUNDLE_DIR, for tests: a folder inside the repository, whose node_modules the bundle imports from): one folder per version of the sources (a run in flight keeps its own while the sources change). */
export const CLI_DIST = process.env.RTI_BUNDLE_DIR ? path.resolve(process.env.RTI_BUNDLE_DIR) : path.join(ROOT, 'dist', 'cli');
/** Older versions are removed once this old. */
const KEEP_MS = 24 * 3600 * 1000;
const STAMP = 'sources.sha256';
const SOURCE_DIRS = ['core', 'encoder'];
/** Bundle entry points: output name → source. The worker scripts keep the names the sources' `new URL('./…-entry.mjs', import.meta.url)` look for. */
const ENTRIES = {
  rti: 'encoder/cli.ts',
  encode: 'encoder/encode.ts',
  'worker-entry': 'encoder/worker.ts',
  'estimate-worker-entry': 'encoder/estimate-worker.ts',
  'jpeg-worker-entry': 'encoder/jpeg-worker.ts',
  'plane-encoder-worker-entry': 'encoder/plane-encoder-worker.ts',
};

/** Hash of every TypeScript source the bundle is made from (relative path and contents), and of this script (how it is made). */
export function sourceHash() {
  const hash = createHash('sha256').update(readFileSync(fileURLToPath(import.meta.url)));
  const walk = (dir) => {
    for (const entry of readdirSync(path.join(ROOT, dir), { withFileTypes: true }).sort((a, b) => (a.name < b.name ? -1 : 1))) {
      const rel = `${dir}/${entry.name}`;
      if (entry.isDirectory()) walk(rel);
      else if (entry.name.endsWith('.ts')) hash.update(`${rel}\0`).update(readFileSync(path.join(ROOT, rel))).update('\0');
    }
  };
  SOURCE_DIRS.forEach(walk);
  return hash.digest('hex');
}

/** The folder of the bundle made from sources with this hash. */
function bundleDir(hash) {
  return path.join(CLI_DIST, hash.slice(0, 16));
}

function bundleIsCurrent(hash) {
  try {
    return readFileSync(path.join(bundleDir(hash), STAMP), 'utf8').trim() === hash;
  } catch {
    return false;
  }
}

/** Make the bundle of the sources in dist/cli/, in a temporary folder renamed into place; returns its folder. Throws where esbuild is missing or the folder is not writable. */
export async function buildCliBundle(hash = sourceHash()) {
  const { build } = await import('esbuild');
  const dir = bundleDir(hash);
  await fs.mkdir(CLI_DIST, { recursive: true });
  const tmp = path.join(CLI_DIST, `.tmp-${process.pid}-${Date.now()}`);
  try {
    await build({
      entryPoints: Object.fromEntries(Object.entries(ENTRIES).map(([name, file]) => [name, path.join(ROOT, file)])),
      outdir: tmp,
      bundle: true,
      splitting: true,
      platform: 'node',
      format: 'esm',
      target: 'node20',
      packages: 'external',
      outExtension: { '.js': '.mjs' },
      chunkNames: 'chunk-[hash]',
      logLevel: 'error',
    });
    await fs.writeFile(path.join(tmp, STAMP), `${hash}\n`);
    // (never remove a current bundle: another process may be loading it)
    try {
      await fs.rename(tmp, dir);
    } catch {
      // another process put the same bundle in place meanwhile; else a folder without its
      // stamp (left by hand), replaced
      if (!bundleIsCurrent(hash)) {
        await fs.rm(dir, { recursive: true, force: true });
        await fs.rename(tmp, dir);
      }
    }
    await removeOldBundles(dir);
    return dir;
  } finally {
    await fs.rm(tmp, { recursive: true, force: true });
  }
}

async function removeOldBundles(keep) {
  const now = Date.now();
  for (const name of await fs.readdir(CLI_DIST)) {
    const dir = path.join(CLI_DIST, name);
    if (dir === keep) continue;
    const stat = await fs.stat(dir).catch(() => null);
    if (stat && now - stat.mtimeMs > KEEP_MS) await fs.rm(dir, { recursive: true, force: true });
  }
}

/**
 * The file URL of a module of the current bundle (`rti.mjs`, `encode.mjs`), making the
 * bundle first where it is missing or older than the sources; null where it cannot be
 * made (or RTI_FROM_SOURCE is set), for the caller to load the sources through tsx.
 */
export async function cliModule(name) {
  if (process.env.RTI_FROM_SOURCE) return null;
  try {
    const hash = sourceHash();
    const dir = bundleIsCurrent(hash) ? bundleDir(hash) : await buildCliBundle(hash);
    const file = path.join(dir, name);
    return existsSync(file) ? pathToFileURL(file).href : null;
  } catch {
    return null;
  }
}

// `node bin/cli-bundle.mjs` (the prepare script): make the bundle now
if (process.argv[1] && path.resolve(process.argv[1]) === fileURLToPath(import.meta.url)) {
  try {
    const hash = sourceHash();
    const dir = bundleIsCurrent(hash) ? bundleDir(hash) : await buildCliBundle(hash);
    console.log(`encoder bundle: ${path.relative(process.cwd(), dir)}`);
  } catch (e) {
    // not fatal: the CLI then runs from the sources through tsx
    console.warn(`encoder bundle not made (${e.message}); the CLI will run from the TypeScript sources`);
  }
}
