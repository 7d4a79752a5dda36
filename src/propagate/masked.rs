//! The batch kernel for the common sizes (n = 12 or 6, m = 0, 1 or 4): the program of
//! [`super::program`] unrolled at compile time, one branch per entry of [Φ Γ] on whether the
//! program keeps it. Each entry's branch sits at its own place in the code and goes the same way
//! every step, so it is always predicted, and the W-lane partial sums stay in registers.
//! The arithmetic is the program kernel's, term for term (same bits).
//!
//! Which entries are kept is read from the program ([`Read`]), or, for the structures of the
//! paper's models, fixed at compile time ([`Fixed`]): the branches then fold away, where read
//! at run time they are a compare and a jump per entry of [Φ Γ] per step (192 for n = 12 and
//! m = 4 against 38 products). A fixed pattern is used only when it equals the program's, so
//! both kinds run the same terms in the same order.

use super::program::Step;

/// Which entries of [Φ Γ] (n × w, row-major) the kernel uses.
pub(super) trait Keep: Copy {
    /// Whether entry (i, j) is used.
    fn at(self, i: usize, j: usize, w: usize) -> bool;
    /// The first `len` entries (so that the compiler knows the length of what it reads).
    fn first(self, len: usize) -> Self;
}

/// The program's `keep`, read at run time.
#[derive(Clone, Copy)]
pub(super) struct Read<'a>(pub &'a [bool]);

impl Keep for Read<'_> {
    #[inline(always)]
    fn at(self, i: usize, j: usize, w: usize) -> bool {
        self.0[i * w + j]
    }
    #[inline(always)]
    fn first(self, len: usize) -> Self {
        Read(&self.0[..len])
    }
}

/// Every entry of Φ (n = N) used, as in a dense closed loop or the full program; Γ's read at
/// run time.
#[derive(Clone, Copy)]
pub(super) struct DensePhi<'a, const N: usize>(pub &'a [bool]);

impl<const N: usize> Keep for DensePhi<'_, N> {
    #[inline(always)]
    fn at(self, i: usize, j: usize, w: usize) -> bool {
        j < N || self.0[i * w + j]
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
    fn at(self, i: usize, j: usize, _w: usize) -> bool {
        (PATTERNS[P].rows[i] >> j) & 1 == 1
    }
    #[inline(always)]
    fn first(self, _len: usize) -> Self {
        self
    }
}

/// A structure of [Φ Γ]: bit j of row i is entry (i, j), the columns of Γ after those of Φ.
pub(super) struct Pattern {
    pub n: usize,
    pub m: usize,
    rows: [u16; 12],
}

/// The 6DOF model with wrench inputs, discretized by ZOH or Tustin (every preset).
pub(super) const SIX_DOF_WRENCH: usize = 0;
/// The 6DOF model with rotor-force inputs, discretized by ZOH or Tustin.
pub(super) const SIX_DOF_ROTOR: usize = 1;
/// The 6DOF model's Φ alone (no inputs).
pub(super) const SIX_DOF_FREE: usize = 2;
/// The 3DOF model, discretized by ZOH or Tustin.
pub(super) const THREE_DOF: usize = 3;

const SIX_DOF_PHI: [u16; 12] = [
    0x489, 0x252, 0x024, 0x488, 0x250, 0x020, 0x240, 0x480, 0x900, 0x200, 0x400, 0x800,
];

const fn with_gamma(phi: [u16; 12], gamma: [u16; 12]) -> [u16; 12] {
    let mut rows = phi;
    let mut i = 0;
    while i < 12 {
        rows[i] |= gamma[i] << 12;
        i += 1;
    }
    rows
}

pub(super) const PATTERNS: [Pattern; 4] = [
    Pattern {
        n: 12,
        m: 4,
        rows: with_gamma(SIX_DOF_PHI, [4, 2, 1, 4, 2, 1, 2, 4, 8, 2, 4, 8]),
    },
    Pattern {
        n: 12,
        m: 4,
        rows: with_gamma(SIX_DOF_PHI, [5, 10, 15, 5, 10, 15, 10, 5, 15, 10, 5, 15]),
    },
    Pattern {
        n: 12,
        m: 0,
        rows: SIX_DOF_PHI,
    },
    Pattern {
        n: 6,
        m: 4,
        rows: [0x289, 0x152, 0x3e4, 0x288, 0x150, 0x3e0, 0, 0, 0, 0, 0, 0],
    },
];

/// Pattern `p`'s rows ORed in groups of `G` (for the one-run kernel): bit 16 g + j is set
/// when column j has an entry in some row of group g.
pub(super) const fn group_mask(p: usize, g: usize) -> u64 {
    let (rows, mut mask, mut i) = (&PATTERNS[p].rows, 0u64, 0);
    while i < 12 {
        mask |= (rows[i] as u64) << (16 * (i / g));
        i += 1;
    }
    mask
}

/// Whether `keep` (n × (n + m)) uses every entry of Φ.
pub(super) fn dense_phi(n: usize, m: usize, keep: &[bool]) -> bool {
    (0..n).all(|i| keep[i * (n + m)..i * (n + m) + n].iter().all(|&k| k))
}

/// The pattern equal to `keep` (n × (n + m)), if any.
pub(super) fn pattern(n: usize, m: usize, keep: &[bool]) -> Option<usize> {
    let w = n + m;
    PATTERNS.iter().position(|p| {
        p.n == n
            && p.m == m
            && (0..n).all(|i| (0..w).all(|j| keep[i * w + j] == ((p.rows[i] >> j) & 1 == 1)))
    })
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
                if J < N && keep.at(I, J, width) {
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
                if K < M && keep.at(I, N + K, width) {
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
