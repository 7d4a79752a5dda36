//! Symplectic power-of-two diagonal scaling of the Hamiltonian (exact scaling and unscaling).

use nalgebra::DMatrix;

/// Power-of-two state scaling `t` minimising the Frobenius norm of the scaled Hamiltonian
/// (coordinate descent; each coordinate problem is convex in `ln t_i²`).
pub(super) fn balance(a: &DMatrix<f64>, g: &DMatrix<f64>, q: &DMatrix<f64>) -> Vec<f64> {
    let n = a.nrows();
    let mut t = vec![1.0f64; n];
    for _sweep in 0..20 {
        let mut changed = false;
        for i in 0..n {
            let (mut al, mut be) = (0.0f64, 0.0f64);
            for j in 0..n {
                if j == i {
                    continue;
                }
                let tj2 = t[j] * t[j];
                al += 2.0 * (a[(i, j)].powi(2) * tj2 + g[(i, j)].powi(2) / tj2);
                be += 2.0 * (a[(j, i)].powi(2) / tj2 + q[(i, j)].powi(2) * tj2);
            }
            let c = g[(i, i)].powi(2);
            let d = q[(i, i)].powi(2);
            if !(al + c > 0.0 && be + d > 0.0 && (al + be + c + d).is_finite()) {
                continue;
            }
            // f(e) for t_i = 2^e, u = 4^e: convex in e; walk to its minimum over the integers.
            let f = |e: i32| {
                let u = 4f64.powi(e);
                al / u + be * u + c / (u * u) + d * u * u
            };
            let mut e = t[i].log2().round() as i32;
            let mut fe = f(e);
            for step in [1, -1] {
                loop {
                    let next = e + step;
                    if !(-60..=60).contains(&next) {
                        break;
                    }
                    let fnext = f(next);
                    if fnext < fe {
                        e = next;
                        fe = fnext;
                    } else {
                        break;
                    }
                }
            }
            let ti = 2f64.powi(e);
            if ti != t[i] {
                t[i] = ti;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    t
}
