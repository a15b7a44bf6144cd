//! Baseline JPEG entropy decoding straight into a projection (see core/jpeg-dct.ts).
//!
//! The projection of the encoder is linear in the pixels, and so are the JPEG decoder's
//! dequantization, inverse DCT, chroma upsampling and colour conversion (up to the final
//! rounding and clamping to 0…255). So Σ_i w_i · pixel_i can be formed on the coefficients:
//! each decoded coefficient c of image i adds w_i[o] · q[k] · c to an accumulator per output
//! o, and one inverse DCT per output replaces one per image. Memory is laid out by the
//! caller (JavaScript); every pointer below is an offset in this module's memory.
#![no_std]
use core::arch::wasm32::*;

mod encode;

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    core::arch::wasm32::unreachable()
}

/// A Huffman table: 9-bit lookahead plus the canonical decoding arrays of JPEG F.2.2.3.
#[repr(C)]
pub struct Huff {
    fast: [u16; 512],
    /// For an AC table: where the 9 bits ahead hold a whole code and its value bits, the
    /// value (bits 16…), the run (bits 4…7) and the bits taken (bits 0…3); else 0.
    fast_ac: [i32; 512],
    maxcode: [i32; 18],
    valptr: [i32; 17],
    mincode: [i32; 17],
    syms: [u8; 256],
}

/// Size in bytes of a Huff table (for the caller's layout).
#[no_mangle]
pub extern "C" fn huff_size() -> usize {
    core::mem::size_of::<Huff>()
}

/// Build a table at `dst` from a DHT entry at `src`: 16 counts, then the symbols. Returns 0, or 1 if the code lengths overflow.
#[no_mangle]
pub unsafe extern "C" fn build_huff(dst: *mut Huff, src: *const u8) -> u32 {
    let t = &mut *dst;
    let counts = core::slice::from_raw_parts(src, 16);
    let mut n = 0usize;
    for c in counts {
        n += *c as usize;
    }
    if n > 256 {
        return 1;
    }
    let syms = core::slice::from_raw_parts(src.add(16), n);
    t.fast = [0; 512];
    t.syms = [0; 256];
    let mut code: i32 = 0;
    let mut k: i32 = 0;
    for l in 1..=16usize {
        t.valptr[l] = k;
        t.mincode[l] = code;
        for _ in 0..counts[l - 1] {
            if code >= (1 << l) {
                return 1;
            }
            if l <= 9 {
                let sh = 9 - l;
                for j in 0..(1i32 << sh) {
                    t.fast[((code << sh) | j) as usize] = ((l as u16) << 8) | syms[k as usize] as u16;
                }
            }
            t.syms[k as usize] = syms[k as usize];
            code += 1;
            k += 1;
        }
        t.maxcode[l] = if counts[l - 1] > 0 { code - 1 } else { -1 };
        code <<= 1;
    }
    t.maxcode[17] = i32::MAX;
    for i in 0..512usize {
        let f = t.fast[i];
        let (l, rs) = ((f >> 8) as usize, (f & 255) as usize);
        let (r, sz) = (rs >> 4, rs & 15);
        t.fast_ac[i] = if f != 0 && sz != 0 && l + sz <= 9 {
            let bits = ((i >> (9 - l - sz)) & ((1 << sz) - 1)) as i32;
            let v = if bits < (1 << (sz - 1)) { bits - (1 << sz) + 1 } else { bits };
            (v << 16) | ((r as i32) << 4) | (l + sz) as i32
        } else {
            0
        };
    }
    0
}

#[repr(C)]
pub struct Comp {
    /// Sampling factors.
    h: u32,
    v: u32,
    dc: *const Huff,
    ac: *const Huff,
    pred: i32,
    /// Weights: 64 (zigzag order, dequantization and IDCT scale folded in) × opad floats.
    wq: *const f32,
    /// First block of this component in an MCU.
    first_block: u32,
    _pad: u32,
}

/// One image's decoder, resumable between runs of MCUs.
#[repr(C)]
pub struct State {
    data: *const u8,
    pos: u32,
    end: u32,
    buf: u64,
    n: u32,
    /// Restart interval in MCUs (0: none).
    restart: u32,
    /// MCUs decoded so far.
    mcu: u32,
    ncomp: u32,
    /// Flags: 1 an invalid Huffman code, 2 a run past the block's end, 4 the data ran out.
    error: u32,
    /// Bytes fed as zeros since the last marker was reached.
    past: u32,
    comps: [Comp; 3],
    /// Where decode_mcus keeps each block's coefficients (null: not kept, or the room ran
    /// out): per block a count byte, then per coefficient its zigzag index (6 bits; bit 6
    /// set: the value takes two bytes) and its value (i8, or i16 little-endian), the DC first
    /// with its absolute value. replay_mcus reads them back.
    store: *mut u8,
    store_end: *mut u8,
}

#[no_mangle]
pub extern "C" fn state_size() -> usize {
    core::mem::size_of::<State>()
}

#[no_mangle]
pub unsafe extern "C" fn init_state(st: *mut State, data: *const u8, start: u32, end: u32, restart: u32, ncomp: u32) {
    let s = &mut *st;
    s.data = data;
    s.pos = start;
    s.end = end;
    s.buf = 0;
    s.n = 0;
    s.restart = restart;
    s.mcu = 0;
    s.ncomp = ncomp;
    s.error = 0;
    s.past = 0;
    s.store = core::ptr::null_mut();
    s.store_end = core::ptr::null_mut();
}

/// Keep the coefficients decode_mcus decodes in [at, end) (see State::store).
#[no_mangle]
pub unsafe extern "C" fn set_store(st: *mut State, at: *mut u8, end: *mut u8) {
    (*st).store = at;
    (*st).store_end = end;
}

/// Where the kept coefficients end, or 0 where the room ran out (or none were kept).
#[no_mangle]
pub unsafe extern "C" fn store_pos(st: *const State) -> u32 {
    (*st).store as u32
}

/// Largest record of one block: its count, then 64 coefficients of 3 bytes.
const BLOCK_RECORD: usize = 1 + 64 * 3;

/// Write one coefficient's record at p; returns its length.
#[inline(always)]
unsafe fn put(p: *mut u8, k: usize, v: i32) -> usize {
    if (-128..=127).contains(&v) {
        *p = k as u8;
        *p.add(1) = v as u8;
        2
    } else {
        *p = k as u8 | 64;
        *p.add(1) = v as u8;
        *p.add(2) = (v >> 8) as u8;
        3
    }
}

/// Read the coefficient record put wrote at p: its zigzag index, its value and its length.
#[inline(always)]
unsafe fn get(p: *const u8) -> (usize, i32, usize) {
    let head = *p;
    let k = (head & 63) as usize;
    if head & 64 == 0 {
        (k, *p.add(1) as i8 as i32, 2)
    } else {
        (k, (*p.add(1) as u16 | ((*p.add(2) as u16) << 8)) as i16 as i32, 3)
    }
}

/// Replay `count` MCUs of kept coefficients (State::store, read from data + pos: set with
/// init_state) into `acc`, as decode_mcus would add them (the same sums in the same order).
#[no_mangle]
pub unsafe extern "C" fn replay_mcus(st: *mut State, count: u32, acc: *mut f32, opad: u32, blocks_per_mcu: u32) {
    let s = &mut *st;
    let opad = opad as usize;
    let bpm = blocks_per_mcu as usize;
    let mut p = s.data.add(s.pos as usize);
    for m in 0..count as usize {
        for ci in 0..s.ncomp as usize {
            let (h, v, wq, first) = {
                let c = &s.comps[ci];
                (c.h, c.v, c.wq, c.first_block as usize)
            };
            for b in 0..(h * v) as usize {
                let base = acc.add((m * bpm + first + b) * 64 * opad);
                let n = *p as usize;
                p = p.add(1);
                for _ in 0..n {
                    let (k, val, len) = get(p);
                    p = p.add(len);
                    mac(base.add(k * opad), wq.add(k * opad), val as f32, opad);
                }
            }
        }
    }
    s.pos = p.offset_from(s.data) as u32;
}

#[no_mangle]
pub unsafe extern "C" fn set_comp(st: *mut State, c: u32, h: u32, v: u32, dc: *const Huff, ac: *const Huff, wq: *const f32, first_block: u32) {
    let comp = &mut (*st).comps[c as usize];
    comp.h = h;
    comp.v = v;
    comp.dc = dc;
    comp.ac = ac;
    comp.pred = 0;
    comp.wq = wq;
    comp.first_block = first_block;
}

/// Where the entropy-coded data stopped (after the last MCU: at the EOI marker for a well-formed file).
#[no_mangle]
pub unsafe extern "C" fn state_pos(st: *const State) -> u32 {
    let s = &*st;
    // whole bytes still in the bit buffer were read ahead
    s.pos - (s.n / 8)
}

#[no_mangle]
pub unsafe extern "C" fn state_error(st: *const State) -> u32 {
    (*st).error
}

