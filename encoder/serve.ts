/** A minimal static file server for previews (loopback only). */
import { createReadStream, promises as fs } from 'node:fs';
import http from 'node:http';
import path from 'node:path';
import { RtiError } from '../core/errors.ts';

/** Content types of the files a dataset folder and the viewer bundle hold. */
export const CONTENT_TYPES: Record<string, string> = {
  '.html': 'text/html; charset=utf-8',
  '.js': 'text/javascript; charset=utf-8',
  '.mjs': 'text/javascript; charset=utf-8',
  '.json': 'application/json',
  '.jpg': 'image/jpeg',
  '.jpeg': 'image/jpeg',
  '.png': 'image/png',
  '.css': 'text/css',
  '.bin': 'application/octet-stream',
  '.svg': 'image/svg+xml',
};

/** Serve `root` on 127.0.0.1:port; resolves with the URL. */
export async function serveFolder(root: string, port: number): Promise<string> {
  const base = path.resolve(root);
  const server = http.createServer(async (req, res) => {
    const url = decodeURIComponent((req.url ?? '/').split('?')[0]);
    let file = path.join(base, url);
    if (!file.startsWith(base)) {
      res.writeHead(403).end();
      return;
    }
    try {
      if ((await fs.stat(file)).isDirectory()) file = path.join(file, 'index.html');
      await fs.access(file);
      res.writeHead(200, { 'content-type': CONTENT_TYPES[path.extname(file)] ?? 'application/octet-stream' });
      createReadStream(file).pipe(res);
    } catch {
      res.writeHead(404).end('not found');
    }
  });
  await new Promise<void>((resolve, reject) => {
    server.once('error', (e: NodeJS.ErrnoException) =>
      reject(new RtiError(e.code === 'EADDRINUSE' ? `port ${port} is in use; pass --port N to serve on another one` : `cannot serve on port ${port} (${e.message})`)),
    );
    server.listen(port, '127.0.0.1', resolve);
  });
  return `http://127.0.0.1:${port}/`;
}
