//! Unit tests of the kernels' sin and cos (a sibling of `sincos.rs`).

use super::*;

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn sym(&mut self, a: f64) -> f64 {
        a * (2.0 * self.next() - 1.0)
    }
}

fn ulps(a: f64, b: f64) -> u64 {
    let ia = a.to_bits() as i64;
    let ib = b.to_bits() as i64;
    let ia = if ia < 0 { i64::MIN - ia } else { ia };
    let ib = if ib < 0 { i64::MIN - ib } else { ib };
    (ia - ib).unsigned_abs()
}

#[test]
fn sincos_matches_libm() {
    let mut rng = Rng(0x9E3779B97F4A7C15);
    let mut worst = 0u64;
    let mut xs: Vec<f64> = (0..200_000)
        .map(|i| rng.sym(if i % 2 == 0 { 4.0 } else { 1e5 }))
        .collect();
    for k in -64i32..=64 {
        let m = k as f64 * std::f64::consts::FRAC_PI_2;
        xs.extend([m, m.next_up(), m.next_down(), m + 1e-9, m * 0.5]);
    }
    xs.extend([
        0.0,
        -0.0,
        1e-300,
        -1e-20,
        std::f64::consts::FRAC_PI_4.next_up(),
        SINCOS_MAX,
        -SINCOS_MAX,
        1e7,
        -3e12,
    ]);
    for &x in &xs {
        let (s, c) = sincos(x);
        // Absolute error relative to 1 (what matters for trajectories), and ulps away from zeros.
        assert!(
            (s - x.sin()).abs() <= 2.3e-16 && (c - x.cos()).abs() <= 2.3e-16,
            "{x}"
        );
        if x.sin().abs() > 1e-3 {
            worst = worst.max(ulps(s, x.sin()));
        }
        if x.cos().abs() > 1e-3 {
            worst = worst.max(ulps(c, x.cos()));
        }
    }
    assert!(worst <= 1, "worst error {worst} ulps");
    assert!(sincos(f64::NAN).0.is_nan() && sincos(f64::INFINITY).1.is_nan());
}

#[test]
fn small_angle_path_gives_the_reduced_bits() {
    let mut rng = Rng(5);
    let mut xs: Vec<f64> = (0..1_000_000).map(|_| rng.sym(0.785)).collect();
    // tiny arguments (z and v underflow), the edges of the path, signed zeros
    for e in [
        1e-8f64, 1e-20, 1e-108, 1e-160, 1e-200, 1e-300, 5e-324, 0.785,
    ] {
        xs.extend([e, -e, e.next_up(), -e.next_down()]);
    }
    for i in 0..2000 {
        xs.push(rng.sym(1e-150 * (i as f64 + 1.0)));
    }
    for &x in &xs {
        let fast = sincos_lanes(Lanes([x, 0.0, -0.0, 0.785]));
        let full = sincos_lanes(Lanes([x, 0.0, -0.0, 3.0])); // 3.0 forces the reduced path
        for i in 0..3 {
            assert_eq!(fast.0 .0[i].to_bits(), full.0 .0[i].to_bits());
            assert_eq!(fast.1 .0[i].to_bits(), full.1 .0[i].to_bits());
        }
    }
}
