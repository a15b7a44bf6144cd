/**
 * WebAssembly SIMD kernels for core/project.ts, emitted as binary at load time (no
 * toolchain: the module is a few hundred bytes of hand-assembled code).
 *
 * Two kinds of function:
 * - convert: interleaved RGB samples of several images → float planes per image
 *   (R block, G block, B block), either by an exact linear map for 8-bit samples
 *   (SIMD deinterleave, v·scale) or through a lookup table (any depth, scalar).
 * - mac (multiply–accumulate): out[k][col] = init[k] + Σ_r coef[r][k] · x[r][col] for
 *   a chunk of KC outputs, 4·MC columns at a time held in registers, so each sample is
 *   loaded once per chunk and each coefficient once per 4·MC columns. `coef` is
 *   pre-splatted (16 bytes per value). The "acc" variant starts from out instead of init.
 *
 * Float32 throughout: each product and each sum is rounded to float32, as the plain
 * JavaScript kernels round their accumulators to float32 after every addition.
 */

export const I32 = 0x7f;
export const F64 = 0x7c;
export const F32 = 0x7d;
export const V128 = 0x7b;

function uleb(n: number): number[] {
  const out: number[] = [];
  do {
    let b = n & 0x7f;
    n >>>= 7;
    if (n !== 0) b |= 0x80;
    out.push(b);
  } while (n !== 0);
  return out;
}

function sleb(n: number): number[] {
  const out: number[] = [];
  for (;;) {
    const b = n & 0x7f;
    n >>= 7;
    if ((n === 0 && (b & 0x40) === 0) || (n === -1 && (b & 0x40) !== 0)) {
      out.push(b);
      return out;
    }
    out.push(b | 0x80);
  }
}

function section(id: number, body: number[]): number[] {
  return [id, ...uleb(body.length), ...body];
}

function vec(items: number[][]): number[] {
  return [...uleb(items.length), ...items.flat()];
}

function name(s: string): number[] {
  const b = [...new TextEncoder().encode(s)];
  return [...uleb(b.length), ...b];
}

/** A tiny instruction writer over numbered locals. */
export class Code {
  bytes: number[] = [];
  /** Raw instruction bytes (for opcodes without a helper). */
  op(...b: number[]): this {
    this.bytes.push(...b);
    return this;
  }
  get(l: number): this {
    return this.op(0x20, ...uleb(l));
  }
  set(l: number): this {
    return this.op(0x21, ...uleb(l));
  }
  tee(l: number): this {
    return this.op(0x22, ...uleb(l));
  }
  i32(v: number): this {
    return this.op(0x41, ...sleb(v));
  }
  add(): this {
    return this.op(0x6a);
  }
  sub(): this {
    return this.op(0x6b);
  }
  mul(): this {
    return this.op(0x6c);
  }
  shl(): this {
    return this.op(0x74);
  }
  loop(): this {
    return this.op(0x03, 0x40);
  }
  end(): this {
    return this.op(0x0b);
  }
  brIf(depth: number): this {
    return this.op(0x0d, ...uleb(depth));
  }
  load8(offset = 0): this {
    return this.op(0x2d, 0, ...uleb(offset));
  }
  load16(offset = 0): this {
    return this.op(0x2f, 1, ...uleb(offset));
  }
  f32load(offset = 0): this {
    return this.op(0x2a, 2, ...uleb(offset));
  }
  f32store(offset = 0): this {
    return this.op(0x38, 2, ...uleb(offset));
  }
  simd(opcode: number, ...imm: number[]): this {
    return this.op(0xfd, ...uleb(opcode), ...imm);
  }
  vload(offset = 0): this {
    return this.simd(0x00, 4, ...uleb(offset));
  }
  vstore(offset = 0): this {
    return this.simd(0x0b, 4, ...uleb(offset));
  }
  shuffle(lanes: number[]): this {
    return this.simd(0x0d, ...lanes);
  }
  /** local += delta (i32 local, i32 local or constant). */
  inc(l: number, delta: { local: number } | number): this {
    this.get(l);
    if (typeof delta === 'number') this.i32(delta);
    else this.get(delta.local);
    return this.add().set(l);
  }
}

