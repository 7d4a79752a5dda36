//! The closed-loop input policy: state feedback through the nominal mixer, with saturation.

use super::fly::{Command, Drive};
use super::lanes::{gather, Flags, Lanes};
use super::plant::State;
use super::vehicle::{clip_mask, mix_lanes, VehicleLanes};
use crate::error::{Error, Result};
use crate::params::QuadParams;
use crate::validate::all_finite;
use nalgebra::DMatrix;

/// The controller: gain, nominal inverse mixer, nominal hover thrust, control period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Controller {
    /// K (4 × 12), row-major.
    pub k: [[f64; 12]; 4],
    /// M_nom⁻¹, row-major.
    pub minv: [[f64; 4]; 4],
    /// m_nom g_nom.
    pub thrust0: f64,
    /// Control period in plant steps (≥ 1).
    pub every: usize,
    /// The gain on the produced rotor forces (columns 12..16 of a 4 × 16 gain), if any: the
    /// controller then feeds back `F − F_hover,nom` of lagged motors.
    pub k_motors: Option<[[f64; 4]; 4]>,
    /// The nominal hover force of one rotor, m g / 4 (the produced forces' setpoint).
    pub force0: f64,
}

impl Controller {
    /// From a 4 × 12 gain (`u = −K (x − x_ref)`) or a 4 × 16 gain that also feeds back the
    /// produced rotor forces (lagged motors), the nominal vehicle and the control period.
    pub fn new(k: &DMatrix<f64>, nominal: &QuadParams, every: usize) -> Result<Self> {
        if k.nrows() != 4 || !(k.ncols() == 12 || k.ncols() == 16) {
            return Err(Error::value(
                "K",
                format!(
                    "must be 4 x 12 (or 4 x 16 with motor states), got {} x {}",
                    k.nrows(),
                    k.ncols()
                ),
            ));
        }
        all_finite("K", k.as_slice())?;
        nominal.validate()?;
        if every == 0 {
            return Err(Error::value("control_every", "must be >= 1"));
        }
        let mi = nominal.mixer_inverse();
        Ok(Controller {
            k: std::array::from_fn(|i| std::array::from_fn(|j| k[(i, j)])),
            minv: std::array::from_fn(|i| std::array::from_fn(|j| mi[(i, j)])),
            thrust0: nominal.mass * nominal.g,
            every,
            k_motors: (k.ncols() == 16)
                .then(|| std::array::from_fn(|i| std::array::from_fn(|j| k[(i, 12 + j)]))),
            force0: nominal.hover_force(),
        })
    }
}

