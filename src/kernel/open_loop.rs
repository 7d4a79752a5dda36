//! The open-loop input policy: inputs read from arrays (rotor forces, clipped and mixed, or the
//! wrench as given), held over each step.

use super::fly::{Command, Drive};
use super::lanes::Lanes;
use super::plant::State;
use super::vehicle::{clip_lanes, mix_lanes, VehicleLanes};

/// The layout of an input array.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputLayout {
    /// The same 4 values at every step for every run.
    Constant,
    /// A sequence T × 4 shared by all runs.
    Shared,
    /// One sequence per run: N × T × 4.
    PerRun,
}

/// What the input array holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputKind {
    /// Rotor forces `[F1..F4]`, clipped to `[0, max_rotor_force]` before use (counted).
    RotorForces,
    /// Wrench `[T, τx, τy, τz]`, used as given (no clipping, saturation counts stay 0).
    Wrench,
}

/// Inputs of one block read from a flat row-major array.
#[derive(Debug, Clone, Copy)]
pub struct FromArrays<'a> {
    /// The input values.
    pub data: &'a [f64],
    /// Their layout.
    pub layout: InputLayout,
    /// What they are.
    pub kind: InputKind,
    /// Number of steps T (the per-run stride).
    pub steps: usize,
    /// The run of lane 0 (per-run inputs).
    pub first: usize,
    /// Lanes that fly (padding lanes read the last one's inputs).
    pub lanes: usize,
}

impl FromArrays<'_> {
    #[inline(always)]
    fn read<const W: usize>(&self, k: usize, v: &VehicleLanes<W>, cmd: &mut Command<W>) {
        let mut u = [Lanes::<W>::splat(0.0); 4];
        for i in 0..W {
            let o = match self.layout {
                InputLayout::Constant => 0,
                InputLayout::Shared => k * 4,
                InputLayout::PerRun => ((self.first + i.min(self.lanes - 1)) * self.steps + k) * 4,
            };
            for j in 0..4 {
                u[j].0[i] = self.data[o + j];
            }
        }
        cmd.u = u;
        if self.kind == InputKind::RotorForces {
            let (fc, s) = clip_lanes(v, &u);
            cmd.f = fc;
            cmd.any_sat = s;
            cmd.wrench = mix_lanes(v, &fc);
        } else {
            cmd.f = u;
            cmd.wrench = u;
        }
    }
}

impl<const W: usize> Drive<W> for FromArrays<'_> {
    const COUNT_FAILED_STEPS: bool = false;

    #[inline(always)]
    fn command(&mut self, k: usize, _: &State<W>, v: &VehicleLanes<W>, cmd: &mut Command<W>) {
        // A constant input is read (clipped and mixed) once.
        if self.layout != InputLayout::Constant || k == 0 {
            self.read(k, v, cmd);
        }
    }
}
