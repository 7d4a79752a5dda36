//! Physical parameters of a quadcopter, the presets (README, "Presets"), validation and the mixer.

use crate::effects::Effects;
use crate::error::{Error, Result};
use crate::validate::positive;
use nalgebra::Matrix4;

/// Rotor layout. `Plus` is the paper's; `X` is the "+" layout turned 45° to the right.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// Rotor 1 front (+x), 2 left (-y), 3 rear (-x), 4 right (+y).
    Plus,
    /// Rotor 1 front-right, 2 front-left, 3 rear-left, 4 rear-right.
    X,
}

impl Layout {
    /// Parse `"plus"`/`"+"` or `"x"`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "plus" | "+" => Ok(Layout::Plus),
            "x" | "X" => Ok(Layout::X),
            _ => Err(Error::value(
                "layout",
                format!("unknown layout {s:?}; expected \"plus\" or \"x\""),
            )),
        }
    }

    /// The canonical name, `"plus"` or `"x"`.
    pub fn name(self) -> &'static str {
        match self {
            Layout::Plus => "plus",
            Layout::X => "x",
        }
    }
}

/// Physical parameters (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuadParams {
    /// Mass m, kg.
    pub mass: f64,
    /// Arm d: distance of each rotor from the centre of gravity, m.
    pub arm: f64,
    /// Principal moments of inertia (Ix, Iy, Iz), kg m².
    pub inertia: [f64; 3],
    /// Force-to-moment factor c (yaw torque per newton of rotor force), m.
    pub yaw_coeff: f64,
    /// Gravitational acceleration, m/s².
    pub g: f64,
    /// Upper limit of one rotor's force, N (`None`: only F ≥ 0 is enforced).
    pub max_rotor_force: Option<f64>,
    /// Rotor layout.
    pub layout: Layout,
    /// Motor lag, drag, angular damping (all zero by default: off).
    pub effects: Effects,
}

/// Names of the built-in presets.
pub const PRESETS: [&str; 2] = ["f450", "crazyflie"];

impl QuadParams {
    /// Build and validate.
    pub fn new(
        mass: f64,
        arm: f64,
        inertia: [f64; 3],
        yaw_coeff: f64,
        g: f64,
        max_rotor_force: Option<f64>,
        layout: Layout,
    ) -> Result<Self> {
        let p = QuadParams {
            mass,
            arm,
            inertia,
            yaw_coeff,
            g,
            max_rotor_force,
            layout,
            effects: Effects::NONE,
        };
        p.validate()?;
        p.check_rigid_body()?;
        Ok(p)
    }

