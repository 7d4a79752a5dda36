//! A banded linear system `A x = B` solved by Gaussian elimination with partial pivoting (the
//! scheme of LAPACK's `gbtrf`/`gbtrs`), one step of iterative refinement included. The spline
//! systems of [`super::spline`] are banded (each row touches two neighbouring segments), so their
//! cost is linear in the number of segments.

use crate::error::{Error, Result};

/// One row of `A`: its first column and its consecutive entries.
#[derive(Debug, Clone)]
pub struct Row {
    /// Column of `values[0]`.
    pub start: usize,
    /// The entries from `start` on.
    pub values: Vec<f64>,
}

/// Solve `A X = B` for the square `A` given by `rows` (row i's entries within its band) and the
/// right-hand sides `b` (n × d, row-major). Returns `X` (n × d, row-major) after one step of
/// iterative refinement. `Numerical` error when `A` is singular.
pub fn solve(rows: &[Row], b: &[f64], d: usize) -> Result<Vec<f64>> {
    let n = rows.len();
    debug_assert_eq!(b.len(), n * d);
    let lu = Lu::factor(rows)?;
    let mut x = b.to_vec();
    lu.solve(&mut x, d);
    // r = b − A x, then x += A⁻¹ r
    let mut r = b.to_vec();
    for (i, row) in rows.iter().enumerate() {
        for (k, &a) in row.values.iter().enumerate() {
            let c = row.start + k;
            for j in 0..d {
                r[i * d + j] -= a * x[c * d + j];
            }
        }
    }
    lu.solve(&mut r, d);
    for (xi, ri) in x.iter_mut().zip(&r) {
        *xi += ri;
    }
    Ok(x)
}

/// The factors: `U` in band storage (row i holds columns i − kl ..= i + kl + ku), the
/// multipliers of each elimination step and its pivot row.
struct Lu {
    n: usize,
    kl: usize,
    ku: usize,
    width: usize,
    u: Vec<f64>,
    mult: Vec<f64>,
    piv: Vec<usize>,
}

impl Lu {
    fn idx(&self, r: usize, c: usize) -> usize {
        r * self.width + (c + self.kl - r)
    }

    fn factor(rows: &[Row]) -> Result<Lu> {
        let n = rows.len();
        let (mut kl, mut ku) = (0, 0);
        for (i, row) in rows.iter().enumerate() {
            if row.values.is_empty() {
                continue;
            }
            let end = row.start + row.values.len() - 1;
            assert!(end < n, "banded row {i} reaches column {end} of {n}");
            kl = kl.max(i.saturating_sub(row.start));
            ku = ku.max(end.saturating_sub(i));
        }
        let width = 2 * kl + ku + 1;
        let mut lu = Lu {
            n,
            kl,
            ku,
            width,
            u: vec![0.0; n * width],
            mult: vec![0.0; n * kl],
            piv: vec![0; n],
        };
        for (i, row) in rows.iter().enumerate() {
            for (k, &a) in row.values.iter().enumerate() {
                let at = lu.idx(i, row.start + k);
                lu.u[at] = a;
            }
        }
        for k in 0..n {
            let last = (k + kl).min(n - 1);
            let mut p = k;
            let mut best = lu.u[lu.idx(k, k)].abs();
            for i in k + 1..=last {
                let v = lu.u[lu.idx(i, k)].abs();
                if v > best {
                    best = v;
                    p = i;
                }
            }
            if !(best > 0.0) {
                return Err(Error::Numerical(format!(
                    "the spline system is singular (column {k})"
                )));
            }
            lu.piv[k] = p;
            let cend = (k + kl + ku).min(n - 1);
            if p != k {
                for c in k..=cend {
                    let (a, b) = (lu.idx(k, c), lu.idx(p, c));
                    lu.u.swap(a, b);
                }
            }
            let pivot = lu.u[lu.idx(k, k)];
            for i in k + 1..=last {
                let l = lu.u[lu.idx(i, k)] / pivot;
                lu.mult[k * kl + (i - k - 1)] = l;
                if l != 0.0 {
                    for c in k + 1..=cend {
                        let v = lu.u[lu.idx(k, c)];
                        let at = lu.idx(i, c);
                        lu.u[at] -= l * v;
                    }
                }
            }
        }
        Ok(lu)
    }

    fn solve(&self, b: &mut [f64], d: usize) {
        let (n, kl) = (self.n, self.kl);
        for k in 0..n {
            let p = self.piv[k];
            if p != k {
                for j in 0..d {
                    b.swap(k * d + j, p * d + j);
                }
            }
            for i in k + 1..=(k + kl).min(n - 1) {
                let l = self.mult[k * kl + (i - k - 1)];
                for j in 0..d {
                    b[i * d + j] -= l * b[k * d + j];
                }
            }
        }
        for k in (0..n).rev() {
            let cend = (k + kl + self.ku).min(n - 1);
            for j in 0..d {
                let mut s = b[k * d + j];
                for c in k + 1..=cend {
                    s -= self.u[self.idx(k, c)] * b[c * d + j];
                }
                b[k * d + j] = s / self.u[self.idx(k, k)];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_system_that_needs_pivoting() {
        // [[0, 1, 0], [2, 0, 1], [0, 3, 4]] x = [1, 4, 11] -> x = [1, 1, 2]
        let rows = vec![
            Row {
                start: 0,
                values: vec![0.0, 1.0],
            },
            Row {
                start: 0,
                values: vec![2.0, 0.0, 1.0],
            },
            Row {
                start: 1,
                values: vec![3.0, 4.0],
            },
        ];
        let x = solve(&rows, &[1.0, 4.0, 11.0], 1).unwrap();
        for (a, b) in x.iter().zip([1.0, 1.0, 2.0]) {
            assert!((a - b).abs() < 1e-15);
        }
        let singular = vec![
            Row {
                start: 0,
                values: vec![1.0, 1.0],
            },
            Row {
                start: 0,
                values: vec![1.0, 1.0],
            },
        ];
        assert!(solve(&singular, &[1.0, 2.0], 1).is_err());
    }
}
