/**
 * Vite: `npm run build` bundles the viewer into dist/viewer/rti-viewer.js (one ES module,
 * three.js and the GLSL inlined, no absolute URLs); `npm run dev` serves viewer/index.html.
 */
import { defineConfig } from 'vite';

export default defineConfig({
  base: './',
  publicDir: false,
  build: {
    outDir: 'dist/viewer',
    emptyOutDir: true,
    target: 'es2022',
    sourcemap: false,
    minify: true,
    rolldownOptions: { output: { minify: true } },
    lib: {
      entry: 'viewer/index.ts',
      formats: ['es'],
      fileName: () => 'rti-viewer.js',
    },
  },
});
