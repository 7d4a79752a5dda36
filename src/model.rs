//! The paper's linear models (3DOF, 6DOF with wrench or rotor inputs) and a general state-space type.

use crate::error::{Error, Result};
use crate::params::QuadParams;
use crate::validate::{all_finite, positive};
use nalgebra::DMatrix;

/// A linear state-space system ẋ = A x + B u, y = C x + D u (continuous, `dt = None`) or
/// x[k+1] = A x[k] + B u[k], y[k] = C x[k] + D u[k] (discrete, `dt = Some(h)`).
#[derive(Debug, Clone, PartialEq)]
pub struct StateSpace {
    /// State matrix, n×n.
    pub a: DMatrix<f64>,
    /// Input matrix, n×m.
    pub b: DMatrix<f64>,
    /// Output matrix, p×n.
    pub c: DMatrix<f64>,
    /// Feed-through matrix, p×m.
    pub d: DMatrix<f64>,
    /// Sample time of a discrete system; `None` for a continuous one.
    pub dt: Option<f64>,
}

impl StateSpace {
    /// Build and validate: A square with n ≥ 1, B n×m, C p×n, D p×m, all entries finite,
    /// `dt` (when given) finite and > 0.
    pub fn new(
        a: DMatrix<f64>,
        b: DMatrix<f64>,
        c: DMatrix<f64>,
        d: DMatrix<f64>,
        dt: Option<f64>,
    ) -> Result<Self> {
        let n = a.nrows();
        if n == 0 || a.ncols() != n {
            return Err(Error::value(
                "A",
                format!(
                    "must be square with n >= 1, got {}x{}",
                    a.nrows(),
                    a.ncols()
                ),
            ));
        }
        if b.nrows() != n {
            return Err(Error::value(
                "B",
                format!("must have n = {n} rows, got {}", b.nrows()),
            ));
        }
        if c.ncols() != n {
            return Err(Error::value(
                "C",
                format!("must have n = {n} columns, got {}", c.ncols()),
            ));
        }
        if d.nrows() != c.nrows() || d.ncols() != b.ncols() {
            return Err(Error::value(
                "D",
                format!(
                    "must be {}x{} (p x m), got {}x{}",
                    c.nrows(),
                    b.ncols(),
                    d.nrows(),
                    d.ncols()
                ),
            ));
        }
        for (name, m) in [("A", &a), ("B", &b), ("C", &c), ("D", &d)] {
            all_finite(name, m.as_slice())?;
        }
        if let Some(h) = dt {
            positive("dt", h)?;
        }
        Ok(StateSpace { a, b, c, d, dt })
    }

    /// Number of states n.
    pub fn n_states(&self) -> usize {
        self.a.nrows()
    }
    /// Number of inputs m.
    pub fn n_inputs(&self) -> usize {
        self.b.ncols()
    }
    /// Number of outputs p.
    pub fn n_outputs(&self) -> usize {
        self.c.nrows()
    }
}

/// Which inputs a 6DOF model takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Inputs {
    /// u = [U1, U2, U3, U4] = [T − m g, τx, τy, τz] (the paper's).
    Wrench,
    /// u = [δF1 … δF4], rotor-force deviations from hover; B = B_U M.
    Rotor,
}

impl Inputs {
    /// Parse `"wrench"` (alias `"U"`) or `"rotor"`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "wrench" | "U" => Ok(Inputs::Wrench),
            "rotor" => Ok(Inputs::Rotor),
            _ => Err(Error::value(
                "inputs",
                format!("unknown inputs {s:?}; expected \"wrench\" or \"rotor\""),
            )),
        }
    }
}

/// The 3DOF attitude model of eq. 21–22: x = [φ, θ, ψ, φ', θ', ψ'], u = [F1..F4], y = [φ, θ, ψ].
///
/// B's rows are those of the mixer's torque rows divided by the inertias, so the "x" layout
/// is covered too.
pub fn model_3dof(p: &QuadParams) -> StateSpace {
    let mut a = DMatrix::zeros(6, 6);
    for i in 0..3 {
        a[(i, i + 3)] = 1.0;
    }
    let mix = p.mixer();
    let mut b = DMatrix::zeros(6, 4);
    for axis in 0..3 {
        for j in 0..4 {
            b[(3 + axis, j)] = mix[(1 + axis, j)] / p.inertia[axis];
        }
    }
    let mut c = DMatrix::zeros(3, 6);
    for i in 0..3 {
        c[(i, i)] = 1.0;
    }
    StateSpace {
        a,
        b,
        c,
        d: DMatrix::zeros(3, 4),
        dt: None,
    }
}