const OP = {
  load32Zero: 0x5c,
  load64Zero: 0x5d,
  f32x4Splat: 0x13,
  i16x8ExtendLowU: 0x89,
  i16x8ExtendHighU: 0x8a,
  i32x4ExtendLowU: 0xa9,
  i32x4ExtendHighU: 0xaa,
  f32x4Add: 0xe4,
  f32x4Mul: 0xe6,
  f32x4ConvertS: 0xfa,
  f32x4RelaxedMadd: 0x105,
  i32x4Splat: 0x11,
  i32x4Add: 0xae,
  i32x4DotI16x8S: 0xba,
};

/**
 * lrgbSums(x, imageStride, plane, images, groups, out, outPlane, lum): lrgb's quadratic
 * sums. For each group of 4 pixels, over the images (planar R, G, B floats `plane` bytes
 * apart, images `imageStride` apart from x), with S = R + G + B: adds Σ R·S, Σ G·S, Σ B·S
 * and Σ S² to out's four rows (`outPlane` bytes apart), images in order, and writes each
 * image's S to its row at lum (`plane` bytes apart), for the luminance projection.
 */
function lrgbSums(): FunctionDef {
  const [x, imageStride, plane, images, groups, out, outPlane, lum] = [0, 1, 2, 3, 4, 5, 6, 7];
  const [xi, i, vr, vg, vb, vs, ar, ag, ab, as, li] = [8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18];
  const acc = [ar, ag, ab, as];
  const c = new Code();
  c.loop(); // groups of 4 pixels
  acc.forEach((a, row) => {
    c.get(out);
    if (row > 0) c.get(outPlane).i32(row).mul().add();
    c.vload(0).set(a);
  });
  c.get(x).set(xi).get(lum).set(li).get(images).set(i);
  c.loop(); // images
  c.get(xi).vload(0).set(vr);
  c.get(xi).get(plane).add().vload(0).set(vg);
  c.get(xi).get(plane).i32(2).mul().add().vload(0).set(vb);
  c.get(li).get(vr).get(vg).simd(OP.f32x4Add).get(vb).simd(OP.f32x4Add).tee(vs).vstore(0);
  [vr, vg, vb, vs].forEach((v, row) => {
    c.get(acc[row]).get(v).get(vs).simd(OP.f32x4Mul).simd(OP.f32x4Add).set(acc[row]);
  });
  c.inc(xi, { local: imageStride }).inc(li, { local: plane });
  c.get(i).i32(1).sub().tee(i).brIf(0);
  c.end();
  acc.forEach((a, row) => {
    c.get(out);
    if (row > 0) c.get(outPlane).i32(row).mul().add();
    c.get(a).vstore(0);
  });
  c.inc(x, 16).inc(out, 16).inc(lum, 16);
  c.get(groups).i32(1).sub().tee(groups).brIf(0);
  c.end();
  return { name: 'lrgbSums', params: [I32, I32, I32, I32, I32, I32, I32, I32], locals: [I32, I32, V128, V128, V128, V128, V128, V128, V128, V128, I32], body: c };
}

export interface FunctionDef {
  name: string;
  params: number[];
  locals: number[];
  body: Code;
}

/**
 * The two shuffles that gather channel `channel` of 16 interleaved RGB pixels (three
 * vectors v0, v1, v2): `first` picks from v0 and v1, `second` from that and v2.
 */
function channelLanes(channel: number): { first: number[]; second: number[] } {
  const first: number[] = [];
  const count = channel === 2 ? 10 : 11;
  for (let p = 0; p < 16; p++) first.push(p < count ? 3 * p + channel : 0);
  const second: number[] = [];
  for (let p = 0; p < 16; p++) second.push(p < count ? p : 16 + (3 * p + channel - 32));
  return { first, second };
}

/**
 * convert8(src, srcStride, dst, dstStride, images, groups, plane, scale): for each image,
 * `groups` runs of 16 pixels (48 bytes) → 16 floats in each of the R, G, B blocks
 * (`plane` bytes apart), value = byte · scale.
 */
