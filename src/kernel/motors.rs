//! The rotors of a block: instant (the produced force is the command), or a first-order lag
//! per rotor whose produced forces are part of the state.
//!
//! Over a step the command `F_c` is held, so a lagged rotor's force is known in closed form,
//! `F(t) = F_c + (F(0) − F_c) e^(−t/τ)`: the RK4 stages use it at their times 0, dt/2 and dt
//! and the step ends at `F(dt)`. The motor is exact for any dt/τ (no stiffness limit); τ = 0
//! gives `e^(−∞) = 0`, the command itself.

use super::lanes::Lanes;
use super::plant::{Linear6, LinearAero, Plant, RigidAero, RigidBody};
use super::vehicle::VehicleLanes;

/// The rotors of a block, and the plants they fly (instant rotors: the ideal plants; lagged
/// rotors: the plants with the vehicle effects).
pub trait Rotors<const W: usize> {
    /// True for lagged rotors (the loop then asks [`Rotors::stages`] and [`Rotors::take`]).
    const LAG: bool;
    /// The rigid body these rotors fly.
    type Rigid: Plant<W> + Default;
    /// The linear 6DOF plant these rotors fly.
    type Linear: Plant<W> + Default;
    /// The produced forces at the start of the step.
    fn produced(&self) -> &[Lanes<W>; 4];
    /// The produced forces at t = 0, dt/2 and dt under the command `fc`.
    fn stages(&self, fc: &[Lanes<W>; 4]) -> [[Lanes<W>; 4]; 3];
    /// The produced forces at the stage times under a command that varies within the step
    /// (`fc[s]` at stage time s): instant rotors produce it; a lagged lane follows the
    /// command at the step's start, `fc[0]`, held over the step.
    fn stages_of(&self, fc: &[[Lanes<W>; 4]; 3]) -> [[Lanes<W>; 4]; 3];
    /// Move to `end` in the lanes that took their step.
    fn take(&mut self, end: &[Lanes<W>; 4], take: &[bool; W]);
}

/// Instant rotors (no state).
pub struct Instant;

impl<const W: usize> Rotors<W> for Instant {
    const LAG: bool = false;
    type Rigid = RigidBody;
    type Linear = Linear6;
    #[inline(always)]
    fn produced(&self) -> &[Lanes<W>; 4] {
        // Never read by the loop for instant rotors; a zero block of the right width.
        zero_forces::<W>()
    }
    #[inline(always)]
    fn stages(&self, fc: &[Lanes<W>; 4]) -> [[Lanes<W>; 4]; 3] {
        [*fc; 3]
    }
    #[inline(always)]
    fn stages_of(&self, fc: &[[Lanes<W>; 4]; 3]) -> [[Lanes<W>; 4]; 3] {
        *fc
    }
    #[inline(always)]
    fn take(&mut self, _: &[Lanes<W>; 4], _: &[bool; W]) {}
}

fn zero_forces<const W: usize>() -> &'static [Lanes<W>; 4] {
    struct Zero<const W: usize>;
    impl<const W: usize> Zero<W> {
        const VALUE: [Lanes<W>; 4] = [Lanes([0.0; W]); 4];
    }
    &Zero::<W>::VALUE
}

/// First-order lagged rotors: the produced forces per lane and the decays of half and a full
/// step, `e^(−dt/(2τ))` and `e^(−dt/τ)`, of each lane's τ.
#[derive(Debug, Clone, Copy)]
pub struct Lagged<const W: usize> {
    f: [Lanes<W>; 4],
    half: Lanes<W>,
    full: Lanes<W>,
    /// Lanes whose rotors are instant (τ = 0): every stage uses the command.
    instant: [bool; W],
}

impl<const W: usize> Lagged<W> {
    /// Rotors starting at `f0`, with the time constants of `v`, for steps of `dt`.
    pub fn new(v: &VehicleLanes<W>, f0: [Lanes<W>; 4], dt: f64) -> Self {
        let mut half = Lanes::splat(0.0);
        let mut full = Lanes::splat(0.0);
        let mut instant = [false; W];
        for i in 0..W {
            let tau = v.fx.motor_tau.0[i];
            instant[i] = !(tau > 0.0);
            if !instant[i] {
                half.0[i] = (-(0.5 * dt) / tau).exp();
                full.0[i] = (-dt / tau).exp();
            }
        }
        Lagged {
            f: f0,
            half,
            full,
            instant,
        }
    }

    /// The hover forces m g / 4 of each lane's vehicle (the default start).
    pub fn hover(v: &VehicleLanes<W>) -> [Lanes<W>; 4] {
        [v.fx.hover_force; 4]
    }
}

impl<const W: usize> Rotors<W> for Lagged<W> {
    const LAG: bool = true;
    type Rigid = RigidAero;
    type Linear = LinearAero;
    #[inline(always)]
    fn produced(&self) -> &[Lanes<W>; 4] {
        &self.f
    }
    #[inline(always)]
    fn stages(&self, fc: &[Lanes<W>; 4]) -> [[Lanes<W>; 4]; 3] {
        let mut out = [self.f; 3];
        for r in 0..4 {
            let gap = self.f[r] - fc[r];
            out[1][r] = fc[r] + gap * self.half;
            out[2][r] = fc[r] + gap * self.full;
            for i in 0..W {
                if self.instant[i] {
                    // τ = 0: the command at every stage (and the step ends at it)
                    for st in out.iter_mut() {
                        st[r].0[i] = fc[r].0[i];
                    }
                }
            }
        }
        out
    }
    #[inline(always)]
    fn stages_of(&self, fc: &[[Lanes<W>; 4]; 3]) -> [[Lanes<W>; 4]; 3] {
        let mut out = self.stages(&fc[0]);
        for (s, st) in out.iter_mut().enumerate() {
            for r in 0..4 {
                for i in 0..W {
                    if self.instant[i] {
                        st[r].0[i] = fc[s][r].0[i];
                    }
                }
            }
        }
        out
    }
    #[inline(always)]
    fn take(&mut self, end: &[Lanes<W>; 4], take: &[bool; W]) {
        for r in 0..4 {
            for i in 0..W {
                if take[i] {
                    self.f[r].0[i] = end[r].0[i];
                }
            }
        }
    }
}