impl State {
    #[inline(always)]
    unsafe fn fill(&mut self) {
        // whole bytes at once where the next 8 hold no 0xff (no stuffing, no marker)
        if self.pos + 8 <= self.end {
            let x = core::ptr::read_unaligned(self.data.add(self.pos as usize) as *const u64).swap_bytes();
            let t = !x;
            if (t.wrapping_sub(0x0101010101010101) & !t & 0x8080808080808080) == 0 {
                let k = (64 - self.n) / 8;
                self.buf = if k >= 8 { x } else { (self.buf << (8 * k)) | (x >> (64 - 8 * k)) };
                self.n += 8 * k;
                self.pos += k;
                return;
            }
        }
        while self.n <= 56 {
            let b: u64 = if self.pos < self.end {
                let b = *self.data.add(self.pos as usize);
                if b == 0xff {
                    let b2 = if self.pos + 1 < self.end { *self.data.add(self.pos as usize + 1) } else { 0xd9 };
                    if b2 == 0 {
                        self.pos += 2;
                        0xff
                    } else {
                        // a marker: feed zeros, do not pass it
                        self.past += 1;
                        0
                    }
                } else {
                    self.pos += 1;
                    b as u64
                }
            } else {
                self.past += 1;
                0
            };
            self.buf = (self.buf << 8) | b;
            self.n += 8;
        }
        // (the decoder looks a few bytes ahead of the codes it takes; more means the data ran out)
        if self.past > 64 {
            self.error |= 4;
        }
    }

    #[inline(always)]
    unsafe fn sym(&mut self, t: &Huff) -> u32 {
        if self.n < 16 {
            self.fill();
        }
        let look = ((self.buf >> (self.n - 9)) & 511) as usize;
        let f = t.fast[look];
        if f != 0 {
            self.n -= (f >> 8) as u32;
            return (f & 255) as u32;
        }
        let mut l = 10usize;
        let mut code = ((self.buf >> (self.n - 10)) & 1023) as i32;
        while code > t.maxcode[l] {
            l += 1;
            if l > 16 {
                self.error |= 1;
                return 0;
            }
            code = ((self.buf >> (self.n - l as u32)) & ((1u64 << l) - 1)) as i32;
        }
        self.n -= l as u32;
        let idx = t.valptr[l] + code - t.mincode[l];
        t.syms[(idx & 255) as usize] as u32
    }

    #[inline(always)]
    unsafe fn receive(&mut self, s: u32) -> i32 {
        if self.n < s {
            self.fill();
        }
        let v = ((self.buf >> (self.n - s)) & ((1u64 << s) - 1)) as i32;
        self.n -= s;
        if v < (1 << (s - 1)) {
            v - (1 << s) + 1
        } else {
            v
        }
    }

    unsafe fn restart_marker(&mut self) {
        self.n = 0;
        self.buf = 0;
        while self.pos + 1 < self.end {
            let a = *self.data.add(self.pos as usize);
            let b = *self.data.add(self.pos as usize + 1);
            if a == 0xff && (0xd0..=0xd7).contains(&b) {
                self.pos += 2;
                break;
            }
            self.pos += 1;
        }
        self.past = 0;
        for c in 0..self.ncomp as usize {
            self.comps[c].pred = 0;
        }
    }
}

/// A block's coefficient k, of value `val`: added to each output's sum (ACC), kept in the
/// ring (RAW: `raw`, its bit set in the block's `mask`), and written to the block's record
/// (REC: at `w`; `count` its entries). OPAD: the outputs (padded), 0 where `opad` says.
#[inline(always)]
unsafe fn take<const ACC: bool, const RAW: bool, const REC: bool, const OPAD: usize>(k: usize, val: i32, base: *mut f32, wq: *const f32, opad: usize, raw: *mut i16, mask: *mut u64, w: &mut *mut u8, count: &mut u8) {
    if ACC {
        let opad = if OPAD > 0 { OPAD } else { opad };
        mac(base.add(k * opad), wq.add(k * opad), val as f32, opad);
    }
    if RAW {
        *raw.add(k) = val as i16;
        *mask |= 1u64 << k;
    }
    if REC {
        *w = w.add(put(*w, k, val));
        *count += 1;
    }
}

#[inline(always)]
unsafe fn mac(acc: *mut f32, w: *const f32, c: f32, opad: usize) {
    let cv = f32x4_splat(c);
    let mut g = 0;
    while g < opad {
        let a = acc.add(g) as *mut v128;
        let wv = v128_load(w.add(g) as *const v128);
        v128_store(a, f32x4_add(v128_load(a), f32x4_mul(wv, cv)));
        g += 4;
    }
}

/// One block of decode_mcus: its DC (component `ci`'s prediction) and AC coefficients, each taken as `take` says.
#[inline(never)]
unsafe fn decode_block<const ACC: bool, const RAW: bool, const REC: bool, const OPAD: usize>(s: &mut State, dc: &Huff, ac: &Huff, ci: usize, base: *mut f32, wq: *const f32, opad: usize, raw: *mut i16, mask: *mut u64, w: &mut *mut u8, count: &mut u8) {
    let t = s.sym(dc);
    let d = if t != 0 { s.receive(t) } else { 0 };
    let pred = s.comps[ci].pred + d;
    s.comps[ci].pred = pred;
    take::<ACC, RAW, REC, OPAD>(0, pred, base, wq, opad, raw, mask, w, count);
    let mut k = 1usize;
    while k < 64 {
        // a short code and its value bits in one look
        if s.n < 16 {
            s.fill();
        }
        let fa = ac.fast_ac[((s.buf >> (s.n - 9)) & 511) as usize];
        if fa != 0 {
            s.n -= (fa & 15) as u32;
            k += ((fa >> 4) & 15) as usize;
            if k > 63 {
                s.error |= 2;
                break;
            }
            take::<ACC, RAW, REC, OPAD>(k, fa >> 16, base, wq, opad, raw, mask, w, count);
            k += 1;
            continue;
        }
        let rs = s.sym(ac);
        let r = (rs >> 4) as usize;
        let sz = rs & 15;
        if sz == 0 {
            if r == 15 {
                k += 16;
                continue;
            }
            break;
        }
        k += r;
        if k > 63 {
            s.error |= 2;
            break;
        }
        let val = s.receive(sz);
        take::<ACC, RAW, REC, OPAD>(k, val, base, wq, opad, raw, mask, w, count);
        k += 1;
    }
}

/// Decode the next `count` MCUs of one image, adding each coefficient's weighted value to
/// `acc` (per MCU, blocks_per_mcu blocks of 64 (zigzag) × opad floats; null: decode only).
/// `ring` (null: none) keeps the raw coefficients of the last three MCU rows, row r in
/// slot r mod 3 (mcux MCUs of blocks_per_mcu × 64 i16), for the samples, then a mask per
/// block of the coefficients it holds (ring_masks), of the MCUs `keep` (one byte per MCU of
/// the image, null: all) marks: those the samples read (the others' slots are left as they
/// are). Returns the error flags.
#[no_mangle]
pub unsafe extern "C" fn decode_mcus(st: *mut State, count: u32, acc: *mut f32, opad: u32, blocks_per_mcu: u32, ring: *mut i16, mcux: u32, keep: *const u8) -> u32 {
    let s = &mut *st;
    let opad = opad as usize;
    let bpm = blocks_per_mcu as usize;
    let mcux = mcux as usize;
    let accumulate = !acc.is_null();
    for m in 0..count as usize {
        if s.restart > 0 && s.mcu > 0 && s.mcu % s.restart == 0 {
            s.restart_marker();
        }
        let (kept, masks) = if ring.is_null() || (!keep.is_null() && *keep.add(s.mcu as usize) == 0) {
            (core::ptr::null_mut(), core::ptr::null_mut())
        } else {
            let mcu = s.mcu as usize;
            let slot = ((mcu / mcux) % 3) * mcux + mcu % mcux;
            let k = ring.add(slot * bpm * 64);
            core::ptr::write_bytes(k, 0, bpm * 64);
            let m = ring_masks(ring, mcux, bpm).add(slot * bpm);
            core::ptr::write_bytes(m, 0, bpm);
            (k, m)
        };
        for ci in 0..s.ncomp as usize {
            let (h, v, dc, ac, wq, first) = {
                let c = &s.comps[ci];
                (c.h, c.v, &*c.dc, &*c.ac, c.wq, c.first_block as usize)
            };
            for b in 0..(h * v) as usize {
                let base = if accumulate { acc.add((m * bpm + first + b) * 64 * opad) } else { acc };
                let raw = if kept.is_null() { kept } else { kept.add((first + b) * 64) };
                let mask = if masks.is_null() { masks } else { masks.add(first + b) };
                // this block's record: its count byte first, filled in at the end
                let record = if !s.store.is_null() && (s.store_end as usize) - (s.store as usize) >= BLOCK_RECORD { s.store } else { core::ptr::null_mut() };
                if !s.store.is_null() && record.is_null() {
                    s.store = core::ptr::null_mut();
                }
                let mut w = if record.is_null() { record } else { record.add(1) };
                let mut count = 0u8;
                let has_raw = !raw.is_null();
                let has_rec = !record.is_null();
                // (one copy of the block's loop for each case, with no test per coefficient: the usual ones with their outputs as constants)
                macro_rules! go {
                    ($acc:literal, $raw:literal, $rec:literal, $opad:literal) => {
                        decode_block::<$acc, $raw, $rec, $opad>(s, dc, ac, ci, base, wq, opad, raw, mask, &mut w, &mut count)
                    };
                }
                match (accumulate, has_raw, has_rec, opad) {
                    (true, false, false, 8) => go!(true, false, false, 8),
                    (true, false, false, 12) => go!(true, false, false, 12),
                    (true, true, false, 8) => go!(true, true, false, 8),
                    (true, true, false, 12) => go!(true, true, false, 12),
                    (true, false, false, _) => go!(true, false, false, 0),
                    (true, true, false, _) => go!(true, true, false, 0),
                    (true, false, true, _) => go!(true, false, true, 0),
                    (true, true, true, _) => go!(true, true, true, 0),
                    (false, false, false, _) => go!(false, false, false, 0),
                    (false, true, false, _) => go!(false, true, false, 0),
                    (false, false, true, _) => go!(false, false, true, 0),
                    (false, true, true, _) => go!(false, true, true, 0),
                }
                if !record.is_null() {
                    *record = count;
                    s.store = w;
                }
            }
        }
        s.mcu += 1;
    }
    s.error
}

