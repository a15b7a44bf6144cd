/**
 * `--basis auto` with a byte budget on the real captures: how close the bytes it estimates
 * on image tiles come to the files it writes, and whether the files stay within the budget.
 *
 *   npx tsx bench/auto-budget.ts [--items item1,item3] [--budgets 40000,100000,250000] [--out docs/bench]
 *
 * Every fifth light held out (as in the bench). Writes auto-budget.csv and auto-budget.md
 * under --out.
 */
import { existsSync, promises as fs } from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { encodeStack } from '../encoder/encode.ts';
import { holdOutSplit } from '../encoder/evaluate.ts';
import { BUDGET_MARGIN } from '../encoder/auto.ts';
import { argValue, objectsToCsv, REALRTI, ROOT } from './args.ts';
import { REALRTI_ITEMS } from './datasets.ts';
import { choiceId } from './grid.ts';

interface BudgetRow {
  item: string;
  budget: number;
  chosen: string;
  /** Whether a candidate was estimated to fit (with the margin). */
  fits: boolean;
  estimated_bytes: number;
  bytes: number;
  bytes_vs_estimate: number;
  bytes_vs_budget: number;
}

async function main(): Promise<void> {
  if (!existsSync(REALRTI)) {
    console.log(`bench/auto-budget: ${REALRTI} not found; skipped`);
    return;
  }
  const items = argValue('items', REALRTI_ITEMS.join(',')).split(',');
  const budgets = argValue('budgets', '40000,100000,250000').split(',').map(Number);
  const out = path.resolve(ROOT, argValue('out', 'docs/bench'));
  const work = await fs.mkdtemp(path.join(os.tmpdir(), 'rti-budget-'));
  const rows: BudgetRow[] = [];
  try {
    for (const item of items) {
      const lp = path.join(REALRTI, item, 'dirs.lp');
      const split = await holdOutSplit(lp);
      for (const budget of budgets) {
        const r = await encodeStack({ input: lp, output: path.join(work, 'out'), force: true, skipMissing: true, exclude: split.exclude, basis: 'auto', maxBytes: budget, onWarning: () => undefined });
        const c = r.auto!.chosen;
        const row: BudgetRow = {
          item,
          budget,
          chosen: choiceId({ ...r, fileQualities: c.candidate.fileQualities }),
          fits: r.auto!.met,
          estimated_bytes: c.bytes,
          bytes: r.bytes,
          bytes_vs_estimate: r.bytes / c.bytes,
          bytes_vs_budget: r.bytes / budget,
        };
        rows.push(row);
        console.log(`${item} budget ${budget}: ${row.chosen} estimated ${c.bytes} wrote ${r.bytes} (× ${row.bytes_vs_estimate.toFixed(3)} the estimate, × ${row.bytes_vs_budget.toFixed(3)} the budget)${row.fits ? '' : ' — no candidate fits'}`);
      }
    }
  } finally {
    await fs.rm(work, { recursive: true, force: true });
  }
  const fitted = rows.filter((r) => r.fits);
  const ratios = rows.map((r) => r.bytes_vs_estimate);
  const lines = [
    '# `--basis auto` with a byte budget',
    '',
    `Written by \`npx tsx bench/auto-budget.ts\` on ${new Date().toISOString().slice(0, 10)}; raw data [auto-budget.csv](auto-budget.csv). Every fifth light held out; \`--max-bytes\` each budget; the choice is the most accurate candidate estimated at most budget ÷ ${(1 + BUDGET_MARGIN).toFixed(2)} (encoder/auto.ts BUDGET_MARGIN).`,
    '',
    '| item | budget | chosen | estimated bytes | bytes written | ÷ estimate | ÷ budget |',
    '| --- | --- | --- | --- | --- | --- | --- |',
    ...rows.map((r) => `| ${r.item} | ${r.budget} | ${r.chosen}${r.fits ? '' : ' (none fits: the smallest)'} | ${r.estimated_bytes} | ${r.bytes} | ${r.bytes_vs_estimate.toFixed(3)} | ${r.bytes_vs_budget.toFixed(3)} |`),
    '',
    `- Files ÷ estimate: ${Math.min(...ratios).toFixed(3)}–${Math.max(...ratios).toFixed(3)}.`,
    `- Within the budget: ${fitted.filter((r) => r.bytes <= r.budget).length} of the ${fitted.length} runs where a candidate was estimated to fit.`,
    '',
  ];
  await fs.mkdir(out, { recursive: true });
  await fs.writeFile(path.join(out, 'auto-budget.csv'), objectsToCsv(rows));
  await fs.writeFile(path.join(out, 'auto-budget.md'), lines.join('\n'));
  console.log(`wrote ${path.relative(ROOT, path.join(out, 'auto-budget.md'))}`);
}

await main();
