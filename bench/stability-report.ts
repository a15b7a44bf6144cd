/** docs/stability/README.md, written by the stability study from its rows. */
import { promises as fs } from 'node:fs';
import { METHODS, LOWER_ORDER } from './stability-cases.ts';
import type { StudyRow } from './stability.ts';
import type { SweepResult } from './stability-sweep.ts';

const BAR_DB = 0.5;

function f(v: number, digits = 2): string {
  return Number.isFinite(v) ? v.toFixed(digits) : '—';
}

function table(header: string[], lines: string[][]): string {
  return [`| ${header.join(' | ')} |`, `| ${header.map(() => '---').join(' | ')} |`, ...lines.map((l) => `| ${l.join(' | ')} |`)].join('\n');
}

/** PSNR table of one (source, condition): a row per level, a column per method. */
function conditionTable(rows: StudyRow[]): string {
  const levels = [...new Set([...rows].sort((a, b) => a.order - b.order).map((r) => r.level))];
  return table(
    ['level', 'lights', ...METHODS.map((m) => m.name), 'worst gap (dB)'],
    levels.map((level) => {
      const at = rows.filter((r) => r.level === level);
      const gaps = at.map((r) => r.gap).filter(Number.isFinite);
      const worst = gaps.length ? Math.max(...gaps) : Number.NaN;
      const who = at.find((r) => r.gap === worst);
      return [
        level,
        String(at[0]?.trainingLights ?? ''),
        ...METHODS.map((m) => {
          const r = at.find((x) => x.method === m.name);
          if (!r) return '';
          if (r.refused) return 'refused';
          const ug = Math.abs(r.psnrUnguarded - r.psnr) >= 0.05 ? ` (${f(r.psnrUnguarded)})` : '';
          return `${f(r.psnr)}${ug}`;
        }),
        Number.isFinite(worst) ? `${f(worst)} (${who?.method})` : '—',
      ];
    }),
  );
}

export interface ReportContext {
  quick: boolean;
  seconds: number;
  size: number;
  items: string[];
  /** synthrti sets in the study (short names), empty when absent or --quick. */
  synthrti?: string[];
}

