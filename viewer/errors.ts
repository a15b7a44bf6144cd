/** Errors the viewer reports in the page and through its `error` event. */
import { RtiError } from '../core/errors.ts';

/** A dataset file could not be fetched or decoded, or does not match info.json. */
export class DatasetError extends RtiError {
  readonly url: string;
  constructor(url: string, message: string) {
    super(`${url}: ${message}`);
    this.url = url;
  }
}

/** The browser cannot run the viewer (no WebGL2, too few texture units…). */
export class UnsupportedError extends RtiError {}
