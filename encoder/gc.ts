/** V8's garbage collector, reached at run time (encoder/pipeline.ts and the estimate workers use it). */
import v8 from 'node:v8';
import vm from 'node:vm';

/**
 * Collect garbage now: for memory that must be let go before more is taken, such as a first
 * projection's planes before a second pass over the stack (V8 lets go of a shared memory only
 * when it collects; at 2480² × 48 hsh 27's 0.5 GB of codes and strided values were still held
 * when the pass that streamed linear values peaked, over the memory bar). V8's collector is
 * reached through its flag, set at run time; false where that fails or RTI_NO_GC is set
 * (then the caller counts the memory as held).
 */
export function collectGarbage(): boolean {
  if (collector === undefined) {
    try {
      v8.setFlagsFromString('--expose-gc');
      const gc: unknown = vm.runInNewContext('gc');
      collector = typeof gc === 'function' ? (gc as () => void) : null;
    } catch {
      collector = null;
    }
  }
  if (!collector || process.env.RTI_NO_GC) return false;
  collector();
  return true;
}
let collector: (() => void) | null | undefined;
