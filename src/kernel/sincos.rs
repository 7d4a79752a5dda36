//! sin and cos for the kernels: branch-free, vectorizable, ≤ 1 ulp, the same bits at any width.
//!
//! An fdlibm/musl-style implementation: Cody–Waite reduction by π/2 with a 119-bit π/2 and an
//! exact two-sum (valid for |x| ≤ 2¹⁹), followed by the musl `__sin`/`__cos` kernels with the
//! reduction tail. Arguments beyond 2¹⁹ rad (or non-finite) fall back lane by lane to
//! `f64::sin`/`cos`. When every lane is below π/4 in magnitude (the common case in flight) the
//! reduction is skipped: there it is the identity (n = 0, tail 0), so the bits are the same.

use super::lanes::Lanes;

/// Largest |argument| handled by the polynomial [`sincos`]; beyond it `f64::sin`/`cos` are used.
pub const SINCOS_MAX: f64 = 524288.0; // 2^19

/// Below this |x| (< π/4, and x · 2/π < 1/2) the reduction by π/2 is the identity.
const SMALL_ANGLE: f64 = 0.785;
const TOINT: f64 = 1.5 / f64::EPSILON; // 1.5 · 2^52: adding and subtracting rounds to an integer
const INVPIO2: f64 = f64::from_bits(0x3FE4_5F30_6DC9_C883); // 2/π
const PIO2_1: f64 = f64::from_bits(0x3FF9_21FB_5440_0000); // first 33 bits of π/2
const PIO2_2: f64 = f64::from_bits(0x3DD0_B461_1A60_0000); // next 33 bits
const PIO2_2T: f64 = f64::from_bits(0x3BA3_198A_2E03_7073); // π/2 − PIO2_1 − PIO2_2
const S1: f64 = f64::from_bits(0xBFC5_5555_5555_5549);
const S2: f64 = f64::from_bits(0x3F81_1111_1110_F8A6);
const S3: f64 = f64::from_bits(0xBF2A_01A0_19C1_61D5);
const S4: f64 = f64::from_bits(0x3EC7_1DE3_57B1_FE7D);
const S5: f64 = f64::from_bits(0xBE5A_E5E6_8A2B_9CEB);
const S6: f64 = f64::from_bits(0x3DE5_D93A_5ACF_D57C);
const C1: f64 = f64::from_bits(0x3FA5_5555_5555_554C);
const C2: f64 = f64::from_bits(0xBF56_C16C_16C1_5177);
const C3: f64 = f64::from_bits(0x3EFA_01A0_19CB_1590);
const C4: f64 = f64::from_bits(0xBE92_7E4F_809C_52AD);
const C5: f64 = f64::from_bits(0x3E21_EE9E_BDB4_B1C4);
const C6: f64 = f64::from_bits(0xBDA8_FAE9_BE88_38D4);

/// musl `__sin(y0, y1, 1)` and `__cos(y0, y1)`: sin and cos of `y0 + y1`, |y0 + y1| ≤ π/4.
#[inline(always)]
fn sincos_kernel(y0: f64, y1: f64) -> (f64, f64) {
    let z = y0 * y0;
    let zz = z * z;
    let rs = S2 + z * (S3 + z * S4) + z * zz * (S5 + z * S6);
    let v = z * y0;
    let sn = y0 - ((z * (0.5 * y1 - v * rs) - y1) - v * S1);
    let rc = z * (C1 + z * (C2 + z * C3)) + zz * zz * (C4 + z * (C5 + z * C6));
    let hz = 0.5 * z;
    let wc = 1.0 - hz;
    let cs = wc + (((1.0 - wc) - hz) + (z * rc - y0 * y1));
    (sn, cs)
}