export async function writeStabilityReadme(file: string, rows: StudyRow[], sweeps: { dataset: string; sweep: SweepResult }[], charts: string[], ctx: ReportContext): Promise<void> {
  const lines: string[] = [];
  const conditions = [...new Set(rows.map((r) => r.condition))];
  const sources = [...new Set(rows.map((r) => r.source))];
  const scored = rows.filter((r) => Number.isFinite(r.gap));
  const worstOf = (rs: StudyRow[]): StudyRow | undefined => rs.reduce<StudyRow | undefined>((w, r) => (Number.isFinite(r.gap) && (!w || r.gap > w.gap) ? r : w), undefined);
  const overall = worstOf(scored);
  const failures = scored.filter((r) => r.gap > BAR_DB);
  lines.push('# Stability study: where each basis breaks, and what the encoder and viewer do about it');
  lines.push('');
  lines.push(`Written by \`npm run bench:stability\`${ctx.quick ? ' **(--quick run: fewer levels, one real capture)**' : ''} in ${(ctx.seconds / 60).toFixed(1)} min. Data: results.csv (one row per encode), sweep.csv (render-direction sweep).`);
  lines.push('');
  lines.push(`Protocol: every case is encoded by \`encodeStack\` (quality 90, sRGB fitting, all guards on) and rendered with the CPU reference (the viewer's weights) at held-out lights. Synthetic: core's Cook–Torrance scene at ${ctx.size}×${ctx.size}, ground truth rendered at each held-out light (30 lights over 12°–85°, none a training light; for extrapolation 16 lights 6° and 15° below the lowest training light). Real: ${ctx.items.length ? ctx.items.join(', ') : '(realrti absent)'} downscaled to 160 px wide, every fifth photo held out, training sets drawn from the rest.${ctx.synthrti?.length ? ` synthrti: ${ctx.synthrti.join(', ')} (its sets, rendered scenes) at 160 px wide, training sets drawn the same way from Dome/'s lights (at 10°, 30°, 50°, 70° and 90°), Test/'s photos held out.` : ''} Numbers are mean per-light PSNR (dB, 8-bit); in brackets the PSNR with the viewer's extrapolation guard off, where it differs by ≥ 0.05 dB. "Gap" = best lower-order basis − this basis (lower order: ${METHODS.map((m) => `${m.name} → ${LOWER_ORDER[m.name].join(', ') || '—'}`).join('; ')}).`);
  lines.push('');
  lines.push('## The bar');
  lines.push('');
  lines.push(
    failures.length === 0
      ? `No basis does worse on held-out lights than its best lower-order alternative by more than ${BAR_DB} dB in any case (worst gap ${f(overall?.gap ?? Number.NaN)} dB: ${overall?.method}, ${overall?.source}, ${overall?.condition}, ${overall?.level}).`
      : `**${failures.length} of ${scored.length} encodes miss the bar** (gap > ${BAR_DB} dB); worst ${f(overall?.gap ?? Number.NaN)} dB (${overall?.method}, ${overall?.source}, ${overall?.condition}, ${overall?.level}). Misses: ${failures.map((r) => `${r.method} ${r.source}/${r.condition}/${r.level} ${f(r.gap)} dB`).join('; ')}.`,
  );
  lines.push('');
  lines.push('Worst gap per condition:');
  lines.push('');
  lines.push(
    table(
      ['condition', ...sources],
      conditions.map((c) => [
        c,
        ...sources.map((s) => {
          const w = worstOf(scored.filter((r) => r.condition === c && r.source === s));
          return w ? `${f(w.gap)} (${w.method}, ${w.level})` : '—';
        }),
      ]),
    ),
  );
  lines.push('');
  const swapped = rows.filter((r) => r.written && Number.isFinite(r.psnrExact) && Number.isFinite(r.psnr));
  if (swapped.length) {
    const gains = swapped.map((r) => r.psnr - r.psnrExact);
    const hurt = swapped.filter((r) => r.psnr < r.psnrExact);
    lines.push(
      `Basis guard: in ${swapped.length} of ${scored.length} encodes the encoder wrote another basis instead of the one asked for, a lower-order one but for lptm on a ring (where leave-one-out preferred it by ≥ 1 dB, ≥ 0.5 dB for ptm on lights that leave parts of the hemisphere unsampled; hsh 12 for lptm unless leave-one-out preferred lptm by ≥ 0.5 dB; never hsh for ptm/lptm on a ring, where lptm is written as ptm 18, and for ptm/lptm on a band of elevations scored by leaving out the lowest, then the highest third of the lights; ptm 18 for hsh 27/48 on lights within 10° of elevation, a ring; hsh 12 for ptm/lptm and hsh 27/48 on lights that leave two or more quadrants unsampled at every elevation; hsh 12 for ptm/lptm on lights at two elevations; never ptm for hsh 27/48 on a band; hsh 12 for a pca whose kernel choice keeps the trend alone), with a warning (\`--exact-basis\` keeps the one asked for). Against the basis as asked, on held-out lights, the swap gained ${f(gains.reduce((a, b) => a + b, 0) / gains.length)} dB on average (best ${f(Math.max(...gains))}); it lost in ${hurt.length} of them${hurt.length ? ` (worst ${f(Math.min(...gains))} dB: ${hurt.map((r) => `${r.method} → ${r.written} ${r.source}/${r.condition}/${r.level} ${f(r.psnr - r.psnrExact)}`).join('; ')})` : ''}. The gaps above are those of what was written.`,
    );
    lines.push('');
  }
  const refused = rows.filter((r) => r.refused);
  lines.push(`Too few lights: ${refused.length} encodes refused, each with a message, e.g. "${refused[0]?.refused ?? '—'}".`);
  lines.push('');
  lines.push('## Per basis: where it fails, what is done about it');
  lines.push('');
  lines.push((await import('./stability-notes.ts')).basisNotes(rows));
  lines.push('');
  lines.push('## Results per condition');
  for (const c of conditions) {
    for (const s of sources) {
      const rs = rows.filter((r) => r.condition === c && r.source === s);
      if (!rs.length) continue;
      lines.push('');
      lines.push(`### ${c} — ${s}`);
      lines.push('');
      lines.push(conditionTable(rs));
    }
    const chart = charts.filter((ch) => ch.endsWith(`-${c.toLowerCase().replace(/[^a-z0-9]+/g, '-').replace(/^-|-$/g, '')}.svg`));
    lines.push('');
    for (const ch of chart) lines.push(`![${c}](${ch})`);
  }
  lines.push('');
  lines.push('## Render-direction sweep');
  lines.push('');
  const bad = sweeps.filter((s) => s.sweep.nonFiniteWeights || s.sweep.outOfRange);
  const ratios = sweeps.map((s) => s.sweep.brightnessRatio).filter(Number.isFinite);
  lines.push(
    `${sweeps.length} datasets (every encode of the first level of each condition and every clustered case, plus RELIGHT's six samples) rendered at ${sweeps[0]?.sweep.directions ?? 0} directions each (rings from the horizon to 80°, the pole, a zero-length, a NaN and a below-horizon light): ${bad.length === 0 ? 'every weight finite and every pixel in 0…1' : `**${bad.length} with non-finite weights or out-of-range pixels**: ${bad.map((b) => b.dataset).join(', ')}`}. Brightest sweep image / brightest capture-light image: at most ${f(Math.max(...ratios))} (median ${f(ratios.sort((a, b) => a - b)[Math.floor(ratios.length / 2)])}).`,
  );
  const relight = sweeps.filter((s) => s.dataset.startsWith('relight-samples'));
  if (relight.length) {
    lines.push('');
    lines.push(table(['dataset', 'non-finite weights', 'pixels outside 0…1', 'brightness ratio'], relight.map((s) => [s.dataset, String(s.sweep.nonFiniteWeights), String(s.sweep.outOfRange), f(s.sweep.brightnessRatio)])));
  }
  lines.push('');
  await fs.writeFile(file, lines.join('\n'));
}