function convert8(): FunctionDef {
  const [src, srcStride, dst, dstStride, images, groups, plane, scale] = [0, 1, 2, 3, 4, 5, 6, 7];
  const [s, d, g, v0, v1, v2, ch, vs, lo] = [8, 9, 10, 11, 12, 13, 14, 15, 16];
  const c = new Code();
  c.get(scale).simd(OP.f32x4Splat).set(vs);
  c.loop(); // images
  c.get(src).set(s).get(dst).set(d).get(groups).set(g);
  c.loop(); // groups of 16 pixels
  c.get(s).vload(0).set(v0).get(s).vload(16).set(v1).get(s).vload(32).set(v2);
  for (let channel = 0; channel < 3; channel++) {
    const { first, second } = channelLanes(channel);
    c.get(v0).get(v1).shuffle(first).get(v2).shuffle(second).set(ch);
    for (let half = 0; half < 2; half++) {
      c.get(ch).simd(half === 0 ? OP.i16x8ExtendLowU : OP.i16x8ExtendHighU).set(lo);
      for (let quarter = 0; quarter < 2; quarter++) {
        // address first, then the value
        c.get(d);
        if (channel > 0) c.get(plane).i32(channel).mul().add();
        c.get(lo).simd(quarter === 0 ? OP.i32x4ExtendLowU : OP.i32x4ExtendHighU).simd(OP.f32x4ConvertS).get(vs).simd(OP.f32x4Mul);
        c.vstore(32 * half + 16 * quarter);
      }
    }
  }
  c.inc(s, 48).inc(d, 64);
  c.get(g).i32(1).sub().tee(g).brIf(0);
  c.end();
  c.inc(src, { local: srcStride }).inc(dst, { local: dstStride });
  c.get(images).i32(1).sub().tee(images).brIf(0);
  c.end();
  return { name: 'convert8', params: [I32, I32, I32, I32, I32, I32, I32, F32], locals: [I32, I32, I32, V128, V128, V128, V128, V128, V128], body: c };
}

/**
 * convertLut(src, srcStride, dst, dstStride, images, pixels, plane, lut): scalar,
 * value = lut[sample], for 8- or 16-bit samples.
 */
function convertLut(bytes: 1 | 2): FunctionDef {
  const [src, srcStride, dst, dstStride, images, pixels, plane, lut] = [0, 1, 2, 3, 4, 5, 6, 7];
  const [s, d, p] = [8, 9, 10];
  const c = new Code();
  c.loop();
  c.get(src).set(s).get(dst).set(d).get(pixels).set(p);
  c.loop();
  for (let channel = 0; channel < 3; channel++) {
    c.get(d);
    if (channel > 0) c.get(plane).i32(channel).mul().add();
    c.get(s);
    if (bytes === 1) c.load8(channel);
    else c.load16(2 * channel);
    c.i32(2).shl().get(lut).add().f32load(0);
    c.f32store(0);
  }
  c.inc(s, 3 * bytes).inc(d, 4);
  c.get(p).i32(1).sub().tee(p).brIf(0);
  c.end();
  c.inc(src, { local: srcStride }).inc(dst, { local: dstStride });
  c.get(images).i32(1).sub().tee(images).brIf(0);
  c.end();
  return { name: `convertLut${8 * bytes}`, params: [I32, I32, I32, I32, I32, I32, I32, I32], locals: [I32, I32, I32], body: c };
}

/**
 * convertLutInterleaved(src, srcStride, dst, dstStride, images, values, 0, lut): scalar,
 * dst[q] = lut[src[q]] in the source's interleaved order (separable mode needs no
 * deinterleave: every channel has the same coefficients).
 */
function convertLutInterleaved(bytes: 1 | 2): FunctionDef {
  const [src, srcStride, dst, dstStride, images, values, , lut] = [0, 1, 2, 3, 4, 5, 6, 7];
  const [s, d, q] = [8, 9, 10];
  const c = new Code();
  c.loop();
  c.get(src).set(s).get(dst).set(d).get(values).set(q);
  c.loop();
  c.get(d).get(s);
  if (bytes === 1) c.load8(0);
  else c.load16(0);
  c.i32(2).shl().get(lut).add().f32load(0).f32store(0);
  c.inc(s, bytes).inc(d, 4);
  c.get(q).i32(1).sub().tee(q).brIf(0);
  c.end();
  c.inc(src, { local: srcStride }).inc(dst, { local: dstStride });
  c.get(images).i32(1).sub().tee(images).brIf(0);
  c.end();
  return { name: `convertLutInterleaved${8 * bytes}`, params: [I32, I32, I32, I32, I32, I32, I32, I32], locals: [I32, I32, I32], body: c };
}

