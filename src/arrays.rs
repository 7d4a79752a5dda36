//! The array arguments of batch calls: initial states and input series (flat, row-major).

/// Initial states of a batch.
#[derive(Debug, Clone, Copy)]
pub enum InitialStates<'a> {
    /// One state (n values) for every run.
    One(&'a [f64]),
    /// One state per run: N × n.
    PerRun(&'a [f64]),
}

/// Inputs of a batch, held constant over each step.
#[derive(Debug, Clone, Copy)]
pub enum InputSeries<'a> {
    /// No input (u = 0, or a system with m = 0); the nonlinear model refuses it.
    None,
    /// The same m values at every step for every run.
    Constant(&'a [f64]),
    /// A sequence T × m shared by all runs.
    Shared(&'a [f64]),
    /// One sequence per run: N × T × m.
    PerRun(&'a [f64]),
}
