//! Fixed-step classic RK4 for linear systems ẋ = A x + B u with u held over each step.
//!
//! For a linear time-invariant system one RK4 step with a held input is itself a linear map,
//! x⁺ = Φ x + Γ u with Φ = I + hA + (hA)²/2 + (hA)³/6 + (hA)⁴/24 and
//! Γ = h (I + hA/2 + (hA)²/6 + (hA)³/24) B: algebraically the same four stages, computed once
//! instead of every step. Propagation then runs through the discrete kernels of
//! [`crate::propagate`].

use crate::error::{Error, Result};
use crate::validate::positive;
use nalgebra::DMatrix;

/// The one-step RK4 matrices (Φ, Γ) of ẋ = A x + B u with step `dt` and u held over the step.
pub fn rk4_step_matrices(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    dt: f64,
) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    positive("dt", dt)?;
    let n = a.nrows();
    let eye = DMatrix::<f64>::identity(n, n);
    let ah = a * dt;
    let a2 = &ah * &ah;
    let a3 = &a2 * &ah;
    let a4 = &a3 * &ah;
    let phi = &eye + &ah + &a2 * 0.5 + &a3 * (1.0 / 6.0) + &a4 * (1.0 / 24.0);
    let series = &eye + &ah * 0.5 + &a2 * (1.0 / 6.0) + &a3 * (1.0 / 24.0);
    let gamma = series * b * dt;
    if !(phi.iter().all(|v| v.is_finite()) && gamma.iter().all(|v| v.is_finite())) {
        return Err(Error::Numerical(
            "the step matrices overflow (dt too large?)".into(),
        ));
    }
    Ok((phi, gamma))
}

/// One classic four-stage RK4 step of ẋ = f(x) (any dimension), for tests and small systems.
pub fn rk4_stage_step(f: impl Fn(&[f64]) -> Vec<f64>, x: &[f64], dt: f64) -> Vec<f64> {
    let k1 = f(x);
    let shift = |k: &[f64], s: f64| {
        x.iter()
            .zip(k)
            .map(|(xi, ki)| xi + s * ki)
            .collect::<Vec<_>>()
    };
    let k2 = f(&shift(&k1, dt / 2.0));
    let k3 = f(&shift(&k2, dt / 2.0));
    let k4 = f(&shift(&k3, dt));
    (0..x.len())
        .map(|i| x[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matrices_equal_four_stages() {
        let a = DMatrix::from_row_slice(3, 3, &[0.1, 1.0, 0.0, -2.0, -0.3, 0.5, 0.0, 0.4, -1.0]);
        let b = DMatrix::from_row_slice(3, 1, &[0.0, 1.0, 0.5]);
        let (phi, gamma) = rk4_step_matrices(&a, &b, 0.05).unwrap();
        let x = [0.3, -0.2, 1.0];
        let u = 0.7;
        let f = |x: &[f64]| {
            (0..3)
                .map(|i| (0..3).map(|j| a[(i, j)] * x[j]).sum::<f64>() + b[(i, 0)] * u)
                .collect()
        };
        let stages = rk4_stage_step(f, &x, 0.05);
        for i in 0..3 {
            let lin: f64 = (0..3).map(|j| phi[(i, j)] * x[j]).sum::<f64>() + gamma[(i, 0)] * u;
            assert!((lin - stages[i]).abs() < 1e-15, "{lin} vs {}", stages[i]);
        }
        assert!(rk4_step_matrices(&a, &b, -1.0).is_err());
    }
}
