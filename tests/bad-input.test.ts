import { describe, expect, it } from 'vitest';
import { promises as fs } from 'node:fs';
import path from 'node:path';
import { spawnSync } from 'node:child_process';
import { encodeStack } from '../encoder/encode.ts';
import { RtiError } from '../core/errors.ts';
import { makeCapture, makeTempDir } from './helpers.ts';

const ROOT = path.resolve(import.meta.dirname, '..');

/** A copy of a small capture whose .lp / images a test can break. */
async function brokenCapture(edit: (dir: string, lpText: string) => Promise<string | void>): Promise<{ dir: string; lp: string; out: string }> {
  const { dir, lp } = await makeCapture({ width: 16, height: 16, lights: 12 });
  const text = await fs.readFile(lp, 'utf8');
  const replaced = await edit(path.dirname(lp), text);
  if (typeof replaced === 'string') await fs.writeFile(lp, replaced);
  return { dir, lp, out: path.join(dir, 'out') };
}

async function expectFailure(lp: string, out: string, message: RegExp, extra: Partial<Parameters<typeof encodeStack>[0]> = {}): Promise<void> {
  let error: unknown;
  try {
    await encodeStack({ input: lp, output: out, basis: 'hsh', planes: 27, ...extra });
  } catch (e) {
    error = e;
  }
  expect(error, 'the encoder should have failed').toBeInstanceOf(RtiError);
  expect((error as Error).message).toMatch(message);
  // nothing half-written: no dataset, no temporary folder
  const left = await fs.readdir(path.dirname(out));
  expect(left.filter((f) => f.includes('.tmp-'))).toEqual([]);
  const outputWasThere = Boolean(extra.output);
  expect(left.includes(path.basename(out))).toBe(outputWasThere);
}

const rows = (text: string): string[] => text.trim().split('\n');
/** A brokenCapture edit that replaces row k of the .lp (row 0 is the count) by line(rows). */
const editRow =
  (k: number, line: (r: string[]) => string) =>
  async (_dir: string, text: string): Promise<string> => {
    const r = rows(text);
    r[k] = line(r);
    return r.join('\n');
  };

describe('bad input gives one clear error naming the file or line', () => {
  it('missing image', async () => {
    const c = await brokenCapture(async (dir) => {
      await fs.rm(path.join(dir, 'image03.png'));
    });
    await expectFailure(c.lp, c.out, /dirs\.lp:5: image .*image03\.png is missing .*--skip-missing/);
  });

  it('missing image with --skip-missing drops the row with a warning', async () => {
    const c = await brokenCapture(async (dir) => {
      await fs.rm(path.join(dir, 'image03.png'));
    });
    const r = await encodeStack({ input: c.lp, output: c.out, basis: 'ptm', skipMissing: true });
    expect(r.lights).toBe(11);
    expect(r.warnings.join()).toMatch(/dropped 1 rows whose image is missing: image03\.png \(line 5\)/);
  });

  it('unreadable image', async () => {
    const c = await brokenCapture(async (dir) => {
      await fs.writeFile(path.join(dir, 'image02.png'), 'not an image');
    });
    await expectFailure(c.lp, c.out, /image02\.png: cannot read the image .*listed on line 4/);
  });

  it('images of different sizes', async () => {
    const c = await brokenCapture(async (dir) => {
      const sharp = (await import('sharp')).default;
      await sharp({ create: { width: 20, height: 16, channels: 3, background: '#808080' } }).png().toFile(path.join(dir, 'image05.png'));
    });
    await expectFailure(c.lp, c.out, /image05\.png: the image is 20×16 but image00\.png is 16×16/);
  });

  it('a count that disagrees with the rows is a warning; the rows are used', async () => {
    const c = await brokenCapture(async (_dir, text) => text.replace(/^12/, '15'));
    const r = await encodeStack({ input: c.lp, output: c.out, basis: 'ptm' });
    expect(r.lights).toBe(12);
    expect(r.warnings.join()).toMatch(/says 15 images but 12 rows follow/);
  });

  it('malformed number', async () => {
    const c = await brokenCapture(editRow(3, (r) => r[3].replace(/ [-0-9.]+$/, ' 0.9x')));
    await expectFailure(c.lp, c.out, /dirs\.lp:4: expected a number for z but found "0\.9x"/);
  });

  it('zero vector', async () => {
    const c = await brokenCapture(editRow(2, () => 'image01.png 0 0 0'));
    await expectFailure(c.lp, c.out, /dirs\.lp:3: light vector of image01\.png has zero length/);
  });

  it('NaN vector', async () => {
    const c = await brokenCapture(editRow(2, () => 'image01.png NaN 0 1'));
    await expectFailure(c.lp, c.out, /dirs\.lp:3: expected a number for x but found "NaN"/);
  });

  it('light below the horizon', async () => {
    const c = await brokenCapture(editRow(6, () => 'image05.png 0.6 0 -0.8'));
    await expectFailure(c.lp, c.out, /dirs\.lp:7: light of image05\.png is below the horizon/);
  });

  it('duplicate lights', async () => {
    const c = await brokenCapture(editRow(5, (r) => `image04.png ${r[2].split(' ').slice(1).join(' ')}`));
    await expectFailure(c.lp, c.out, /dirs\.lp:6: light of image04\.png duplicates line 3/);
  });

  it('fewer lights than the model has terms', async () => {
    const c = await brokenCapture(async (_dir, text) => rows(text).slice(0, 9).join('\n'));
    await expectFailure(c.lp, c.out, /8 lights is too few for --basis hsh with 27 planes \(needs at least 9\)/);
  });

  it('a file name that points outside the folder', async () => {
    const c = await brokenCapture(editRow(1, (r) => r[1].replace('image00.png', '../image00.png')));
    await expectFailure(c.lp, c.out, /dirs\.lp:2: image "\.\.\/image00\.png" points outside the folder/);
  });

  it('an output path that is a file', async () => {
    const c = await brokenCapture(async () => {});
    await fs.writeFile(c.out, 'x');
    await expectFailure(c.lp, c.out, /the output path is a file/, { output: c.out });
  });

  it('an existing dataset is not replaced without force, and is replaced with it', async () => {
    const c = await brokenCapture(async () => {});
    await encodeStack({ input: c.lp, output: c.out, basis: 'ptm' });
    await expect(encodeStack({ input: c.lp, output: c.out, basis: 'ptm' })).rejects.toThrow(/already exists there; pass --force/);
    const r = await encodeStack({ input: c.lp, output: c.out, basis: 'hsh', planes: 12, force: true });
    expect(r.info.type).toBe('hsh');
    expect((await fs.readdir(c.dir)).filter((f) => f.includes('.tmp-') || f.includes('.old-'))).toEqual([]);
  });

  it('a folder without an .lp file', async () => {
    const dir = await makeTempDir();
    await expect(encodeStack({ input: dir, output: path.join(dir, 'out') })).rejects.toThrow(/the folder holds no \.lp light file/);
  });

  it('bad options name the option and the value', async () => {
    const c = await brokenCapture(async () => {});
    await expect(encodeStack({ input: c.lp, output: c.out, basis: 'hsh', planes: 10 })).rejects.toThrow(
      'Expected 12 or 27 or 48 (for --basis hsh) for planes but received 10 of type number',
    );
    await expect(encodeStack({ input: c.lp, output: c.out, quality: 0 })).rejects.toThrow('Expected integer from 1 to 100 for quality but received 0 of type number');
    await expect(encodeStack({ input: c.lp, output: c.out, basis: 'rbf' as never })).rejects.toThrow(/Expected one of ptm, lptm, hsh, pca for basis but received "rbf"/);
  });
});

