//! Per-step statistics of a set of runs (count, mean, M2, min, max), merged by Chan et al.'s
//! pairwise update in a fixed order, so that they are bit-identical for any thread count and
//! any chunking.

use super::estimation::EstStats;
use crate::alloc::alloc_f64;
use crate::error::{Error, Result};
use crate::kernel::plant::State;
use crate::kernel::LANES;
use crate::validate::checked_len;

/// Per-step statistics of a set of runs: count, mean, M2 (sum of squared deviations), min, max.
#[derive(Debug, Clone, PartialEq)]
pub struct Stats {
    /// Steps + 1.
    pub len: usize,
    /// Active runs per step, (T+1).
    pub count: Vec<u64>,
    /// Mean, (T+1) × 12.
    pub mean: Vec<f64>,
    /// Sum of squared deviations, (T+1) × 12.
    pub m2: Vec<f64>,
    /// Minimum, (T+1) × 12 (+inf where count = 0).
    pub min: Vec<f64>,
    /// Maximum, (T+1) × 12 (−inf where count = 0).
    pub max: Vec<f64>,
    /// With an estimator: the estimation statistics of the same runs (merged with them).
    pub est: Option<Box<EstStats>>,
    /// Chan's weights of the last full group pushed.
    pub memo: WeightMemo,
}

/// Chan's weights of the last full group pushed, by the count before it: a group's steps
/// usually all have the same count, so the division is made once per group, not per step. A
/// memo, not part of the statistics' value: two memos are always equal.
#[derive(Debug, Clone, Copy, Default)]
pub struct WeightMemo(Option<(u64, Option<(f64, f64)>)>);

impl PartialEq for WeightMemo {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl Stats {
    /// Empty statistics for `len` = T+1 steps.
    pub fn new(len: usize) -> Result<Self> {
        let n = checked_len("statistics", &[len, 12])?;
        let mut min = alloc_f64("statistics", &[n])?;
        let mut max = alloc_f64("statistics", &[n])?;
        min.fill(f64::INFINITY);
        max.fill(f64::NEG_INFINITY);
        Ok(Stats {
            len,
            count: vec![0; len],
            mean: alloc_f64("statistics", &[n])?,
            m2: alloc_f64("statistics", &[n])?,
            min,
            max,
            est: None,
            memo: WeightMemo::default(),
        })
    }

    /// Back to empty (no allocation).
    pub fn reset(&mut self) {
        self.count.fill(0);
        self.mean.fill(0.0);
        self.m2.fill(0.0);
        self.min.fill(f64::INFINITY);
        self.max.fill(f64::NEG_INFINITY);
        if let Some(e) = &mut self.est {
            e.reset();
        }
    }

    /// Add the active lanes of a group of runs at step k: the group's own mean and squared
    /// deviations (lanes in order), then one Chan update.
    ///
    /// This is a call of its own (compiled for the CPU's vector width), not code inlined into
    /// the flight kernel: inlined, it made the kernel's register allocation worse and the whole
    /// Monte Carlo run 4–5% slower.
    #[inline]
    pub fn push_group(&mut self, k: usize, x: &State<LANES>, active: &[bool; LANES], lanes: usize) {
        #[cfg(target_arch = "x86_64")]
        match crate::simd::simd_level() {
            // SAFETY: simd_level() checked that the CPU has AVX-512F.
            crate::simd::Simd::Avx512 => return unsafe { self.push_avx512(k, x, active, lanes) },
            // SAFETY: simd_level() checked that the CPU has AVX2.
            crate::simd::Simd::Avx2 => return unsafe { self.push_avx2(k, x, active, lanes) },
            crate::simd::Simd::Base => {}
        }
        self.push(k, x, active, lanes)
    }

