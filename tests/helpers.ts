/** Shared helpers for encoder tests: temporary folders and small synthetic captures. */
import { promises as fs } from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { afterAll, beforeAll } from 'vitest';
import { writeSampleCapture, type SampleOptions } from '../encoder/sample.ts';

export async function makeTempDir(prefix = 'rti-test-'): Promise<string> {
  return fs.mkdtemp(path.join(os.tmpdir(), prefix));
}

/** A small synthetic capture (PNG, exact) in a fresh temporary folder. */
export async function makeCapture(options: SampleOptions = {}): Promise<{ dir: string; lp: string }> {
  const dir = await makeTempDir();
  const { lp } = await writeSampleCapture(path.join(dir, 'capture'), { width: 48, height: 48, lights: 30, format: 'png', ...options });
  return { dir, lp };
}

/**
 * A capture made once for a describe block (makeCapture in beforeAll) and removed after it:
 * its dir and lp are set by the time the block's tests run.
 *
 * @example
 * const capture = captureFixture({ width: 64, height: 48, lights: 16 });
 * it('encodes', async () => { await encodeStack({ input: capture.lp, … }); });
 */
export function captureFixture(options: SampleOptions = {}): { dir: string; lp: string } {
  const fixture = { dir: '', lp: '' };
  beforeAll(async () => {
    Object.assign(fixture, await makeCapture(options));
  }, 60_000);
  afterAll(async () => {
    if (fixture.dir) await fs.rm(fixture.dir, { recursive: true, force: true });
  });
  return fixture;
}

export const SHARED_DATA = path.resolve(import.meta.dirname, '../../shared/data');

export async function hasSharedData(): Promise<boolean> {
  try {
    await fs.access(path.join(SHARED_DATA, 'realrti'));
    return true;
  } catch {
    console.warn(`[skip] ../shared/data not found at ${SHARED_DATA}: tests on real captures are skipped`);
    return false;
  }
}
