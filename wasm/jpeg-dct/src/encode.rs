//! Baseline JPEG encoding of RGB bytes, 4:4:4 in one interleaved scan, computed as sharp's
//! encoder computes it (mozjpeg with libvips' settings, which are libjpeg-turbo's: RGB to
//! YCbCr in fixed point, the islow integer DCT, quantization by reciprocals, edge blocks
//! padded with the last column and row), with the optimal Huffman tables libjpeg builds
//! for optimize_coding: the same file, byte for byte, as sharp's `optimiseCoding: true`
//! (tests/jpeg-encode.test.ts), in one pass over the pixels and without decoding anything
//! again (core/jpeg-dct.ts JpegEncoder drives it, strip by strip of 8 rows).
//!
//! Every block's symbols are counted and recorded as they are made (one u32 each, as the
//! re-coder records them); `enc_finish` builds the tables from the counts and writes the
//! records with them. The caller keeps room for a strip's worst case before each strip.

use super::{encode_table, optimal_table, quantize_u16_rgb, write_dht, write_records, BitWriter, Codes, Freq, ZIGZAG};
use core::arch::wasm32::*;

#[repr(C)]
pub struct Encoder {
    width: u32,
    blocks_across: u32,
    /// Per component, natural order: libjpeg-turbo's reciprocal, correction and scale for
    /// a divisor of 8·q (compute_reciprocal): |c| → (((|c| + corr) · recip) >> 16) · scale >> 16,
    /// the second step, a shift by s (scale = 2^(16 − s), s ≥ 2), taken as a rounding Q15
    /// multiply by 2^(15 − s) of the value less 2^(s − 1): `half` and `q15` below.
    recip: [[u16; 64]; 3],
    corr: [[u16; 64]; 3],
    half: [[u16; 64]; 3],
    q15: [[u16; 64]; 3],
    /// Per component its DC and AC table indices (2·dc, 2·ac + 1, as Codes indexes them).
    td: [usize; 3],
    ta: [usize; 3],
    last_dc: [i32; 3],
    /// Symbol counts per table (enc_finish widens them to Freq).
    freq: [[u32; 257]; 4],
    rec: *mut u32,
    rec_len: u32,
    rec_cap: u32,
    /// 1: a coefficient past baseline's range; 2: the records' room ran out.
    error: u32,
    /// The strip's Y, Cb and Cr, each 8 rows of 8·blocks_across, levels shifted (−128).
    planes: *mut i16,
    /// The mosaic of blocks to copy out (enc_mosaic): its block indices (row-major over the
    /// image's blocks, ascending), how many, the next not yet copied, where it goes, and its
    /// width in blocks; the next strip's row of blocks.
    mosaic_blocks: *const i32,
    mosaic_count: u32,
    mosaic_next: u32,
    mosaic_dst: *mut u8,
    mosaic_across: u32,
    strip_row: u32,
    /// The optimal tables as enc_bound built them (for enc_finish): codes, and per table its
    /// code lengths, symbols and their count (`built`: whether they are there).
    codes: Codes,
    dht_bits: [[u8; 17]; 4],
    dht_vals: [[u8; 256]; 4],
    dht_count: [usize; 4],
    built: bool,
    /// For each row r of a block and byte b of its nonzero mask (bit x: column x), the bits
    /// of those coefficients in zigzag order.
    zigzag: [[u64; 256]; 8],
}

#[no_mangle]
pub extern "C" fn enc_size() -> usize {
    core::mem::size_of::<Encoder>()
}

/// The i16 scratch `enc_init`'s `planes` needs for an image `width` wide (in elements).
#[no_mangle]
pub extern "C" fn enc_planes_len(width: u32) -> u32 {
    3 * 8 * 8 * width.div_ceil(8)
}

/// libjpeg-turbo's compute_reciprocal (jcdctmgr.c): reciprocal, correction, and the scale
/// that makes the second 16-bit high multiply shift by r − 16.
fn reciprocal(divisor: u32) -> (u32, u32, u32) {
    let b = 31 - divisor.leading_zeros();
    let mut r = 16 + b;
    let mut fq = (1u32 << r) / divisor;
    let fr = (1u32 << r) % divisor;
    let mut c = divisor / 2;
    if fr == 0 {
        fq >>= 1;
        r -= 1;
    } else if fr <= divisor / 2 {
        c += 1;
    } else {
        fq += 1;
    }
    (fq, c, 1u32 << (32 - r))
}

