//! The batch kernel for the common sizes (n = 12 or 6, m = 0, 1 or 4): the program of
//! [`super::program`] unrolled at compile time, the W-lane partial sums in registers. The
//! arithmetic is the program kernel's, term for term (same bits).
//!
//! Which entries of [Φ Γ] it uses is a [`Keep`]: read from the program every step ([`Read`]:
//! a compare and a branch per entry, 192 for n = 12 and m = 4 against the 38 products of the
//! f450 ZOH model), fixed at compile time for the paper's models ([`Fixed`], a pattern of
//! [`super::patterns`]: the branches fold away), or every entry of Φ with Γ's read
//! ([`DensePhi`], for dense closed loops). A fixed pattern is used only when it equals the
//! program's, so every kind runs the same terms in the same order.

use super::patterns::PATTERNS;
use super::program::Step;

/// Which entries of [Φ Γ] (n × w, row-major) the kernel uses.
pub(super) trait Keep: Copy {
    /// Whether entry (i, j) is used.
    fn at(self, i: usize, j: usize, n: usize, w: usize) -> bool;
    /// The first `len` entries (so that the compiler knows the length of what it reads).
    fn first(self, len: usize) -> Self;
}

/// The program's `keep`, read at run time.
#[derive(Clone, Copy)]
pub(super) struct Read<'a>(pub &'a [bool]);

impl Keep for Read<'_> {
    #[inline(always)]
    fn at(self, i: usize, j: usize, _n: usize, w: usize) -> bool {
        self.0[i * w + j]
    }
    #[inline(always)]
    fn first(self, len: usize) -> Self {
        Read(&self.0[..len])
    }
}

/// Every entry of Φ used, as in a dense closed loop or the full program; Γ's read at run
/// time.
#[derive(Clone, Copy)]
pub(super) struct DensePhi<'a>(pub &'a [bool]);

impl Keep for DensePhi<'_> {
    #[inline(always)]
    fn at(self, i: usize, j: usize, n: usize, w: usize) -> bool {
        j < n || self.0[i * w + j]
    }
    #[inline(always)]
    fn first(self, len: usize) -> Self {
        DensePhi(&self.0[..len])
    }
}

/// Pattern `P` of [`PATTERNS`], known at compile time.
#[derive(Clone, Copy)]
pub(super) struct Fixed<const P: usize>;

impl<const P: usize> Keep for Fixed<P> {
    #[inline(always)]
    fn at(self, i: usize, j: usize, _n: usize, _w: usize) -> bool {
        PATTERNS[P].has(i, j)
    }
    #[inline(always)]
    fn first(self, _len: usize) -> Self {
        self
    }
}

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
pub(super) fn step<const N: usize, const M: usize, const W: usize, K: Keep>(
    coef: &[f64],
    keep: K,
    x: &[f64],
    u: Step,
    y: &mut [f64],
) {
    let width = N + M;
    let (coef, keep, x, y) = (
        &coef[..N * width],
        keep.first(N * width),
        &x[..N * W],
        &mut y[..N * W],
    );
    each!(I in [0 1 2 3 4 5 6 7 8 9 10 11] {
        if I < N {
            let c = &coef[I * width..(I + 1) * width];
            let (mut p0, mut p1, mut p2, mut p3) = ([0.0f64; W], [0.0f64; W], [0.0f64; W], [0.0f64; W]);
            let (mut h0, mut h1, mut h2, mut h3) = (false, false, false, false);
            each!(J in [0 1 2 3 4 5 6 7 8 9 10 11] {
                if J < N && keep.at(I, J, N, width) {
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
                if K < M && keep.at(I, N + K, N, width) {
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
