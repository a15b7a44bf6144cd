/** Build the viewer bundle and write the generated datasets once per e2e run. */
import { build } from 'vite';
import { generateDatasets, REPO } from './support/datasets.ts';

export default async function globalSetup(): Promise<void> {
  await build({ root: REPO, configFile: `${REPO}vite.config.ts`, logLevel: 'warn' });
  await generateDatasets();
}
