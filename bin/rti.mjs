#!/usr/bin/env node
// Runs the TypeScript CLI from source through tsx.
import { register } from 'tsx/esm/api';
register();
const { main } = await import('../encoder/cli.ts');
process.exitCode = await main(process.argv.slice(2));