/// Set up `enc` for an image `width` wide: `quant` the three components' quantization
/// tables (64 u16 each, natural order, as DQT's values), `tables` each component's
/// (dc << 4) | ac Huffman table numbers (0 or 1), `planes` enc_planes_len(width) i16s, and
/// `rec` room for `rec_cap` records (enc_room raises it). Returns 0, or 1 for bad tables.
#[no_mangle]
pub unsafe extern "C" fn enc_init(enc: *mut Encoder, width: u32, quant: *const u16, tables: *const u8, planes: *mut i16, rec: *mut u32, rec_cap: u32) -> u32 {
    let e = &mut *enc;
    e.width = width;
    e.blocks_across = width.div_ceil(8);
    for c in 0..3 {
        for k in 0..64 {
            let q = *quant.add(64 * c + k) as u32;
            if q == 0 || q > 255 {
                return 1;
            }
            let (fq, corr, scale) = reciprocal(8 * q);
            e.recip[c][k] = fq as u16;
            e.corr[c][k] = corr as u16;
            e.half[c][k] = ((1u32 << 15) / scale) as u16;
            e.q15[c][k] = (scale / 2) as u16;
        }
        let t = *tables.add(c);
        if t >> 4 > 1 || t & 15 > 1 {
            return 1;
        }
        e.td[c] = 2 * (t >> 4) as usize;
        e.ta[c] = 2 * (t & 15) as usize + 1;
        e.last_dc[c] = 0;
    }
    e.freq = [[0; 257]; 4];
    e.rec = rec;
    e.rec_len = 0;
    e.rec_cap = rec_cap;
    e.error = 0;
    e.planes = planes;
    e.mosaic_count = 0;
    e.mosaic_next = 0;
    e.strip_row = 0;
    e.built = false;
    let mut pos = [0u8; 64];
    for (z, &n) in ZIGZAG.iter().enumerate() {
        pos[n as usize] = z as u8;
    }
    for r in 0..8 {
        for b in 0..256usize {
            let mut m = 0u64;
            for x in 0..8 {
                if b >> x & 1 != 0 {
                    m |= 1u64 << pos[8 * r + x];
                }
            }
            e.zigzag[r][b] = m;
        }
    }
    0
}

/// Copy the RGB of these blocks (`count` block indices, row-major over the image's 8×8
/// blocks, ascending) out as the strips pass, into a mosaic `across` blocks wide at `dst`
/// (block k at row k / across, column k % across; edge blocks padded with the last column and
/// row, as the encoder pads them): the pixels the fit check decodes (write-planes.ts checkMosaic).
#[no_mangle]
pub unsafe extern "C" fn enc_mosaic(enc: *mut Encoder, blocks: *const i32, count: u32, dst: *mut u8, across: u32) {
    let e = &mut *enc;
    e.mosaic_blocks = blocks;
    e.mosaic_count = count;
    e.mosaic_next = 0;
    e.mosaic_dst = dst;
    e.mosaic_across = across.max(1);
}

/// The mosaic's blocks in the strip at `src` (`rows` rows), copied out.
unsafe fn mosaic_strip(e: &mut Encoder, src: *const u8, rows: usize) {
    let (w, ba) = (e.width as usize, e.blocks_across as usize);
    let mw = 8 * e.mosaic_across as usize;
    while e.mosaic_next < e.mosaic_count {
        let b = *e.mosaic_blocks.add(e.mosaic_next as usize) as usize;
        if b / ba != e.strip_row as usize {
            break;
        }
        let k = e.mosaic_next as usize;
        let (x0, mx, my) = ((b % ba) * 8, (k % e.mosaic_across as usize) * 8, (k / e.mosaic_across as usize) * 8);
        for dy in 0..8 {
            let row = src.add(3 * w * dy.min(rows - 1));
            let out = e.mosaic_dst.add(3 * ((my + dy) * mw + mx));
            for dx in 0..8 {
                let s = row.add(3 * (x0 + dx).min(w - 1));
                *out.add(3 * dx) = *s;
                *out.add(3 * dx + 1) = *s.add(1);
                *out.add(3 * dx + 2) = *s.add(2);
            }
        }
        e.mosaic_next += 1;
    }
}

