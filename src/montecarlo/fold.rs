//! The fold of a study's chunks: block statistics merged left to right in chunk order, and the
//! metrics added up. The local runner and the distributed one both fold with it, so their
//! results are the same bits.

use super::metrics::Metrics;
use super::stats::Stats;
use crate::error::{Error, Result};

/// What a chunk contributes to the fold.
#[derive(Debug, Clone, PartialEq)]
pub struct Partial {
    /// First run.
    pub start: usize,
    /// Runs.
    pub runs: usize,
    /// Statistics of each block, in block order.
    pub blocks: Vec<Stats>,
    /// The runs' metrics.
    pub metrics: Metrics,
}

/// Running totals of a study's chunks, added in run order.
#[derive(Debug, Clone, PartialEq)]
pub struct Fold {
    /// Statistics of the runs folded so far.
    pub stats: Stats,
    /// Metrics of the runs folded so far.
    pub metrics: Metrics,
    /// The run the next chunk must start at.
    pub next: usize,
}

impl Fold {
    /// An empty fold for statistics of `len` = T+1 steps.
    pub fn new(len: usize) -> Result<Self> {
        Ok(Fold {
            stats: Stats::new(len)?,
            metrics: Metrics::new(),
            next: 0,
        })
    }

    /// Add the next chunk (it must start where the previous one ended).
    pub fn add(&mut self, part: &Partial) -> Result<()> {
        if part.start != self.next {
            return Err(Error::value(
                "chunk",
                format!(
                    "expected the chunk starting at run {}, got {}",
                    self.next, part.start
                ),
            ));
        }
        for b in &part.blocks {
            self.stats.merge(b)?;
        }
        self.metrics.merge(&part.metrics);
        self.next += part.runs;
        Ok(())
    }
}