/// Setpoints.
#[derive(Debug, Clone, Copy)]
pub enum Setpoint<'a> {
    /// One full state (12) for every run and step.
    Fixed(&'a [f64]),
    /// A full-state series (T × 12) shared by every run.
    Series(&'a [f64]),
    /// One full state per run (N × 12).
    PerRun(&'a [f64]),
}

/// Feed-forward added to U.
#[derive(Debug, Clone, Copy)]
pub enum Feedforward<'a> {
    /// None.
    Zero,
    /// One (4) for every step.
    Fixed(&'a [f64]),
    /// A series (T × 4).
    Series(&'a [f64]),
    /// A series at every half step, t = j dt/2 for j = 0 ..= 2T ((2T+1) × 4): evaluated at the
    /// RK4 stage times of every step (t_k, t_k + dt/2, t_k + dt) and added to the feedback
    /// held since the last control instant (a trajectory's feed-forward wrench; the commanded
    /// rotor forces then vary within the step).
    Staged(&'a [f64]),
}

impl Feedforward<'_> {
    /// True for a feed-forward evaluated at the RK4 stage times.
    pub fn is_staged(&self) -> bool {
        matches!(self, Feedforward::Staged(_))
    }
}

/// State feedback for one block: U = −K (x − x_ref[k]) + ff[k], F = M_nom⁻¹ (U + [m g, 0, 0, 0])
/// clipped to `[0, fmax]` of the flown vehicle, recomputed every `every` steps and held between.
#[derive(Debug, Clone, Copy)]
pub struct Feedback<'a, const W: usize> {
    ctrl: &'a Controller,
    setpoint: Setpoint<'a>,
    feedforward: Feedforward<'a>,
    per_run: Option<State<W>>,
    /// The last command; its clipping mask is filled only under a staged feed-forward (else
    /// [`Drive::last`] derives it from `raw`).
    cmd: Command<W>,
    /// The rotor forces of the last command before clipping.
    raw: [Lanes<W>; 4],
    any_sat: Flags<W>,
    /// K (x − x_ref) (and the motor feedback) of the last control instant.
    ke: [Lanes<W>; 4],
}

impl<'a, const W: usize> Feedback<'a, W> {
    /// The feedback of the block whose lane 0 is run `first` (`lanes` of them fly).
    pub fn new(
        ctrl: &'a Controller,
        setpoint: Setpoint<'a>,
        feedforward: Feedforward<'a>,
        first: usize,
        lanes: usize,
    ) -> Self {
        let per_run = match setpoint {
            Setpoint::PerRun(r) => Some(gather(r, true, first, lanes)),
            _ => None,
        };
        Feedback {
            ctrl,
            setpoint,
            feedforward,
            per_run,
            cmd: Command::default(),
            raw: [Lanes::splat(0.0); 4],
            any_sat: [0; W],
            ke: [Lanes::splat(0.0); 4],
        }
    }
}

impl<const W: usize> Feedback<'_, W> {
    /// The rotor forces of the last command (clipped), without building its clipping mask.
    #[inline(always)]
    pub fn forces(&self) -> &[Lanes<W>; 4] {
        &self.cmd.f
    }

    /// True when its feed-forward is evaluated at the RK4 stage times.
    #[inline(always)]
    pub fn is_staged(&self) -> bool {
        self.feedforward.is_staged()
    }

    /// Recompute the feedback K (x − x_ref) at a control instant (every `every` steps; held
    /// between), and the command from it and the feed-forward `ff`.
    #[inline(always)]
    fn update(
        &mut self,
        k: usize,
        x: &State<W>,
        produced: Option<&[Lanes<W>; 4]>,
        pl: &VehicleLanes<W>,
    ) {
        let ctrl = self.ctrl;
        if is_instant(k, ctrl.every) {
            let r: State<W> = match self.setpoint {
                Setpoint::Fixed(r) => splat12(r),
                Setpoint::Series(r) => splat12(&r[k * 12..k * 12 + 12]),
                Setpoint::PerRun(_) => self.per_run.unwrap_or([Lanes::splat(0.0); 12]),
            };
            let mut e = [Lanes::splat(0.0); 12];
            each!(J in [0 1 2 3 4 5 6 7 8 9 10 11] {
                e[J] = x[J] - r[J];
            });
            // Written out (rows and columns): as loops, LLVM vectorized the last two rows of
            // the product across lanes and rows at once, in reversed half-width pieces (three
            // instructions per multiply-add instead of one); the sums are the same, in order.
            let mut ke = [Lanes::splat(0.0); 4];
            each!(A in [0 1 2 3] {
                let row = &ctrl.k[A];
                let mut s = Lanes::splat(0.0);
                each!(J in [0 1 2 3 4 5 6 7 8 9 10 11] {
                    s = s + Lanes::splat(row[J]) * e[J];
                });
                if let (Some(km), Some(f)) = (&ctrl.k_motors, produced) {
                    for j in 0..4 {
                        s = s + Lanes::splat(km[A][j]) * (f[j] - Lanes::splat(ctrl.force0));
                    }
                }
                ke[A] = s;
            });
            self.ke = ke;
            let ff: [f64; 4] = match self.feedforward {
                Feedforward::Zero => [0.0; 4],
                Feedforward::Fixed(v) => [v[0], v[1], v[2], v[3]],
                Feedforward::Series(v) => [v[k * 4], v[k * 4 + 1], v[k * 4 + 2], v[k * 4 + 3]],
                Feedforward::Staged(v) => [v[k * 8], v[k * 8 + 1], v[k * 8 + 2], v[k * 8 + 3]],
            };
            self.any_sat = self.mix(&ff, pl);
        }
    }

    /// The command U = ff − K e and its clipped rotor forces F = M_nom⁻¹ (U + [m g, 0, 0, 0])
    /// into `cmd` (the forces before clipping into `raw`); per lane whether any rotor was
    /// clipped. The per-rotor mask is not stored here: written byte by byte every step, it cost
    /// more than the clipping (see [`clip_mask`]).
    #[inline(always)]
    fn mix(&mut self, ff: &[f64; 4], pl: &VehicleLanes<W>) -> Flags<W> {
        let ctrl = self.ctrl;
        let u: [Lanes<W>; 4] = std::array::from_fn(|a| Lanes::splat(ff[a]) - self.ke[a]);
        let shifted = [u[0] + Lanes::splat(ctrl.thrust0), u[1], u[2], u[3]];
        let mut any = [0; W];
        each!(R in [0 1 2 3] {
            let row = &ctrl.minv[R];
            let raw = ((Lanes::splat(row[0]) * shifted[0] + Lanes::splat(row[1]) * shifted[1])
                + Lanes::splat(row[2]) * shifted[2])
                + Lanes::splat(row[3]) * shifted[3];
            let mut f = raw;
            for i in 0..W {
                let v = raw.0[i];
                let c = v.max(0.0).min(pl.fmax.0[i]);
                any[i] |= (c != v) as u64;
                f.0[i] = c;
            }
            self.raw[R] = raw;
            self.cmd.f[R] = f;
        });
        self.cmd.u = u;
        any
    }

    /// The clipped rotor forces at the three RK4 stage times of step `k` under a staged
    /// feed-forward (the command recorded is the one at t_k), and per lane whether any rotor
    /// was clipped at any stage.
    #[inline(always)]
    fn staged_forces(
        &mut self,
        v: &[f64],
        k: usize,
        x: &State<W>,
        produced: Option<&[Lanes<W>; 4]>,
        pl: &VehicleLanes<W>,
    ) -> ([[Lanes<W>; 4]; 3], Flags<W>) {
        self.update(k, x, produced, pl);
        let at = |j: usize| [v[j * 4], v[j * 4 + 1], v[j * 4 + 2], v[j * 4 + 3]];
        let mut f = [[Lanes::splat(0.0); 4]; 3];
        let mut any = [0; W];
        let mut clipped = [[false; W]; 4];
        // Stages at t_k + dt and t_k + dt/2 first, then t_k: `cmd` ends as the command at t_k,
        // its clipping mask that of any stage (as the saturated-step count).
        for s in [2, 1, 0] {
            let sat = self.mix(&at(2 * k + s), pl);
            f[s] = self.cmd.f;
            let mask = clip_mask(&self.cmd.f, &self.raw);
            for i in 0..W {
                any[i] |= sat[i];
                for (c, m) in clipped.iter_mut().zip(&mask) {
                    c[i] |= m[i];
                }
            }
        }
        self.cmd.sat = clipped;
        self.any_sat = any;
        (f, any)
    }
}

#[inline(always)]
fn splat12<const W: usize>(r: &[f64]) -> State<W> {
    let mut out = [Lanes::splat(0.0); 12];
    for j in 0..12 {
        out[j] = Lanes::splat(r[j]);
    }
    out
}

impl<const W: usize> Drive<W> for Feedback<'_, W> {
    const COUNT_FAILED_STEPS: bool = true;

    #[inline(always)]
    fn command(
        &mut self,
        k: usize,
        x: &State<W>,
        pl: &VehicleLanes<W>,
    ) -> ([Lanes<W>; 4], Flags<W>) {
        self.update(k, x, None, pl);
        (mix_lanes(pl, &self.cmd.f), self.any_sat)
    }

    #[inline(always)]
    fn rotors(
        &mut self,
        k: usize,
        x: &State<W>,
        produced: &[Lanes<W>; 4],
        pl: &VehicleLanes<W>,
    ) -> ([Lanes<W>; 4], Flags<W>) {
        self.update(k, x, Some(produced), pl);
        (self.cmd.f, self.any_sat)
    }

    fn last(&self, _: &VehicleLanes<W>) -> Command<W> {
        let mut cmd = self.cmd;
        if !self.is_staged() {
            cmd.sat = clip_mask(&cmd.f, &self.raw);
        }
        cmd
    }

    #[inline(always)]
    fn staged(
        &mut self,
        k: usize,
        x: &State<W>,
        produced: Option<&[Lanes<W>; 4]>,
        pl: &VehicleLanes<W>,
    ) -> Option<([[Lanes<W>; 4]; 3], Flags<W>)> {
        let Feedforward::Staged(v) = self.feedforward else {
            return None;
        };
        Some(self.staged_forces(v, k, x, produced, pl))
    }
}

