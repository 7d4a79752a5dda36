//! The flight kernel: one loop that flies blocks of runs, whatever the plant, the inputs and
//! what is recorded.
//!
//! * [`lanes`]: `Lanes<W>`, `W` runs side by side, and their `Flags<W>`; [`LANES`] runs per
//!   block.
//! * [`sincos`]: the kernels' sin and cos (≤ 1 ulp, the same bits at any width).
//! * [`vehicle`]: per-vehicle constants, the mixer and rotor clipping.
//! * [`plant`]: the plant pieces ([`plant::RigidBody`], [`plant::Linear6`]) behind one trait.
//! * [`step`]: the one RK4 step, its per-lane status, and the rule that applies it.
//! * [`fly`]: the loop, with its input policy ([`fly::Drive`]: [`open_loop::FromArrays`],
//!   [`feedback::Feedback`]), disturbances and observer.
//! * [`sensor`], [`estimator`]: the measurement model and the steady-state Kalman filter, with
//!   the estimating policy [`estimator::Estimating`] (off unless asked for).
//! * [`status`], [`envelope`], [`cancel`], [`fleet`]: how a run ends, the envelope that ends it,
//!   the token that stops the work, and the runs of a block.
//!
//! No fused multiply-add is used and every operation is lane-local, so results are bit-identical
//! for any SIMD level (one run-time dispatch: [`crate::simd::dispatch`]), any thread count and
//! any position of a run in a batch.

pub mod cancel;
pub mod envelope;
pub mod estimator;
pub mod feedback;
pub mod fleet;
pub mod fly;
pub mod lanes;
pub mod motors;
pub mod open_loop;
pub mod plant;
pub mod sensor;
pub mod sincos;
pub mod status;
pub mod step;
pub mod vehicle;
pub mod weather;

pub use lanes::{Lanes, LANES};

use fleet::PlantKind;
use fly::{fly, Disturb, Drive, Flight, Observer, Outcome};
use motors::Rotors;
use plant::{Plant, State};
use vehicle::VehicleLanes;

struct Block<'f, 'c, P, D, X, O, M> {
    flight: &'f Flight<'c>,
    plant: P,
    v: &'f VehicleLanes<LANES>,
    x0: State<LANES>,
    lanes: usize,
    drive: &'f mut D,
    disturb: &'f mut X,
    obs: &'f mut O,
    motors: &'f mut M,
}

impl<P: Plant<LANES>, D: Drive<LANES>, X: Disturb<LANES>, O: Observer<LANES>, M: Rotors<LANES>>
    crate::simd::Kernel for Block<'_, '_, P, D, X, O, M>
{
    type Output = Outcome<LANES>;
    #[inline(always)]
    fn run<const WIDE: usize>(self) -> Outcome<LANES> {
        fly(
            self.flight,
            &self.plant,
            self.v,
            self.x0,
            self.lanes,
            self.drive,
            self.disturb,
            self.obs,
            self.motors,
        )
    }
}

/// Fly one block of [`LANES`] runs (`lanes` of them real) with the plant `kind`, compiled for the
/// CPU's best vector level. Lagged rotors ([`motors::Lagged`], the vehicle effects on) fly the
/// plant with its effects ([`plant::RigidAero`], [`plant::LinearAero`]); instant rotors the
/// ideal one.
#[allow(clippy::too_many_arguments)]
pub fn fly_block<D: Drive<LANES>, X: Disturb<LANES>, O: Observer<LANES>, M: Rotors<LANES>>(
    kind: PlantKind,
    flight: &Flight,
    v: &VehicleLanes<LANES>,
    x0: State<LANES>,
    lanes: usize,
    drive: &mut D,
    disturb: &mut X,
    obs: &mut O,
    motors: &mut M,
) -> Outcome<LANES> {
    use crate::simd::dispatch;
    macro_rules! go {
        ($plant:expr) => {
            dispatch(Block {
                flight,
                plant: $plant,
                v,
                x0,
                lanes,
                drive,
                disturb,
                obs,
                motors,
            })
        };
    }
    match kind {
        PlantKind::Nonlinear => go!(M::Rigid::default()),
        PlantKind::Linear => go!(M::Linear::default()),
    }
}
