#!/usr/bin/env node
// Runs the CLI from the bundle of its TypeScript sources (bin/cli-bundle.mjs: made on
// npm ci and whenever the sources change), else from the sources through tsx.
// A large encode runs in a child process with glibc's malloc set to use transparent huge
// pages (bin/malloc-tunables.mjs); this process then only waits for it.
import { encodeEnv } from './malloc-tunables.mjs';

const args = process.argv.slice(2);
const env = args[0] === 'encode' ? encodeEnv(args.slice(1)) : undefined;
const child = env ? await runChild(env) : undefined;
if (child) {
  // (runChild has removed its listeners: the signal's default action ends this process)
  if (child.signal) process.kill(process.pid, child.signal);
  process.exitCode = child.code ?? 1;
} else {
  const { cliModule } = await import('./cli-bundle.mjs');
  const bundled = await cliModule('rti.mjs');
  let main;
  if (bundled) ({ main } = await import(bundled));
  else {
    const { register } = await import('tsx/esm/api');
    register();
    ({ main } = await import('../encoder/cli.ts'));
  }
  process.exitCode = await main(args);
}

/** This command again in a child with `env`; its exit code or signal, or undefined where it could not start (then the encode runs here). */
async function runChild(childEnv) {
  const { spawn } = await import('node:child_process');
  return new Promise((resolve) => {
    const proc = spawn(process.execPath, [...process.execArgv, ...process.argv.slice(1)], { stdio: 'inherit', env: childEnv });
    // a terminal's Ctrl-C reaches both processes; a signal sent to this one alone is passed on
    const signals = ['SIGINT', 'SIGTERM', 'SIGHUP'];
    const pass = (signal) => proc.kill(signal);
    signals.forEach((s) => process.on(s, pass));
    const done = (result) => {
      signals.forEach((s) => process.off(s, pass));
      resolve(result);
    };
    proc.on('error', () => done(undefined));
    proc.on('exit', (code, signal) => done({ code, signal }));
  });
}
