/**
 * sharp, loaded with `require`. Imported as an ES module, Node first parses its CommonJS
 * sources for their exports (cjs-module-lexer, optimized by TurboFan as it goes): 240 ms of
 * CPU against 65–95 ms for `require` (3 runs each). Every thread that reads or writes
 * images pays that once: the main thread at the start, and the colour-profile estimate's
 * worker when it starts, which at 4096² is after the projection, with both cores busy.
 */
import { createRequire } from 'node:module';
import type Sharp from 'sharp';

export const sharp: typeof Sharp = createRequire(import.meta.url)('sharp');