/// Records made so far.
#[no_mangle]
pub unsafe extern "C" fn enc_records(enc: *const Encoder) -> u32 {
    (*enc).rec_len
}

/// The records' room, in records (the caller grew the memory behind them).
#[no_mangle]
pub unsafe extern "C" fn enc_room(enc: *mut Encoder, rec_cap: u32) {
    (*enc).rec_cap = rec_cap;
}

/// The most records a strip can add: 64 per block.
#[no_mangle]
pub unsafe extern "C" fn enc_strip_records(enc: *const Encoder) -> u32 {
    3 * 64 * (*enc).blocks_across
}

/// Y − 128, Cb − 128, Cr − 128 of one pixel (jccolor.c rgb_ycc_convert: FIX(x) = x·2^16 rounded).
#[inline(always)]
fn ycc1(r: i32, g: i32, b: i32) -> (i16, i16, i16) {
    let y = ((19595 * r + 38470 * g + 7471 * b + 32768) >> 16) - 128;
    let cb = (-11059 * r - 21709 * g + 32768 * b + 32767) >> 16;
    let cr = (32768 * r - 27439 * g - 5329 * b + 32767) >> 16;
    (y as i16, cb as i16, cr as i16)
}

/// One row's colour transform into the strip's three planes (row `y` of 8), padded on the
/// right by the last pixel.
unsafe fn ycc_row(e: &Encoder, src: *const u8, y: usize) {
    let w = e.width as usize;
    let stride = 8 * e.blocks_across as usize;
    let py = e.planes.add(y * stride);
    let pcb = e.planes.add((8 + y) * stride);
    let pcr = e.planes.add((16 + y) * stride);
    const Z: u8 = 0x80;
    let ir = [i8x16(0, 3, 6, 9, 12, 15, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8), i8x16(Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, 2, 5, 8, 11, 14, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8), i8x16(Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, 1, 4, 7, 10, 13)];
    let ig = [i8x16(1, 4, 7, 10, 13, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8), i8x16(Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, 0, 3, 6, 9, 12, 15, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8), i8x16(Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, 2, 5, 8, 11, 14)];
    let ib = [i8x16(2, 5, 8, 11, 14, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8), i8x16(Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, 1, 4, 7, 10, 13, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8), i8x16(Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, Z as i8, 0, 3, 6, 9, 12, 15)];
    let pick = |v: &[v128; 3], idx: &[v128; 3]| v128_or(v128_or(i8x16_swizzle(v[0], idx[0]), i8x16_swizzle(v[1], idx[1])), i8x16_swizzle(v[2], idx[2]));
    // in 16-bit pairs (0.587 = 0.337 + 0.250: 38470 = 22086 + 16384): Y = (R, G)·(0.299, 0.337) + (B, G)·(0.114, 0.250), Cb = (R, G)·(−0.16874,
    // −0.33126) + B/2, Cr = R/2 + (B, G)·(−0.08131, −0.41869), each in 2^16ths as jccolor.c's FIX
    let (y_rg, y_bg, cb_rg, cr_bg) = (k2(19595, 22086), k2(7471, 16384), k2(-11059, -21709), k2(-5329, -27439));
    let (half_y, half_c) = (i32x4_splat(32768 - (128 << 16)), i32x4_splat(32767));
    let mut x = 0usize;
    while x + 16 <= w {
        let s = src.add(3 * x);
        let v = [v128_load(s as *const v128), v128_load(s.add(16) as *const v128), v128_load(s.add(32) as *const v128)];
        let (r8, g8, b8) = (pick(&v, &ir), pick(&v, &ig), pick(&v, &ib));
        let (r16, g16, b16) = ([u16x8_extend_low_u8x16(r8), u16x8_extend_high_u8x16(r8)], [u16x8_extend_low_u8x16(g8), u16x8_extend_high_u8x16(g8)], [u16x8_extend_low_u8x16(b8), u16x8_extend_high_u8x16(b8)]);
        for h in 0..2 {
            let (rg0, rg1) = pairs(r16[h], g16[h]);
            let (bg0, bg1) = pairs(b16[h], g16[h]);
            let half15 = |x: v128| (i32x4_shl(u32x4_extend_low_u16x8(x), 15), i32x4_shl(u32x4_extend_high_u16x8(x), 15));
            let (b0, b1) = half15(b16[h]);
            let (r0, r1) = half15(r16[h]);
            let out = |a: v128, add: v128| i32x4_shr(i32x4_add(a, add), 16);
            let y0 = out(i32x4_add(i32x4_dot_i16x8(rg0, y_rg), i32x4_dot_i16x8(bg0, y_bg)), half_y);
            let y1 = out(i32x4_add(i32x4_dot_i16x8(rg1, y_rg), i32x4_dot_i16x8(bg1, y_bg)), half_y);
            let cb0 = out(i32x4_add(i32x4_dot_i16x8(rg0, cb_rg), b0), half_c);
            let cb1 = out(i32x4_add(i32x4_dot_i16x8(rg1, cb_rg), b1), half_c);
            let cr0 = out(i32x4_add(i32x4_dot_i16x8(bg0, cr_bg), r0), half_c);
            let cr1 = out(i32x4_add(i32x4_dot_i16x8(bg1, cr_bg), r1), half_c);
            let o = x + 8 * h;
            // (Y: the level shift folded into the rounding constant, exactly: 128 · 2^16 is whole)
            v128_store(py.add(o) as *mut v128, i16x8_narrow_i32x4(y0, y1));
            v128_store(pcb.add(o) as *mut v128, i16x8_narrow_i32x4(cb0, cb1));
            v128_store(pcr.add(o) as *mut v128, i16x8_narrow_i32x4(cr0, cr1));
        }
        x += 16;
    }
    while x < w {
        let s = src.add(3 * x);
        let (a, b, c) = ycc1(*s as i32, *s.add(1) as i32, *s.add(2) as i32);
        *py.add(x) = a;
        *pcb.add(x) = b;
        *pcr.add(x) = c;
        x += 1;
    }
    for p in [py, pcb, pcr] {
        let last = *p.add(w - 1);
        for x in w..stride {
            *p.add(x) = last;
        }
    }
}