/**
 * deinterleaveAdd(src, srcStride, dst, planeBytes, outputs, groups): for each of
 * `outputs` rows of interleaved RGB floats (srcStride bytes apart), add 4 pixels at a
 * time into planes 3k, 3k+1, 3k+2 (planeBytes apart, starting at dst).
 * deinterleaveSet (`add` false) stores them instead, never reading the planes: on
 * memory not yet touched, a read maps the zero page and the store then faults a second
 * time (at 4096², 590 000 page faults and 1.3 s for ptm's planes against half of that).
 */
function deinterleaveAdd(add = true): FunctionDef {
  const [src, srcStride, dst, planeBytes, outputs, groups] = [0, 1, 2, 3, 4, 5];
  const [s, d, g, v0, v1, v2, address] = [6, 7, 8, 9, 10, 11, 12];
  const lanes = (l: number[]): number[] => l.flatMap((x) => [4 * x, 4 * x + 1, 4 * x + 2, 4 * x + 3]);
  const c = new Code();
  c.loop(); // outputs
  c.get(src).set(s).get(dst).set(d).get(groups).set(g);
  c.loop(); // groups of 4 pixels
  c.get(s).vload(0).set(v0).get(s).vload(16).set(v1).get(s).vload(32).set(v2);
  const first = [lanes([0, 3, 6, 0]), lanes([1, 4, 7, 0]), lanes([2, 5, 0, 0])];
  const second = [lanes([0, 1, 2, 5]), lanes([0, 1, 2, 6]), lanes([0, 1, 4, 7])];
  for (let channel = 0; channel < 3; channel++) {
    // address of plane 3k + channel at this pixel
    c.get(d);
    if (channel > 0) c.get(planeBytes).i32(channel).mul().add();
    c.set(address);
    c.get(address);
    if (add) c.get(address).vload(0);
    c.get(v0).get(v1).shuffle(first[channel]).get(v2).shuffle(second[channel]);
    if (add) c.simd(OP.f32x4Add);
    c.vstore(0);
  }
  c.inc(s, 48).inc(d, 16);
  c.get(g).i32(1).sub().tee(g).brIf(0);
  c.end();
  c.inc(src, { local: srcStride });
  c.get(dst).get(planeBytes).i32(3).mul().add().set(dst);
  c.get(outputs).i32(1).sub().tee(outputs).brIf(0);
  c.end();
  return { name: add ? 'deinterleaveAdd' : 'deinterleaveSet', params: [I32, I32, I32, I32, I32, I32], locals: [I32, I32, I32, V128, V128, V128, I32], body: c };
}

/**
 * mac(x, rowStride, rows, groups, coef, init, out, outStride) for KC outputs and MC
 * column vectors. `input` u8: x holds bytes, converted to float in registers (the
 * byte→value scale is folded into coef); f32: x holds values. `accumulate` starts
 * from out instead of init.
 */
