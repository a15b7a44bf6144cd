/**
 * Publishing: make a dataset folder a self-contained web page. Copies the viewer bundle
 * (dist/viewer, built on demand with Vite's JS API) into `<dir>/viewer/` and writes
 * `<dir>/index.html` showing `<rti-viewer src="./">`. Every URL is relative, so the folder
 * works unchanged from any static host under any sub-path.
 *
 * @example
 * await publishDataset('out/coin', { title: 'Coin, PTM' });
 */
import { existsSync, promises as fs, statSync } from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { RtiError } from '../core/errors.ts';

/** The repository root: the nearest folder above this module that holds vite.config.ts (this module runs from encoder/ or from the bundle in dist/cli/). */
const REPO_ROOT = ((): string => {
  const here = path.dirname(fileURLToPath(import.meta.url));
  for (let dir = here; ; dir = path.dirname(dir)) {
    if (existsSync(path.join(dir, 'vite.config.ts'))) return dir;
    if (path.dirname(dir) === dir) return path.resolve(here, '..');
  }
})();
/** Where `npm run build` writes the viewer bundle. */
export const VIEWER_DIST = path.join(REPO_ROOT, 'dist', 'viewer');
const BUNDLE = 'rti-viewer.js';
/** Folder name of the bundle inside a published dataset or gallery. */
export const VIEWER_FOLDER = 'viewer';

/** Something went wrong publishing (folder missing, bundle cannot be built, not writable). */
export class PublishError extends RtiError {}