/// 8×8 of i16, rows to columns (vector y lane x to vector x lane y).
#[inline(always)]
fn transpose8(r: &[v128; 8]) -> [v128; 8] {
    let a0 = i16x8_shuffle::<0, 8, 1, 9, 2, 10, 3, 11>(r[0], r[1]);
    let a1 = i16x8_shuffle::<4, 12, 5, 13, 6, 14, 7, 15>(r[0], r[1]);
    let a2 = i16x8_shuffle::<0, 8, 1, 9, 2, 10, 3, 11>(r[2], r[3]);
    let a3 = i16x8_shuffle::<4, 12, 5, 13, 6, 14, 7, 15>(r[2], r[3]);
    let a4 = i16x8_shuffle::<0, 8, 1, 9, 2, 10, 3, 11>(r[4], r[5]);
    let a5 = i16x8_shuffle::<4, 12, 5, 13, 6, 14, 7, 15>(r[4], r[5]);
    let a6 = i16x8_shuffle::<0, 8, 1, 9, 2, 10, 3, 11>(r[6], r[7]);
    let a7 = i16x8_shuffle::<4, 12, 5, 13, 6, 14, 7, 15>(r[6], r[7]);
    let b0 = i32x4_shuffle::<0, 4, 1, 5>(a0, a2);
    let b1 = i32x4_shuffle::<2, 6, 3, 7>(a0, a2);
    let b2 = i32x4_shuffle::<0, 4, 1, 5>(a1, a3);
    let b3 = i32x4_shuffle::<2, 6, 3, 7>(a1, a3);
    let b4 = i32x4_shuffle::<0, 4, 1, 5>(a4, a6);
    let b5 = i32x4_shuffle::<2, 6, 3, 7>(a4, a6);
    let b6 = i32x4_shuffle::<0, 4, 1, 5>(a5, a7);
    let b7 = i32x4_shuffle::<2, 6, 3, 7>(a5, a7);
    [
        i64x2_shuffle::<0, 2>(b0, b4),
        i64x2_shuffle::<1, 3>(b0, b4),
        i64x2_shuffle::<0, 2>(b1, b5),
        i64x2_shuffle::<1, 3>(b1, b5),
        i64x2_shuffle::<0, 2>(b2, b6),
        i64x2_shuffle::<1, 3>(b2, b6),
        i64x2_shuffle::<0, 2>(b3, b7),
        i64x2_shuffle::<1, 3>(b3, b7),
    ]
}

