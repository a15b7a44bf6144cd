/**
 * RELIGHT's published held-out figures for the shared datasets, taken as given (RELIGHT
 * is not installed here, so these are not re-measured). realrti: every fifth light held
 * out; synthrti: Test/ lights. "default" is RELIGHT's rbf with 9 planes at JPEG quality 95.
 */

export interface RelightReference {
  /** Best held-out PSNR (dB) over RELIGHT's configurations. */
  bestPsnr: number;
  /** Bytes per pixel of the best configuration; null where only a range is published. */
  bestBpp: number | null;
  /** Range of bytes per pixel over the set, where the per-item figure is not given. */
  bestBppRange?: [number, number];
  /** Held-out PSNR (dB) of the default (rbf, 9 planes, q95); its size is not published. */
  defaultPsnr: number;
}

const SYNTHRTI_BPP_RANGE: [number, number] = [3.2, 7.2];

export const RELIGHT_REFERENCE: Readonly<Record<string, RelightReference>> = {
  item1: { bestPsnr: 36.2, bestBpp: 6.1, defaultPsnr: 33.0 },
  item3: { bestPsnr: 33.1, bestBpp: 7.4, defaultPsnr: 31.3 },
  item5: { bestPsnr: 32.0, bestBpp: 5.5, defaultPsnr: 27.9 },
  item7: { bestPsnr: 33.1, bestBpp: 4.0, defaultPsnr: 27.9 },
  item9: { bestPsnr: 24.4, bestBpp: 8.6, defaultPsnr: 21.2 },
  item11: { bestPsnr: 29.7, bestBpp: 4.9, defaultPsnr: 28.0 },
  multi_object1_material1: { bestPsnr: 31.5, bestBpp: null, bestBppRange: SYNTHRTI_BPP_RANGE, defaultPsnr: 25.6 },
  multi_object1_material5: { bestPsnr: 31.0, bestBpp: null, bestBppRange: SYNTHRTI_BPP_RANGE, defaultPsnr: 23.3 },
  single_object1_material1: { bestPsnr: 53.0, bestBpp: null, bestBppRange: SYNTHRTI_BPP_RANGE, defaultPsnr: 36.0 },
  single_object1_material4: { bestPsnr: 46.1, bestBpp: null, bestBppRange: SYNTHRTI_BPP_RANGE, defaultPsnr: 36.5 },
  single_object1_material8: { bestPsnr: 41.5, bestBpp: null, bestBppRange: SYNTHRTI_BPP_RANGE, defaultPsnr: 32.9 },
};