/// The masks after a ring's coefficients: per block a u64, bit k set where coefficient k
/// (zigzag) is not zero (the rest of the block's 64 are).
#[inline(always)]
unsafe fn ring_masks(ring: *mut i16, mcux: usize, bpm: usize) -> *mut u64 {
    ring.add(3 * mcux * bpm * 64) as *mut u64
}

/// Σ_k raw[k] · quant[k] · basis[k] over the coefficients of a block that its mask says are
/// not zero (a sample's dot: a block holds a few of its 64, dot64 takes them all).
#[inline(always)]
unsafe fn dot_sparse(raw: *const i16, mask: u64, quant: *const f32, basis: *const f32) -> f32 {
    let (mut m, mut a, mut b) = (mask, 0.0f32, 0.0f32);
    while m != 0 {
        let k = m.trailing_zeros() as usize;
        a += *raw.add(k) as f32 * *quant.add(k) * *basis.add(k);
        m &= m - 1;
        if m == 0 {
            break;
        }
        let k = m.trailing_zeros() as usize;
        b += *raw.add(k) as f32 * *quant.add(k) * *basis.add(k);
        m &= m - 1;
    }
    a + b
}

/// Σ_k raw[k] · quant[k] · basis[k] over a block's 64 zigzag coefficients.
#[inline(always)]
unsafe fn dot64(raw: *const i16, quant: *const f32, basis: *const f32) -> f32 {
    let mut sum = f32x4_splat(0.0);
    let mut k = 0;
    while k < 64 {
        let r = v128_load(raw.add(k) as *const v128);
        let lo = f32x4_convert_i32x4(i32x4_extend_low_i16x8(r));
        let hi = f32x4_convert_i32x4(i32x4_extend_high_i16x8(r));
        sum = f32x4_add(sum, f32x4_mul(f32x4_mul(lo, v128_load(quant.add(k) as *const v128)), v128_load(basis.add(k) as *const v128)));
        sum = f32x4_add(sum, f32x4_mul(f32x4_mul(hi, v128_load(quant.add(k + 4) as *const v128)), v128_load(basis.add(k + 4) as *const v128)));
        k += 8;
    }
    f32x4_extract_lane::<0>(sum) + f32x4_extract_lane::<1>(sum) + f32x4_extract_lane::<2>(sum) + f32x4_extract_lane::<3>(sum)
}

#[inline(always)]
fn to_byte(v: f32) -> u8 {
    if v <= 0.0 {
        0
    } else if v >= 255.0 {
        255
    } else {
        (v + 0.5) as u8
    }
}

/// The chroma samples pixel (x, y) is upsampled from (libjpeg's triangle filter): its own
/// (j, r) and the nearer neighbour along each doubled axis (jn, rn; the same where not doubled).
#[inline(always)]
fn chroma_taps(x: usize, y: usize, hmax: usize, vmax: usize, cw: usize, ch: usize) -> (usize, usize, usize, usize) {
    let j = (x / hmax).min(cw - 1);
    let r = (y / vmax).min(ch - 1);
    let jn = if hmax == 1 { j } else if x % 2 == 1 { (j + 1).min(cw - 1) } else { j.saturating_sub(1) };
    let rn = if vmax == 1 { r } else if y % 2 == 1 { (r + 1).min(ch - 1) } else { r.saturating_sub(1) };
    (j, r, jn, rn)
}

/// Mark in `keep` (one byte per MCU of the image, row major) the MCUs whose coefficients
/// sample_pixels reads for the `count` pixels at `pix` (x, y pairs): the block of each
/// pixel's Y and those of its chroma taps (one chroma block per MCU). decode_mcus keeps
/// only those in the rings.
#[no_mangle]
pub unsafe extern "C" fn mark_ring_mcus(pix: *const u32, count: u32, geom: *const u32, mcux: u32, keep: *mut u8) {
    let mcux = mcux as usize;
    let (hmax, vmax, cw, ch) = (*geom as usize, *geom.add(1) as usize, *geom.add(2) as usize, *geom.add(3) as usize);
    for i in 0..count as usize {
        let x = *pix.add(2 * i) as usize;
        let y = *pix.add(2 * i + 1) as usize;
        *keep.add((y / (8 * vmax)) * mcux + x / (8 * hmax)) = 1;
        let (j, r, jn, rn) = chroma_taps(x, y, hmax, vmax, cw, ch);
        for cy in [r, rn] {
            for cx in [j, jn] {
                *keep.add((cy / 8) * mcux + cx / 8) = 1;
            }
        }
    }
}

/// The 8-bit RGB values of `count` sample pixels (x, y pairs in `pix`) of one image, all in
/// MCU rows whose neighbours are in `ring` (and its masks: see decode_mcus), as a decoder gives them:
/// Y, Cb, Cr at each pixel (chroma upsampled as combine_rgb does), converted, rounded and
/// clamped. `geom`: hmax, vmax, cw, ch (valid chroma samples). `quant`: 3 × 64 zigzag
/// quantization steps (floats). `basis`: for each pixel of a block (64) its 64 zigzag
/// inverse DCT weights. `chroma_basis`: for taps (j + dj, r + dr), dj and dr in −1…1
/// (variant (dj + 1) · 3 + dr + 1), and each chroma position (64), the upsampling's
/// weighted sum of the taps' bases, for pixels whose taps are all in one block. Writes 3
/// bytes per sample to `out`.
#[no_mangle]
pub unsafe extern "C" fn sample_pixels(ring: *const i16, mcux: u32, blocks_per_mcu: u32, geom: *const u32, quant: *const f32, basis: *const f32, chroma_basis: *const f32, pix: *const u32, count: u32, out: *mut u8) {
    let (mcux, bpm) = (mcux as usize, blocks_per_mcu as usize);
    let (hmax, vmax, cw, ch) = (*geom as usize, *geom.add(1) as usize, *geom.add(2) as usize, *geom.add(3) as usize);
    let yblocks = hmax * vmax;
    let masks = ring_masks(ring as *mut i16, mcux, bpm);
    // a block's dot: over its coefficients that are not zero, or all 64 where most are not
    let dot = |blk: usize, quant: *const f32, basis: *const f32| -> f32 {
        let m = *masks.add(blk);
        if m.count_ones() > 24 {
            dot64(ring.add(blk * 64), quant, basis)
        } else {
            dot_sparse(ring.add(blk * 64), m, quant, basis)
        }
    };
    for i in 0..count as usize {
        let x = *pix.add(2 * i) as usize;
        let y = *pix.add(2 * i + 1) as usize;
        let slot = ((y / (8 * vmax)) % 3) * mcux + x / (8 * hmax);
        let b = ((y / 8) % vmax) * hmax + (x / 8) % hmax;
        let yy = dot(slot * bpm + b, quant, basis.add(((y % 8) * 8 + (x % 8)) * 64)) + 128.0;
        let (j, r, jn, rn) = chroma_taps(x, y, hmax, vmax, cw, ch);
        let wx = if hmax == 1 { 1.0 } else { 0.75 };
        let wy = if vmax == 1 { 1.0 } else { 0.75 };
        let mut cb = 0.0f32;
        let mut cr = 0.0f32;
        if jn / 8 == j / 8 && rn / 8 == r / 8 {
            // every tap in one block: one dot with the taps' weighted basis (chroma_basis)
            let cslot = ((r / 8) % 3) * mcux + j / 8;
            let variant = ((jn + 1 - j) * 3 + (rn + 1 - r)) * 64 + (r % 8) * 8 + (j % 8);
            let cbasis = chroma_basis.add(variant * 64);
            cb = dot(cslot * bpm + yblocks, quant.add(64), cbasis);
            cr = dot(cslot * bpm + yblocks + 1, quant.add(128), cbasis);
        } else {
            let taps = [(j, r, wx * wy), (jn, r, (1.0 - wx) * wy), (j, rn, wx * (1.0 - wy)), (jn, rn, (1.0 - wx) * (1.0 - wy))];
            for &(cx, cy, w) in taps.iter() {
                if w == 0.0 {
                    continue;
                }
                let cslot = ((cy / 8) % 3) * mcux + cx / 8;
                let pos = ((cy % 8) * 8 + (cx % 8)) * 64;
                cb += w * dot(cslot * bpm + yblocks, quant.add(64), basis.add(pos));
                cr += w * dot(cslot * bpm + yblocks + 1, quant.add(128), basis.add(pos));
            }
        }
        *out.add(3 * i) = to_byte(yy + 1.402 * cr);
        *out.add(3 * i + 1) = to_byte(yy - 0.344136286 * cb - 0.714136286 * cr);
        *out.add(3 * i + 2) = to_byte(yy + 1.772 * cb);
    }
}

