/** Worker thread: runs projection kernels on bands of a shared stack. */
import { parentPort } from 'node:worker_threads';
import { projectBand, type ProjectionJob } from '../core/project.ts';

parentPort!.on('message', (job: ProjectionJob & { id: number }) => {
  try {
    projectBand(job);
    parentPort!.postMessage({ id: job.id, ok: true });
  } catch (e) {
    parentPort!.postMessage({ id: job.id, ok: false, message: (e as Error).message });
  }
});