/// Σ a·ka + b·kb over interleaved pairs (the two i16 vectors' lanes), eight lanes as two i32x4.
#[inline(always)]
fn dot2(lo: v128, hi: v128, k: v128) -> (v128, v128) {
    (i32x4_dot_i16x8(lo, k), i32x4_dot_i16x8(hi, k))
}

/// The pairs (a_i, b_i) of two i16 vectors: lanes 0–3 and 4–7.
#[inline(always)]
fn pairs(a: v128, b: v128) -> (v128, v128) {
    (i16x8_shuffle::<0, 8, 1, 9, 2, 10, 3, 11>(a, b), i16x8_shuffle::<4, 12, 5, 13, 6, 14, 7, 15>(a, b))
}

#[inline(always)]
fn k2(a: i16, b: i16) -> v128 {
    i32x4_splat(((b as u16 as u32) << 16 | a as u16 as u32) as i32)
}

/// One 8-point pass of jfdctint.c's islow DCT on eight lanes of i16 (the first pass, rows,
/// with `FIRST`, else the second, columns), as libjpeg-turbo's SIMD code computes it: sums
/// in 16 bits, each product term of the odd part and the rotation folded into a 16-bit
/// multiply-add of pairs (the same integers before the one rounding).
#[inline(always)]
fn fdct8<const FIRST: bool>(d: &[v128; 8]) -> [v128; 8] {
    let (add, sub) = (i16x8_add, i16x8_sub);
    let n = if FIRST { 11 } else { 15 };
    let round = i32x4_splat(1 << (n - 1));
    let descale = |(lo, hi): (v128, v128)| i16x8_narrow_i32x4(i32x4_shr(i32x4_add(lo, round), n), i32x4_shr(i32x4_add(hi, round), n));
    let sum = |(a, b): (v128, v128), (c, e): (v128, v128)| (i32x4_add(a, c), i32x4_add(b, e));
    let tmp0 = add(d[0], d[7]);
    let tmp7 = sub(d[0], d[7]);
    let tmp1 = add(d[1], d[6]);
    let tmp6 = sub(d[1], d[6]);
    let tmp2 = add(d[2], d[5]);
    let tmp5 = sub(d[2], d[5]);
    let tmp3 = add(d[3], d[4]);
    let tmp4 = sub(d[3], d[4]);
    let tmp10 = add(tmp0, tmp3);
    let tmp13 = sub(tmp0, tmp3);
    let tmp11 = add(tmp1, tmp2);
    let tmp12 = sub(tmp1, tmp2);
    let (o0, o4) = if FIRST {
        (i16x8_shl(add(tmp10, tmp11), 2), i16x8_shl(sub(tmp10, tmp11), 2))
    } else {
        let two = i16x8_splat(2);
        (i16x8_shr(add(add(tmp10, tmp11), two), 2), i16x8_shr(add(sub(tmp10, tmp11), two), 2))
    };
    // z1 = (tmp12 + tmp13)·0.541196100; o2 = z1 + tmp13·0.765366865, o6 = z1 − tmp12·1.847759065
    let (e0, e1) = pairs(tmp12, tmp13);
    let o2 = descale(dot2(e0, e1, k2(4433, 4433 + 6270)));
    let o6 = descale(dot2(e0, e1, k2(4433 - 15137, 4433)));
    // the odd part's z1 … z5 expanded: each output a sum of tmp4 … tmp7 times constants
    let (a0, a1) = pairs(tmp4, tmp5);
    let (b0, b1) = pairs(tmp6, tmp7);
    let o1 = descale(sum(dot2(a0, a1, k2(2260, 6437)), dot2(b0, b1, k2(9633, 11363))));
    let o3 = descale(sum(dot2(a0, a1, k2(-6436, -11362)), dot2(b0, b1, k2(-2259, 9633))));
    let o5 = descale(sum(dot2(a0, a1, k2(9633, 2261)), dot2(b0, b1, k2(-11362, 6437))));
    let o7 = descale(sum(dot2(a0, a1, k2(-11363, 9633)), dot2(b0, b1, k2(-6436, 2260))));
    [o0, o1, o2, o3, o4, o5, o6, o7]
}

