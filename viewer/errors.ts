/** Errors the viewer reports in the page and through its `error` event. */
import { RtiError } from '../core/errors.ts';

/** A dataset file could not be fetched or decoded, or does not match info.json. */
export class DatasetError extends RtiError {
  readonly url: string;
  /** The HTTP status of a fetch the server refused (absent for other errors). */
  readonly status?: number;
  constructor(url: string, message: string, status?: number) {
    super(`${url}: ${message}`);
    this.url = url;
    if (status !== undefined) this.status = status;
  }
}

/** The browser cannot run the viewer (no WebGL2, too few texture units…). */
export class UnsupportedError extends RtiError {}