    /// [`Stats::push_group`] compiled with AVX-512F.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    #[inline(never)]
    unsafe fn push_avx512(
        &mut self,
        k: usize,
        x: &State<LANES>,
        active: &[bool; LANES],
        lanes: usize,
    ) {
        // All eight flags at once (a bool is one byte, 0 or 1).
        const ALL: u64 = u64::from_ne_bytes([1; LANES]);
        if u64::from_ne_bytes(active.map(u8::from)) == ALL {
            // A full group (the usual case): the whole update in registers.
            let prior = self.count[k];
            let w = match self.memo.0 {
                Some((p, w)) if p == prior => w,
                _ => {
                    let w = ChanWeights::new(prior, LANES as u64).w;
                    self.memo.0 = Some((prior, w));
                    w
                }
            };
            let o = k * 12;
            let rows = super::stats_avx512::RowRefs {
                mean: row(&mut self.mean, o),
                m2: row(&mut self.m2, o),
                min: row(&mut self.min, o),
                max: row(&mut self.max, o),
            };
            // SAFETY: the caller checked that the CPU has AVX-512F.
            unsafe { super::stats_avx512::push_full(x, w, rows) };
            self.count[k] = prior + LANES as u64;
            return;
        }
        self.push(k, x, active, lanes)
    }

    /// [`Stats::push_group`] compiled with AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[inline(never)]
    unsafe fn push_avx2(
        &mut self,
        k: usize,
        x: &State<LANES>,
        active: &[bool; LANES],
        lanes: usize,
    ) {
        self.push(k, x, active, lanes)
    }

    /// The body of [`Stats::push_group`].
    #[inline(always)]
    fn push(&mut self, k: usize, x: &State<LANES>, active: &[bool; LANES], lanes: usize) {
        // Only the first `lanes` lanes ever fly (the padding lanes of a block are never active),
        // so the mask alone says which rows count; the loops below then have a fixed length and
        // select instead of branching (the same values are added, in the same order).
        debug_assert!(active[lanes..].iter().all(|&a| !a));
        let na = active.iter().filter(|&&a| a).count();
        if na == 0 {
            return;
        }
        let nb = na as f64;
        // Lane-major copy, so that the twelve states go together in vectors; the active lanes
        // are added one after the other, in lane order.
        let t = super::transpose::rows(x);
        // A full group (the usual case) needs no selects; dividing by 8 is multiplying by 1/8.
        let (mean, m2, lo, hi) = if na == LANES {
            group_moments(&t, &[true; LANES], LANES as f64)
        } else {
            group_moments(&t, active, nb)
        };
        let o = k * 12;
        let prior = self.count[k];
        let w = ChanWeights::new(prior, na as u64);
        merge_row(
            &w,
            row(&mut self.mean, o),
            row(&mut self.m2, o),
            row(&mut self.min, o),
            row(&mut self.max, o),
            &mean,
            &m2,
            &lo,
            &hi,
        );
        self.count[k] = prior + na as u64;
    }