/// Where a strip's symbols go: the counts, and the next record (room checked per strip).
struct Sink {
    freq: *mut u32,
    rec: *mut u32,
}

impl Sink {
    /// Count and record one symbol of table `t` with `sz` value bits `bits`.
    #[inline(always)]
    unsafe fn emit(&mut self, t: usize, sym: u32, sz: u32, bits: u32) {
        *self.freq.add(257 * t + sym as usize) += 1;
        *self.rec = ((t as u32) << 28) | (sym << 20) | (sz << 16) | bits;
        self.rec = self.rec.add(1);
    }
}

/// Size in bits of |v| and v's value bits (JPEG F.1.2.1: negative values as v − 1).
#[inline(always)]
fn magnitude(v: i32) -> (u32, u32) {
    let sz = 32 - v.unsigned_abs().leading_zeros();
    let bits = if v < 0 { (v - 1) as u32 & ((1u32 << sz) - 1) } else { v as u32 };
    (sz, bits)
}

/// DCT, quantize and record the block of component `c` at block column `bx` of the strip.
#[inline(always)]
unsafe fn block(e: &mut Encoder, out: &mut Sink, c: usize, bx: usize) {
    let stride = 8 * e.blocks_across as usize;
    let p = e.planes.add(8 * c * stride + 8 * bx);
    let mut rows = [i16x8_splat(0); 8];
    for y in 0..8 {
        rows[y] = v128_load(p.add(y * stride) as *const v128);
    }
    // rows: lanes are rows after the transpose; columns: lanes are the row pass's frequencies
    let f = fdct8::<false>(&transpose8(&fdct8::<true>(&transpose8(&rows))));
    // quantize (f[v] lane u: coefficient 8v + u), as libjpeg-turbo's SIMD quantize:
    // |c| + corr, times recip, high 16 bits, then that >> s, sign restored. The shift: t < 2^15
    // (|c| stays far below), and (t − 2^(s−1)) · 2^(15−s) + 2^14, the Q15 multiply's rounded
    // product before its >> 15, is t · 2^(15−s) exactly, so the multiply gives t >> s
    let mut q = [0i16; 64];
    let mut nonzero = 0u64;
    let (recip, corr, half, q15) = (e.recip[c].as_ptr(), e.corr[c].as_ptr(), e.half[c].as_ptr(), e.q15[c].as_ptr());
    let mulhi = |a: v128, b: v128| u16x8_narrow_i32x4(u32x4_shr(u32x4_extmul_low_u16x8(a, b), 16), u32x4_shr(u32x4_extmul_high_u16x8(a, b), 16));
    for v in 0..8 {
        let at = 8 * v;
        let neg = i16x8_shr(f[v], 15);
        let a = i16x8_add(i16x8_abs(f[v]), v128_load(corr.add(at) as *const v128));
        let t = mulhi(a, v128_load(recip.add(at) as *const v128));
        let t = i16x8_q15mulr_sat(i16x8_sub(t, v128_load(half.add(at) as *const v128)), v128_load(q15.add(at) as *const v128));
        let row = i16x8_sub(v128_xor(t, neg), neg);
        v128_store(q.as_mut_ptr().add(at) as *mut v128, row);
        let zeros = i16x8_bitmask(i16x8_eq(row, i16x8_splat(0))) as usize;
        nonzero |= *e.zigzag.get_unchecked(v).get_unchecked(zeros ^ 0xff);
    }
    // DC: the difference from the component's last block
    let dc = q[0] as i32;
    let diff = dc - e.last_dc[c];
    e.last_dc[c] = dc;
    let (sz, bits) = magnitude(diff);
    if sz > 11 {
        e.error |= 1;
    }
    let (td, ta) = (e.td[c], e.ta[c]);
    out.emit(td, sz, sz, bits & 0xffff);
    // AC: runs of zeros in zigzag order, 16 at a time (ZRL), then end of block (the AC
    // table's counts and the records' tag taken once)
    let fac = out.freq.add(257 * ta);
    let tag = (ta as u32) << 28;
    let mut rec = out.rec;
    let mut m = nonzero & !1u64;
    let mut prev = 0u32;
    let mut widest = 0u32;
    while m != 0 {
        let k = m.trailing_zeros();
        let mut run = k - prev - 1;
        while run > 15 {
            *fac.add(0xf0) += 1;
            *rec = tag | (0xf0 << 20);
            rec = rec.add(1);
            run -= 16;
        }
        let v = *q.get_unchecked(*ZIGZAG.get_unchecked(k as usize) as usize) as i32;
        let sz = 32 - v.unsigned_abs().leading_zeros();
        // (negative values as v − 1: its low sz bits)
        let bits = (v + (v >> 31)) as u32 & ((1u32 << sz) - 1);
        widest = widest.max(sz);
        let sym = (run << 4) | sz;
        *fac.add(sym as usize) += 1;
        *rec = tag | (sym << 20) | (sz << 16) | bits;
        rec = rec.add(1);
        prev = k;
        m &= m - 1;
    }
    if prev != 63 {
        *fac += 1;
        *rec = tag;
        rec = rec.add(1);
    }
    out.rec = rec;
    if widest > 10 {
        e.error |= 1;
    }
}