const ZIGZAG: [u8; 64] = [
    0, 1, 8, 16, 9, 2, 3, 10, 17, 24, 32, 25, 18, 11, 4, 5, 12, 19, 26, 33, 40, 48, 41, 34, 27, 20, 13, 6, 7, 14, 21, 28, 35, 42, 49, 56, 57, 50, 43, 36, 29,
    22, 15, 23, 30, 37, 44, 51, 58, 59, 52, 45, 38, 31, 39, 46, 53, 60, 61, 54, 47, 55, 62, 63,
];

/// 8-point inverse DCT (AAN, as IJG's jidctflt.c), on 4 lanes at once.
#[inline(always)]
fn idct8(x: [v128; 8]) -> [v128; 8] {
    let k1414 = f32x4_splat(1.414213562);
    let k1847 = f32x4_splat(1.847759065);
    let k1082 = f32x4_splat(1.082392200);
    let k2613 = f32x4_splat(-2.613125930);
    // even part
    let tmp10 = f32x4_add(x[0], x[4]);
    let tmp11 = f32x4_sub(x[0], x[4]);
    let tmp13 = f32x4_add(x[2], x[6]);
    let tmp12 = f32x4_sub(f32x4_mul(f32x4_sub(x[2], x[6]), k1414), tmp13);
    let e0 = f32x4_add(tmp10, tmp13);
    let e3 = f32x4_sub(tmp10, tmp13);
    let e1 = f32x4_add(tmp11, tmp12);
    let e2 = f32x4_sub(tmp11, tmp12);
    // odd part
    let z13 = f32x4_add(x[5], x[3]);
    let z10 = f32x4_sub(x[5], x[3]);
    let z11 = f32x4_add(x[1], x[7]);
    let z12 = f32x4_sub(x[1], x[7]);
    let t7 = f32x4_add(z11, z13);
    let t11 = f32x4_mul(f32x4_sub(z11, z13), k1414);
    let z5 = f32x4_mul(f32x4_add(z10, z12), k1847);
    let t10 = f32x4_sub(f32x4_mul(z12, k1082), z5);
    let t12 = f32x4_add(f32x4_mul(z10, k2613), z5);
    let t6 = f32x4_sub(t12, t7);
    let t5 = f32x4_sub(t11, t6);
    let t4 = f32x4_add(t10, t5);
    [
        f32x4_add(e0, t7),
        f32x4_add(e1, t6),
        f32x4_add(e2, t5),
        f32x4_sub(e3, t4),
        f32x4_add(e3, t4),
        f32x4_sub(e2, t5),
        f32x4_sub(e1, t6),
        f32x4_sub(e0, t7),
    ]
}

/// Inverse DCT of every block of `count` MCUs in `acc` (as decode_mcus lays them out) for
/// each group of 4 outputs, writing pixels to per-output planes, then zeroing `acc`.
/// `dest`: per component, 9 u32: h, v, plane stride (floats), clip width, clip height,
/// x0 (first pixel column of the run, in the component), y0 (row), pointer to a table
/// of opad plane pointers (0: output not written), and 1 to add to the planes rather than
/// store. Values written are the IDCT's (no level shift); the weights carry the 1/8 of the
/// 2-D transform and IJG's AAN scale factors.
#[no_mangle]
pub unsafe extern "C" fn idct_mcus(acc: *mut f32, count: u32, opad: u32, blocks_per_mcu: u32, ncomp: u32, dest: *const u32) {
    let opad = opad as usize;
    let bpm = blocks_per_mcu as usize;
    let mut first = 0usize;
    for ci in 0..ncomp as usize {
        let d = dest.add(ci * 9);
        let (h, v, stride, clipw, cliph, x0, y0, planes) =
            (*d as usize, *d.add(1) as usize, *d.add(2) as usize, *d.add(3) as usize, *d.add(4) as usize, *d.add(5) as usize, *d.add(6) as usize, *d.add(7) as *const u32);
        let add = *d.add(8) != 0;
        for m in 0..count as usize {
            for by in 0..v {
                for bx in 0..h {
                    let block = m * bpm + first + by * h + bx;
                    let px = x0 + (m * h + bx) * 8;
                    let py = y0 + by * 8;
                    if px >= clipw || py >= cliph {
                        continue;
                    }
                    let w = if clipw - px < 8 { clipw - px } else { 8 };
                    let hh = if cliph - py < 8 { cliph - py } else { 8 };
                    let base = acc.add(block * 64 * opad);
                    let mut g = 0;
                    while g < opad {
                        // natural-order coefficients of 4 outputs
                        let mut ws = [f32x4_splat(0.0); 64];
                        for k in 0..64 {
                            ws[ZIGZAG[k] as usize] = v128_load(base.add(k * opad + g) as *const v128);
                        }
                        // columns
                        for c in 0..8 {
                            let col = idct8([ws[c], ws[8 + c], ws[16 + c], ws[24 + c], ws[32 + c], ws[40 + c], ws[48 + c], ws[56 + c]]);
                            for r in 0..8 {
                                ws[r * 8 + c] = col[r];
                            }
                        }
                        for r in 0..hh {
                            let c = idct8([ws[r * 8], ws[r * 8 + 1], ws[r * 8 + 2], ws[r * 8 + 3], ws[r * 8 + 4], ws[r * 8 + 5], ws[r * 8 + 6], ws[r * 8 + 7]]);
                            let off = (py + r) * stride + px;
                            // 4 outputs × 8 pixels → per output, pixels 0–3 and 4–7
                            let mut lanes = [[f32x4_splat(0.0); 2]; 4];
                            for half in 0..2 {
                                let (a, b2, c2, d) = (c[4 * half], c[4 * half + 1], c[4 * half + 2], c[4 * half + 3]);
                                let t0 = i32x4_shuffle::<0, 4, 1, 5>(a, b2);
                                let t1 = i32x4_shuffle::<0, 4, 1, 5>(c2, d);
                                let t2 = i32x4_shuffle::<2, 6, 3, 7>(a, b2);
                                let t3 = i32x4_shuffle::<2, 6, 3, 7>(c2, d);
                                lanes[0][half] = i32x4_shuffle::<0, 1, 4, 5>(t0, t1);
                                lanes[1][half] = i32x4_shuffle::<2, 3, 6, 7>(t0, t1);
                                lanes[2][half] = i32x4_shuffle::<0, 1, 4, 5>(t2, t3);
                                lanes[3][half] = i32x4_shuffle::<2, 3, 6, 7>(t2, t3);
                            }
                            for lane in 0..4usize {
                                let p = *planes.add(g + lane) as *mut f32;
                                if p.is_null() {
                                    continue;
                                }
                                let dst = p.add(off);
                                if w == 8 {
                                    for half in 0..2 {
                                        let q = dst.add(4 * half) as *mut v128;
                                        let v = lanes[lane][half];
                                        v128_store(q, if add { f32x4_add(v128_load(q), v) } else { v });
                                    }
                                } else {
                                    let mut vals = [0f32; 8];
                                    v128_store(vals.as_mut_ptr() as *mut v128, lanes[lane][0]);
                                    v128_store(vals.as_mut_ptr().add(4) as *mut v128, lanes[lane][1]);
                                    for c in 0..w {
                                        if add {
                                            *dst.add(c) += vals[c];
                                        } else {
                                            *dst.add(c) = vals[c];
                                        }
                                    }
                                }
                            }
                        }
                        g += 4;
                    }
                }
            }
        }
        first += h * v;
    }
    // blocks outside the clip were skipped above: zero them too
    core::ptr::write_bytes(acc, 0, count as usize * bpm * 64 * opad);
}

/// Rows [row0, row1) of one separable output, from its Y (Y − 128) and chroma (Cb − 128,
/// Cr − 128) rings: row y of the image at ring row y mod yrows (Y, `width` floats a row)
/// or y mod crows (chroma, cs floats a row; cw × ch valid samples in all). Chroma is
/// upsampled by (sx, sy) as libjpeg's "fancy" upsampling does, then colour-converted,
/// scaled by `a` and shifted by `bias`: R, G, B rows into `r_out`, `g_out`, `b_out`
/// (row y at (y − row0) · width), pixel columns [x0, x1) only (the chroma they take: those
/// columns' samples and one more each side). `tmp`: 2 · (width + cw) floats.
#[no_mangle]
pub unsafe extern "C" fn combine_rgb(y: *const f32, yrows: u32, cb: *const f32, cr: *const f32, crows: u32, r_out: *mut f32, g_out: *mut f32, b_out: *mut f32, width: u32, cs: u32, cw: u32, ch: u32, sx: u32, sy: u32, row0: u32, row1: u32, a: f32, bias: f32, tmp: *mut f32, x0: u32, x1: u32) {
    let (width, cs, cw, ch) = (width as usize, cs as usize, cw as usize, ch as usize);
    let (x0, x1) = (x0 as usize, x1 as usize);
    // (each row buffer: width values, then the vertical pass's cw)
    let cbrow = tmp;
    let crrow = tmp.add(width + cw);
    for row in row0 as usize..row1 as usize {
        upsample_row(cb, crows as usize, cbrow, row, width, cs, cw, ch, sx as usize, sy as usize, x0, x1);
        upsample_row(cr, crows as usize, crrow, row, width, cs, cw, ch, sx as usize, sy as usize, x0, x1);
        let src = y.add((row % yrows as usize) * width);
        let off = (row - row0 as usize) * width;
        for x in x0..x1 {
            let yy = *src.add(x);
            let u = *cbrow.add(x);
            let v = *crrow.add(x);
            *r_out.add(off + x) = a * (yy + 1.402 * v) + bias;
            *g_out.add(off + x) = a * (yy - 0.344136286 * u - 0.714136286 * v) + bias;
            *b_out.add(off + x) = a * (yy + 1.772 * u) + bias;
        }
    }
}

