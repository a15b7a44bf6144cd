/**
 * Shared memory for large arrays that are made once and held until the projection or the
 * encode ends (the planes' 16-bit codes, float planes, the samples, the quantiles' strided
 * values, the workers' hand-over slots): taken from a shared WebAssembly.Memory rather than a
 * SharedArrayBuffer, so that its pages are faulted in 4 KiB at a time instead of as
 * transparent huge pages.
 *
 * Why: the CLI runs large encodes with glibc.malloc.hugetlb=1 (bin/malloc-tunables.mjs), so
 * every big malloc'd buffer, SharedArrayBuffers included, is madvised for huge pages. That
 * pays where buffers are freed and taken again (decoded images, libjpeg's buffers: a page
 * faulted in once serves many). But on the microVMs this project is measured on, the first
 * touch of memory the guest has not used lately is slow, and slower in huge pages: 906 MB
 * (hsh 27's codes at 4096²) took 1.28–1.51 s as a SharedArrayBuffer with the tunable, and
 * 0.66–0.83 s as a shared WebAssembly.Memory, which V8 maps itself, without that advice
 * (fresh processes, 7 s apart; bench/first-touch.ts: medians 1042 against 616 ms for 960 MB;
 * docs/encode-speed.md, stop 27). A buffer that is never freed
 * and taken again gains little from huge pages afterwards.
 *
 * Where a memory of that size cannot be made (over 4 GiB, no shared WebAssembly memory, or
 * no address space left for its reservation), for buffers under 16 MiB, and past MAX_LIVE
 * such memories at once, a plain SharedArrayBuffer is used.
 */

const PAGE = 65536;
/** Smaller buffers are plain SharedArrayBuffers: each memory reserves gigabytes of address space. */
export const TOUCHED_ONCE_MIN_BYTES = 16 << 20;
let minBytes = TOUCHED_ONCE_MIN_BYTES;

/** Buffers from this many bytes come from WebAssembly memory (tests lower it to use that path on small images); returns the previous value. */
export function setTouchedOnceMinimum(bytes: number): number {
  const previous = minBytes;
  minBytes = bytes;
  return previous;
}
/** A WebAssembly memory (32-bit) holds at most 65536 pages of 64 KiB. */
const MAX_PAGES = 65536;

/**
 * At most this many of these memories at once: V8 reserves about 10 GiB of address space for
 * each WebAssembly memory and caps the total at about 1 TiB, which the encoder's own modules
 * (the coefficient workers', the kernels') must still find room in. (pca 24 at 4096² holds 27.)
 */
const MAX_LIVE = 40;
let live = 0;
const released = typeof FinalizationRegistry === 'undefined' ? null : new FinalizationRegistry<null>(() => void live--);

/** A zeroed shared buffer of at least `bytes` bytes, written once (see above). */
export function touchedOnceBuffer(bytes: number): SharedArrayBuffer {
  const pages = Math.ceil(bytes / PAGE);
  if (bytes >= minBytes && pages > 0 && pages <= MAX_PAGES && live < MAX_LIVE && released && typeof WebAssembly !== 'undefined') {
    try {
      const buffer = new WebAssembly.Memory({ initial: pages, maximum: pages, shared: true }).buffer as unknown as SharedArrayBuffer;
      live++;
      released.register(buffer, null);
      return buffer;
    } catch {
      // (no memory of that size here: a SharedArrayBuffer below)
    }
  }
  return new SharedArrayBuffer(bytes);
}

/** A zeroed shared Uint16Array of `length` values (touchedOnceBuffer). */
export function touchedOnceUint16(length: number): Uint16Array {
  return new Uint16Array(touchedOnceBuffer(length * 2), 0, length);
}

/** A zeroed shared Float32Array of `length` values (touchedOnceBuffer). */
export function touchedOnceFloat32(length: number): Float32Array {
  return new Float32Array(touchedOnceBuffer(length * 4), 0, length);
}
