// Loads the TypeScript plane-encoder worker through tsx, so workers run from source like the CLI.
import { register } from 'tsx/esm/api';
register();
await import('./plane-encoder-worker.ts');