/// dst[i] += src[i] for i < len, in float32 (four at a time): another worker's partial sums
/// added to this one's rings (the same sums as JavaScript's `dst[i] += src[i]`).
#[no_mangle]
pub unsafe extern "C" fn add_f32(dst: *mut f32, src: *const f32, len: u32) {
    let len = len as usize;
    let mut i = 0;
    while i + 4 <= len {
        let d = dst.add(i) as *mut v128;
        v128_store(d, f32x4_add(v128_load(d), v128_load(src.add(i) as *const v128)));
        i += 4;
    }
    while i < len {
        *dst.add(i) += *src.add(i);
        i += 1;
    }
}

/// dst[r · dst_stride + x] += src[r · src_stride + x] for r < rows, x < cols, in float32:
/// another worker's partial sums of some columns added to this one's rings.
#[no_mangle]
pub unsafe extern "C" fn add_cols(dst: *mut f32, dst_stride: u32, src: *const f32, src_stride: u32, rows: u32, cols: u32) {
    for r in 0..rows as usize {
        add_f32(dst.add(r * dst_stride as usize), src.add(r * src_stride as usize), cols);
    }
}

/// Rows [row0, row1) of one joint output: a · (Y + up(C)) + bias (rings as combine_rgb's), into `out`, columns [x0, x1).
#[no_mangle]
pub unsafe extern "C" fn combine_sum(y: *const f32, yrows: u32, c: *const f32, crows: u32, out: *mut f32, width: u32, cs: u32, cw: u32, ch: u32, sx: u32, sy: u32, row0: u32, row1: u32, a: f32, bias: f32, tmp: *mut f32, x0: u32, x1: u32) {
    let width = width as usize;
    let (x0, x1) = (x0 as usize, x1 as usize);
    for row in row0 as usize..row1 as usize {
        upsample_row(c, crows as usize, tmp, row, width, cs as usize, cw as usize, ch as usize, sx as usize, sy as usize, x0, x1);
        let src = y.add((row % yrows as usize) * width);
        let off = (row - row0 as usize) * width;
        for x in x0..x1 {
            *out.add(off + x) = a * (*src.add(x) + *tmp.add(x)) + bias;
        }
    }
}

/// One output row of a chroma ring (row r at r mod crows), upsampled by (sx, sy) with
/// libjpeg's triangle filter (weights 3/4 and 1/4 per doubled axis, edges replicated).
/// `cs`: row stride; cw × ch valid samples. Pixel columns [x0, x1) of the row only (from the
/// chroma columns they take). Uses out[width … width + cw) as scratch.
unsafe fn upsample_row(c: *const f32, crows: usize, out: *mut f32, row: usize, width: usize, cs: usize, cw: usize, ch: usize, sx: usize, sy: usize, x0: usize, x1: usize) {
    let cy = (row / sy).min(ch - 1);
    let near = c.add((cy % crows) * cs);
    let col: *const f32 = if sy == 1 {
        near
    } else {
        let o = if row % 2 == 1 { (cy + 1).min(ch - 1) } else { cy.saturating_sub(1) };
        let other = c.add((o % crows) * cs);
        let tmp = out.add(width);
        for j in (x0 / sx).saturating_sub(1)..((x1 + sx - 1) / sx + 1).min(cw) {
            *tmp.add(j) = 0.75 * *near.add(j) + 0.25 * *other.add(j);
        }
        tmp
    };
    if sx == 1 {
        for x in x0..x1 {
            *out.add(x) = *col.add(x.min(cw - 1));
        }
        return;
    }
    let one = |x: usize| {
        let j = (x / 2).min(cw - 1);
        let jn = if x % 2 == 1 { (j + 1).min(cw - 1) } else { j.saturating_sub(1) };
        *out.add(x) = 0.75 * *col.add(j) + 0.25 * *col.add(jn);
    };
    // inside the row, eight pixels from four chroma samples and their neighbours at once
    // (the same products and sums as `one`, so the same floats)
    let mut x = x0;
    while x < x1 && (x % 2 == 1 || x < 2) {
        one(x);
        x += 1;
    }
    let (k75, k25) = (f32x4_splat(0.75), f32x4_splat(0.25));
    while x + 8 <= x1 && x / 2 + 5 <= cw {
        let j = x / 2;
        let a = f32x4_mul(k75, v128_load(col.add(j) as *const v128));
        let even = f32x4_add(a, f32x4_mul(k25, v128_load(col.add(j - 1) as *const v128)));
        let odd = f32x4_add(a, f32x4_mul(k25, v128_load(col.add(j + 1) as *const v128)));
        v128_store(out.add(x) as *mut v128, i32x4_shuffle::<0, 4, 1, 5>(even, odd));
        v128_store(out.add(x + 4) as *mut v128, i32x4_shuffle::<2, 6, 3, 7>(even, odd));
        x += 8;
    }
    while x < x1 {
        one(x);
        x += 1;
    }
}

// ---------------------------------------------------------------------------------------
// Huffman optimization of a baseline JPEG, losslessly (as jpegtran -optimize): the scan is
// entropy decoded once, counting and recording its symbols (decoded a second time where the
// record's room runs out), and the symbols are written again with optimal tables built as
// libjpeg builds them (jchuff.c jpeg_gen_optimal_table), so the result is the file libjpeg
// writes with optimize_coding for the same coefficients. The coefficients themselves are
// never formed: each symbol's value bits are copied as they are.

/// Symbol counts of one table (257: libjpeg's reserved pseudo-symbol 256 included).
type Freq = [i64; 257];

/// libjpeg's jpeg_gen_optimal_table: code lengths (bits[1..=16]) and symbols by length.
fn optimal_table(freq_in: &Freq, bits_out: &mut [u8; 17], vals: &mut [u8; 256]) -> usize {
    const MAX_CLEN: usize = 32;
    let mut freq = *freq_in;
    let mut bits = [0i32; MAX_CLEN + 1];
    let mut codesize = [0i32; 257];
    let mut others = [-1i32; 257];
    freq[256] = 1;
    // the symbols whose frequency is not 0, ascending (the searches below visit only these,
    // in the same order as libjpeg's over all 257, so they pick the same ones)
    let mut live = [0u16; 257];
    let mut n = 0usize;
    for i in 0..257 {
        if freq[i] != 0 {
            live[n] = i as u16;
            n += 1;
        }
    }
    loop {
        // the smallest nonzero frequency, ties to the larger symbol; then the next smallest
        let mut c1: i32 = -1;
        let mut v: i64 = 1_000_000_000_000;
        for &i in &live[..n] {
            let i = i as usize;
            if freq[i] <= v {
                v = freq[i];
                c1 = i as i32;
            }
        }
        let mut c2: i32 = -1;
        v = 1_000_000_000_000;
        for &i in &live[..n] {
            let i = i as usize;
            if freq[i] <= v && i as i32 != c1 {
                v = freq[i];
                c2 = i as i32;
            }
        }
        if c2 < 0 {
            break;
        }
        // (c2's frequency goes to c1: it leaves the list)
        let mut k = 0usize;
        while live[k] as i32 != c2 {
            k += 1;
        }
        while k + 1 < n {
            live[k] = live[k + 1];
            k += 1;
        }
        n -= 1;
        let (mut a, mut b) = (c1 as usize, c2 as usize);
        freq[a] += freq[b];
        freq[b] = 0;
        codesize[a] += 1;
        while others[a] >= 0 {
            a = others[a] as usize;
            codesize[a] += 1;
        }
        others[a] = c2;
        codesize[b] += 1;
        while others[b] >= 0 {
            b = others[b] as usize;
            codesize[b] += 1;
        }
    }
    for i in 0..257 {
        if codesize[i] != 0 {
            if codesize[i] as usize > MAX_CLEN {
                return 0;
            }
            bits[codesize[i] as usize] += 1;
        }
    }
    // no code longer than 16 bits (JPEG's limit)
    let mut i = MAX_CLEN;
    while i > 16 {
        while bits[i] > 0 {
            let mut j = i - 2;
            while bits[j] == 0 {
                j -= 1;
            }
            bits[i] -= 2;
            bits[i - 1] += 1;
            bits[j + 1] += 2;
            bits[j] -= 1;
        }
        i -= 1;
    }
    // the pseudo-symbol's code goes
    while bits[i] == 0 {
        i -= 1;
    }
    bits[i] -= 1;
    for l in 0..17 {
        bits_out[l] = bits[l] as u8;
    }
    let mut p = 0usize;
    for l in 1..=MAX_CLEN as i32 {
        for j in 0..256 {
            if codesize[j] == l {
                vals[p] = j as u8;
                p += 1;
            }
        }
    }
    p
}

/// Canonical codes (JPEG C.2) of a table: code and length per symbol (length 0: no code).
fn encode_table(bits: &[u8; 17], vals: &[u8; 256], code: &mut [u32; 256], size: &mut [u8; 256]) {
    *code = [0; 256];
    *size = [0; 256];
    let mut c: u32 = 0;
    let mut k = 0usize;
    for l in 1..=16usize {
        for _ in 0..bits[l] {
            code[vals[k] as usize] = c;
            size[vals[k] as usize] = l as u8;
            c += 1;
            k += 1;
        }
        c <<= 1;
    }
}

