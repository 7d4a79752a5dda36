//! quadrs: fast, exact simulation of quadcopter state-space models.
//!
//! The crate is pure Rust; the Python bindings live in `src/python/` behind the `python`
//! feature. Frame, orderings and matrices follow the project's conventions (NED, "+" layout,
//! the paper's corrected 6DOF matrices): see the README's "Conventions" section.
//!
//! ```
//! use quadrs::{params::QuadParams, model};
//! let p = QuadParams::preset("f450").unwrap();
//! let s = model::model_6dof(&p, model::Inputs::Wrench);
//! assert_eq!(s.a[(3, 7)], -9.81);
//! assert_eq!(s.b[(5, 0)], -1.0 / 0.468);
//! ```
#![deny(missing_docs)]
// Numeric kernels index several arrays with one counter, and NaN-aware comparisons are written
// as `!(a <= b)` on purpose.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

/// Expand `$body` once for each literal, with `$v` a constant of that value: the unrolled
/// kernels of `propagate`, the RK4 step's loops over the twelve state components (which, left
/// rolled, LLVM vectorized across the components with strided gathers) and the feedback's gain
/// product (whose last rows it vectorized across lanes and rows in half-width pieces).
macro_rules! each {
    ($v:ident in [$($i:literal)*] $body:block) => {
        $( { const $v: usize = $i; $body } )*
    };
}

pub mod alloc;
pub mod arrays;
pub mod closed_loop;
pub mod discretize;
pub mod effects;
pub mod error;
pub mod integrate;
pub mod kernel;
pub mod model;
pub mod montecarlo;
pub mod nonlinear;
pub mod params;
pub mod propagate;
pub mod riccati;
pub mod simd;
pub mod stepper;
pub mod threads;
pub mod trajectory;
pub mod validate;
pub mod wind;

#[cfg(feature = "python")]
mod python;

pub use error::{Error, Result};
pub use params::{Layout, QuadParams};
