//! The runs of a block: which plant flies, the vehicles (one for all runs or one per run), and
//! the lanes of a block built from them.

use super::lanes::{gather, lane_run, LANES};
use super::plant::State;
use super::vehicle::{Vehicle, VehicleLanes};
use crate::error::{Error, Result};

/// Which plant flies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlantKind {
    /// The Newton–Euler rigid body ([`super::plant::RigidBody`]).
    Nonlinear,
    /// The paper's (corrected) linear 6DOF model of the flown vehicle ([`super::plant::Linear6`]).
    Linear,
}

/// The plant names, as Python spells them.
pub const PLANT_NAMES: [&str; 2] = ["nonlinear", "linear"];

impl PlantKind {
    /// Parse `"nonlinear"` or `"linear"`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "nonlinear" => Ok(PlantKind::Nonlinear),
            "linear" => Ok(PlantKind::Linear),
            _ => Err(Error::value(
                "plant",
                format!("unknown plant {s:?}; expected \"nonlinear\" or \"linear\""),
            )),
        }
    }
}

/// The vehicles flown: one for every run, or one per run.
#[derive(Debug, Clone, Copy)]
pub enum Fleet<'a> {
    /// The same vehicle for every run.
    One(&'a Vehicle),
    /// One vehicle per run.
    PerRun(&'a [Vehicle]),
}

/// The lanes of the block of runs `first .. first + lanes`: vehicles and initial states
/// (`x0`: one state of 12, or N × 12 when `x0_per_run`). Padding lanes repeat the last run.
pub fn block_lanes(
    fleet: Fleet,
    x0: &[f64],
    x0_per_run: bool,
    first: usize,
    lanes: usize,
) -> (VehicleLanes<LANES>, State<LANES>) {
    let pl = match fleet {
        Fleet::One(p) => VehicleLanes::splat(p),
        Fleet::PerRun(ps) => {
            let mut pl = VehicleLanes::splat(&ps[lane_run(first, lanes, 0)]);
            for i in 1..LANES {
                pl.set_lane(i, &ps[lane_run(first, lanes, i)]);
            }
            pl
        }
    };
    let x = gather(x0, x0_per_run, first, lanes);
    (pl, x)
}

/// The columns of a per-run vehicle table (closed loop `p_true`), in order.
pub const FLEET_COLUMNS: [&str; 16] = [
    "mass",
    "Ix",
    "Iy",
    "Iz",
    "arm",
    "yaw_coeff",
    "g",
    "max_rotor_force",
    "motor_tau",
    "drag_x",
    "drag_y",
    "drag_z",
    "drag_quadratic",
    "angular_drag_p",
    "angular_drag_q",
    "angular_drag_r",
];

/// Vehicles from a row-major table of [`FLEET_COLUMNS`] (`max_rotor_force` inf: none) with the
/// given layout. Errors name `"{arg}[i].field"`.
pub fn fleet_from_table(
    arg: &str,
    table: &[f64],
    layout: crate::params::Layout,
) -> Result<Vec<Vehicle>> {
    let w = FLEET_COLUMNS.len();
    if !table.len().is_multiple_of(w) {
        return Err(Error::value(
            arg,
            format!("a vehicle table must have {w} columns {FLEET_COLUMNS:?}"),
        ));
    }
    table
        .chunks_exact(w)
        .enumerate()
        .map(|(i, r)| {
            let p = crate::params::QuadParams {
                mass: r[0],
                inertia: [r[1], r[2], r[3]],
                arm: r[4],
                yaw_coeff: r[5],
                g: r[6],
                max_rotor_force: if r[7].is_infinite() && r[7] > 0.0 {
                    None
                } else {
                    Some(r[7])
                },
                layout,
                effects: crate::effects::Effects {
                    motor_tau: r[8],
                    drag: [r[9], r[10], r[11]],
                    drag_quadratic: r[12],
                    angular_drag: [r[13], r[14], r[15]],
                },
            };
            Vehicle::new(&p).map_err(|e| match e {
                Error::Value { arg: a, msg } => Error::value(format!("{arg}[{i}].{a}"), msg),
                other => other,
            })
        })
        .collect()
}
