//! The batch kernel for the common sizes (n = 12 or 6, m = 0, 1 or 4): the program of
//! [`super::program`] unrolled at compile time, one branch per entry of [Φ Γ] on whether the
//! program keeps it. Each entry's branch sits at its own place in the code and goes the same way
//! every step, so it is always predicted, and the W-lane partial sums stay in registers.
//! The arithmetic is the program kernel's, term for term (same bits).

use super::program::Step;

#[inline(always)]
fn madd<const W: usize>(acc: &mut [f64; W], a: f64, s: &[f64]) {
    let s: &[f64; W] = s[..W].try_into().unwrap();
    for l in 0..W {
        acc[l] += a * s[l];
    }
}

#[inline(always)]
fn splat_add<const W: usize>(acc: &mut [f64; W], q: f64) {
    for l in 0..W {
        acc[l] += q;
    }
}

/// a + b when both are present, else the present one (an absent partial sum is +0.0, and
/// adding it would change nothing: see the program docs).
#[inline(always)]
fn join<const W: usize>(a: &[f64; W], ha: bool, b: &[f64; W], hb: bool) -> [f64; W] {
    if ha && hb {
        let mut o = [0.0; W];
        for l in 0..W {
            o[l] = a[l] + b[l];
        }
        o
    } else if hb {
        *b
    } else {
        *a
    }
}

/// One step y = Φ x + Γ u of W lanes; `coef`, `keep`: the rows of [Φ Γ] (n × (n + m)) and
/// which of their entries the program uses.
#[inline(always)]
pub(super) fn step<const N: usize, const M: usize, const W: usize>(
    coef: &[f64],
    keep: &[bool],
    x: &[f64],
    u: Step,
    y: &mut [f64],
) {
    let width = N + M;
    let (coef, keep, x, y) = (
        &coef[..N * width],
        &keep[..N * width],
        &x[..N * W],
        &mut y[..N * W],
    );
    each!(I in [0 1 2 3 4 5 6 7 8 9 10 11] {
        if I < N {
            let (c, kp) = (&coef[I * width..(I + 1) * width], &keep[I * width..(I + 1) * width]);
            let (mut p0, mut p1, mut p2, mut p3) = ([0.0f64; W], [0.0f64; W], [0.0f64; W], [0.0f64; W]);
            let (mut h0, mut h1, mut h2, mut h3) = (false, false, false, false);
            each!(J in [0 1 2 3 4 5 6 7 8 9 10 11] {
                if J < N && kp[J] {
                    let s = &x[J * W..J * W + W];
                    match J & 3 {
                        0 => { madd(&mut p0, c[J], s); h0 = true; }
                        1 => { madd(&mut p1, c[J], s); h1 = true; }
                        2 => { madd(&mut p2, c[J], s); h2 = true; }
                        _ => { madd(&mut p3, c[J], s); h3 = true; }
                    }
                }
            });
            each!(K in [0 1 2 3] {
                if K < M && kp[N + K] {
                    let a = c[N + K];
                    let acc = match (N + K) & 3 {
                        0 => { &mut p0 }
                        1 => { &mut p1 }
                        2 => { &mut p2 }
                        _ => { &mut p3 }
                    };
                    let used = match u {
                        Step::None => false,
                        Step::Uniform(u) => { splat_add(acc, a * u[K]); true }
                        Step::Lanes(u) => { madd(acc, a, &u[K * W..K * W + W]); true }
                    };
                    match (N + K) & 3 {
                        0 => { h0 |= used; }
                        1 => { h1 |= used; }
                        2 => { h2 |= used; }
                        _ => { h3 |= used; }
                    }
                }
            });
            let left = join(&p0, h0, &p1, h1);
            let right = join(&p2, h2, &p3, h3);
            let o: &mut [f64; W] = (&mut y[I * W..I * W + W]).try_into().unwrap();
            *o = join(&left, h0 || h1, &right, h2 || h3);
        }
    });
}