struct BitWriter {
    out: *mut u8,
    pos: usize,
    cap: usize,
    acc: u64,
    n: u32,
    overflow: bool,
}

impl BitWriter {
    /// Append `size` ≤ 32 bits (a code and its value bits: at most 27); whole 32-bit words go out at once (byte by byte, stuffed, where one holds 0xff).
    #[inline(always)]
    unsafe fn put(&mut self, value: u32, size: u32) {
        self.acc = (self.acc << size) | (value as u64 & ((1u64 << size) - 1));
        self.n += size;
        if self.n >= 32 {
            self.n -= 32;
            let x = (self.acc >> self.n) as u32;
            let t = !x;
            if (t.wrapping_sub(0x01010101) & !t & 0x80808080) == 0 && self.pos + 4 <= self.cap {
                core::ptr::write_unaligned(self.out.add(self.pos) as *mut u32, x.swap_bytes());
                self.pos += 4;
            } else {
                for sh in [24, 16, 8, 0] {
                    self.stuffed((x >> sh) as u8);
                }
            }
        }
    }
    #[inline(always)]
    unsafe fn byte(&mut self, b: u8) {
        if self.pos < self.cap {
            *self.out.add(self.pos) = b;
            self.pos += 1;
        } else {
            self.overflow = true;
        }
    }
    /// The bits left, then libjpeg's flush: the partial byte filled with ones.
    unsafe fn flush(&mut self) {
        let pad = (8 - self.n % 8) % 8;
        self.acc = (self.acc << pad) | ((1u64 << pad) - 1);
        self.n += pad;
        while self.n >= 8 {
            self.n -= 8;
            self.stuffed((self.acc >> self.n) as u8);
        }
    }
    /// A byte of the scan: 0xff is followed by a 0 (JPEG's byte stuffing).
    #[inline(always)]
    unsafe fn stuffed(&mut self, b: u8) {
        self.byte(b);
        if b == 0xff {
            self.byte(0);
        }
    }
}

impl State {
    /// `s` raw value bits (not sign-extended).
    #[inline(always)]
    unsafe fn raw_bits(&mut self, s: u32) -> u32 {
        if s == 0 {
            return 0;
        }
        if self.n < s {
            self.fill();
        }
        let v = ((self.buf >> (self.n - s)) & ((1u64 << s) - 1)) as u32;
        self.n -= s;
        v
    }
}

/// One scan component for the transcoder: blocks per MCU and its tables (0 or 1).
#[derive(Clone, Copy)]
struct ScanComp {
    h: u32,
    v: u32,
    dc: usize,
    ac: usize,
}

/// Codes of the new tables, per table index (2·table for DC, + 1 for AC): code and length per symbol.
struct Codes {
    code: [[u32; 256]; 4],
    size: [[u8; 256]; 4],
}

impl Codes {
    /// Write symbol `sym` of table `t` and its `sz` value bits; false where it has no code.
    #[inline(always)]
    unsafe fn write(&self, w: &mut BitWriter, t: usize, sym: usize, sz: u32, bits: u32) -> bool {
        let size = *self.size.get_unchecked(t).get_unchecked(sym) as u32;
        if size == 0 {
            return false;
        }
        w.put((*self.code.get_unchecked(t).get_unchecked(sym) << sz) | bits, size + sz);
        true
    }
}

/// Decode every block of the scan: counting each table's symbols (`ENCODE` false), or
/// writing each symbol with its new code and its value bits as they were (`ENCODE`). False
/// where the data is corrupt, or (encoding) a symbol has no new code.
/// Counting, each symbol is also recorded (`rec`: table index, symbol, value size and bits in
/// a u32) while the room lasts (`rec_len` set to the count, or past `rec_cap` where it ran out).
unsafe fn walk_scan<const ENCODE: bool>(st: &mut State, comps: &[ScanComp; 3], n: usize, mcus: u32, tables: &[Huff; 4], freq: &mut [Freq; 4], codes: &Codes, w: &mut BitWriter, rec: *mut u32, rec_cap: usize, rec_len: &mut usize) -> bool {
    let mut r = 0usize;
    // one symbol: written, or counted and recorded
    macro_rules! take {
        ($t:expr, $sym:expr, $sz:expr, $bits:expr) => {
            if ENCODE {
                if !codes.write(w, $t, $sym as usize, $sz, $bits) {
                    return false;
                }
            } else {
                *freq.get_unchecked_mut($t).get_unchecked_mut($sym as usize) += 1;
                if r < rec_cap {
                    *rec.add(r) = (($t as u32) << 28) | (($sym as u32) << 20) | (($sz as u32) << 16) | $bits as u32;
                }
                r += 1;
            }
        };
    }
    for _ in 0..mcus {
        for c in comps.iter().take(n) {
            let (td, ta) = (2 * c.dc, 2 * c.ac + 1);
            let dct = tables.get_unchecked(td);
            let act = tables.get_unchecked(ta);
            for _ in 0..c.h * c.v {
                let s = st.sym(dct);
                if s > 15 {
                    return false;
                }
                let b = st.raw_bits(s);
                take!(td, s, s, b);
                let mut k = 1u32;
                while k < 64 {
                    if st.n < 16 {
                        st.fill();
                    }
                    // a short code and its value bits in one look (the value's size from the value)
                    let fa = *act.fast_ac.get_unchecked(((st.buf >> (st.n - 9)) & 511) as usize);
                    let (rs, bits, sz) = if fa != 0 {
                        st.n -= (fa & 15) as u32;
                        let v = fa >> 16;
                        let sz = 32 - v.unsigned_abs().leading_zeros();
                        let bits = if v < 0 { (v + (1 << sz) - 1) as u32 } else { v as u32 };
                        ((((fa >> 4) & 15) as u32) << 4 | sz, bits, sz)
                    } else {
                        let rs = st.sym(act);
                        let sz = rs & 15;
                        (rs, st.raw_bits(sz), sz)
                    };
                    take!(ta, rs, sz, bits);
                    if sz == 0 {
                        if rs >> 4 == 15 {
                            k += 16;
                            continue;
                        }
                        break;
                    }
                    k += (rs >> 4) + 1;
                }
                if k > 64 || st.error != 0 {
                    return false;
                }
            }
        }
    }
    *rec_len = r;
    st.error == 0
}

/// A DHT segment of table `t` (2·table for DC, + 1 for AC): its code lengths and `count` symbols.
unsafe fn write_dht(w: &mut BitWriter, t: usize, bits: &[u8; 17], vals: &[u8; 256], count: usize) {
    let l = 2 + 1 + 16 + count;
    for b in [0xff, 0xc4, (l >> 8) as u8, l as u8, (((t & 1) << 4) | (t >> 1)) as u8] {
        w.byte(b);
    }
    for i in 1..17 {
        w.byte(bits[i]);
    }
    for i in 0..count {
        w.byte(vals[i]);
    }
}

/// The recorded symbols written with their new codes; false where one has none.
unsafe fn write_records(rec: *const u32, count: usize, codes: &Codes, w: &mut BitWriter) -> bool {
    for i in 0..count {
        let x = *rec.add(i);
        if !codes.write(w, (x >> 28) as usize, ((x >> 20) & 255) as usize, (x >> 16) & 15, x & 0xffff) {
            return false;
        }
    }
    true
}

#[inline(always)]
unsafe fn be16(p: *const u8) -> usize {
    ((*p as usize) << 8) | *p.add(1) as usize
}

