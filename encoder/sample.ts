/**
 * The built-in sample: a synthetic capture rendered from core's ground-truth scene
 * (Cook–Torrance relief) under a dome of lights, written as images + dirs.lp.
 */
import { promises as fs } from 'node:fs';
import path from 'node:path';
import { sharp } from './sharp.ts';
import { domeLights, type Vec3 } from '../core/lights.ts';
import { createSyntheticScene, renderSyntheticImage, type SyntheticOptions } from '../core/synthetic.ts';

export interface SampleOptions extends SyntheticOptions {
  /** Number of dome lights (default 48). */
  lights?: number | Vec3[];
  /** Image format (default jpg, quality 95). */
  format?: 'jpg' | 'png';
  /** Lowest light elevation in degrees (default 15). */
  minElevation?: number;
}

/**
 * Write a synthetic capture to `dir` (dirs.lp + images); returns the .lp path and lights.
 *
 * @example
 * const { lp } = await writeSampleCapture('out/sample/capture', { width: 256, height: 256, lights: 48 });
 */
export async function writeSampleCapture(dir: string, options: SampleOptions = {}): Promise<{ lp: string; lights: Vec3[] }> {
  const scene = createSyntheticScene({ width: 256, height: 256, ...options });
  const lights = Array.isArray(options.lights) ? options.lights : domeLights(options.lights ?? 48, options.minElevation ?? 15);
  const format = options.format ?? 'jpg';
  await fs.mkdir(dir, { recursive: true });
  const rows: string[] = [String(lights.length)];
  for (let i = 0; i < lights.length; i++) {
    const name = `image${String(i).padStart(2, '0')}.${format}`;
    const rgb = renderSyntheticImage(scene, lights[i]);
    const img = sharp(rgb, { raw: { width: scene.width, height: scene.height, channels: 3 } });
    await (format === 'png' ? img.png() : img.jpeg({ quality: 95, chromaSubsampling: '4:4:4' })).toFile(path.join(dir, name));
    rows.push(`${name} ${lights[i].map((v) => v.toFixed(6)).join(' ')}`);
  }
  const lp = path.join(dir, 'dirs.lp');
  await fs.writeFile(lp, rows.join('\n') + '\n');
  return { lp, lights };
}
