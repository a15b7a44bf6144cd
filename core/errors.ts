/**
 * Error classes shared by the encoder, the viewer and the tests. Every message
 * names what was wrong and where (file, line or JSON path) so a user can act on it.
 */

/** Base class: any error a user can cause with bad input or bad options. */
export class RtiError extends Error {
  constructor(message: string) {
    super(message);
    this.name = new.target.name;
  }
}

/** A field of info.json is missing or has the wrong type/value. `path` is a JSON path like `materials[0].scale[3]`. */
export class FormatError extends RtiError {
  readonly path: string;
  constructor(path: string, message: string, source?: string) {
    super(`${source ? source + ': ' : ''}${path}: ${message}`);
    this.path = path;
  }
}

/** A light file (.lp) problem, with the file name and 1-based line number. */
export class LightFileError extends RtiError {
  readonly file: string;
  readonly line: number;
  constructor(file: string, line: number, message: string) {
    super(line > 0 ? `${file}:${line}: ${message}` : `${file}: ${message}`);
    this.file = file;
    this.line = line;
  }
}

/** An option or parameter outside its allowed range. */
export class OptionError extends RtiError {}

/** Describe a value for an error message: `1.5 of type number`. */
export function describeValue(value: unknown): string {
  if (value === null) return 'null';
  if (value === undefined) return 'nothing';
  if (typeof value === 'string') return `"${value.length > 40 ? value.slice(0, 40) + '…' : value}" of type string`;
  if (Array.isArray(value)) return `an array of length ${value.length}`;
  if (typeof value === 'object') return 'an object';
  return `${String(value)} of type ${typeof value}`;
}

/** The one helper behind option errors: "Expected positive integer for planes but received 1.5 of type number". */
export function expectationError(expected: string, name: string, value: unknown): OptionError {
  return new OptionError(`Expected ${expected} for ${name} but received ${describeValue(value)}`);
}
