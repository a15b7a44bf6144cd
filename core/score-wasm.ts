/**
 * The estimator's scoring loop (render.ts shadedPsnr, display-value models) as a
 * WebAssembly kernel in float64, with the same operations in the same order as the
 * JavaScript loop, so the same squared error to the last bit: per pixel, colour_c =
 * base_c + Σ_files ((w0·t0 + w3·t1) + w6·t2), clamped to 0…1 (NaN → 0), ×255 rounded
 * (floor(x + 0.5)), minus the 8-bit truth, squared and summed. Scalar: the byte loads
 * dominate, and two-lane float64 SIMD did not pay for its lane shuffles. Null where
 * WebAssembly is unavailable.
 */
import { Code, F64, I32, lazyKernel, type FunctionDef } from './project-wasm.ts';

const OP = {
  f64load: 0x2b,
  f64store: 0x39,
  f64const: 0x44,
  f64add: 0xa0,
  f64mul: 0xa2,
  f64floor: 0x9c,
  f64lt: 0x63,
  f64gt: 0x64,
  select: 0x1b,
  f64ConvertI32U: 0xb8,
  f64ConvertI32S: 0xb7,
  i32TruncF64S: 0xaa,
};

function f64const(c: Code, v: number): Code {
  const b = new Uint8Array(new Float64Array([v]).buffer);
  return c.op(OP.f64const, ...b);
}

/**
 * score(planes, planeStride, files, w, b0, b1, b2, truth, count, texelStep3, truthStep3, out):
 * the squared error of `count` pixels (plane bytes at planes + j·texelStep3 + f·planeStride,
 * truth bytes at truth + j·truthStep3), written as a float64 at `out`. Needs count, files ≥ 1.
 */
function score(): FunctionDef {
  const [planes, planeStride, files, w, b0, b1, b2, truth, count, texel3, truth3, out] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11];
  // locals: i32 f, wp, pp, sum; f64 r, g, b, t0, t1, t2, se, v; i32 d
  const [f, wp, pp, sum] = [12, 13, 14, 15];
  const [r, g, b, t0, t1, t2, se, v] = [16, 17, 18, 19, 20, 21, 22, 23];
  const d = 24;
  const c = new Code();
  f64const(c, 0).set(se);
  c.loop(); // pixels
  c.get(b0).set(r).get(b1).set(g).get(b2).set(b);
  c.get(files).set(f).get(w).set(wp).get(planes).set(pp);
  c.loop(); // plane files
  for (const [t, at] of [
    [t0, 0],
    [t1, 1],
    [t2, 2],
  ])
    c.get(pp).load8(at).op(OP.f64ConvertI32U).set(t);
  // channel k: acc_k + ((w[k]·t0 + w[3 + k]·t1) + w[6 + k]·t2)
  [r, g, b].forEach((acc, k) => {
    c.get(acc);
    c.get(wp).op(OP.f64load, 3, 8 * k).get(t0).op(OP.f64mul);
    c.get(wp).op(OP.f64load, 3, 8 * (3 + k)).get(t1).op(OP.f64mul).op(OP.f64add);
    c.get(wp).op(OP.f64load, 3, 8 * (6 + k)).get(t2).op(OP.f64mul).op(OP.f64add);
    c.op(OP.f64add).set(acc);
  });
  c.inc(wp, 72).inc(pp, { local: planeStride });
  c.get(f).i32(1).sub().tee(f).brIf(0);
  c.end();
  // sum = Σ_c (round(clamp(v_c)·255) − truth_c)²
  c.i32(0).set(sum);
  [r, g, b].forEach((acc, k) => {
    // clamp: v > 0 ? (v < 1 ? v : 1) : 0
    c.get(acc).set(v);
    c.get(v);
    f64const(c, 1);
    c.get(v);
    f64const(c, 1);
    c.op(OP.f64lt).op(OP.select); // v < 1 ? v : 1
    f64const(c, 0);
    c.get(v);
    f64const(c, 0);
    c.op(OP.f64gt).op(OP.select); // v > 0 ? … : 0
    f64const(c, 255);
    c.op(OP.f64mul);
    f64const(c, 0.5);
    c.op(OP.f64add).op(OP.f64floor).op(OP.i32TruncF64S);
    c.get(truth).load8(k).sub().tee(d).get(d).mul().get(sum).add().set(sum);
  });
  c.get(se).get(sum).op(OP.f64ConvertI32S).op(OP.f64add).set(se);
  c.inc(planes, { local: texel3 }).inc(truth, { local: truth3 });
  c.get(count).i32(1).sub().tee(count).brIf(0);
  c.end();
  c.get(out).get(se).op(OP.f64store, 3, 0);
  return {
    name: 'score',
    params: [I32, I32, I32, I32, F64, F64, F64, I32, I32, I32, I32, I32],
    locals: [I32, I32, I32, I32, F64, F64, F64, F64, F64, F64, F64, F64, I32],
    body: c,
  };
}

type Score = (planes: number, planeStride: number, files: number, w: number, b0: number, b1: number, b2: number, truth: number, count: number, texel3: number, truth3: number, out: number) => void;

const scoreKernel = lazyKernel<Score>(score, 32);

/**
 * Σ over j < count and c < 3 of (round(clamp(base_c + Σ_f,t w[9f + 3t + c]·planes[f][p + t])·255)
 * − truth[o + c])², p = 3·j·texelStep, o = truthOffset + 3·j·truthStep: the folded loop of
 * shadedPsnr for display-value models, or null without WebAssembly.
 */
export function scoredSquaredError(
  planes: readonly ArrayLike<number>[],
  w: Float64Array,
  base: readonly [number, number, number],
  truth: Uint8Array,
  truthOffset: number,
  count: number,
  texelStep: number,
  truthStep: number,
): number | null {
  const k = scoreKernel();
  const files = planes.length;
  if (!k || count < 1 || files < 1) return null;
  const texelBytes = 3 * ((count - 1) * texelStep + 1);
  const truthBytes = 3 * ((count - 1) * truthStep + 1);
  if (planes.some((p) => !(p instanceof Uint8Array) || p.length < texelBytes) || truth.length < truthOffset + truthBytes) return null;
  const wAt = 8;
  const planesAt = wAt + 72 * files;
  const stride = texelBytes + ((8 - (texelBytes & 7)) & 7);
  const truthAt = planesAt + files * stride;
  const need = truthAt + truthBytes;
  k.reserve(need);
  const bytes = new Uint8Array(k.memory.buffer);
  new Float64Array(k.memory.buffer, wAt, 9 * files).set(w.subarray(0, 9 * files));
  planes.forEach((p, f) => bytes.set((p as Uint8Array).subarray(0, texelBytes), planesAt + f * stride));
  bytes.set(truth.subarray(truthOffset, truthOffset + truthBytes), truthAt);
  k.run(planesAt, stride, files, wAt, base[0], base[1], base[2], truthAt, count, 3 * texelStep, 3 * truthStep, 0);
  return new Float64Array(k.memory.buffer, 0, 1)[0];
}