/// [`sincos_kernel`]`(y0, +0)` for the small-angle path (0 ≤ |y0| ≤ [`SMALL_ANGLE`],
/// y0 ≠ −0), with the terms that the zero tail makes exact left out; the same bits:
/// * sin: `y0 − ((z·(0.5·0 − v·rs) − 0) − v·S1)` is `y0 + (z·(v·rs) + v·S1)`: negating a
///   product or a sum commutes with rounding, and where a zero's sign differs it is added to a
///   non-zero y0 (for y0 = +0 both are +0);
/// * cos: `z·rc − y0·0` is `z·rc`: y0·0 is ±0 and z·rc is never −0 (z ≥ 0, and rc ≥ +0 below π/4:
///   positive, or +0 where z·C1 underflows).
#[inline(always)]
fn sincos_small(y0: f64) -> (f64, f64) {
    let z = y0 * y0;
    let zz = z * z;
    let rs = S2 + z * (S3 + z * S4) + z * zz * (S5 + z * S6);
    let v = z * y0;
    let sn = y0 + (z * (v * rs) + v * S1);
    let rc = z * (C1 + z * (C2 + z * C3)) + zz * zz * (C4 + z * (C5 + z * C6));
    let hz = 0.5 * z;
    let wc = 1.0 - hz;
    let cs = wc + (((1.0 - wc) - hz) + z * rc);
    (sn, cs)
}

/// Branch-free polynomial sin and cos, valid for |x| ≤ [`SINCOS_MAX`].
#[inline(always)]
fn sincos_poly(x: f64) -> (f64, f64) {
    // n = round(x · 2/π), quadrant = n mod 4 from the low bits of the biased sum.
    let t = x * INVPIO2 + TOINT;
    let n = t - TOINT;
    let quad = t.to_bits() & 3;
    // x − n π/2 as a double-double (y0, y1): n·PIO2_1 and n·PIO2_2 are exact for |n| < 2^20.
    let r = x - n * PIO2_1;
    let w = n * PIO2_2;
    let s = r - w;
    let bb = s - r;
    let err = (r - (s - bb)) + (-w - bb); // exact: s + err = r − w
    let lo = err - n * PIO2_2T;
    let y0 = s + lo;
    let y1 = lo - (y0 - s);
    let (sn, cs) = sincos_kernel(y0, y1);
    // Quadrant: (sin, cos) = (s, c), (c, −s), (−s, −c), (−c, s).
    let swap = quad & 1 != 0;
    let a = if swap { cs } else { sn };
    let b = if swap { sn } else { cs };
    let sin = f64::from_bits(a.to_bits() ^ ((quad & 2) << 62));
    let cos = f64::from_bits(b.to_bits() ^ (((quad + 1) & 2) << 62));
    (sin, cos)
}

/// sin and cos of every lane (≤ 1 ulp; see the module documentation).
#[inline(always)]
pub fn sincos_lanes<const W: usize>(x: Lanes<W>) -> (Lanes<W>, Lanes<W>) {
    let mut s = [0.0; W];
    let mut c = [0.0; W];
    let mut small = true;
    for i in 0..W {
        small &= x.0[i].abs() <= SMALL_ANGLE;
    }
    if small {
        // For |x| ≤ SMALL_ANGLE the reduction gives n = 0, y0 = x + 0 and y1 = +0 exactly, so
        // skipping it (and the terms of y1) yields the same bits.
        for i in 0..W {
            let (si, ci) = sincos_small(x.0[i] + 0.0);
            s[i] = si;
            c[i] = ci;
        }
        return (Lanes(s), Lanes(c));
    }
    let mut big = false;
    for i in 0..W {
        let (si, ci) = sincos_poly(x.0[i]);
        s[i] = si;
        c[i] = ci;
        big |= !(x.0[i].abs() <= SINCOS_MAX);
    }
    if big {
        for i in 0..W {
            if !(x.0[i].abs() <= SINCOS_MAX) {
                s[i] = x.0[i].sin();
                c[i] = x.0[i].cos();
            }
        }
    }
    (Lanes(s), Lanes(c))
}

/// sin and cos of one angle, exactly as the model kernels compute them (≤ 1 ulp).
pub fn sincos(x: f64) -> (f64, f64) {
    let (s, c) = sincos_lanes(Lanes([x]));
    (s.0[0], c.0[0])
}

#[cfg(test)]
#[path = "sincos_tests.rs"]
mod tests;
