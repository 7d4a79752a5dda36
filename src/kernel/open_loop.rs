//! The open-loop input policy: inputs read from arrays (rotor forces, clipped and mixed, or the
//! wrench as given), held over each step.

use super::fly::{Command, Drive};
use super::lanes::{lane_run, Flags, Lanes};
use super::plant::State;
use super::vehicle::{clip_lanes, clip_mask, mix_lanes, VehicleLanes};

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
pub struct FromArrays<'a, const W: usize> {
    data: &'a [f64],
    layout: InputLayout,
    kind: InputKind,
    steps: usize,
    first: usize,
    lanes: usize,
    /// The step last read (its command is what [`Drive::last`] rebuilds).
    last: usize,
    /// A constant input, clipped and mixed once: the wrench and the saturation mask.
    fixed: ([Lanes<W>; 4], Flags<W>),
}

impl<'a, const W: usize> FromArrays<'a, W> {
    /// The inputs of the block whose lane 0 is run `first` (`lanes` of them fly) for a run of
    /// `steps` steps, flown by the vehicles `v`.
    pub fn new(
        data: &'a [f64],
        layout: InputLayout,
        kind: InputKind,
        steps: usize,
        first: usize,
        lanes: usize,
        v: &VehicleLanes<W>,
    ) -> Self {
        let mut me = FromArrays {
            data,
            layout,
            kind,
            steps,
            first,
            lanes,
            last: 0,
            fixed: ([Lanes::splat(0.0); 4], [0; W]),
        };
        if layout == InputLayout::Constant {
            me.fixed = me.wrench(&me.read(0), v);
        }
        me
    }

    /// The inputs of step `k`, per lane.
    #[inline(always)]
    fn read(&self, k: usize) -> [Lanes<W>; 4] {
        let mut u = [Lanes::<W>::splat(0.0); 4];
        match self.layout {
            InputLayout::Constant | InputLayout::Shared => {
                let o = if self.layout == InputLayout::Shared {
                    k * 4
                } else {
                    0
                };
                for j in 0..4 {
                    u[j] = Lanes::splat(self.data[o + j]);
                }
            }
            InputLayout::PerRun => {
                for i in 0..W {
                    let o = (lane_run(self.first, self.lanes, i) * self.steps + k) * 4;
                    for j in 0..4 {
                        u[j].0[i] = self.data[o + j];
                    }
                }
            }
        }
        u
    }

    /// The wrench of inputs `u` and the lanes where a rotor force was clipped.
    #[inline(always)]
    fn wrench(&self, u: &[Lanes<W>; 4], v: &VehicleLanes<W>) -> ([Lanes<W>; 4], Flags<W>) {
        if self.kind == InputKind::RotorForces {
            let (fc, s) = clip_lanes(v, u);
            (mix_lanes(v, &fc), s)
        } else {
            (*u, [0; W])
        }
    }
}

impl<const W: usize> Drive<W> for FromArrays<'_, W> {
    const COUNT_FAILED_STEPS: bool = false;

    #[inline(always)]
    fn command(
        &mut self,
        k: usize,
        _: &State<W>,
        v: &VehicleLanes<W>,
    ) -> ([Lanes<W>; 4], Flags<W>) {
        self.last = k;
        if self.layout == InputLayout::Constant {
            return self.fixed;
        }
        let u = self.read(k);
        self.wrench(&u, v)
    }

    #[inline(always)]
    fn rotors(
        &mut self,
        k: usize,
        _: &State<W>,
        _: &[Lanes<W>; 4],
        v: &VehicleLanes<W>,
    ) -> ([Lanes<W>; 4], Flags<W>) {
        self.last = k;
        let u = self.read(if self.layout == InputLayout::Constant {
            0
        } else {
            k
        });
        if self.kind == InputKind::RotorForces {
            clip_lanes(v, &u)
        } else {
            // a wrench input is used as given: its rotor forces M⁻¹ w, not clipped
            let m = &v.fx.mixer_inv;
            let mut f = [Lanes::splat(0.0); 4];
            for r in 0..4 {
                f[r] = (m[r][0] * u[0] + m[r][1] * u[1]) + (m[r][2] * u[2] + m[r][3] * u[3]);
            }
            (f, [0; W])
        }
    }

    fn last(&self, v: &VehicleLanes<W>) -> Command<W> {
        let u = self.read(self.last);
        let mut cmd = Command {
            u,
            f: u,
            sat: [[false; W]; 4],
        };
        if self.kind == InputKind::RotorForces {
            cmd.f = clip_lanes(v, &u).0;
            cmd.sat = clip_mask(&cmd.f, &u);
        }
        cmd
    }
}