    /// A preset (README, "Presets"): `"f450"` (Luukkonen 2011) or `"crazyflie"` (Förster 2015).
    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "f450" => Ok(QuadParams {
                mass: 0.468,
                arm: 0.225,
                inertia: [4.856e-3, 4.856e-3, 8.801e-3],
                yaw_coeff: 1.140e-7 / 2.980e-6,
                g: 9.81,
                max_rotor_force: None,
                layout: Layout::Plus,
                effects: Effects::NONE,
            }),
            "crazyflie" => Ok(QuadParams {
                mass: 0.027,
                arm: 0.046,
                inertia: [16.571710e-6, 16.655602e-6, 29.261652e-6],
                yaw_coeff: 0.005964552,
                g: 9.81,
                max_rotor_force: Some(0.1125),
                layout: Layout::Plus,
                effects: Effects::NONE,
            }),
            _ => Err(Error::value(
                "preset",
                format!(
                    "unknown preset {name:?}; known presets: {}",
                    PRESETS.join(", ")
                ),
            )),
        }
    }

    /// Check every field: mass, arm, inertia, yaw_coeff, g finite, > 0 and normal (not
    /// subnormal: their reciprocals must be finite); the weight m g and the model's ratios
    /// (1/m, d/Ix, d/Iy, c/Iz) finite and normal; max_rotor_force > 0 when set, and large
    /// enough to hover (4 F_max ≥ m g). [`QuadParams::new`] also checks
    /// [`QuadParams::check_rigid_body`]; per-run vehicles of a batch (drawn or given) are
    /// checked with this function only.
    pub fn validate(&self) -> Result<()> {
        normal("mass", self.mass)?;
        normal("arm", self.arm)?;
        let names = ["inertia[0] (Ix)", "inertia[1] (Iy)", "inertia[2] (Iz)"];
        for (i, name) in names.iter().enumerate() {
            normal(name, self.inertia[i])?;
        }
        normal("yaw_coeff", self.yaw_coeff)?;
        normal("g", self.g)?;
        derived("mass", "m g", self.mass * self.g)?;
        derived("mass", "1 / m", 1.0 / self.mass)?;
        let [ix, iy, iz] = self.inertia;
        derived(names[0], "arm / Ix", self.arm / ix)?;
        derived(names[1], "arm / Iy", self.arm / iy)?;
        derived(names[2], "yaw_coeff / Iz", self.yaw_coeff / iz)?;
        self.effects.validate()?;
        self.effects.check_scale(self.mass, &self.inertia)?;
        if let Some(f) = self.max_rotor_force {
            positive("max_rotor_force", f)?;
            if 4.0 * f < self.mass * self.g {
                return Err(Error::value(
                    "max_rotor_force",
                    format!(
                        "{f} N per rotor cannot lift the vehicle: 4 x {f} < m g = {}",
                        self.mass * self.g
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The principal inertias are those of a rigid body: each at most the sum of the other two.
    pub fn check_rigid_body(&self) -> Result<()> {
        let [ix, iy, iz] = self.inertia;
        // A rigid body's principal moments obey the triangle inequalities (a flat plate has
        // Iz = Ix + Iy); a few ulps of slack for sums rounded by the caller.
        let slack = 1.0 - 8.0 * f64::EPSILON;
        for (k, (a, b, c)) in [(ix, iy, iz), (iy, iz, ix), (iz, ix, iy)]
            .into_iter()
            .enumerate()
        {
            if a + b < c * slack {
                let (na, nb, nc) = [("Ix", "Iy", "Iz"), ("Iy", "Iz", "Ix"), ("Iz", "Ix", "Iy")][k];
                return Err(Error::value(
                    "inertia",
                    format!(
                        "not the principal moments of a rigid body: {na} + {nb} = {} < {nc} = {c} \
                         (each moment must be at most the sum of the other two)",
                        a + b
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Hover force of one rotor, m g / 4.
    pub fn hover_force(&self) -> f64 {
        self.mass * self.g / 4.0
    }

    /// Mixer M: [T, τx, τy, τz]ᵀ = M [F1, F2, F3, F4]ᵀ for the vehicle's layout.
    pub fn mixer(&self) -> Matrix4<f64> {
        let c = self.yaw_coeff;
        match self.layout {
            Layout::Plus => {
                let d = self.arm;
                Matrix4::new(
                    1.0, 1.0, 1.0, 1.0, //
                    0.0, d, 0.0, -d, //
                    d, 0.0, -d, 0.0, //
                    -c, c, -c, c,
                )
            }
            Layout::X => {
                let a = self.arm / std::f64::consts::SQRT_2;
                Matrix4::new(
                    1.0, 1.0, 1.0, 1.0, //
                    -a, a, a, -a, //
                    a, a, -a, -a, //
                    -c, c, -c, c,
                )
            }
        }
    }

    /// Inverse mixer M⁻¹: rotor forces from [T, τx, τy, τz], in closed form.
    pub fn mixer_inverse(&self) -> Matrix4<f64> {
        let c = self.yaw_coeff;
        let q = 0.25;
        match self.layout {
            Layout::Plus => {
                let d = self.arm;
                let h = 0.5 / d;
                let k = q / c;
                Matrix4::new(
                    q, 0.0, h, -k, //
                    q, h, 0.0, k, //
                    q, 0.0, -h, -k, //
                    q, -h, 0.0, k,
                )
            }
            Layout::X => {
                let a = self.arm / std::f64::consts::SQRT_2;
                let h = q / a;
                let k = q / c;
                Matrix4::new(
                    q, -h, h, -k, //
                    q, h, h, k, //
                    q, h, -h, -k, //
                    q, -h, -h, k,
                )
            }
        }
    }
}

/// A finite, strictly positive, normal (not subnormal) number.
fn normal(arg: &str, value: f64) -> Result<f64> {
    positive(arg, value)?;
    if !value.is_normal() {
        return Err(Error::value(
            arg,
            format!("must not be subnormal (its reciprocal overflows), got {value:e}"),
        ));
    }
    Ok(value)
}

/// A quantity derived from the parameters (`what`) must be finite and normal; `arg` is blamed.
fn derived(arg: &str, what: &str, value: f64) -> Result<()> {
    if value.is_normal() {
        Ok(())
    } else {
        Err(Error::value(
            arg,
            format!("out of range: {what} = {value:e} is not a finite, normal number"),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_valid_and_mixer_inverts() {
        for name in PRESETS {
            for layout in [Layout::Plus, Layout::X] {
                let mut p = QuadParams::preset(name).unwrap();
                p.layout = layout;
                p.validate().unwrap();
                let e = p.mixer() * p.mixer_inverse() - Matrix4::identity();
                assert!(e.abs().max() < 1e-12, "{name} {layout:?}: {e}");
            }
        }
    }

    #[test]
    fn rejects_bad_values() {
        let p = QuadParams::preset("f450").unwrap();
        assert!(QuadParams { mass: -1.0, ..p }
            .validate()
            .unwrap_err()
            .to_string()
            .starts_with("mass"));
        assert!(QuadParams {
            inertia: [1.0, 0.0, 1.0],
            ..p
        }
        .validate()
        .is_err());
        assert!(QuadParams {
            max_rotor_force: Some(0.1),
            ..p
        }
        .validate()
        .is_err());
        assert!(QuadParams::preset("nope").is_err());
        let msg = |q: QuadParams| q.validate().unwrap_err().to_string();
        assert!(msg(QuadParams { mass: 1e-310, ..p }).starts_with("mass: "));
        assert!(msg(QuadParams { mass: 1e308, ..p }).starts_with("mass: "));
        let rigid = |inertia: [f64; 3]| QuadParams { inertia, ..p }.check_rigid_body();
        assert!(rigid([1.0, 2.0, 3.5])
            .unwrap_err()
            .to_string()
            .starts_with("inertia: "));
        assert!(rigid([3.5, 1.0, 2.0]).is_err());
        assert!(rigid([1.0, 3.5, 2.0]).is_err());
        rigid([0.1, 0.2, 0.1 + 0.2]).unwrap(); // a flat plate (Iz = Ix + Iy) is a rigid body
        let q = p;
        assert!(QuadParams::new(
            q.mass,
            q.arm,
            [1.0, 2.0, 3.5],
            q.yaw_coeff,
            q.g,
            None,
            q.layout
        )
        .is_err());
        assert!(Layout::parse("h").is_err());
    }
}
