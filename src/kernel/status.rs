//! The status of a run, one type for the whole crate, with the codes and names that Python reads.

use super::step::StepStatus;

/// How a run ended. A stopped run is frozen at its last valid state from that step on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunStatus {
    /// Flew every step (inside the envelope, when there is one).
    Ok,
    /// Left the flight envelope at state index `step` (frozen at x[step]).
    LeftEnvelope {
        /// State index.
        step: usize,
    },
    /// Step `step` (x[step] → x[step+1]) would have crossed the Euler-angle singularity.
    Singular {
        /// Step index.
        step: usize,
    },
    /// Step `step` would have produced a non-finite state.
    NonFinite {
        /// Step index.
        step: usize,
    },
}

/// The status names, indexed by [`RunStatus::code`]: what Python shows in `status` arrays.
pub const STATUS_NAMES: [&str; 4] = ["ok", "diverged", "singular", "nonfinite"];

impl RunStatus {
    /// The status of a run whose step `step` failed with `code` (not `Ok`).
    #[inline(always)]
    pub fn failed(code: StepStatus, step: usize) -> Self {
        if code == StepStatus::Singular {
            RunStatus::Singular { step }
        } else {
            RunStatus::NonFinite { step }
        }
    }

    /// Code: 0 ok, 1 left the envelope, 2 singular, 3 non-finite (see [`STATUS_NAMES`]).
    pub fn code(&self) -> u8 {
        match self {
            RunStatus::Ok => 0,
            RunStatus::LeftEnvelope { .. } => 1,
            RunStatus::Singular { .. } => 2,
            RunStatus::NonFinite { .. } => 3,
        }
    }

    /// The name of the status (`"ok"`, `"diverged"`, `"singular"`, `"nonfinite"`).
    pub fn name(&self) -> &'static str {
        STATUS_NAMES[self.code() as usize]
    }

    /// The step at which the run stopped, −1 if it did not.
    pub fn step(&self) -> i64 {
        match *self {
            RunStatus::Ok => -1,
            RunStatus::LeftEnvelope { step }
            | RunStatus::Singular { step }
            | RunStatus::NonFinite { step } => step as i64,
        }
    }

    /// True unless `Ok`.
    pub fn stopped(&self) -> bool {
        !matches!(self, RunStatus::Ok)
    }
}