/// True when step `k` is a control instant of a controller run every `every` steps (≥ 1):
/// `every == 1` is tested first, the usual case, without a division per step.
#[inline(always)]
pub fn is_instant(k: usize, every: usize) -> bool {
    every == 1 || k.is_multiple_of(every)
}

/// The full-state setpoint of a hover setpoint `(x, y, z, ψ)`: those four in their places
/// (states 0, 1, 2 and 8), every other state zero (at rest, level).
pub fn expand_setpoint(hover: &[f64; 4]) -> [f64; 12] {
    let mut r = [0.0; 12];
    r[..3].copy_from_slice(&hover[..3]);
    r[8] = hover[3];
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::vehicle::Vehicle;

    /// Lanes: 0 inside, 1 above a small fmax, 2 below zero (thrust pulled down), 3 NaN.
    fn setup() -> (Controller, VehicleLanes<4>, State<4>) {
        let p = QuadParams::preset("f450").unwrap();
        let mut k = DMatrix::zeros(4, 12);
        k[(0, 0)] = 1.0; // U_T = −x
        let ctrl = Controller::new(&k, &p, 1).unwrap();
        let mut pl = VehicleLanes::<4>::splat(&Vehicle::new(&p).unwrap());
        pl.fmax.0[1] = 0.1;
        let mut x = [Lanes::splat(0.0); 12];
        x[0].0[2] = 100.0;
        x[0].0[3] = f64::NAN;
        (ctrl, pl, x)
    }

    /// The rotor forces before clipping, computed apart: M⁻¹ (U + [m g, 0, 0, 0]).
    fn raw_forces(ctrl: &Controller, u: &[Lanes<4>; 4]) -> [Lanes<4>; 4] {
        let s = [u[0] + Lanes::splat(ctrl.thrust0), u[1], u[2], u[3]];
        std::array::from_fn(|r| {
            let m = &ctrl.minv[r];
            ((Lanes::splat(m[0]) * s[0] + Lanes::splat(m[1]) * s[1]) + Lanes::splat(m[2]) * s[2])
                + Lanes::splat(m[3]) * s[3]
        })
    }

    fn clipped(raw: f64, fmax: f64) -> bool {
        raw.is_nan() || raw < 0.0 || raw > fmax
    }

    /// The per-rotor mask that a recorder reads and the per-lane flag that counts saturated
    /// steps both say which forces were clipped, including a NaN force.
    #[test]
    fn clipping_mask_and_flags_say_which_forces_were_clipped() {
        let (ctrl, pl, x) = setup();
        let mut fb =
            Feedback::<4>::new(&ctrl, Setpoint::Fixed(&[0.0; 12]), Feedforward::Zero, 0, 4);
        let (_, any) = fb.command(0, &x, &pl);
        let cmd = fb.last(&pl);
        let raw = raw_forces(&ctrl, &cmd.u);
        for i in 0..4 {
            let mut want_any = false;
            for r in 0..4 {
                let want = clipped(raw[r].0[i], pl.fmax.0[i]);
                assert_eq!(cmd.sat[r][i], want, "rotor {r}, lane {i}");
                want_any |= want;
            }
            assert_eq!(any[i], want_any as u64, "lane {i}");
        }
        assert_eq!(any, [0, 1, 1, 1]);
        // Lagged motors read the same forces and flags.
        let (f, any_r) = fb.rotors(0, &x, &[Lanes::splat(0.0); 4], &pl);
        assert_eq!(any_r, any);
        assert_eq!(
            f.map(|l| l.0.map(f64::to_bits)),
            cmd.f.map(|l| l.0.map(f64::to_bits))
        );
    }

    /// Between control instants the command, its mask and its flags are held.
    #[test]
    fn held_commands_keep_their_mask() {
        let (mut ctrl, pl, x) = setup();
        ctrl.every = 3;
        let mut fb =
            Feedback::<4>::new(&ctrl, Setpoint::Fixed(&[0.0; 12]), Feedforward::Zero, 0, 4);
        let (_, any0) = fb.command(0, &x, &pl);
        let sat0 = fb.last(&pl).sat;
        let calm = [Lanes::splat(0.0); 12];
        for k in 1..3 {
            let (_, any) = fb.command(k, &calm, &pl);
            assert_eq!(any, any0, "step {k}");
            assert_eq!(fb.last(&pl).sat, sat0, "step {k}");
        }
        // At the next instant the calm state clips only where fmax is below hover.
        let (_, any) = fb.command(3, &calm, &pl);
        assert_eq!(any, [0, 1, 0, 0]);
    }

    /// Under a staged feed-forward the mask and the flag are those of any of the three stage
    /// times, and the forces recorded are those at t_k.
    #[test]
    fn staged_mask_is_that_of_any_stage() {
        let (ctrl, pl, _) = setup();
        let calm = [Lanes::splat(0.0); 12];
        // Feed-forward at t_k and t_k + dt/2: none; at t_k + dt: a thrust pulling every force
        // below zero.
        let big = 4.0 * ctrl.thrust0;
        let ff = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -big, 0.0, 0.0, 0.0];
        let mut fb = Feedback::<4>::new(
            &ctrl,
            Setpoint::Fixed(&[0.0; 12]),
            Feedforward::Staged(&ff),
            0,
            4,
        );
        let (f, any) = fb.staged(0, &calm, None, &pl).unwrap();
        // Stage 3 pulls every force below zero: every lane clipped at some stage.
        assert_eq!(any, [1, 1, 1, 1]);
        let cmd = fb.last(&pl);
        assert!(cmd.sat.iter().all(|r| r.iter().all(|&s| s)));
        // The recorded forces are those at t_k, where only lane 1 clipped.
        assert_eq!(
            cmd.f.map(|l| l.0.map(f64::to_bits)),
            f[0].map(|l| l.0.map(f64::to_bits))
        );
        for (r, fr) in f[2].iter().enumerate() {
            assert_eq!(fr.0, [0.0; 4], "rotor {r} at t_k + dt");
        }
    }
}