/// Code the next strip: `rows` (1…8; fewer only at the image's end, the last row repeated
/// as libjpeg pads) rows of interleaved RGB from `src`. Returns the error flags.
#[no_mangle]
pub unsafe extern "C" fn enc_rows_rgb(enc: *mut Encoder, src: *const u8, rows: u32) -> u32 {
    let e = &mut *enc;
    let rows = rows.clamp(1, 8) as usize;
    let stride = 8 * e.blocks_across as usize;
    // (blocks before this row were never asked for in order: skipped)
    while e.mosaic_next < e.mosaic_count && (*e.mosaic_blocks.add(e.mosaic_next as usize) as u32) / e.blocks_across < e.strip_row {
        e.mosaic_next += 1;
    }
    mosaic_strip(e, src, rows);
    e.strip_row += 1;
    for y in 0..rows {
        ycc_row(e, src.add(3 * e.width as usize * y), y);
    }
    for c in 0..3 {
        let p = e.planes.add(8 * c * stride);
        for y in rows..8 {
            core::ptr::copy_nonoverlapping(p.add((rows - 1) * stride), p.add(y * stride), stride);
        }
    }
    if e.rec_len as usize + 3 * 64 * e.blocks_across as usize > e.rec_cap as usize {
        e.error |= 2;
        return e.error;
    }
    let mut out = Sink { freq: e.freq.as_mut_ptr() as *mut u32, rec: e.rec.add(e.rec_len as usize) };
    for bx in 0..e.blocks_across as usize {
        for c in 0..3 {
            block(e, &mut out, c, bx);
        }
    }
    e.rec_len = out.rec.offset_from(e.rec) as u32;
    e.error
}

/// enc_rows_rgb from interleaved 16-bit codes (quantize_u16_rgb's bytes of them, into `rgb`:
/// room for 8 rows).
#[no_mangle]
pub unsafe extern "C" fn enc_rows_codes(enc: *mut Encoder, src: *const u16, rows: u32, k: *const f32, c0: *const f32, rgb: *mut u8) -> u32 {
    let rows = rows.clamp(1, 8);
    quantize_u16_rgb(src, rows * (*enc).width, k, c0, rgb);
    enc_rows_rgb(enc, rgb, rows)
}

