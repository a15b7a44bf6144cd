import { describe, expect, it } from 'vitest';
import { parseLightFile, lightFromDisk, domeLights } from '../core/lights.ts';
import { LightFileError } from '../core/errors.ts';

describe('parseLightFile', () => {
  it('reads a plain file and normalizes vectors', () => {
    const r = parseLightFile('2\nimage00.jpg 0 0 2\nimage01.jpg 0.6 0 0.8\n', 'a.lp');
    expect(r.entries).toHaveLength(2);
    expect(r.entries[0].light).toEqual([0, 0, 1]);
    expect(r.entries[0].writtenLength).toBeCloseTo(2);
    expect(r.entries[1].light[0]).toBeCloseTo(0.6);
  });

  it('accepts CRLF, trailing spaces, blank lines, a count with spaces, decimal commas', () => {
    const text = '3   \r\nimg a.jpg 0,1 0,2 0,97  \r\n\r\nimg_b.jpg\t-0.3 0.1 0.9 \r\nimg_c.jpg 0.2 -0.4 0.85\r\n';
    const r = parseLightFile(text, 'a.lp');
    expect(r.entries.map((e) => e.file)).toEqual(['img a.jpg', 'img_b.jpg', 'img_c.jpg']);
    expect(r.entries[0].light[0]).toBeCloseTo(0.1 / Math.hypot(0.1, 0.2, 0.97), 6);
    expect(r.entries[1].line).toBe(4);
  });

  it('warns when the count disagrees with the rows and uses the rows', () => {
    const r = parseLightFile('5\na.jpg 0 0 1\nb.jpg 0.5 0 0.8\n', 'x.lp');
    expect(r.entries).toHaveLength(2);
    expect(r.warnings.join()).toMatch(/says 5 images but 2 rows follow/);
  });

  it('warns about non-unit vectors (handheld captures)', () => {
    const r = parseLightFile('2\na.jpg 0 0 0.8\nb.jpg 0.5 0 1.0\n', 'x.lp');
    expect(r.warnings.join()).toMatch(/not unit length/);
  });

  it('keeps a light on the horizon and rejects one below it', () => {
    const r = parseLightFile('1\na.jpg 0.999 0.008 -0.001\n', 'x.lp');
    expect(r.entries[0].light[2]).toBe(0);
    expect(() => parseLightFile('1\na.jpg 0.5 0 -0.5\n', 'x.lp')).toThrow(/x.lp:2: light of a.jpg is below the horizon/);
  });

  it('reads backslashes as folder separators (light files written on Windows)', () => {
    const r = parseLightFile('2\r\nphotos\\a.jpg 0 0 1\r\nphotos\\b c.jpg 0.6 0 0.8\r\n', 'x.lp');
    expect(r.entries.map((e) => e.file)).toEqual(['photos/a.jpg', 'photos/b c.jpg']);
    expect(() => parseLightFile('1\n..\\a.jpg 0 0 1\n', 'x.lp')).toThrow(/x.lp:2: image "\.\.\\a\.jpg" points outside the folder/);
  });

  it('with namesOnly keeps each file name alone, whatever path precedes it', () => {
    const text = '3\nC:\\Users\\me\\jpeg-exports\\a.jpg 0 0 1\n/home/me/b.jpg 0.6 0 0.8\nc.jpg 0 0.6 0.8\n';
    expect(() => parseLightFile(text, 'x.lp')).toThrow(/x.lp:2: .*points outside the folder of the light file; .*--images/);
    expect(parseLightFile(text, 'x.lp', { namesOnly: true }).entries.map((e) => e.file)).toEqual(['a.jpg', 'b.jpg', 'c.jpg']);
    expect(() => parseLightFile('1\nC:\\captures\\ 0 0 1\n', 'x.lp', { namesOnly: true })).toThrow(/x.lp:2: expected an image file name but "C:\\captures\\" ends in a folder/);
    // two paths to one name would read one image twice
    expect(() => parseLightFile('2\nA/a.jpg 0 0 1\nB/a.jpg 0.6 0 0.8\n', 'x.lp', { namesOnly: true })).toThrow(/x.lp:3: image a.jpg is listed twice/);
  });

  const bad: [string, string, RegExp][] = [
    ['malformed number', '1\na.jpg 0 zero 1\n', /x.lp:2: expected a number for y but found "zero"/],
    ['missing column', '1\na.jpg 0 1\n', /x.lp:2: expected "filename x y z"/],
    ['zero vector', '1\na.jpg 0 0 0\n', /x.lp:2: light vector of a.jpg has zero length/],
    ['NaN vector', '1\na.jpg NaN 0 1\n', /x.lp:2: expected a number for x but found "NaN"/],
    ['duplicate light', '2\na.jpg 0 0 1\nb.jpg 0 0 1\n', /x.lp:3: light of b.jpg duplicates line 2/],
    ['duplicate file', '2\na.jpg 0 0 1\na.jpg 0.5 0 0.8\n', /x.lp:3: image a.jpg is listed twice/],
    ['path outside', '1\n../secret.jpg 0 0 1\n', /x.lp:2: image "..\/secret.jpg" points outside the folder/],
    ['absolute path', '1\n/etc/a.jpg 0 0 1\n', /points outside the folder/],
    ['no count', 'a.jpg 0 0 1\n', /x.lp:1: expected the number of images on the first line/],
    ['empty', '\n\n', /x.lp: the file is empty/],
    ['no rows', '3\n', /x.lp:1: no light rows/],
  ];
  for (const [name, text, message] of bad) {
    it(`rejects ${name} with file and line`, () => {
      let error: unknown;
      try {
        parseLightFile(text, 'x.lp');
      } catch (e) {
        error = e;
      }
      expect(error).toBeInstanceOf(LightFileError);
      expect((error as Error).message).toMatch(message);
    });
  }
});

describe('light helpers', () => {
  it('maps the disk to the hemisphere', () => {
    expect(lightFromDisk(0, 0)).toEqual([0, 0, 1]);
    const l = lightFromDisk(0.6, 0);
    expect(l[2]).toBeCloseTo(0.8);
    expect(lightFromDisk(2, 0)).toEqual([1, 0, 0]);
  });
  it('spreads dome lights above the minimum elevation', () => {
    const lights = domeLights(40, 20);
    expect(lights).toHaveLength(40);
    for (const l of lights) {
      expect(Math.hypot(...l)).toBeCloseTo(1, 9);
      expect(l[2]).toBeGreaterThanOrEqual(Math.sin((20 * Math.PI) / 180) - 1e-9);
    }
  });
});
