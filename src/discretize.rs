//! Discretization of a continuous linear system: exact zero-order hold, forward Euler, Tustin.

use crate::error::{Error, Result};
use crate::model::StateSpace;
use nalgebra::DMatrix;

/// A discretization method.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Exact for inputs held over each step: [Ad Bd; 0 I] = exp([A B; 0 0] dt).
    Zoh,
    /// Forward Euler: Ad = I + A dt, Bd = B dt.
    Euler,
    /// Tustin (bilinear), with scipy's `cont2discrete(method="bilinear")` convention for C, D.
    Tustin,
}

impl Method {
    /// Parse `"zoh"`, `"euler"` or `"tustin"` (alias `"bilinear"`).
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "zoh" => Ok(Method::Zoh),
            "euler" => Ok(Method::Euler),
            "tustin" | "bilinear" => Ok(Method::Tustin),
            _ => Err(Error::value(
                "method",
                format!("unknown discretization method {s:?}; expected \"zoh\", \"euler\" or \"tustin\""),
            )),
        }
    }
}

/// Exact ZOH step matrices (Ad, Bd) by the matrix exponential of the augmented matrix.
pub fn zoh(a: &DMatrix<f64>, b: &DMatrix<f64>, dt: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let (n, m) = (a.nrows(), b.ncols());
    let mut aug = DMatrix::zeros(n + m, n + m);
    aug.view_mut((0, 0), (n, n)).copy_from(&(a * dt));
    aug.view_mut((0, n), (n, m)).copy_from(&(b * dt));
    let e = aug.exp();
    (
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
    )
}

/// Discretize a continuous system with sample time `dt`.
pub fn discretize(sys: &StateSpace, dt: f64, method: Method) -> Result<StateSpace> {
    if sys.dt.is_some() {
        return Err(Error::value("dt", "the system is already discrete"));
    }
    crate::validate::positive("dt", dt)?;
    let n = sys.n_states();
    let eye = DMatrix::<f64>::identity(n, n);
    let (ad, bd, cd, dd) = match method {
        Method::Zoh => {
            let (ad, bd) = zoh(&sys.a, &sys.b, dt);
            (ad, bd, sys.c.clone(), sys.d.clone())
        }
        Method::Euler => (
            &eye + &sys.a * dt,
            &sys.b * dt,
            sys.c.clone(),
            sys.d.clone(),
        ),
        Method::Tustin => {
            let ima = &eye - &sys.a * (0.5 * dt);
            let lu = ima.clone().lu();
            let ad = lu
                .solve(&(&eye + &sys.a * (0.5 * dt)))
                .ok_or_else(|| Error::Numerical("tustin: I - A dt/2 is singular".into()))?;
            let bd = lu
                .solve(&(&sys.b * dt))
                .ok_or_else(|| Error::Numerical("tustin: I - A dt/2 is singular".into()))?;
            let cd = ima
                .transpose()
                .lu()
                .solve(&sys.c.transpose())
                .ok_or_else(|| Error::Numerical("tustin: I - A dt/2 is singular".into()))?
                .transpose();
            let dd = &sys.d + &sys.c * &bd * 0.5;
            (ad, bd, cd, dd)
        }
    };
    for (name, m) in [("A", &ad), ("B", &bd), ("C", &cd), ("D", &dd)] {
        if m.iter().any(|v| !v.is_finite()) {
            return Err(Error::Numerical(format!(
                "discretization overflowed: {name} has non-finite entries (dt too large?)"
            )));
        }
    }
    Ok(StateSpace {
        a: ad,
        b: bd,
        c: cd,
        d: dd,
        dt: Some(dt),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{model_6dof, Inputs};
    use crate::params::QuadParams;

    #[test]
    fn zoh_of_double_integrator() {
        // ẍ = u: Ad = [1 h; 0 1], Bd = [h²/2; h].
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let (ad, bd) = zoh(&a, &b, 0.1);
        assert!((ad[(0, 1)] - 0.1).abs() < 1e-15 && (ad[(0, 0)] - 1.0).abs() < 1e-15);
        assert!((bd[(0, 0)] - 0.005).abs() < 1e-15 && (bd[(1, 0)] - 0.1).abs() < 1e-15);
    }

    #[test]
    fn six_dof_zoh_is_polynomial() {
        // A is nilpotent (A⁴ = 0 for the position chain), so exp(A h) = I + Ah + A²h²/2 + A³h³/6.
        let p = QuadParams::preset("f450").unwrap();
        let s = model_6dof(&p, Inputs::Wrench);
        let h = 0.01;
        let d = discretize(&s, h, Method::Zoh).unwrap();
        let ah = &s.a * h;
        let a2 = &ah * &ah;
        let a3 = &a2 * &ah;
        let exact = DMatrix::identity(12, 12) + &ah + &a2 * 0.5 + &a3 / 6.0;
        assert!((&d.a - exact).abs().max() < 1e-15);
        assert!(discretize(&d, h, Method::Zoh).is_err());
        assert!(Method::parse("rk45").is_err());
    }
}
