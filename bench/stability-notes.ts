/** The per-basis narrative of docs/stability/README.md, with numbers pulled from the rows. */
import type { StudyRow } from './stability.ts';
import { sourceGroup } from './stability-cases.ts';

const FAILURE: Record<string, string> = {
  hsh4: 'too smooth to hold highlights and shadows, but the most robust: it degrades last as lights get few or clustered.',
  ptm: 'a quadratic in (lx, ly) with no term for elevation: cannot hold highlights or shadows, falls well below hsh4 once lights are few or clustered, and its quadratic runs away when extrapolated to grazing light.',
  lptm: 'PTM luminance × RGB albedo: PTM\'s failures plus colour that cannot change with light (coloured speculars); same fallbacks as ptm.',
  hsh9: 'rings and overfits when lights are few (9 unknowns per channel) or clustered; ill-conditioned when lights do not span the hemisphere (a ring at one elevation leaves the polar terms undetermined, and lights at two elevations its terms of m = 0 above order 1); on a band of elevations leave-one-out among the band\'s lights does not see how its orders extrapolate above and below it.',
  hsh16: 'the most expressive term basis and the most fragile: needs ≥ 16 lights, overfits below ~24, ill-conditioned on rings and one-quadrant sets.',
  pca9: 'needs enough lights for its grid resampling; grid nodes that no light is near fall back on the kernel\'s HSH trend, which is extrapolated at grazing light.',
};

const GUARD: Record<string, string> = {
  hsh4: 'refused below 4 lights; ridge chosen by leave-one-out (with 8-bit storage noise) when lights are few or clustered; on a ring below 30° of elevation, its zonal term H₁⁰ is centred on the constant, so that the ridge fits the change with elevation the ring leaves undetermined as none instead of darkening the image towards the pole (core/fit.ts zonalCentring); viewer guard at grazing light.',
  ptm: 'refused below 6 lights; order (6 → 3 → 1 terms, unused planes left zero) and ridge chosen by leave-one-out; when leave-one-out says hsh 12 planes is ≥ 1 dB better on unseen lights, the encoder writes hsh 12 planes instead and says so (`--exact-basis` keeps ptm and only suggests it, as it does at 0.5–1 dB); where the lights leave parts of the hemisphere unsampled, both are scored leaving each light out with its neighbours within the viewer\'s guard radius, and hsh 12 planes is written from a 0.5 dB gain (encoder/fits.ts GAP_SWITCH_MARGIN_DB), and where they leave two or more quadrants unsampled at every elevation hsh 12 planes is written whatever leave-one-out says (encoder/fits.ts WIDE_GAP_QUADRANTS); on a ring (lights within 10° of elevation) hsh 12 is never weighed against it (core/stability.ts RING_SPREAD_DEGREES), and x² and y² are centred on the constant and its column brightens towards the pole as a matte surface does ((z / z₀)^(1/2.2) on display values, z / z₀ on linear ones, for a ring at height z₀), so that the ridge fits the change with elevation the ring leaves undetermined that way instead of darkening the image towards the pole (core/fit.ts zonalCentring); on a band of elevations (spread under 50°, core/stability.ts BAND_SPREAD_DEGREES) both are scored by how they extrapolate in elevation, the lowest and then the highest third of the lights left out (core/stability.ts elevationBlocks; why: [bands.md](bands.md)), and hsh 12 planes is written from a 1 dB gain; on lights at two elevations (two rings, core/stability.ts TWO_RINGS_GAP_DEGREES), where neither score sees its quadratic in elevation run away above and below them, hsh 12 planes is written whatever they say; viewer guard.',
  lptm: 'as ptm (two rings included), its leave-one-out charged for writing colour as albedo × luminance (core/stability.ts lrgbLeaveOneOutPsnr); hsh 12 written instead unless leave-one-out finds lptm at least 0.5 dB better than it (encoder/fits.ts LPTM_SWITCH_MARGIN_DB, a negative margin: lptm as asked was 0.48 dB under hsh 12 on held-out lights in the median case of this study, its leave-one-out runs high, JPEG noise on its luminance files being one part it does not see, and its files take about the bytes of hsh 12 planes); on a ring of lights (within 10° of elevation), where hsh 12 cannot stand in for it, ptm 18 is written instead (encoder/fits.ts layoutSwap: on 99 synthetic rings of 8–32 lights at 20°–80°, [rings.md](rings.md), ptm was 0.18–0.58 dB better than lptm on held-out lights in every one, and leave-one-out saw the colour cost only near the pole with 16 lights or more); its luminance files quantize Cb and Cr with the table of Y (encoder/write-planes.ts fileTable), as they hold three different PTM terms as R, G, B.',
  hsh9: 'refused below 9 lights; nested order (9 → 4 → 1) and ridge chosen by leave-one-out with storage noise, at most 4 terms below 14 lights (1.5 per term; core/stability.ts termOrderCap); on a band of elevations (spread under 50°) with 14 lights or more, the terms are taken in fit order and the order goes no lower than 6 (its first 4 terms and the two sectoral ones of order 2, which hold how the image changes around the band as PTM\'s quadratic does; core/stability.ts fitColumns, termOrders), and no order the lights do not determine is taken (condition number over 1e8, e.g. lights at two elevations: core/stability.ts UNDETERMINED_CONDITION); condition number reported when > 1e4; ptm written instead when leave-one-out prefers it by 1 dB (suggested from 0.5 dB, or with `--exact-basis`), but not on a band, where leave-one-out does not see PTM run away above and below the lights, and always where the lights lie within 10° of elevation (a ring, which cannot determine HSH\'s elevation terms; core/stability.ts RING_SPREAD_DEGREES); hsh 12 planes (its first 4 terms) written instead where the lights leave two or more quadrants unsampled at every elevation (encoder/fits.ts WIDE_GAP_QUADRANTS, as for ptm); hsh 12 planes also written where the lights form a band of elevations (spread under 50°, wider than a ring) and cross-validation over elevation (the lowest, then the highest third of the lights left out) finds its first 4 terms ≥ 1 dB better (encoder/fits.ts bandOrderCap; on 23 real bands, misses > 0.5 dB against hsh 12 and ptm went from 8 to 4: [bands.md](bands.md)); viewer guard.',
  hsh16: 'refused below 16 lights; nested order (16 → 9 → 4 → 1) and ridge by leave-one-out, at most 9 terms below 24 lights; as hsh9 otherwise.',
  pca9: 'refused below max(4, planes/3 + 1) lights; kernel width, ridge, trend order (4 terms from 5 lights) and trend ridge chosen by leave-one-out, the neighbours of each light left out with it where lights are sparse or clustered; below 12 lights the kernel must beat the 4-term trend alone by 1 dB, else the trend alone is used (core/fit.ts chooseKernel; on a ring below 30° its zonal term centred as hsh 12\'s is, zonalCentring), and a pca that keeps the trend alone is written as hsh 12 planes holding that trend, without the grid\'s interpolation (encoder/fit-plan.ts trendAlone); viewer guard.',
};