/// The bytes of `src` (a baseline, sequential, Huffman-coded JPEG without restart markers,
/// of one interleaved scan or one component) with optimal Huffman tables, written to `dst`
/// (room for `cap` bytes). Returns the length written, or 0 where the file is not of that
/// kind, is corrupt, or the room ran out: the caller then keeps another encoder's output.
#[no_mangle]
pub unsafe extern "C" fn optimize_huffman(src: *const u8, len: u32, dst: *mut u8, cap: u32, rec: *mut u32, rec_cap: u32) -> u32 {
    let len = len as usize;
    if len < 4 || *src != 0xff || *src.add(1) != 0xd8 {
        return 0;
    }
    let mut tables: [Huff; 4] = core::mem::zeroed();
    let mut have = [false; 4];
    // SOF: component ids and sampling; SOS: the scan's components and tables
    let mut ids = [0u8; 4];
    let mut samp = [(0u32, 0u32); 4];
    let mut nframe = 0usize;
    let (mut width, mut height) = (0usize, 0usize);
    let mut w = BitWriter { out: dst, pos: 0, cap: cap as usize, acc: 0, n: 0, overflow: false };
    let mut p = 2usize;
    w.byte(0xff);
    w.byte(0xd8);
    loop {
        if p + 4 > len || *src.add(p) != 0xff {
            return 0;
        }
        let marker = *src.add(p + 1);
        if marker == 0xff {
            p += 1;
            continue;
        }
        let seg = be16(src.add(p + 2));
        if seg < 2 || p + 2 + seg > len {
            return 0;
        }
        let body = src.add(p + 4);
        let body_len = seg - 2;
        match marker {
            0xc0 | 0xc1 => {
                if body_len < 6 || *body != 8 {
                    return 0;
                }
                height = be16(body.add(1));
                width = be16(body.add(3));
                nframe = *body.add(5) as usize;
                if nframe == 0 || nframe > 3 || body_len < 6 + 3 * nframe || width == 0 || height == 0 {
                    return 0;
                }
                for c in 0..nframe {
                    ids[c] = *body.add(6 + 3 * c);
                    let hv = *body.add(7 + 3 * c);
                    samp[c] = ((hv >> 4) as u32, (hv & 15) as u32);
                    if samp[c].0 == 0 || samp[c].1 == 0 || samp[c].0 > 2 || samp[c].1 > 2 {
                        return 0;
                    }
                }
            }
            0xc2 | 0xc3 | 0xc5..=0xc7 | 0xc9..=0xcb | 0xcd..=0xcf => return 0,
            0xc4 => {
                // read the tables; the segment is not copied (new ones go before the scan)
                let mut q = 0usize;
                while q < body_len {
                    if q + 17 > body_len {
                        return 0;
                    }
                    let tc = (*body.add(q) >> 4) as usize;
                    let th = (*body.add(q) & 15) as usize;
                    if tc > 1 || th > 1 {
                        return 0;
                    }
                    let mut count = 0usize;
                    for i in 0..16 {
                        count += *body.add(q + 1 + i) as usize;
                    }
                    if q + 17 + count > body_len || build_huff(&mut tables[2 * th + tc], body.add(q + 1)) != 0 {
                        return 0;
                    }
                    have[2 * th + tc] = true;
                    q += 17 + count;
                }
                p += 2 + seg;
                continue;
            }
            0xdd => {
                if body_len >= 2 && be16(body) != 0 {
                    return 0;
                }
            }
            0xda => {
                let n = *body as usize;
                if nframe == 0 || n == 0 || n > nframe || body_len < 4 + 2 * n {
                    return 0;
                }
                let mut comps = [ScanComp { h: 1, v: 1, dc: 0, ac: 0 }; 3];
                for s in 0..n {
                    let id = *body.add(1 + 2 * s);
                    let t = *body.add(2 + 2 * s);
                    let Some(c) = (0..nframe).find(|&c| ids[c] == id) else { return 0 };
                    comps[s] = ScanComp { h: samp[c].0, v: samp[c].1, dc: (t >> 4) as usize, ac: (t & 15) as usize };
                    if comps[s].dc > 1 || comps[s].ac > 1 || !have[2 * comps[s].dc] || !have[2 * comps[s].ac + 1] {
                        return 0;
                    }
                }
                let (ss, se, ahl) = (*body.add(1 + 2 * n), *body.add(2 + 2 * n), *body.add(3 + 2 * n));
                // (one scan of every component: a frame of several scans is not handled)
                if ss != 0 || se != 63 || ahl != 0 || n != nframe {
                    return 0;
                }
                let mcus = if n == 1 {
                    // one component: its blocks, whatever its sampling factors say
                    comps[0].h = 1;
                    comps[0].v = 1;
                    width.div_ceil(8) * height.div_ceil(8)
                } else {
                    let hmax = (0..n).map(|c| samp[c].0).max().unwrap_or(1) as usize;
                    let vmax = (0..n).map(|c| samp[c].1).max().unwrap_or(1) as usize;
                    width.div_ceil(8 * hmax) * height.div_ceil(8 * vmax)
                } as u32;
                // the scan's data: up to the first marker that is not a restart
                let start = p + 2 + seg;
                let mut end = start;
                while end + 1 < len {
                    if *src.add(end) == 0xff {
                        let b = *src.add(end + 1);
                        if b != 0 && !(0xd0..=0xd7).contains(&b) {
                            break;
                        }
                    }
                    end += 1;
                }
                if end + 1 >= len {
                    return 0;
                }
                // count the symbols
                let mut freq: [Freq; 4] = [[0; 257]; 4];
                let mut codes: Codes = core::mem::zeroed();
                let scan = |st: &mut State| {
                    *st = core::mem::zeroed();
                    st.data = src;
                    st.pos = start as u32;
                    st.end = end as u32;
                    st.ncomp = n as u32;
                };
                let mut st: State = core::mem::zeroed();
                scan(&mut st);
                let mut recorded = 0usize;
                if !walk_scan::<false>(&mut st, &comps, n, mcus, &tables, &mut freq, &codes, &mut w, rec, rec_cap as usize, &mut recorded) {
                    return 0;
                }
                // the new tables, as libjpeg emits them: per scan component its DC then its AC table, each once
                let mut bits = [[0u8; 17]; 4];
                let mut vals = [[0u8; 256]; 4];
                let mut sent = [false; 4];
                for c in comps.iter().take(n) {
                    for t in [2 * c.dc, 2 * c.ac + 1] {
                        if sent[t] {
                            continue;
                        }
                        sent[t] = true;
                        let count = optimal_table(&freq[t], &mut bits[t], &mut vals[t]);
                        if count == 0 {
                            return 0;
                        }
                        encode_table(&bits[t], &vals[t], &mut codes.code[t], &mut codes.size[t]);
                        write_dht(&mut w, t, &bits[t], &vals[t], count);
                    }
                }
                // the scan header as it was, then the symbols again under the new codes
                for i in 0..2 + seg {
                    w.byte(*src.add(p + i));
                }
                // (from the records, or where their room ran out by decoding the scan again)
                let ok = if recorded <= rec_cap as usize {
                    write_records(rec, recorded, &codes, &mut w)
                } else {
                    scan(&mut st);
                    walk_scan::<true>(&mut st, &comps, n, mcus, &tables, &mut freq, &codes, &mut w, rec, 0, &mut recorded)
                };
                if !ok {
                    return 0;
                }
                w.flush();
                // whatever follows the scan (EOI) as it was
                for i in end..len {
                    w.byte(*src.add(i));
                }
                return if w.overflow { 0 } else { w.pos as u32 };
            }
            _ => {}
        }
        // any other segment is copied
        for i in 0..2 + seg {
            w.byte(*src.add(p + i));
        }
        p += 2 + seg;
    }
}

/// Codes of one channel's 8 floats: round((v − lo) · inv) clamped to 0…65535, and the lanes clamped (or NaN).
#[inline(always)]
unsafe fn codes8(p: *const f32, lo: v128, inv: v128, bad: &mut v128) -> v128 {
    let (half, zero, top) = (f32x4_splat(0.5), f32x4_splat(0.0), f32x4_splat(65535.5));
    let a = f32x4_add(f32x4_mul(f32x4_sub(v128_load(p as *const v128), lo), inv), half);
    let b = f32x4_add(f32x4_mul(f32x4_sub(v128_load(p.add(4) as *const v128), lo), inv), half);
    // out of 0 … 65535.5 (or NaN: not >= 0): clamped
    *bad = v128_or(*bad, v128_or(v128_not(f32x4_ge(a, zero)), f32x4_ge(a, top)));
    *bad = v128_or(*bad, v128_or(v128_not(f32x4_ge(b, zero)), f32x4_ge(b, top)));
    u16x8_narrow_i32x4(i32x4_trunc_sat_f32x4(a), i32x4_trunc_sat_f32x4(b))
}

#[inline(always)]
fn code1(v: f32, lo: f32, inv: f32, flag: &mut u32) -> u16 {
    let t = (v - lo) * inv + 0.5;
    if !(t >= 0.0) || t >= 65535.5 {
        *flag = 1;
    }
    if !(t >= 0.0) {
        0
    } else if t >= 65535.0 {
        65535
    } else {
        t as u16
    }
}

/// `n` pixels of three float32 rows (R, G, B: `r`, `g`, `b`) as interleaved 16-bit codes
/// (RGB RGB …) into `dst`: round((v − lo[c]) · inv[c]), clamped to 0…65535 (an output's
/// planes held in half the memory, a plane file's three together). Returns 1 where a value
/// was clamped (or NaN), else 0.
#[no_mangle]
pub unsafe extern "C" fn to_u16_rgb(r: *const f32, g: *const f32, b: *const f32, n: u32, lo: *const f32, inv: *const f32, dst: *mut u16) -> u32 {
    let n = n as usize;
    let rows = [r, g, b];
    let los = [f32x4_splat(*lo), f32x4_splat(*lo.add(1)), f32x4_splat(*lo.add(2))];
    let invs = [f32x4_splat(*inv), f32x4_splat(*inv.add(1)), f32x4_splat(*inv.add(2))];
    let mut bad = i32x4_splat(0);
    let mut i = 0usize;
    while i + 8 <= n {
        let cr = codes8(r.add(i), los[0], invs[0], &mut bad);
        let cg = codes8(g.add(i), los[1], invs[1], &mut bad);
        let cb = codes8(b.add(i), los[2], invs[2], &mut bad);
        let lo_rg = i16x8_shuffle::<0, 8, 1, 9, 2, 10, 3, 11>(cr, cg);
        let hi_rg = i16x8_shuffle::<4, 12, 5, 13, 6, 14, 7, 15>(cr, cg);
        let out0 = i16x8_shuffle::<0, 1, 8, 2, 3, 9, 4, 5>(lo_rg, cb);
        let t = i16x8_shuffle::<10, 6, 7, 11, 0, 0, 12, 0>(lo_rg, cb);
        let out1 = i16x8_shuffle::<0, 1, 2, 3, 8, 9, 6, 10>(t, hi_rg);
        let out2 = i16x8_shuffle::<3, 13, 4, 5, 14, 6, 7, 15>(hi_rg, cb);
        let d = dst.add(3 * i);
        v128_store(d as *mut v128, out0);
        v128_store(d.add(8) as *mut v128, out1);
        v128_store(d.add(16) as *mut v128, out2);
        i += 8;
    }
    let mut flag = if v128_any_true(bad) { 1 } else { 0 };
    while i < n {
        for c in 0..3 {
            *dst.add(3 * i + c) = code1(*rows[c].add(i), *lo.add(c), *inv.add(c), &mut flag);
        }
        i += 1;
    }
    flag
}

