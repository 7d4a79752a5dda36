//! Study metrics: counts and maxima over the runs, computed per chunk and combined exactly
//! (integer sums and maxima do not depend on the grouping).

use crate::kernel::status::RunStatus;

/// A run is *settled* when, at its final state and still flying, its position is within this of
/// the final setpoint (m)...
pub const SETTLE_POSITION: f64 = 0.1;
/// ... its speed is below this (m/s) ...
pub const SETTLE_SPEED: f64 = 0.1;
/// ... and its tilt max(|φ|, |θ|) below this (rad).
pub const SETTLE_TILT: f64 = 0.05;

/// Metrics of a set of runs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Metrics {
    /// Runs counted.
    pub runs: u64,
    /// Runs that left the envelope.
    pub diverged: u64,
    /// Runs stopped at the Euler singularity.
    pub singular: u64,
    /// Runs stopped by a non-finite state.
    pub nonfinite: u64,
    /// Runs that flew to the end and settled ([`SETTLE_POSITION`] …).
    pub settled: u64,
    /// Runs with at least one saturated step.
    pub saturated_runs: u64,
    /// Saturated steps, all runs together.
    pub sat_steps: u64,
    /// Largest tilt seen (0 with no runs).
    pub tilt_max: f64,
    /// Largest final position error of the runs that flew to the end (0 when none did).
    pub final_error_max: f64,
}

/// |p − p_ref| of a final state, summed as NumPy's `linalg.norm(axis=1)` does: ((a² + b²) + c²).
#[inline]
pub fn final_error(x: &[f64], reference: &[f64]) -> f64 {
    let d: [f64; 3] = std::array::from_fn(|j| x[j] - reference[j]);
    ((d[0] * d[0] + d[1] * d[1]) + d[2] * d[2]).sqrt()
}

fn settled(x: &[f64], reference: &[f64]) -> bool {
    let speed = ((x[3] * x[3] + x[4] * x[4]) + x[5] * x[5]).sqrt();
    final_error(x, reference) < SETTLE_POSITION
        && speed < SETTLE_SPEED
        && x[6].abs().max(x[7].abs()) < SETTLE_TILT
}

impl Metrics {
    /// Empty metrics (no runs).
    pub fn new() -> Self {
        Self::default()
    }

    /// The metrics of the runs of a chunk: final states `final_x` (runs × 12), statuses,
    /// saturated steps, largest tilts, against the final setpoint `reference` (12).
    pub fn of_runs(
        final_x: &[f64],
        width: usize,
        status: &[RunStatus],
        sat_steps: &[u64],
        max_tilt: &[f64],
        reference: &[f64],
    ) -> Self {
        let mut m = Metrics::new();
        for (r, st) in status.iter().enumerate() {
            let x = &final_x[r * width..r * width + 12];
            m.runs += 1;
            match st {
                RunStatus::Ok => {
                    m.settled += settled(x, reference) as u64;
                    m.final_error_max = m.final_error_max.max(final_error(x, reference));
                }
                RunStatus::LeftEnvelope { .. } => m.diverged += 1,
                RunStatus::Singular { .. } => m.singular += 1,
                RunStatus::NonFinite { .. } => m.nonfinite += 1,
            }
            m.saturated_runs += (sat_steps[r] > 0) as u64;
            m.sat_steps += sat_steps[r];
            m.tilt_max = m.tilt_max.max(max_tilt[r]);
        }
        m
    }

    /// Add the metrics of other runs.
    pub fn merge(&mut self, o: &Metrics) {
        self.runs += o.runs;
        self.diverged += o.diverged;
        self.singular += o.singular;
        self.nonfinite += o.nonfinite;
        self.settled += o.settled;
        self.saturated_runs += o.saturated_runs;
        self.sat_steps += o.sat_steps;
        self.tilt_max = self.tilt_max.max(o.tilt_max);
        self.final_error_max = self.final_error_max.max(o.final_error_max);
    }
}