/**
 * The 12-light test capture laid out as RTIBuilder leaves a project: the light file in
 * assembly-files/, listing absolute Windows paths, the images in jpeg-exports/.
 */
async function rtiBuilderProject(): Promise<{ dir: string; lp: string; images: string; out: string; original: string }> {
  const c = await brokenCapture(async () => {});
  const project = path.join(c.dir, 'project');
  const images = path.join(project, 'jpeg-exports');
  await fs.mkdir(path.join(project, 'assembly-files'), { recursive: true });
  await fs.cp(path.dirname(c.lp), images, { recursive: true });
  await fs.rm(path.join(images, path.basename(c.lp)));
  const text = await fs.readFile(c.lp, 'utf8');
  const lp = path.join(project, 'assembly-files', 'project.lp');
  await fs.writeFile(lp, rows(text).map((r, k) => (k === 0 ? r : `C:\\Users\\me\\project\\jpeg-exports\\${r}`)).join('\r\n') + '\r\n');
  return { dir: c.dir, lp, images, out: c.out, original: c.lp };
}

describe('light files written by other tools', () => {
  it('backslashes in file names are folder separators (a light file written on Windows)', async () => {
    const c = await brokenCapture(async (dir, text) => {
      await fs.mkdir(path.join(dir, 'photos'));
      for (const f of await fs.readdir(dir)) if (f.endsWith('.png')) await fs.rename(path.join(dir, f), path.join(dir, 'photos', f));
      return rows(text).map((r, k) => (k === 0 ? r : `photos\\${r}`)).join('\r\n');
    });
    const r = await encodeStack({ input: c.lp, output: c.out, basis: 'ptm', exactBasis: true });
    expect(r.lights).toBe(12);
  });

  it('names that match their files only ignoring case (a light file written on Windows) are read, with a warning', async () => {
    const c = await brokenCapture(async (_dir, text) => rows(text).map((r, k) => (k === 0 ? r : k % 2 ? r.replace('image', 'IMAGE').replace('.png', '.PNG') : r)).join('\n'));
    const r = await encodeStack({ input: c.lp, output: c.out, basis: 'ptm', exactBasis: true });
    expect(r.lights).toBe(12);
    expect(r.warnings.join('\n')).toMatch(/6 image names match their files only ignoring case \(IMAGE00\.PNG is image00\.png, IMAGE02\.PNG is image02\.png, …\); using those files/);
    // two rows naming one file in two cases: listed twice
    const twice = await brokenCapture(editRow(2, (r) => `IMAGE00.PNG ${r[2].split(' ').slice(1).join(' ')}`));
    await expectFailure(twice.lp, twice.out, /dirs\.lp:3: image image00\.png is listed twice, ignoring case \(also on line 2\)/);
  });

  it("RTIBuilder's absolute paths: an error that names --images, then the encode with it", async () => {
    const p = await rtiBuilderProject();
    await expectFailure(p.lp, p.out, /project\.lp:2: image "C:\\Users\\me\\project\\jpeg-exports\\image00\.png" points outside the folder of the light file; .*--images/);
    const r = await encodeStack({ input: p.lp, output: p.out, basis: 'ptm', exactBasis: true, images: p.images });
    const reference = await encodeStack({ input: p.original, output: `${p.out}-reference`, basis: 'ptm', exactBasis: true });
    expect(r.lights).toBe(12);
    // the same rows, the same images: the same dataset
    const info = JSON.parse(await fs.readFile(path.join(p.out, 'info.json'), 'utf8'));
    const referenceInfo = JSON.parse(await fs.readFile(path.join(`${p.out}-reference`, 'info.json'), 'utf8'));
    expect(info.lights).toEqual(referenceInfo.lights);
    expect(await fs.readFile(path.join(p.out, 'plane_0.jpg'))).toEqual(await fs.readFile(path.join(`${p.out}-reference`, 'plane_0.jpg')));
    expect(reference.bytes).toBe(r.bytes);
  });

  it('an --images folder that does not exist is named in the error', async () => {
    const p = await rtiBuilderProject();
    await expectFailure(p.lp, p.out, /jpeg-export: no such folder; expected the folder that holds the images \(--images\)/, { images: `${p.images.slice(0, -1)}` });
  });
});

