#!/usr/bin/env node
// Runs the CLI from the bundle of its TypeScript sources (bin/cli-bundle.mjs: made on
// npm ci and whenever the sources change), else from the sources through tsx.
import { cliModule } from './cli-bundle.mjs';

const bundled = await cliModule('rti.mjs');
let main;
if (bundled) ({ main } = await import(bundled));
else {
  const { register } = await import('tsx/esm/api');
  register();
  ({ main } = await import('../encoder/cli.ts'));
}
process.exitCode = await main(process.argv.slice(2));
