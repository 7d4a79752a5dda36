//! Vehicle effects carried by [`crate::params::QuadParams`]: first-order motor lag, rotor and
//! parasitic drag, angular damping (README, "Vehicle effects"; `docs/effects.md`). All zero by
//! default (off): the vehicle is then the ideal rigid body of the conventions.

use crate::error::{Error, Result};

/// The effect coefficients of a vehicle (SI units; all zero: off).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Effects {
    /// Time constant of every rotor's first-order lag, s (0: instant).
    pub motor_tau: f64,
    /// Rotor-drag coefficients (kx, ky, kz) on the body-frame air-relative velocity, N s/m.
    pub drag: [f64; 3],
    /// Parasitic drag `½ ρ C_d A`, kg/m: force `−c |v_rel| v_rel`.
    pub drag_quadratic: f64,
    /// Angular damping (kp, kq, kr) on the body rates, N m s/rad.
    pub angular_drag: [f64; 3],
}

/// The effect fields, as Python spells them (one definition: `_core.EFFECT_FIELDS`).
pub const EFFECT_FIELDS: [&str; 4] = ["motor_tau", "drag", "drag_quadratic", "angular_drag"];

impl Effects {
    /// Every effect off.
    pub const NONE: Effects = Effects {
        motor_tau: 0.0,
        drag: [0.0; 3],
        drag_quadratic: 0.0,
        angular_drag: [0.0; 3],
    };

    /// True when no effect is on (the vehicle is the ideal rigid body).
    pub fn is_off(&self) -> bool {
        *self == Effects::NONE || (self.motor_tau == 0.0 && !self.has_drag())
    }

    /// True when the rotors lag (16 states).
    pub fn has_motors(&self) -> bool {
        self.motor_tau > 0.0
    }

    /// True when some drag coefficient is non-zero (the vehicle then feels the wind).
    pub fn has_drag(&self) -> bool {
        self.drag.iter().any(|&k| k != 0.0)
            || self.drag_quadratic != 0.0
            || self.angular_drag.iter().any(|&k| k != 0.0)
    }

    /// Every coefficient finite and ≥ 0; errors name the field (`drag[1]`, ...).
    pub fn validate(&self) -> Result<()> {
        // The names are made only for an error (this runs once per dispersed vehicle).
        let check = |name: &dyn Fn() -> String, v: f64| -> Result<()> {
            if !(v.is_finite() && v >= 0.0) {
                Err(Error::value(
                    name(),
                    format!("must be a finite number >= 0, got {v}"),
                ))
            } else if v != 0.0 && !v.is_normal() {
                Err(Error::value(
                    name(),
                    format!("must be 0 or a normal number (not subnormal), got {v:e}"),
                ))
            } else {
                Ok(())
            }
        };
        check(&|| "motor_tau".into(), self.motor_tau)?;
        for (i, &k) in self.drag.iter().enumerate() {
            check(&|| format!("drag[{i}]"), k)?;
        }
        check(&|| "drag_quadratic".into(), self.drag_quadratic)?;
        for (i, &k) in self.angular_drag.iter().enumerate() {
            check(&|| format!("angular_drag[{i}]"), k)?;
        }
        Ok(())
    }

    /// The coefficients' effects on a vehicle of mass `mass` and inertias `inertia` are finite
    /// numbers (k / m, c / m, k_ω / I, 1 / τ): huge coefficients are refused, naming the field.
    pub fn check_scale(&self, mass: f64, inertia: &[f64; 3]) -> Result<()> {
        let bad = |name: &dyn Fn() -> String, what: &str, v: f64| -> Result<()> {
            if v.is_finite() {
                Ok(())
            } else {
                Err(Error::value(
                    name(),
                    format!("out of range: {what} = {v:e} is not finite"),
                ))
            }
        };
        for k in 0..3 {
            bad(&|| format!("drag[{k}]"), "k / m", self.drag[k] / mass)?;
            bad(
                &|| format!("angular_drag[{k}]"),
                "k / I",
                self.angular_drag[k] / inertia[k],
            )?;
        }
        bad(
            &|| "drag_quadratic".into(),
            "c / m",
            self.drag_quadratic / mass,
        )?;
        if self.motor_tau > 0.0 {
            bad(&|| "motor_tau".into(), "1 / τ", 1.0 / self.motor_tau)?;
        }
        Ok(())
    }

    /// Sourced effect values of a preset (README, "Presets"), for `preset(name, effects=True)`.
    pub fn preset(name: &str) -> Result<Effects> {
        match name {
            // Luukkonen 2011, table 1: drag force coefficients Ax = Ay = Az = 0.25 kg/s (a
            // linear drag on the velocity, isotropic). No motor time constant is published.
            "f450" => Ok(Effects {
                drag: [0.25; 3],
                ..Effects::NONE
            }),
            // Rotor drag: Förster 2015 (ETH), K_aero = diag(9.1785, 9.1785, 10.311)e-7 kg/rad
            // times the summed rotor speed, here at the preset's hover (4 x 2272.8 rad/s with the
            // thrust constant 1.2819184e-8 N s^2 of CrazyS): kx = ky = 8.344e-3, kz = 9.374e-3
            // N s/m. Motor lag: CrazyS (Silano et al., MED 2018), time constant 0.0125 s (rising).
            "crazyflie" => Ok(Effects {
                motor_tau: 0.0125,
                drag: [8.344e-3, 8.344e-3, 9.374e-3],
                ..Effects::NONE
            }),
            _ => Err(Error::value("preset", format!("unknown preset {name:?}"))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn off_by_default_and_validated() {
        assert!(Effects::default().is_off());
        let bad = Effects {
            drag: [0.0, -1.0, 0.0],
            ..Effects::NONE
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .starts_with("drag[1]: "));
        let nan = Effects {
            motor_tau: f64::NAN,
            ..Effects::NONE
        };
        assert!(nan
            .validate()
            .unwrap_err()
            .to_string()
            .starts_with("motor_tau: "));
        assert!(Effects::preset("crazyflie").unwrap().has_motors());
        assert!(!Effects::preset("f450").unwrap().is_off());
    }
}
