/**
 * Float planes that wait on disk while the stack is streamed again for the next terms
 * (pipeline.ts streamInPasses): each plane is one file of float32 values, with its
 * quantization range taken before it leaves memory (the range planeQuantization would
 * take), so that the planes still in memory can be quantized with them at the end.
 */
import { promises as fs } from 'node:fs';
import path from 'node:path';
import { RtiError } from '../core/errors.ts';
import { quantileRange, type PlaneRange } from '../core/quantize.ts';

export class SpilledPlanes {
  /** The range of each plane spilled so far (plane j is the j-th spilled). */
  readonly ranges: PlaneRange[] = [];
  private made = false;

  constructor(readonly folder: string) {}

  /** Planes spilled so far. */
  get count(): number {
    return this.ranges.length;
  }

  /** Write `planes` after those spilled so far. */
  async add(planes: readonly Float32Array[]): Promise<void> {
    try {
      if (!this.made) await fs.mkdir(this.folder, { recursive: true });
      this.made = true;
      for (const plane of planes) {
        const j = this.ranges.length;
        await fs.writeFile(this.file(j), new Uint8Array(plane.buffer, plane.byteOffset, plane.byteLength));
        this.ranges.push(quantileRange(plane));
      }
    } catch (e) {
      // (a full disk, a folder that cannot be written: the user's to fix, so no stack trace)
      const bytes = planes.reduce((t, p) => t + p.byteLength, 0);
      throw new RtiError(`${this.folder}: cannot write the planes of an earlier pass there (${(e as NodeJS.ErrnoException).code ?? (e as Error).message}); planes too large for memory wait on disk beside the output, ${(bytes / 1e9).toFixed(1)} GB a pass`);
    }
  }

  /** Read spilled plane j back into `into` (of the plane's length). */
  async read(j: number, into: Float32Array): Promise<void> {
    const view = new Uint8Array(into.buffer, into.byteOffset, into.byteLength);
    const handle = await fs.open(this.file(j), 'r');
    try {
      for (let at = 0; at < view.length; ) {
        const { bytesRead } = await handle.read(view, at, view.length - at, at);
        if (bytesRead === 0) throw new Error(`${this.file(j)}: ${at} of ${view.length} bytes (the spilled plane was cut short)`);
        at += bytesRead;
      }
    } finally {
      await handle.close();
    }
  }

  /** Remove the folder and every plane in it. */
  async remove(): Promise<void> {
    await fs.rm(this.folder, { recursive: true, force: true });
  }

  private file(j: number): string {
    return path.join(this.folder, `plane_${j}.f32`);
  }
}