function mac(kc: number, mc: number, accumulate: boolean, input: 'f32' | 'u8' = 'f32', fma = false): FunctionDef {
  const [x, rowStride, rows, groups, coef, init, out, outStride] = [0, 1, 2, 3, 4, 5, 6, 7];
  const [px, pc, r, po, pk] = [8, 9, 10, 11, 12];
  const accBase = 13;
  const acc = (m: number, k: number): number => accBase + m * kc + k;
  const xv = (m: number): number => accBase + mc * kc + m;
  const cv = accBase + mc * kc + mc;
  const wide = cv + 1;
  const c = new Code();
  c.get(out).set(po);
  c.loop(); // column groups
  c.get(po).set(pk);
  for (let k = 0; k < kc; k++) {
    for (let m = 0; m < mc; m++) {
      if (accumulate) c.get(pk).vload(16 * m);
      else c.get(init).vload(16 * k);
      c.set(acc(m, k));
    }
    if (accumulate) c.inc(pk, { local: outStride });
  }
  c.get(x).set(px).get(coef).set(pc).get(rows).set(r);
  c.loop(); // rows
  if (input === 'f32') for (let m = 0; m < mc; m++) c.get(px).vload(16 * m).set(xv(m));
  else
    for (let m = 0; m < mc; m += 2) {
      if (m + 1 < mc) {
        c.get(px).simd(OP.load64Zero, 3, ...uleb(4 * m)).simd(OP.i16x8ExtendLowU).set(wide);
        c.get(wide).simd(OP.i32x4ExtendLowU).simd(OP.f32x4ConvertS).set(xv(m));
        c.get(wide).simd(OP.i32x4ExtendHighU).simd(OP.f32x4ConvertS).set(xv(m + 1));
      } else {
        c.get(px).simd(OP.load32Zero, 2, ...uleb(4 * m)).simd(OP.i16x8ExtendLowU).simd(OP.i32x4ExtendLowU).simd(OP.f32x4ConvertS).set(xv(m));
      }
    }
  for (let k = 0; k < kc; k++) {
    c.get(pc).vload(16 * k).set(cv);
    for (let m = 0; m < mc; m++) {
      if (fma) c.get(xv(m)).get(cv).get(acc(m, k)).simd(OP.f32x4RelaxedMadd).set(acc(m, k));
      else c.get(acc(m, k)).get(xv(m)).get(cv).simd(OP.f32x4Mul).simd(OP.f32x4Add).set(acc(m, k));
    }
  }
  c.inc(px, { local: rowStride }).inc(pc, 16 * kc);
  c.get(r).i32(1).sub().tee(r).brIf(0);
  c.end();
  c.get(po).set(pk);
  for (let k = 0; k < kc; k++) {
    for (let m = 0; m < mc; m++) c.get(pk).get(acc(m, k)).vstore(16 * m);
    if (k < kc - 1) c.inc(pk, { local: outStride });
  }
  // next column group
  c.inc(x, (input === 'f32' ? 16 : 4) * mc);
  c.inc(po, 16 * mc);
  c.get(groups).i32(1).sub().tee(groups).brIf(0);
  c.end();
  return {
    name: `mac${input === 'u8' ? 'U8' : ''}${kc}x${mc}${accumulate ? 'acc' : ''}`,
    params: [I32, I32, I32, I32, I32, I32, I32, I32],
    locals: [I32, I32, I32, I32, I32, ...Array(mc * kc + mc + 2).fill(V128)],
    body: c,
  };
}

/**
 * pairs8(src, srcStride, dst, pairStride, imagePairs, groups, 0, 0): interleaved RGB bytes of
 * images 2m and 2m + 1 (srcStride apart) → for each channel c, the byte pair row 3m + c
 * (pairStride apart): a0 b0 a1 b1 … (channel c of image 2m, then of 2m + 1, pixel by pixel),
 * `groups` runs of 16 pixels.
 */
function pairs8(): FunctionDef {
  const [src, srcStride, dst, pairStride, pairs, groups] = [0, 1, 2, 3, 4, 5];
  const [sa, sb, d, g, a0, a1, a2, b0, b1, b2, ca, cb] = [8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19];
  const c = new Code();
  c.loop(); // image pairs
  c.get(src).set(sa).get(src).get(srcStride).add().set(sb).get(dst).set(d).get(groups).set(g);
  c.loop(); // groups of 16 pixels
  c.get(sa).vload(0).set(a0).get(sa).vload(16).set(a1).get(sa).vload(32).set(a2);
  c.get(sb).vload(0).set(b0).get(sb).vload(16).set(b1).get(sb).vload(32).set(b2);
  for (let channel = 0; channel < 3; channel++) {
    const { first, second } = channelLanes(channel);
    c.get(a0).get(a1).shuffle(first).get(a2).shuffle(second).set(ca);
    c.get(b0).get(b1).shuffle(first).get(b2).shuffle(second).set(cb);
    for (let half = 0; half < 2; half++) {
      const lanes: number[] = [];
      for (let p = 0; p < 8; p++) lanes.push(8 * half + p, 16 + 8 * half + p);
      c.get(d);
      if (channel > 0) c.get(pairStride).i32(channel).mul().add();
      c.get(ca).get(cb).shuffle(lanes).vstore(16 * half);
    }
  }
  c.inc(sa, 48).inc(sb, 48).inc(d, 32);
  c.get(g).i32(1).sub().tee(g).brIf(0);
  c.end();
  c.get(src).get(srcStride).i32(2).mul().add().set(src);
  c.get(dst).get(pairStride).i32(3).mul().add().set(dst);
  c.get(pairs).i32(1).sub().tee(pairs).brIf(0);
  c.end();
  return { name: 'pairs8', params: [I32, I32, I32, I32, I32, I32, I32, I32], locals: [I32, I32, I32, I32, V128, V128, V128, V128, V128, V128, V128, V128], body: c };
}

