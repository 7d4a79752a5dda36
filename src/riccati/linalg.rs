//! Small dense helpers: relative residuals, symmetrization, inverse with log-determinant.

use nalgebra::DMatrix;

use super::checks::all_finite;

pub(super) fn rel(num: f64, den: f64) -> f64 {
    if den > 0.0 {
        num / den
    } else if num == 0.0 {
        0.0
    } else {
        f64::INFINITY
    }
}

pub(super) fn symmetrize(x: &mut DMatrix<f64>) {
    let n = x.nrows();
    for i in 0..n {
        for j in (i + 1)..n {
            let v = 0.5 * (x[(i, j)] + x[(j, i)]);
            x[(i, j)] = v;
            x[(j, i)] = v;
        }
    }
}

/// Inverse and ln|det| by Gauss–Jordan elimination with partial pivoting (on a row-major
/// `[X | I]` work array; several times faster than a generic LU for these small sizes).
/// `None` if `x` is singular or the result is not finite.
pub(super) fn inverse_logdet(x: &DMatrix<f64>) -> Option<(DMatrix<f64>, f64)> {
    let n = x.nrows();
    let w = 2 * n;
    let mut aug = vec![0.0f64; n * w];
    for i in 0..n {
        for j in 0..n {
            aug[i * w + j] = x[(i, j)];
        }
        aug[i * w + n + i] = 1.0;
    }
    let mut ld = 0.0;
    for k in 0..n {
        let mut p = k;
        let mut best = aug[k * w + k].abs();
        for i in (k + 1)..n {
            let v = aug[i * w + k].abs();
            if v > best {
                best = v;
                p = i;
            }
        }
        if best == 0.0 || !best.is_finite() {
            return None;
        }
        if p != k {
            for j in 0..w {
                aug.swap(k * w + j, p * w + j);
            }
        }
        let piv = aug[k * w + k];
        ld += piv.abs().ln();
        let inv_piv = 1.0 / piv;
        for v in &mut aug[k * w + k..(k + 1) * w] {
            *v *= inv_piv;
        }
        let pivot_row: Vec<f64> = aug[k * w + k..(k + 1) * w].to_vec();
        for i in 0..n {
            if i == k {
                continue;
            }
            let row = &mut aug[i * w + k..(i + 1) * w];
            let factor = row[0];
            if factor != 0.0 {
                for (r, pr) in row.iter_mut().zip(&pivot_row) {
                    *r -= factor * pr;
                }
            }
        }
    }
    let inv = DMatrix::from_fn(n, n, |i, j| aug[i * w + n + j]);
    if all_finite(&inv) {
        Some((inv, ld))
    } else {
        None
    }
}
