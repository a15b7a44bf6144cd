/**
 * Vite: `npm run build` bundles the viewer into dist/viewer/rti-viewer.js (one ES module,
 * three.js and the GLSL inlined, no absolute URLs); `npm run dev` serves viewer/index.html.
 * The `test` block is vitest's (used while there is no vitest.config.ts): Playwright specs
 * under tests/e2e are not vitest's.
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
    lib: {
      entry: 'viewer/index.ts',
      formats: ['es'],
      fileName: () => 'rti-viewer.js',
    },
  },
  test: {
    include: ['tests/**/*.test.ts'],
    exclude: ['tests/e2e/**', 'node_modules/**'],
  },
} as never);
