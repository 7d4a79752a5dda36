//! Estimation statistics of a study with an estimator: per step, across the runs still flying,
//! the mean, std, min and max of the estimation error e = x − x̂ (a [`Stats`]) and the average
//! NEES eᵀ P⁻¹ e; per run, the RMS of e over the steps it flew. They are gathered and merged
//! in the same fixed order as the state statistics, so they are bit-identical for any thread
//! count and chunking.

use super::stats::Stats;
use crate::error::{Error, Result};
use crate::kernel::estimator::Estimator;
use crate::kernel::plant::State;
use crate::kernel::{Lanes, LANES};

/// Per-step estimation statistics of a set of runs.
#[derive(Debug, Clone, PartialEq)]
pub struct EstStats {
    /// Statistics of x − x̂, (T+1) × 12.
    pub err: Stats,
    /// Runs in the NEES average per step, (T+1).
    pub nees_count: Vec<u64>,
    /// Average NEES per step, (T+1) (0 where no run flies or the filter has no covariance).
    pub nees_mean: Vec<f64>,
}

impl EstStats {
    /// Empty statistics for `len` = T+1 steps.
    pub fn new(len: usize) -> Result<Self> {
        Ok(EstStats {
            err: Stats::new(len)?,
            nees_count: vec![0; len],
            nees_mean: crate::alloc::alloc_f64("statistics", &[len])?,
        })
    }

    /// Back to empty.
    pub fn reset(&mut self) {
        self.err.reset();
        self.nees_count.fill(0);
        self.nees_mean.fill(0.0);
    }

    /// Add a group's errors `e` and NEES at step k (active lanes in lane order, then one
    /// Chan update of the mean).
    #[inline(always)]
    pub fn push_group(
        &mut self,
        k: usize,
        e: &State<LANES>,
        nees: &Lanes<LANES>,
        active: &[bool; LANES],
        lanes: usize,
    ) {
        self.err.push_group(k, e, active, lanes);
        let mut n = 0u64;
        let mut s = 0.0;
        for i in 0..lanes {
            if active[i] {
                n += 1;
                s += nees.0[i];
            }
        }
        if n > 0 {
            merge_mean(
                &mut self.nees_count[k],
                &mut self.nees_mean[k],
                n,
                s / n as f64,
            );
        }
    }

    /// Fold `b` (later runs) into `self`.
    pub fn merge(&mut self, b: &EstStats) -> Result<()> {
        if b.nees_count.len() != self.nees_count.len() {
            return Err(Error::value(
                "stats",
                "cannot merge estimation statistics of different lengths",
            ));
        }
        self.err.merge(&b.err)?;
        for k in 0..self.nees_count.len() {
            if b.nees_count[k] > 0 {
                merge_mean(
                    &mut self.nees_count[k],
                    &mut self.nees_mean[k],
                    b.nees_count[k],
                    b.nees_mean[k],
                );
            }
        }
        Ok(())
    }
}

#[inline(always)]
fn merge_mean(count: &mut u64, mean: &mut f64, nb: u64, mean_b: f64) {
    if *count == 0 {
        *mean = mean_b;
    } else {
        let n = (*count + nb) as f64;
        *mean += (mean_b - *mean) * (nb as f64 / n);
    }
    *count += nb;
}

/// What a block's observer gathers of the estimate: the statistics, the runs' squared errors,
/// and the kept runs' estimates.
pub struct EstGather<'a> {
    /// The filter (its covariance gives the NEES).
    pub est: &'a Estimator,
    /// Where the statistics go.
    pub stats: &'a mut EstStats,
    /// The last state seen, and which lanes were flying then.
    pub x: State<LANES>,
    /// Lanes active at the last state.
    pub active: [bool; LANES],
    /// Per lane and state: sum of squared errors over the steps flown.
    pub sq: [[f64; 12]; LANES],
    /// Per lane: steps flown.
    pub n: [u64; LANES],
    /// Kept estimates, kept × (T+1) × 12.
    pub kept: &'a mut [f64],
    /// Kept lanes of this block.
    pub kept_lanes: usize,
    /// Steps T.
    pub steps: usize,
    /// Real lanes.
    pub lanes: usize,
}

impl EstGather<'_> {
    /// The estimate x̂[k] (after the state x[k] was seen).
    #[inline(always)]
    pub fn estimate(
        &mut self,
        k: usize,
        xhat: &State<LANES>,
        cov_factor: Option<&[[Lanes<LANES>; 12]; 12]>,
    ) {
        let mut e = [Lanes::splat(0.0); 12];
        for j in 0..12 {
            e[j] = self.x[j] - xhat[j];
        }
        let nees = match cov_factor {
            None => self.est.nees(&e),
            // The filter's own covariance per lane (the extended Kalman filter).
            Some(l) => crate::kernel::estimator::chol_nees(l, &e),
        };
        self.stats
            .push_group(k, &e, &nees, &self.active, self.lanes);
        for i in 0..self.lanes {
            if self.active[i] {
                self.n[i] += 1;
                for j in 0..12 {
                    self.sq[i][j] += e[j].0[i] * e[j].0[i];
                }
            }
        }
        for i in 0..self.kept_lanes {
            let at = (i * (self.steps + 1) + k) * 12;
            for j in 0..12 {
                self.kept[at + j] = xhat[j].0[i];
            }
        }
    }

    /// The RMS errors of lane i (12), NaN for a run that never flew.
    pub fn rms(&self, i: usize) -> [f64; 12] {
        std::array::from_fn(|j| (self.sq[i][j] / self.n[i] as f64).sqrt())
    }
}