    /// Fold `b` (the statistics of later runs) into `self` (Chan et al.).
    pub fn merge(&mut self, b: &Stats) -> Result<()> {
        if b.len != self.len {
            return Err(Error::value(
                "stats",
                format!(
                    "cannot merge statistics of {} and {} steps",
                    self.len, b.len
                ),
            ));
        }
        if let Some(be) = &b.est {
            if self.est.is_none() {
                self.est = Some(Box::new(EstStats::new(self.len)?));
            }
            if let Some(e) = &mut self.est {
                e.merge(be)?;
            }
        }
        // The weights depend on the two counts only, which rarely change from one step to the
        // next: they are computed again only when they do (the same values).
        let mut weights: Option<((u64, u64), ChanWeights)> = None;
        for k in 0..self.len {
            let (na, nb) = (self.count[k], b.count[k]);
            if nb == 0 {
                continue;
            }
            let w = match weights {
                Some((c, w)) if c == (na, nb) => w,
                _ => {
                    let w = ChanWeights::new(na, nb);
                    weights = Some(((na, nb), w));
                    w
                }
            };
            let o = k * 12;
            merge_row(
                &w,
                row(&mut self.mean, o),
                row(&mut self.m2, o),
                row(&mut self.min, o),
                row(&mut self.max, o),
                row_of(&b.mean, o),
                row_of(&b.m2, o),
                row_of(&b.min, o),
                row_of(&b.max, o),
            );
            self.count[k] = na + nb;
        }
        Ok(())
    }
}

/// Step row `o / 12` of a (T+1) × 12 array.
#[inline(always)]
fn row(v: &mut [f64], o: usize) -> &mut [f64; 12] {
    (&mut v[o..o + 12]).try_into().expect("a row of 12")
}

/// The same row, to read.
#[inline(always)]
fn row_of(v: &[f64], o: usize) -> &[f64; 12] {
    (&v[o..o + 12]).try_into().expect("a row of 12")
}

/// Mean, M2, minimum and maximum of the active rows of a group (rows in order). Minimum and
/// maximum keep the earlier value on a tie, by comparison (a NaN never enters: it compares
/// false). Inlined with a constant all-true mask, the selects vanish; the values and their order
/// are the same.
#[allow(clippy::type_complexity)]
#[inline(always)]
fn group_moments(
    t: &super::transpose::Rows,
    active: &[bool; LANES],
    nb: f64,
) -> ([f64; 12], [f64; 12], [f64; 12], [f64; 12]) {
    // Twelve states (the rows' padding is not read).
    let mut sum = [0.0f64; 12];
    let mut lo = [f64::INFINITY; 12];
    let mut hi = [f64::NEG_INFINITY; 12];
    for (row, &on) in t.iter().zip(active) {
        for j in 0..12 {
            let v = row[j];
            sum[j] = if on { sum[j] + v } else { sum[j] };
            lo[j] = if on && v < lo[j] { v } else { lo[j] };
            hi[j] = if on && v > hi[j] { v } else { hi[j] };
        }
    }
    let mut mean = [0.0f64; 12];
    for j in 0..12 {
        mean[j] = sum[j] / nb;
    }
    let mut m2 = [0.0f64; 12];
    for (row, &on) in t.iter().zip(active) {
        for j in 0..12 {
            let d = row[j] - mean[j];
            m2[j] = if on { m2[j] + d * d } else { m2[j] };
        }
    }
    (mean, m2, lo, hi)
}

/// One step's row of the running statistics updated with a group's (Chan et al.); the rows are
/// separate arguments so that the compiler knows they do not overlap and vectorizes the update.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn merge_row(
    w: &ChanWeights,
    mean: &mut [f64; 12],
    m2: &mut [f64; 12],
    min: &mut [f64; 12],
    max: &mut [f64; 12],
    g_mean: &[f64; 12],
    g_m2: &[f64; 12],
    g_lo: &[f64; 12],
    g_hi: &[f64; 12],
) {
    for j in 0..12 {
        let (m, q) = w.apply(mean[j], m2[j], g_mean[j], g_m2[j]);
        mean[j] = m;
        m2[j] = q;
        min[j] = min[j].min(g_lo[j]);
        max[j] = max[j].max(g_hi[j]);
    }
}

/// Chan et al.: mean and M2 of the union of a set of `na` values and a later one of `nb`; the
/// weights depend on the counts only, so they are computed once for all twelve states.
#[derive(Clone, Copy)]
struct ChanWeights {
    /// None when the first set is empty (the union is the second set).
    w: Option<(f64, f64)>,
}

impl ChanWeights {
    #[inline(always)]
    fn new(na: u64, nb: u64) -> Self {
        if na == 0 {
            return ChanWeights { w: None };
        }
        let n = (na + nb) as f64;
        let (fa, fb) = (na as f64, nb as f64);
        ChanWeights {
            w: Some((fb / n, fa * fb / n)),
        }
    }

