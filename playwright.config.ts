/**
 * Playwright: end-to-end tests of the viewer in Debian's Chromium (no browser download),
 * WebGL2 through SwiftShader. `npm run test:e2e`.
 */
import { defineConfig } from '@playwright/test';

export const CHROMIUM_ARGS = [
  '--no-sandbox',
  '--disable-gpu',
  '--use-angle=swiftshader',
  '--enable-unsafe-swiftshader',
  '--disable-background-networking',
  '--disable-component-update',
  '--disable-sync',
  '--no-first-run',
];

export default defineConfig({
  testDir: 'tests/e2e',
  testMatch: '**/*.spec.ts',
  globalSetup: './tests/e2e/global-setup.ts',
  timeout: 60_000,
  workers: 2,
  reporter: [['list']],
  outputDir: '.tmp/e2e/results',
  use: {
    browserName: 'chromium',
    headless: true,
    viewport: { width: 900, height: 700 },
    launchOptions: { executablePath: process.env.CHROMIUM_PATH ?? '/usr/bin/chromium', args: CHROMIUM_ARGS },
  },
});