/// Bytes of `n` pixels of interleaved 16-bit codes (RGB RGB …: to_u16_rgb's), in the same
/// order: byte = clamp(trunc(code · k[c] + c0[c]), 0, 255), the multiply and the add each
/// rounded to float32 (as JavaScript's `Math.fround(Math.fround(code * k) + c0)` with k and
/// c0 float32: write-planes.ts gives the same bytes without this), 8 pixels at a time.
#[no_mangle]
pub unsafe extern "C" fn quantize_u16_rgb(src: *const u16, n: u32, k: *const f32, c0: *const f32, out: *mut u8) {
    let n = n as usize;
    // the channel of each lane: 24 codes (8 pixels) in three vectors of 8, two float vectors of 4 each
    let lane = |v: usize, half: usize, j: usize| (8 * v + 4 * half + j) % 3;
    let pat = |t: *const f32, v: usize, half: usize| f32x4(*t.add(lane(v, half, 0)), *t.add(lane(v, half, 1)), *t.add(lane(v, half, 2)), *t.add(lane(v, half, 3)));
    let ks = [[pat(k, 0, 0), pat(k, 0, 1)], [pat(k, 1, 0), pat(k, 1, 1)], [pat(k, 2, 0), pat(k, 2, 1)]];
    let cs = [[pat(c0, 0, 0), pat(c0, 0, 1)], [pat(c0, 1, 0), pat(c0, 1, 1)], [pat(c0, 2, 0), pat(c0, 2, 1)]];
    let words = |x: v128, v: usize| -> v128 {
        let lo = f32x4_add(f32x4_mul(f32x4_convert_u32x4(u32x4_extend_low_u16x8(x)), ks[v][0]), cs[v][0]);
        let hi = f32x4_add(f32x4_mul(f32x4_convert_u32x4(u32x4_extend_high_u16x8(x)), ks[v][1]), cs[v][1]);
        // truncated, then saturated (below 0: 0; past 255: 255 at the byte narrowing)
        i16x8_narrow_i32x4(i32x4_trunc_sat_f32x4(lo), i32x4_trunc_sat_f32x4(hi))
    };
    let mut i = 0usize;
    while i + 8 <= n {
        let s = src.add(3 * i);
        let w0 = words(v128_load(s as *const v128), 0);
        let w1 = words(v128_load(s.add(8) as *const v128), 1);
        let w2 = words(v128_load(s.add(16) as *const v128), 2);
        let o = out.add(3 * i);
        v128_store(o as *mut v128, u8x16_narrow_i16x8(w0, w1));
        v128_store64_lane::<0>(u8x16_narrow_i16x8(w2, w2), o.add(16) as *mut u64);
        i += 8;
    }
    for j in 3 * i..3 * n {
        let c = j % 3;
        let v = *src.add(j) as f32 * *k.add(c) + *c0.add(c);
        *out.add(j) = if !(v >= 0.0) { 0 } else if v >= 255.0 { 255 } else { v as u8 };
    }
}

/// lptm's (lrgb) planes from a separable PTM fit's, on 16-bit codes (core's `lrgbCodes`): `src`
/// holds `t` plane files of `n` pixels, file k at src + 3·n·k, its codes interleaved (term k of
/// R, G, B; value = lo + code · step). Each pixel's luminance terms are the channels' sum, and
/// each channel's albedo (Q·coef)·c ÷ coefᵀ·Q·coef (core/fit.ts lrgbTransform; grey, a third,
/// where the luminance is zero at every light). Written in place as lptm's codes: file 0 the
/// albedo, files 1 … the luminance terms, three a file, code = clamp(round((v − lo′) · inv′),
/// 0, 65535). `params`, f32: lo[3t], step[3t], Q[t·t] (row-major, symmetric), lo′[3 + t],
/// inv′[3 + t]. A pixel's codes are all read before any is written. `n` a multiple of 4 (four
/// pixels a vector; the caller pads: core/jpeg-dct.ts lrgbCodes), any rest left as it is.
#[no_mangle]
pub unsafe extern "C" fn lrgb_codes(src: *mut u16, n: u32, t: u32, params: *const f32) {
    // (lptm's 6 terms: a fit of fewer keeps the others zero)
    if t == 6 {
        let n = n as usize;
        lrgb_codes_simd(src, n, n & !3, params);
    }
}

/// lrgb_codes on pixels 0 … end − 1 (a multiple of 4), four pixels a vector (f32 lanes).
#[inline(never)]
unsafe fn lrgb_codes_simd(src: *mut u16, n: usize, end: usize, params: *const f32) {
    const T: usize = 6;
    let p = |i: usize| f32x4_splat(*params.add(i));
    let mut lo = [f32x4_splat(0.0); 18];
    let mut step = [f32x4_splat(0.0); 18];
    for i in 0..3 * T {
        lo[i] = p(i);
        step[i] = p(3 * T + i);
    }
    let mut qm = [f32x4_splat(0.0); 36];
    for i in 0..T * T {
        qm[i] = p(6 * T + i);
    }
    let at = 6 * T + T * T;
    let mut lo_out = [f32x4_splat(0.0); 9];
    let mut inv_out = [f32x4_splat(0.0); 9];
    for i in 0..3 + T {
        lo_out[i] = p(at + i);
        inv_out[i] = p(at + 3 + T + i);
    }
    let top = f32x4_splat(65535.0);
    let zero = f32x4_splat(0.0);
    let tiny = f32x4_splat(1e-9);
    let third = f32x4_splat(1.0 / 3.0);
    // (rounded to the nearest code by adding 2²³, whose float's low mantissa bits then hold it: exact for 0 … 65535)
    let magic = f32x4_splat(8388608.0);
    let low = i32x4_splat(0xffff);
    let code = |v: v128, q: usize| -> v128 {
        let x = f32x4_min(f32x4_max(f32x4_mul(f32x4_sub(v, lo_out[q]), inv_out[q]), zero), top);
        v128_and(f32x4_add(x, magic), low)
    };
    let mut x = 0usize;
    while x < end {
        let mut c = [[f32x4_splat(0.0); T]; 3];
        let mut coef = [f32x4_splat(0.0); T];
        for k in 0..T {
            let f = src.add(3 * (n * k + x));
            // 12 codes: R0 G0 B0 R1 G1 B1 R2 G2 | B2 R3 G3 B3
            let a = v128_load(f as *const v128);
            let b = v128_load64_zero(f.add(8) as *const u64);
            let r = i8x16_shuffle::<0, 1, 6, 7, 12, 13, 18, 19, 0, 0, 0, 0, 0, 0, 0, 0>(a, b);
            let gg = i8x16_shuffle::<2, 3, 8, 9, 14, 15, 20, 21, 0, 0, 0, 0, 0, 0, 0, 0>(a, b);
            let bb = i8x16_shuffle::<4, 5, 10, 11, 16, 17, 22, 23, 0, 0, 0, 0, 0, 0, 0, 0>(a, b);
            let ch = [r, gg, bb];
            for q in 0..3 {
                let v = f32x4_convert_i32x4(u32x4_extend_low_u16x8(ch[q]));
                c[q][k] = f32x4_add(lo[3 * k + q], f32x4_mul(v, step[3 * k + q]));
            }
            coef[k] = f32x4_add(f32x4_add(c[0][k], c[1][k]), c[2][k]);
        }
        let mut v = [f32x4_splat(0.0); T];
        let mut den = f32x4_splat(0.0);
        for s in 0..T {
            let mut a = f32x4_splat(0.0);
            for r in 0..T {
                a = f32x4_add(a, f32x4_mul(qm[r * T + s], coef[r]));
            }
            v[s] = a;
            den = f32x4_add(den, f32x4_mul(a, coef[s]));
        }
        let lit = f32x4_gt(den, tiny);
        let mut out = [i32x4_splat(0); 9];
        for q in 0..3 {
            let mut num = f32x4_splat(0.0);
            for s in 0..T {
                num = f32x4_add(num, f32x4_mul(v[s], c[q][s]));
            }
            out[q] = code(v128_bitselect(f32x4_div(num, den), third, lit), q);
        }
        for k in 0..T {
            out[3 + k] = code(coef[k], 3 + k);
        }
        for j in 0..3 {
            // the file's three outputs as u16 lanes, interleaved back: R0 G0 B0 R1 G1 B1 R2 G2 | B2 R3 G3 B3
            let rg = u16x8_narrow_i32x4(out[3 * j], out[3 * j + 1]);
            let bz = u16x8_narrow_i32x4(out[3 * j + 2], out[3 * j + 2]);
            let lo8 = i8x16_shuffle::<0, 1, 8, 9, 16, 17, 2, 3, 10, 11, 18, 19, 4, 5, 12, 13>(rg, bz);
            let hi4 = i8x16_shuffle::<20, 21, 6, 7, 14, 15, 22, 23, 0, 0, 0, 0, 0, 0, 0, 0>(rg, bz);
            let f = src.add(3 * (n * j + x));
            v128_store(f as *mut v128, lo8);
            v128_store64_lane::<0>(hi4, f.add(8) as *mut u64);
        }
        x += 4;
    }
}