function f(v: number): string {
  return Number.isFinite(v) ? v.toFixed(2) : '—';
}

export function basisNotes(rows: StudyRow[]): string {
  const methods = [...new Set(rows.map((r) => r.method))];
  const out: string[] = [];
  for (const m of methods) {
    const rs = rows.filter((r) => r.method === m);
    const parts: string[] = [];
    for (const source of ['synthetic', 'realrti', 'synthrti'] as const) {
      const src = rs.filter((r) => sourceGroup(r.source) === source);
      if (!src.length) continue;
      const conds = [...new Set(src.map((r) => r.condition))].map((c) => {
        const cr = src.filter((r) => r.condition === c && Number.isFinite(r.psnr));
        const base = cr.filter((r) => r.order === 0);
        const worst = cr.reduce<StudyRow | undefined>((w, r) => (!w || r.psnr < w.psnr ? r : w), undefined);
        const mean = (xs: StudyRow[]): number => xs.reduce((s, r) => s + r.psnr, 0) / xs.length;
        return worst ? `${c} ${f(mean(base))} → ${f(worst.psnr)} dB (${source === 'synthetic' ? worst.level : `${worst.source} ${worst.level}`})` : `${c}: always refused`;
      });
      parts.push(`${source}: ${conds.join('; ')}`);
    }
    const scored = rs.filter((r) => Number.isFinite(r.gap));
    const worstGap = scored.reduce<StudyRow | undefined>((w, r) => (!w || r.gap > w.gap ? r : w), undefined);
    const famScored = rs.filter((r) => Number.isFinite(r.gapFamily));
    const worstFam = famScored.reduce<StudyRow | undefined>((w, r) => (!w || r.gapFamily > w.gapFamily ? r : w), undefined);
    const extra = rs.filter((r) => r.condition.startsWith('extrapolation') && Number.isFinite(r.psnr));
    const guardGain = extra.length ? extra.reduce((s, r) => s + r.psnr - r.psnrUnguarded, 0) / extra.length : Number.NaN;
    const refused = rs.filter((r) => r.refused).length;
    out.push(`### ${m}`);
    out.push('');
    out.push(`- **Fails:** ${FAILURE[m] ?? ''}`);
    out.push(`- **Measured** (first level → worst level, held-out PSNR): ${parts.join('. ')}.`);
    out.push(
      `- **Against lower orders:** worst gap ${worstGap ? `${f(worstGap.gap)} dB (${worstGap.source}, ${worstGap.condition}, ${worstGap.level})` : '— (lowest order)'}${worstFam ? `; against its own family's lower orders (what the nested order choice can reach) ${f(worstFam.gapFamily)} dB (${worstFam.source}, ${worstFam.condition}, ${worstFam.level})` : ''}. Refused ${refused} of ${rs.length} encodes (too few lights).`,
    );
    const swapped = rs.filter((r) => r.written && Number.isFinite(r.psnrExact));
    if (swapped.length) {
      const gains = swapped.map((r) => r.psnr - r.psnrExact);
      out.push(`- **Basis guard:** wrote ${[...new Set(swapped.map((r) => r.written))].join(' / ')} instead in ${swapped.length} of ${rs.length} encodes; against the basis as asked ${f(gains.reduce((a, b) => a + b, 0) / gains.length)} dB on average (${f(Math.min(...gains))} … +${f(Math.max(...gains))}).`);
    }
    if (Number.isFinite(guardGain)) out.push(`- **Viewer guard at lights below the lowest capture light:** ${guardGain >= 0 ? '+' : ''}${f(guardGain)} dB on average over the unguarded render.`);
    out.push(`- **Now:** ${GUARD[m] ?? ''}`);
    out.push('');
  }
  return out.join('\n');
}