function escapeHtml(text: string): string {
  return text.replace(/[&<>"']/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;', "'": '&#39;' })[c]!);
}

/** Build the viewer bundle if dist/viewer/rti-viewer.js is missing; returns the dist folder. */
export async function ensureViewerBundle(): Promise<string> {
  if (existsSync(path.join(VIEWER_DIST, BUNDLE))) return VIEWER_DIST;
  let vite: typeof import('vite');
  try {
    vite = await import('vite');
  } catch (e) {
    throw new PublishError(`The viewer bundle ${path.join(VIEWER_DIST, BUNDLE)} is missing and Vite is not installed to build it (${(e as Error).message}); run npm install, then npm run build`);
  }
  try {
    await vite.build({ root: REPO_ROOT, configFile: path.join(REPO_ROOT, 'vite.config.ts'), logLevel: 'warn' });
  } catch (e) {
    throw new PublishError(`Could not build the viewer bundle with Vite: ${(e as Error).message}`);
  }
  if (!existsSync(path.join(VIEWER_DIST, BUNDLE))) throw new PublishError(`Vite finished but ${path.join(VIEWER_DIST, BUNDLE)} was not written`);
  return VIEWER_DIST;
}

async function copyBundle(targetDir: string): Promise<void> {
  const dist = await ensureViewerBundle();
  const target = path.join(targetDir, VIEWER_FOLDER);
  try {
    await fs.mkdir(target, { recursive: true });
    await fs.cp(dist, target, { recursive: true, force: true });
  } catch (e) {
    throw new PublishError(`Could not copy the viewer into ${target}: ${(e as Error).message}`);
  }
}

function checkDatasetDir(datasetDir: string): void {
  if (typeof datasetDir !== 'string' || datasetDir === '') throw new PublishError(`Expected a dataset folder for datasetDir but received ${JSON.stringify(datasetDir)}`);
  if (!existsSync(datasetDir) || !statSync(datasetDir).isDirectory()) throw new PublishError(`Dataset folder ${datasetDir} does not exist`);
  if (!existsSync(path.join(datasetDir, 'info.json'))) throw new PublishError(`${datasetDir} has no info.json; expected an RTI dataset folder (info.json and plane_*.jpg)`);
  // Mode bits, not access(): as root every folder is writable, and a read-only folder
  // (a mounted archive, someone else's data) must not be changed by surprise.
  if ((statSync(datasetDir).mode & 0o222) === 0)
    throw new PublishError(`${datasetDir} is read-only; copy the dataset to a folder of yours and publish the copy`);
}

const PAGE_STYLE = `html, body { margin: 0; height: 100%; background: #111; color: #eee; font: 14px/1.4 system-ui, sans-serif; }
main { box-sizing: border-box; height: 100%; display: flex; flex-direction: column; padding: 8px; gap: 6px; }
h1 { font-size: 16px; font-weight: 600; margin: 0; }
rti-viewer { flex: 1; min-height: 0; width: 100%; }
.gallery { display: flex; flex-wrap: wrap; gap: 8px; flex: 1; }
figure { margin: 0; flex: 1 1 320px; display: flex; flex-direction: column; }
figure rti-viewer { aspect-ratio: auto; height: min(70vh, 640px); flex: none; }
figcaption { padding: 4px 0; }
p.hint { margin: 0; color: #aaa; font-size: 12px; }`;

const HINT = 'Drag to move the light (arrow keys too) · wheel or pinch to zoom · Shift-drag or two fingers to pan · double-click resets the view';

/**
 * Copy the viewer into `datasetDir/viewer/` and write `datasetDir/index.html`.
 * The folder is written to in place: to publish a read-only folder, copy it first.
 */
/** The start of a page that loads the viewer bundle, up to and including <body>. */
function pageHead(title: string): string {
  return `<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<link rel="icon" href="data:,">
<title>${escapeHtml(title)}</title>
<style>
${PAGE_STYLE}
</style>
<script type="module" src="${VIEWER_FOLDER}/${BUNDLE}"></script>
</head>
<body>`;
}

export async function publishDataset(datasetDir: string, options: { title?: string } = {}): Promise<void> {
  checkDatasetDir(datasetDir);
  await copyBundle(datasetDir);
  const title = options.title ?? path.basename(path.resolve(datasetDir));
  const html = `${pageHead(title)}
<main>
<h1>${escapeHtml(title)}</h1>
<rti-viewer src="./"></rti-viewer>
<p class="hint">${HINT}</p>
</main>
</body>
</html>
`;
  try {
    await fs.writeFile(path.join(datasetDir, 'index.html'), html);
  } catch (e) {
    throw new PublishError(`Could not write ${path.join(datasetDir, 'index.html')}: ${(e as Error).message}`);
  }
}

/** URL path from `fromDir` to `toDir`, relative, with forward slashes and a trailing slash. */
export function relativeFolderUrl(fromDir: string, toDir: string): string {
  const rel = path.relative(path.resolve(fromDir), path.resolve(toDir)).split(path.sep).map(encodeURIComponent).join('/');
  return rel === '' ? './' : `${rel}/`;
}

/**
 * Write `outDir/index.html` showing several datasets side by side with one shared light
 * (moving the light in one viewer moves it in all), and copy the viewer into `outDir/viewer/`.
 * Dataset folders are linked relatively, so keep them inside `outDir` for a portable page.
 *
 * @example
 * await writeGallery('out/sample', [{ name: 'ptm', dir: 'out/sample/ptm' }, { name: 'hsh', dir: 'out/sample/hsh' }]);
 */
export async function writeGallery(outDir: string, datasets: { name: string; dir: string }[]): Promise<void> {
  if (!Array.isArray(datasets) || datasets.length === 0) throw new PublishError('Expected at least one dataset for the gallery');
  for (const d of datasets) checkDatasetDir(d.dir);
  await fs.mkdir(outDir, { recursive: true });
  await copyBundle(outDir);
  const figures = datasets
    .map((d) => `<figure><figcaption>${escapeHtml(d.name)}</figcaption><rti-viewer src="${escapeHtml(relativeFolderUrl(outDir, d.dir))}"></rti-viewer></figure>`)
    .join('\n');
  const html = `${pageHead('RTI datasets side by side')}
<main>
<h1>RTI datasets side by side (shared light)</h1>
<p class="hint">${HINT}</p>
<div class="gallery">
${figures}
</div>
</main>
<script type="module">
  // One light for all: a viewer's lightchange sets the others (setLight ignores an unchanged light, so this does not loop).
  const viewers = [...document.querySelectorAll('rti-viewer')];
  for (const v of viewers) {
    v.addEventListener('lightchange', (e) => {
      const [x, y, z] = e.detail.light;
      for (const other of viewers) if (other !== v && other.loaded) other.setLight(x, y, z);
    });
    v.addEventListener('load', () => {
      const source = viewers.find((o) => o !== v && o.loaded);
      if (source) v.setLight(...source.getLight());
    });
  }
</script>
</body>
</html>
`;
  await fs.writeFile(path.join(outDir, 'index.html'), html);
}