/**
 * pairRows8(src, srcStride, dst, pairStride, pairs, groups, 0, 0): rows 2m and 2m + 1 of
 * bytes (srcStride apart) → byte pair row m (pairStride apart): a0 b0 a1 b1 …, `groups`
 * runs of 16 bytes (separable mode: every value of an image's interleaved RGB is a column).
 */
function pairRows8(): FunctionDef {
  const [src, srcStride, dst, pairStride, pairs, groups] = [0, 1, 2, 3, 4, 5];
  const [sa, sb, d, g, a, b] = [8, 9, 10, 11, 12, 13];
  const c = new Code();
  c.loop(); // row pairs
  c.get(src).set(sa).get(src).get(srcStride).add().set(sb).get(dst).set(d).get(groups).set(g);
  c.loop(); // groups of 16 bytes
  c.get(sa).vload(0).set(a).get(sb).vload(0).set(b);
  for (let half = 0; half < 2; half++) {
    const lanes: number[] = [];
    for (let p = 0; p < 8; p++) lanes.push(8 * half + p, 16 + 8 * half + p);
    c.get(d).get(a).get(b).shuffle(lanes).vstore(16 * half);
  }
  c.inc(sa, 16).inc(sb, 16).inc(d, 32);
  c.get(g).i32(1).sub().tee(g).brIf(0);
  c.end();
  c.get(src).get(srcStride).i32(2).mul().add().set(src);
  c.inc(dst, { local: pairStride });
  c.get(pairs).i32(1).sub().tee(pairs).brIf(0);
  c.end();
  return { name: 'pairRows8', params: [I32, I32, I32, I32, I32, I32, I32, I32], locals: [I32, I32, I32, I32, V128, V128], body: c };
}

/**
 * macDot(x, pairStride, pairs, groups, coef, init, out, outStride, scale) for KC outputs and
 * MC vectors of 4 pixels: x holds byte pair rows (pairs8), coef int16 pairs (16 bytes per
 * pair row and output: c_a c_b four times); the int32 dot products of each output are
 * summed exactly, then out = init (or out, `accumulate`) + sum · scale[k] in float32.
 */
function macDot(kc: number, mc: number, accumulate: boolean): FunctionDef {
  const [x, rowStride, rows, groups, coef, init, out, outStride, scale] = [0, 1, 2, 3, 4, 5, 6, 7, 8];
  const [px, pc, r, po, pk] = [9, 10, 11, 12, 13];
  const accBase = 14;
  const acc = (m: number, k: number): number => accBase + m * kc + k;
  const xv = (m: number): number => accBase + mc * kc + m;
  const cv = accBase + mc * kc + mc;
  const c = new Code();
  c.get(out).set(po);
  c.loop(); // column groups
  for (let k = 0; k < kc; k++) for (let m = 0; m < mc; m++) c.i32(0).simd(OP.i32x4Splat).set(acc(m, k));
  c.get(x).set(px).get(coef).set(pc).get(rows).set(r);
  c.loop(); // pair rows
  for (let m = 0; m < mc; m++) c.get(px).simd(OP.load64Zero, 3, ...uleb(8 * m)).simd(OP.i16x8ExtendLowU).set(xv(m));
  for (let k = 0; k < kc; k++) {
    c.get(pc).vload(16 * k).set(cv);
    for (let m = 0; m < mc; m++) c.get(acc(m, k)).get(xv(m)).get(cv).simd(OP.i32x4DotI16x8S).simd(OP.i32x4Add).set(acc(m, k));
  }
  c.inc(px, { local: rowStride }).inc(pc, 16 * kc);
  c.get(r).i32(1).sub().tee(r).brIf(0);
  c.end();
  c.get(po).set(pk);
  for (let k = 0; k < kc; k++) {
    for (let m = 0; m < mc; m++) {
      c.get(pk);
      if (accumulate) c.get(pk).vload(16 * m);
      else c.get(init).vload(16 * k);
      c.get(acc(m, k)).simd(OP.f32x4ConvertS).get(scale).vload(16 * k).simd(OP.f32x4Mul).simd(OP.f32x4Add).vstore(16 * m);
    }
    if (k < kc - 1) c.inc(pk, { local: outStride });
  }
  c.inc(x, 8 * mc);
  c.inc(po, 16 * mc);
  c.get(groups).i32(1).sub().tee(groups).brIf(0);
  c.end();
  return {
    name: `macDot${kc}x${mc}${accumulate ? 'acc' : ''}`,
    params: [I32, I32, I32, I32, I32, I32, I32, I32, I32],
    locals: [I32, I32, I32, I32, I32, ...Array(mc * kc + mc + 1).fill(V128)],
    body: c,
  };
}