/// The bytes enc_finish writes after `head` and `sos` as the counts say, before JPEG's byte
/// stuffing (a 0 after each 0xff of the scan: at most as many again, about 1/256 of them on
/// coded data): the tables, the scan, EOI, and `stuffing` more: 0, none (for tests: room
/// that any stuffing overruns); 1, 1/64 of the scan; 2, the scan again (whatever the
/// stuffing). 0 where a table cannot be built.
#[no_mangle]
pub unsafe extern "C" fn enc_bound(enc: *mut Encoder, stuffing: u32) -> u32 {
    let e = &mut *enc;
    if !build_tables(e) {
        return 0;
    }
    let mut bits = 0u64;
    for t in 0..4 {
        if e.dht_count[t] == 0 {
            continue;
        }
        for sym in 0..256usize {
            // (value bits: a DC symbol is their count, an AC symbol's low nibble)
            let value = if t & 1 == 0 { sym } else { sym & 15 } as u64;
            bits += e.freq[t][sym] as u64 * (e.codes.size[t][sym] as u64 + value);
        }
    }
    let scan = bits.div_ceil(8);
    let tables = 4 * (5 + 16 + 256) as u64;
    let total = match stuffing {
        0 => scan,
        1 => scan + scan / 64,
        _ => 2 * scan,
    } + tables
        + 16;
    total.min(u32::MAX as u64) as u32
}

/// The optimal table of each table the scan uses, from the counts (once: kept in `e`), with
/// its codes; tables it does not use keep a count of 0. False where one cannot be built.
unsafe fn build_tables(e: &mut Encoder) -> bool {
    if e.built {
        return true;
    }
    e.codes = core::mem::zeroed();
    e.dht_count = [0; 4];
    for c in 0..3 {
        for t in [e.td[c], e.ta[c]] {
            if e.dht_count[t] != 0 {
                continue;
            }
            let mut freq: Freq = [0; 257];
            for (f, &n) in freq.iter_mut().zip(e.freq[t].iter()) {
                *f = n as i64;
            }
            let count = optimal_table(&freq, &mut e.dht_bits[t], &mut e.dht_vals[t]);
            if count == 0 {
                return false;
            }
            e.dht_count[t] = count;
            encode_table(&e.dht_bits[t], &e.dht_vals[t], &mut e.codes.code[t], &mut e.codes.size[t]);
        }
    }
    e.built = true;
    true
}

/// Write the file to `dst` (room for `cap` bytes): `head` (SOI up to the frame header, as
/// the caller patched it), the optimal tables (per component its DC then its AC table, each
/// once, as libjpeg emits them), `sos` (the scan header), the scan, EOI. Returns the length,
/// or 0 where the room ran out, a record was lost or a coefficient is out of range.
#[no_mangle]
pub unsafe extern "C" fn enc_finish(enc: *mut Encoder, head: *const u8, head_len: u32, sos: *const u8, sos_len: u32, dst: *mut u8, cap: u32) -> u32 {
    let e = &mut *enc;
    if e.error != 0 || !build_tables(e) {
        return 0;
    }
    let mut w = BitWriter { out: dst, pos: 0, cap: cap as usize, acc: 0, n: 0, overflow: false };
    for i in 0..head_len as usize {
        w.byte(*head.add(i));
    }
    // (per component its DC then its AC table, each once, as libjpeg emits them)
    let mut sent = [false; 4];
    for c in 0..3 {
        for t in [e.td[c], e.ta[c]] {
            if !sent[t] {
                sent[t] = true;
                write_dht(&mut w, t, &e.dht_bits[t], &e.dht_vals[t], e.dht_count[t]);
            }
        }
    }
    for i in 0..sos_len as usize {
        w.byte(*sos.add(i));
    }
    if !write_records(e.rec, e.rec_len as usize, &e.codes, &mut w) {
        return 0;
    }
    w.flush();
    w.byte(0xff);
    w.byte(0xd9);
    if w.overflow {
        0
    } else {
        w.pos as u32
    }
}
