// Loads the TypeScript Huffman worker through tsx, so workers run from source like the CLI.
import { register } from 'tsx/esm/api';
register();
await import('./huffman-worker.ts');