    /// (mean, M2) of the union from (mean_a, m2_a) and (mean_b, m2_b).
    #[inline(always)]
    fn apply(&self, mean_a: f64, m2_a: f64, mean_b: f64, m2_b: f64) -> (f64, f64) {
        match self.w {
            None => (mean_b, m2_b),
            Some((wb, wab)) => {
                let d = mean_b - mean_a;
                (mean_a + d * wb, m2_a + m2_b + d * d * wab)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::Lanes;

    /// A state whose values repeat and include ±0, so that ties and signed zeros are exercised.
    fn state(seed: &mut u64) -> State<LANES> {
        let pool = [0.0, -0.0, 1.5, -1.5, 3.0e-3, -7.25, 1e-300, -2.0e5];
        std::array::from_fn(|_| {
            Lanes(std::array::from_fn(|_| {
                *seed ^= *seed << 13;
                *seed ^= *seed >> 7;
                *seed ^= *seed << 17;
                let v = pool[(*seed % 8) as usize];
                if seed.is_multiple_of(97) {
                    // now and then an infinity (a NaN mean and M2 follow: one NaN pattern)
                    if seed.is_multiple_of(2) {
                        f64::INFINITY
                    } else {
                        f64::NEG_INFINITY
                    }
                } else if seed.is_multiple_of(3) {
                    v * (1.0 + (*seed >> 40) as f64 * 1e-6)
                } else {
                    v
                }
            }))
        })
    }

    fn bits(s: &Stats) -> Vec<u64> {
        [&s.mean, &s.m2, &s.min, &s.max]
            .iter()
            .flat_map(|v| v.iter().map(|x| x.to_bits()))
            .chain(s.count.iter().copied())
            .collect()
    }

    /// 40 groups of `steps` pushes from the same pseudo-random states, mostly full groups and
    /// now and then a partial one (the general body), each pushed by `push`.
    fn pushed(
        steps: usize,
        mut push: impl FnMut(&mut Stats, usize, &State<LANES>, &[bool; LANES], usize),
    ) -> Stats {
        let mut seed = 0x9E37_79B9_7F4A_7C15u64;
        let mut s = Stats::new(steps).unwrap();
        let full = [true; LANES];
        let mut part = [false; LANES];
        part[..5].iter_mut().for_each(|a| *a = true);
        for g in 0..40 {
            for k in 0..steps {
                let x = state(&mut seed);
                let (active, lanes) = if (g + k) % 7 == 3 {
                    (&part, 5)
                } else {
                    (&full, 8)
                };
                push(&mut s, k, &x, active, lanes);
            }
        }
        s
    }

    /// Full groups go through the AVX-512 routine only on a CPU with AVX-512F; elsewhere this
    /// compares the dispatched body (AVX2 or portable) with the portable one.
    #[test]
    fn every_simd_level_pushes_the_same_bits() {
        let steps = 4;
        let want = pushed(steps, |s, k, x, a, l| s.push(k, x, a, l));
        let got = pushed(steps, |s, k, x, a, l| s.push_group(k, x, a, l));
        assert_eq!(bits(&got), bits(&want));
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked above).
            let fast = pushed(steps, |s, k, x, a, l| unsafe { s.push_avx512(k, x, a, l) });
            assert_eq!(bits(&fast), bits(&want));
        }
    }

    /// A row holding +0 (or −0) as its minimum and maximum, then a group whose minimum and
    /// maximum are the other zero: every level keeps the same one.
    #[test]
    fn signed_zero_ties_are_broken_alike() {
        let full = [true; LANES];
        for (first, second) in [(0.0f64, -0.0f64), (-0.0, 0.0)] {
            let group = |v: f64| -> State<LANES> { [Lanes::splat(v); 12] };
            let mut want = Stats::new(1).unwrap();
            want.push(0, &group(first), &full, LANES);
            want.push(0, &group(second), &full, LANES);
            let mut got = Stats::new(1).unwrap();
            got.push_group(0, &group(first), &full, LANES);
            got.push_group(0, &group(second), &full, LANES);
            assert_eq!(bits(&got), bits(&want));
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx512f") {
                let mut fast = Stats::new(1).unwrap();
                // SAFETY: the CPU has AVX-512F (checked above).
                unsafe {
                    fast.push_avx512(0, &group(first), &full, LANES);
                    fast.push_avx512(0, &group(second), &full, LANES);
                }
                assert_eq!(bits(&fast), bits(&want));
            }
        }
    }
}