/// The corrected 6DOF model (README, "Conventions"): x = [x, y, z, x', y', z', φ, θ, ψ, φ', θ', ψ'],
/// y = [x, y, z, φ, θ, ψ]; inputs per [`Inputs`].
pub fn model_6dof(p: &QuadParams, inputs: Inputs) -> StateSpace {
    let mut a = DMatrix::zeros(12, 12);
    a[(0, 3)] = 1.0;
    a[(1, 4)] = 1.0;
    a[(2, 5)] = 1.0;
    a[(3, 7)] = -p.g;
    a[(4, 6)] = p.g;
    a[(6, 9)] = 1.0;
    a[(7, 10)] = 1.0;
    a[(8, 11)] = 1.0;
    let mut bu = DMatrix::zeros(12, 4);
    bu[(5, 0)] = -1.0 / p.mass;
    bu[(9, 1)] = 1.0 / p.inertia[0];
    bu[(10, 2)] = 1.0 / p.inertia[1];
    bu[(11, 3)] = 1.0 / p.inertia[2];
    let b = match inputs {
        Inputs::Wrench => bu,
        Inputs::Rotor => {
            let m = p.mixer();
            let mix = DMatrix::from_fn(4, 4, |i, j| m[(i, j)]);
            bu * mix
        }
    };
    let mut c = DMatrix::zeros(6, 12);
    for (row, col) in [0usize, 1, 2, 6, 7, 8].iter().enumerate() {
        c[(row, *col)] = 1.0;
    }
    StateSpace {
        a,
        b,
        c,
        d: DMatrix::zeros(6, 4),
        dt: None,
    }
}

/// State names of the 3DOF model.
pub const STATES_3DOF: [&str; 6] = ["phi", "theta", "psi", "phi_dot", "theta_dot", "psi_dot"];
/// State names of the 6DOF model.
pub const STATES_6DOF: [&str; 12] = [
    "x",
    "y",
    "z",
    "x_dot",
    "y_dot",
    "z_dot",
    "phi",
    "theta",
    "psi",
    "phi_dot",
    "theta_dot",
    "psi_dot",
];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Layout;

    #[test]
    fn six_dof_entries() {
        let p = QuadParams::preset("f450").unwrap();
        let s = model_6dof(&p, Inputs::Wrench);
        assert_eq!(s.a.iter().filter(|v| **v != 0.0).count(), 8);
        assert_eq!(s.b.iter().filter(|v| **v != 0.0).count(), 4);
        assert_eq!(s.a[(4, 6)], 9.81);
        assert_eq!(s.b[(11, 3)], 1.0 / 8.801e-3);
        let r = model_6dof(&p, Inputs::Rotor);
        assert_eq!(r.b[(9, 1)], 0.225 / 4.856e-3);
        assert_eq!(r.b[(9, 0)], 0.0);
    }

    #[test]
    fn three_dof_x_layout() {
        let mut p = QuadParams::preset("crazyflie").unwrap();
        p.layout = Layout::X;
        let s = model_3dof(&p);
        let a = p.arm / 2f64.sqrt();
        assert!((s.b[(3, 0)] + a / p.inertia[0]).abs() < 1e-9);
        assert!((s.b[(4, 1)] - a / p.inertia[1]).abs() < 1e-9);
    }

    #[test]
    fn validation() {
        let z = |r, c| DMatrix::<f64>::zeros(r, c);
        assert!(StateSpace::new(z(2, 3), z(2, 1), z(1, 2), z(1, 1), None).is_err());
        assert!(StateSpace::new(z(2, 2), z(3, 1), z(1, 2), z(1, 1), None).is_err());
        assert!(StateSpace::new(z(2, 2), z(2, 1), z(1, 2), z(1, 1), Some(0.0)).is_err());
        let mut a = z(2, 2);
        a[(0, 0)] = f64::NAN;
        assert!(StateSpace::new(a, z(2, 1), z(1, 2), z(1, 1), None)
            .unwrap_err()
            .to_string()
            .starts_with('A'));
        assert!(StateSpace::new(z(2, 2), z(2, 0), z(0, 2), z(0, 0), Some(0.1)).is_ok());
    }
}