/** Columns (floats) per register group for KC outputs: enough independent sums to hide latency, few enough to stay in 16 registers. */
export function macColumns(kc: number): number {
  return 4 * Math.max(1, Math.min(4, Math.floor(12 / kc)));
}

/** The largest output chunk one mac call takes. */
export const MAX_CHUNK = 8;

/** The module of `functions` over an imported memory (`shared`: a shared one, of at most 65536 pages). */
export function buildModule(functions: FunctionDef[], shared = false): Uint8Array<ArrayBuffer> {
  const types = functions.map((f) => [0x60, ...vec(f.params.map((p) => [p])), 0]);
  const imports = [[...name('env'), ...name('memory'), 0x02, ...(shared ? [0x03, 1, ...uleb(65536)] : [0x00, 1])]];
  const exports = functions.map((f, i) => [...name(f.name), 0x00, ...uleb(i)]);
  const bodies = functions.map((f) => {
    const groups: number[][] = [];
    for (const t of f.locals) {
      const last = groups[groups.length - 1];
      if (last && last[1] === t) last[0]++;
      else groups.push([1, t]);
    }
    const body = [...vec(groups.map(([n, t]) => [...uleb(n), t])), ...f.body.bytes, 0x0b];
    return [...uleb(body.length), ...body];
  });
  return new Uint8Array([
    0x00, 0x61, 0x73, 0x6d, 1, 0, 0, 0,
    ...section(1, vec(types)),
    ...section(2, vec(imports)),
    ...section(3, vec(functions.map((_, i) => uleb(i)))),
    ...section(7, vec(exports)),
    ...section(10, vec(bodies)),
  ]);
}

/** A kernel function instantiated over its own (growable) memory. */
export interface Kernel<F> {
  memory: WebAssembly.Memory;
  run: F;
  /** Grow the memory to at least `bytes` (views of it taken before are then detached). */
  reserve(bytes: number): void;
}

/**
 * A getter for one kernel function, compiled and instantiated over its own memory of
 * `pages` × 64 KiB on first use and kept; null where WebAssembly (or the SIMD it uses)
 * is unavailable: the caller then runs its JavaScript loop.
 */
export function lazyKernel<F>(fn: () => FunctionDef, pages: number): () => Kernel<F> | null {
  let kernel: Kernel<F> | null | undefined;
  return () => {
    if (kernel !== undefined) return kernel;
    try {
      const def = fn();
      const memory = new WebAssembly.Memory({ initial: pages });
      const instance = new WebAssembly.Instance(new WebAssembly.Module(buildModule([def])), { env: { memory } });
      kernel = {
        memory,
        run: instance.exports[def.name] as F,
        reserve: (bytes) => {
          if (memory.buffer.byteLength < bytes) memory.grow(Math.ceil((bytes - memory.buffer.byteLength) / 65536));
        },
      };
    } catch {
      kernel = null;
    }
    return kernel;
  };
}

export type MacFunction = (x: number, rowStride: number, rows: number, groups: number, coef: number, init: number, out: number, outStride: number) => void;
export type ConvertFunction = (src: number, srcStride: number, dst: number, dstStride: number, images: number, count: number, plane: number, scaleOrLut: number) => void;
export type DotFunction = (x: number, pairStride: number, pairs: number, groups: number, coef: number, init: number, out: number, outStride: number, scale: number) => void;
export type DeinterleaveFunction = (src: number, srcStride: number, dst: number, planeBytes: number, outputs: number, groups: number) => void;