describe('the CLI', () => {
  const rti = (args: string[]): { status: number | null; stdout: string; stderr: string } => {
    const r = spawnSync(process.execPath, [path.join(ROOT, 'bin/rti.mjs'), ...args], { encoding: 'utf8', cwd: ROOT });
    return { status: r.status, stdout: r.stdout, stderr: r.stderr };
  };

  it('prints one error line and exits 1 for a user mistake, without a stack trace', async () => {
    const c = await brokenCapture(async (dir) => {
      await fs.rm(path.join(dir, 'image03.png'));
    });
    const r = rti(['encode', c.lp, '-o', c.out]);
    expect(r.status).toBe(1);
    expect(r.stderr).toMatch(/^error: .*image03\.png is missing/);
    expect(r.stderr).not.toMatch(/\n\s+at /);
    expect(r.stderr.trim().split('\n')).toHaveLength(1);
  });

  it('rejects unknown options and non-numeric values', () => {
    expect(rti(['encode', 'x.lp', '--bogus']).stderr).toMatch(/^error: Unknown option '--bogus'/);
    expect(rti(['encode', 'x.lp', '--planes', 'nine']).stderr).toMatch(/^error: Expected an integer for --planes but received "nine"/);
  });

  it('--json prints one object with the documented fields', async () => {
    const c = await brokenCapture(async () => {});
    const r = rti(['encode', path.dirname(c.lp), '-o', c.out, '--basis', 'ptm', '--exact-basis', '--quality', '70', '--json']);
    expect(r.status).toBe(0);
    const json = JSON.parse(r.stdout);
    for (const key of ['basis', 'planes', 'quality', 'bytes', 'bpp', 'seconds']) expect(json).toHaveProperty(key);
    expect(json.basis).toBe('ptm');
    expect(json.planes).toBe(18);
    expect(json.quality).toBe(70);
    expect(json.bpp).toBeGreaterThan(0);
  });

  it('--images looks the rows up by file name in that folder; the dataset is named after the project', async () => {
    const p = await rtiBuilderProject();
    // (run where the default output folder, out/project, may be written)
    const r = spawnSync(process.execPath, [path.join(ROOT, 'bin/rti.mjs'), 'encode', path.dirname(p.lp), '--basis', 'ptm', '--images', p.images, '--json'], { encoding: 'utf8', cwd: p.dir });
    expect(r.stderr).not.toMatch(/error/);
    expect(r.status).toBe(0);
    const json = JSON.parse(r.stdout);
    expect(json.lights).toBe(12);
    expect(json.output).toBe(path.join(await fs.realpath(p.dir), 'out', 'project'));
  });

  it('--help lists the options', () => {
    const r = rti(['--help']);
    expect(r.status).toBe(0);
    for (const flag of ['--basis', '--planes', '--quality', '--force', '--json', '--publish', '--images', '--layout']) expect(r.stdout).toContain(flag);
  });
});

describe('publish', () => {
  it('refuses a read-only dataset folder instead of writing into it', async () => {
    const { publishDataset } = await import('../encoder/publish.ts');
    const dir = await makeTempDir();
    await fs.writeFile(path.join(dir, 'info.json'), '{}');
    await fs.chmod(dir, 0o555);
    try {
      await expect(publishDataset(dir)).rejects.toThrow(/is read-only; copy the dataset/);
      expect(await fs.readdir(dir)).toEqual(['info.json']);
    } finally {
      await fs.chmod(dir, 0o755);
    }
  });
});
