//! Lanes: `W` runs side by side, one `f64` each, with element-wise IEEE arithmetic, and
//! [`Flags`], one 0-or-1 integer per run.
//!
//! Every kernel of the crate works on structure-of-arrays blocks of [`LANES`] runs: each state
//! component is a `Lanes<LANES>`. All operations are lane-local and no fused multiply-add is
//! used, so run i gives the same bits alone, inside any batch, at any SIMD width.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// Runs processed together in one SIMD block (8 doubles = one AVX-512 register).
pub const LANES: usize = 8;

/// A vector of `W` doubles, one per run of a block; all arithmetic is element-wise IEEE.
///
/// Aligned to 64 bytes (one cache line, one AVX-512 register for `W = 8`): the kernels keep
/// their stage states on the stack, and aligned slots never split a cache line.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C, align(64))]
pub struct Lanes<const W: usize>(pub [f64; W]);

impl<const W: usize> Lanes<W> {
    /// All lanes equal to `a`.
    #[inline(always)]
    pub fn splat(a: f64) -> Self {
        Lanes([a; W])
    }
}

macro_rules! lane_op {
    ($tr:ident, $f:ident, $op:tt) => {
        impl<const W: usize> $tr for Lanes<W> {
            type Output = Lanes<W>;
            #[inline(always)]
            fn $f(self, o: Lanes<W>) -> Lanes<W> {
                let mut r = self.0;
                for i in 0..W {
                    r[i] = self.0[i] $op o.0[i];
                }
                Lanes(r)
            }
        }
    };
}
lane_op!(Add, add, +);
lane_op!(Sub, sub, -);
lane_op!(Mul, mul, *);
lane_op!(Div, div, /);

impl<const W: usize> Neg for Lanes<W> {
    type Output = Lanes<W>;
    #[inline(always)]
    fn neg(self) -> Lanes<W> {
        let mut r = self.0;
        for v in r.iter_mut() {
            *v = -*v;
        }
        Lanes(r)
    }
}

/// Per-lane flags as 64-bit integers, 0 or 1 (which lanes clipped a rotor force).
///
/// Not `[bool; W]`: built from vector compares, bytes cost a dozen instructions per flag on
/// AVX-512F (LLVM moved each bit out of the mask register on its own, after merging the masks
/// of two rotors into one); 64-bit lanes cost one compare and one mask OR per rotor and one
/// move at the end.
pub type Flags<const W: usize> = [u64; W];

/// The run of lane `i` of the block whose lane 0 is run `first` and `lanes` of whose lanes fly:
/// padding lanes repeat the last run.
#[inline(always)]
pub fn lane_run(first: usize, lanes: usize, i: usize) -> usize {
    first + i.min(lanes - 1)
}

/// The rows of the block's runs from a row-major table of rows of `N` values (`per_run`), or the
/// same row (the table's first) in every lane.
#[inline(always)]
pub fn gather<const W: usize, const N: usize>(
    table: &[f64],
    per_run: bool,
    first: usize,
    lanes: usize,
) -> [Lanes<W>; N] {
    std::array::from_fn(|j| {
        Lanes(std::array::from_fn(|i| {
            let r = if per_run {
                lane_run(first, lanes, i)
            } else {
                0
            };
            table[r * N + j]
        }))
    })
}