export interface WasmKernels {
  memory: WebAssembly.Memory;
  convert8: ConvertFunction;
  convertLut8: ConvertFunction;
  convertLut16: ConvertFunction;
  convertLutInterleaved8: ConvertFunction;
  convertLutInterleaved16: ConvertFunction;
  deinterleaveAdd: DeinterleaveFunction;
  deinterleaveSet: DeinterleaveFunction;
  /** mac[kc - 1]: float input (set, accumulate), byte input (set) and byte pairs with int16 coefficients (set, accumulate) for KC outputs. */
  mac: { set: MacFunction; acc: MacFunction; u8: MacFunction; dot: DotFunction; dotAcc: DotFunction }[];
  pairs8: ConvertFunction;
  pairRows8: ConvertFunction;
  lrgbSums: (x: number, imageStride: number, plane: number, images: number, groups: number, out: number, outPlane: number, lum: number) => void;
}

const compiled = new Map<boolean, WebAssembly.Module | null>();

function kernelModule(shared: boolean): WebAssembly.Module | null {
  const done = compiled.get(shared);
  if (done !== undefined) return done;
  const functions = [convert8(), convertLut(1), convertLut(2), convertLutInterleaved(1), convertLutInterleaved(2), deinterleaveAdd(), deinterleaveAdd(false), pairs8(), pairRows8(), lrgbSums()];
  for (let kc = 1; kc <= MAX_CHUNK; kc++) {
    const mc = macColumns(kc) / 4;
    functions.push(mac(kc, mc, false), mac(kc, mc, true), mac(kc, mc, false, 'u8'), macDot(kc, mc, false), macDot(kc, mc, true));
  }
  let module: WebAssembly.Module | null;
  try {
    module = new WebAssembly.Module(buildModule(functions, shared));
  } catch {
    module = null;
  }
  compiled.set(shared, module);
  return module;
}

/**
 * A fresh instance of the kernels over its own memory of `pages` × 64 KiB (it grows on
 * demand), or null where WebAssembly SIMD is unavailable. `shared`: a shared memory of
 * exactly `pages` (it cannot grow), whose views other threads can read in place; null where
 * one cannot be made.
 */
export function createWasmKernels(pages = 64, shared = false): WasmKernels | null {
  const module = kernelModule(shared);
  if (!module) return null;
  let memory: WebAssembly.Memory;
  try {
    memory = shared ? new WebAssembly.Memory({ initial: pages, maximum: pages, shared: true }) : new WebAssembly.Memory({ initial: pages });
  } catch {
    return null;
  }
  const e = new WebAssembly.Instance(module, { env: { memory } }).exports as Record<string, unknown>;
  const mac: WasmKernels['mac'] = [];
  for (let kc = 1; kc <= MAX_CHUNK; kc++) {
    const mc = macColumns(kc) / 4;
    mac.push({
      set: e[`mac${kc}x${mc}`] as MacFunction,
      acc: e[`mac${kc}x${mc}acc`] as MacFunction,
      u8: e[`macU8${kc}x${mc}`] as MacFunction,
      dot: e[`macDot${kc}x${mc}`] as DotFunction,
      dotAcc: e[`macDot${kc}x${mc}acc`] as DotFunction,
    });
  }
  const f = (n: string): ConvertFunction => e[n] as ConvertFunction;
  return {
    memory,
    convert8: f('convert8'),
    convertLut8: f('convertLut8'),
    convertLut16: f('convertLut16'),
    convertLutInterleaved8: f('convertLutInterleaved8'),
    convertLutInterleaved16: f('convertLutInterleaved16'),
    deinterleaveAdd: e.deinterleaveAdd as DeinterleaveFunction,
    deinterleaveSet: e.deinterleaveSet as DeinterleaveFunction,
    pairs8: f('pairs8'),
    pairRows8: f('pairRows8'),
    lrgbSums: e.lrgbSums as WasmKernels['lrgbSums'],
    mac,
  };
}

let shared: WasmKernels | null | undefined;

/** The kernels of this thread (one instance, created on first use). */
export function wasmKernels(): WasmKernels | null {
  if (shared === undefined) shared = createWasmKernels();
  return shared;
}
