//! The simulated operator of seed 001's pick-and-place study (§7.1–7.2) in direct
//! co-manipulation: they hold the remote arm's tool and push it, there is no input device.
//!
//! **Hand.** An impedance (Hogan 1985) at the TCP pulls it towards the operator's intended
//! point: `f = K_lat (x_ref − x)_⊥ + K_h (x_ref − x)_∥ + D_h (ẋ_ref − ẋ) + n(t)`, a rotational
//! spring holds the tool pointing down, and the force is limited to
//! [`ComanipParams::max_force`]. `n(t)` is the motor noise: an Ornstein–Uhlenbeck force of
//! [`ComanipParams::noise_force`] N with time constant [`ComanipParams::noise_tau`].
//!
//! **Intent.** Every movement is a minimum-jerk time law (Flash & Hogan 1985) along a
//! Catmull-Rom curve through the operator's via points — the same path model as the
//! demonstrations of [`crate::learning::guides::demos`], so the operator and the expert who
//! made the default guides aim at the same routes. A disc is: reach and descend to it, grip
//! (dwell), lift to the workstation start, carry it over the box's via points into the box,
//! release (dwell), lift out and go back over the same via points reversed.
//!
//! **Human error.** Per operator (seeded): a via-point bias ([`ComanipParams::bias_sd`], the
//! same for every movement of that operator: their idea of the route), a speed factor; per
//! movement: via-point scatter ([`ComanipParams::scatter_sd`]), a lateral error of the point
//! where they descend into the box ([`ComanipParams::drop_sd`]), and with probability
//! [`ComanipParams::p_hesitate`] a hesitation (the intent stops for a while mid-movement).
//! The hand lags its intent (impedance against the arm's inertia), so curves are cut: with
//! the scatter this makes the carried disc clip box walls at a rate set by these parameters.
//! After a collision ([`ComanipOperator::collided`]) the operator stops, lifts the tool
//! [`ComanipParams::backoff`] and re-plans the rest of the movement over the nominal via points
//! with half their scatter.
//!
//! **Feeling the guide.** A felt guide force (telemetry `|w_VF|`, the only fixture in this
//! scenario) above [`ComanipParams::f_trust`] makes the operator yield: while their lateral
//! error is within [`ComanipParams::yield_radius`], their intent follows the tool across the
//! direction of the intended motion (time constant [`ComanipParams::yield_tau`]),
//! so the guide takes over laterally while the hand keeps driving progress along it (seed 001
//! §3: the virtual mechanism is stiff across its rail and free along it). The operator is
//! A tool held back further than [`ComanipParams::push_dead`] is pushed harder (the force
//! grows at [`ComanipParams::push_gain`]), so the operator can leave a guide they do not want
//! (the guides' force saturates at `Config::max_vf_force`). The operator is
//! *not* made faster by the guide: any time gained comes from the motion itself (fewer
//! collisions and re-plans).
//!
//! Everything random comes from the caller's seeded RNG: a trial is reproducible.

use nalgebra::{UnitQuaternion, Vector3, Vector6};
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::Serialize;

use crate::learning::guides::demos::{catmull_rom, min_jerk};
use crate::scenario::pick_place::PickPlaceLayout;

/// Parameters of the co-manipulating operator (SI units).
#[derive(Debug, Clone, Copy, Serialize)]
pub(crate) struct ComanipParams {
    /// Hand stiffness (N/m).
    pub k_hand: f64,
    /// Hand damping (N·s/m).
    pub d_hand: f64,
    /// Rotational stiffness (N·m/rad) and damping (N·m·s/rad) holding the tool down.
    pub k_rot: [f64; 2],
    /// Largest hand force (N).
    pub max_force: f64,
    /// Motor noise: OU force standard deviation (N).
    pub noise_force: f64,
    /// Motor noise time constant (s).
    pub noise_tau: f64,
    /// Nominal duration of carrying a disc to the blue, brown, black box (s).
    pub transport_s: [f64; 3],
    /// Nominal duration of reaching a disc and of lifting it to the start (s).
    pub reach_s: f64,
    /// Nominal duration of going back to the start from a box (s).
    pub return_s: f64,
    /// Per-operator speed factor range (durations are divided by it).
    pub speed: [f64; 2],
    /// Grip and release dwell (s).
    pub dwell_s: f64,
    /// Per-operator via-point bias, standard deviation per axis (m).
    pub bias_sd: f64,
    /// Per-movement via-point scatter, standard deviation per axis (m).
    pub scatter_sd: f64,
    /// Lateral error of the descent point into a box, standard deviation per axis (m).
    pub drop_sd: f64,
    /// Probability of a hesitation in a transport.
    pub p_hesitate: f64,
    /// Hesitation length range (s).
    pub hesitate_s: [f64; 2],
    /// Felt force at which the operator fully yields (N).
    pub f_trust: f64,
    /// Time constant (s) at which a trusting operator's intent follows the tool laterally
    /// (where the guide moved it).
    pub yield_tau: f64,
    /// The operator yields only while their own lateral error is below this (m): a guide
    /// pulling them further off their route (a neighbouring box's guide) is resisted.
    pub yield_radius: f64,
    /// "Pushing harder": the rate (N/(m·s)) at which the hand force grows with an error
    /// beyond [`ComanipParams::push_dead`] after the intent has stopped, or with a lateral
    /// error beyond [`ComanipParams::yield_radius`] while moving — a tool held back (by a guide the operator wants
    /// to leave, e.g. to pick a disc below the guides' common start) is pushed harder.
    pub push_gain: f64,
    /// Error below which the operator does not push harder (m).
    pub push_dead: f64,
    /// Time constant (s) of the push's decay once the error is small again.
    pub push_tau: f64,
    /// Largest push (N).
    pub push_max: f64,
    /// Pause after a collision (s).
    pub collision_pause_s: f64,
    /// Lift after a collision (m).
    pub backoff: f64,
}

impl Default for ComanipParams {
    fn default() -> Self {
        Self {
            k_hand: 300.0,
            d_hand: 30.0,
            k_rot: [8.0, 0.8],
            max_force: 50.0,
            noise_force: 1.0,
            noise_tau: 0.3,
            transport_s: [2.0, 2.6, 3.4],
            reach_s: 1.0,
            return_s: 1.6,
            speed: [0.85, 1.2],
            dwell_s: 0.5,
            bias_sd: 0.012,
            scatter_sd: 0.01,
            drop_sd: 0.008,
            p_hesitate: 0.4,
            hesitate_s: [0.3, 1.0],
            f_trust: 4.0,
            yield_tau: 0.3,
            yield_radius: 0.03,
            push_gain: 400.0,
            push_dead: 0.02,
            push_tau: 0.5,
            push_max: 25.0,
            collision_pause_s: 0.6,
            backoff: 0.04,
        }
    }
}

/// What the operator is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Step {
    /// Reaching down to disc `i`.
    Reach,
    /// Closing the gripper on it.
    Grip,
    /// Lifting it to the workstation start.
    Lift,
    /// Carrying it into its box.
    Transport,
    /// Opening the gripper in the box.
    Release,
    /// Going back to the start.
    Return,
    /// All discs placed.
    Done,
}

/// An event of the task, for the report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TaskEvent {
    /// Time (s).
    pub t: f64,
    /// Disc (index in the layout).
    pub disc: usize,
    /// What began.
    pub step: Step,
}

/// One planned movement: a curve through `pts` traversed by minimum jerk in `duration`,
/// optionally frozen for `pause.1` s at `pause.0` of its duration (a hesitation).
#[derive(Debug, Clone)]
struct Movement {
    pts: Vec<Vector3<f64>>,
    t0: f64,
    duration: f64,
    pause: Option<(f64, f64)>,
}

impl Movement {
    /// Active (unfrozen) time since the start.
    fn active(&self, t: f64) -> f64 {
        let e = (t - self.t0).max(0.0);
        match self.pause {
            Some((at, len)) => {
                let a = at * self.duration;
                if e < a {
                    e
                } else if e < a + len {
                    a
                } else {
                    e - len
                }
            }
            None => e,
        }
    }

    fn end_time(&self) -> f64 {
        self.t0 + self.duration + self.pause.map_or(0.0, |p| p.1)
    }

    fn at(&self, t: f64) -> Vector3<f64> {
        let segs = (self.pts.len() - 1) as f64;
        catmull_rom(&self.pts, segs * min_jerk(self.active(t) / self.duration))
    }
}

/// The operator of one trial.
#[derive(Debug, Clone)]
pub(crate) struct ComanipOperator {
    p: ComanipParams,
    layout: PickPlaceLayout,
    order: Vec<usize>,
    next: usize,
    step: Step,
    mv: Movement,
    bias: Vector3<f64>,
    speed: f64,
    noise: Vector3<f64>,
    push: Vector3<f64>,
    adapt: Vector3<f64>,
    refractory_until: f64,
    trust: f64,
    dwell_until: f64,
    hold: Option<Vector3<f64>>,
    /// The last transport's via points (reversed for the way back).
    route: Vec<Vector3<f64>>,
    events: Vec<TaskEvent>,
    replans: u32,
}

fn gauss3(rng: &mut impl Rng, sd: f64) -> Vector3<f64> {
    match Normal::new(0.0, sd) {
        Ok(n) if sd > 0.0 => Vector3::new(n.sample(rng), n.sample(rng), n.sample(rng)),
        _ => Vector3::zeros(),
    }
}

/// Above a point by `dz`.
fn up(p: Vector3<f64>, dz: f64) -> Vector3<f64> {
    p + Vector3::new(0.0, 0.0, dz)
}

impl ComanipOperator {
    /// Who the operator is: their via-point bias (their idea of the route) and their speed
    /// factor, the first draws of their stream. [`ComanipOperator::new`] draws them the same
    /// way, so a personal guide library can be demonstrated with that operator's own bias.
    pub fn identity(p: &ComanipParams, rng: &mut impl Rng) -> (Vector3<f64>, f64) {
        let bias = gauss3(rng, p.bias_sd);
        let speed = rng.gen_range(p.speed[0]..=p.speed[1].max(p.speed[0]));
        (bias, speed)
    }

    /// A seeded operator at TCP position `x0`, who places the discs in `order` (indices into
    /// `layout.discs`).
    pub fn new(
        p: ComanipParams,
        layout: PickPlaceLayout,
        order: Vec<usize>,
        x0: Vector3<f64>,
        rng: &mut impl Rng,
    ) -> Self {
        let (bias, speed) = Self::identity(&p, rng);
        let mut op = Self {
            p,
            layout,
            order,
            next: 0,
            step: Step::Done,
            mv: Movement {
                pts: vec![x0, x0],
                t0: 0.0,
                duration: 1.0,
                pause: None,
            },
            bias,
            speed,
            noise: Vector3::zeros(),
            push: Vector3::zeros(),
            adapt: Vector3::zeros(),
            refractory_until: 0.0,
            trust: 0.0,
            dwell_until: 0.0,
            hold: None,
            route: Vec::new(),
            events: Vec::new(),
            replans: 0,
        };
        op.begin_reach(0.0, x0);
        op
    }

    /// What the operator is doing.
    pub(crate) fn step_kind(&self) -> Step {
        self.step
    }

    /// The disc being handled (index into the layout), if any.
    pub(crate) fn disc(&self) -> Option<usize> {
        self.order.get(self.next).copied()
    }

    /// True while a disc is in the gripper.
    pub(crate) fn carrying(&self) -> bool {
        matches!(self.step, Step::Lift | Step::Transport)
    }

    /// The task events so far.
    pub fn events(&self) -> &[TaskEvent] {
        &self.events
    }

    /// Movements re-planned after a collision.
    pub(crate) fn replans(&self) -> u32 {
        self.replans
    }

    /// The per-operator speed factor.
    pub(crate) fn speed(&self) -> f64 {
        self.speed
    }

    fn event(&mut self, t: f64, step: Step) {
        self.step = step;
        if let Some(disc) = self.disc() {
            self.events.push(TaskEvent { t, disc, step });
        }
    }

    fn plan(&mut self, t: f64, pts: Vec<Vector3<f64>>, duration: f64, pause: Option<(f64, f64)>) {
        // A new movement: the operator's intent starts afresh.
        self.push = Vector3::zeros();
        self.adapt = Vector3::zeros();
        self.mv = Movement {
            pts,
            t0: t,
            duration: (duration / self.speed).max(0.2),
            pause,
        };
    }

    fn begin_reach(&mut self, t: f64, x: Vector3<f64>) {
        let Some(d) = self.disc() else {
            self.step = Step::Done;
            self.hold = Some(x);
            return;
        };
        let disc = Vector3::from(self.layout.discs[d].0);
        self.event(t, Step::Reach);
        self.plan(t, vec![x, up(disc, 0.05), disc], self.p.reach_s, None);
    }

    fn begin_transport(&mut self, t: f64, x: Vector3<f64>, rng: &mut impl Rng) {
        let Some(d) = self.disc() else { return };
        let b = &self.layout.boxes[self.layout.discs[d].1];
        let mut pts = vec![x];
        for v in &b.via {
            pts.push(Vector3::from(*v) + self.bias + gauss3(rng, self.p.scatter_sd));
        }
        let mut drop_err = gauss3(rng, self.p.drop_sd);
        drop_err.z = 0.0;
        pts.push(Vector3::from(b.drop) + drop_err);
        self.route = pts[1..pts.len() - 1].to_vec();
        let pause = (rng.gen_bool(self.p.p_hesitate.clamp(0.0, 1.0))).then(|| {
            (
                rng.gen_range(0.3..0.85),
                rng.gen_range(
                    self.p.hesitate_s[0]..=self.p.hesitate_s[1].max(self.p.hesitate_s[0]),
                ),
            )
        });
        let dur = self.p.transport_s[self.layout.discs[d].1];
        self.event(t, Step::Transport);
        self.plan(t, pts, dur, pause);
    }

    /// A collision with box `box_index` was detected at TCP `x`: stop, lift by
    /// [`ComanipParams::backoff`] and at least that much above the box's walls, and re-plan the rest of the movement — over the via points
    /// still ahead (nominal, half the bias and scatter), to above the end point, then down to
    /// it with half of its lateral error corrected (module doc).
    pub(crate) fn collided(
        &mut self,
        t: f64,
        x: Vector3<f64>,
        box_index: usize,
        rng: &mut impl Rng,
    ) {
        if !matches!(self.step, Step::Transport | Step::Return) || t < self.refractory_until {
            return;
        }
        self.replans += 1;
        self.refractory_until = t + self.p.collision_pause_s + 0.5;
        let rest = 1.0 - min_jerk(self.mv.active(t) / self.mv.duration);
        let mut end = *self.mv.pts.last().unwrap_or(&x);
        // Lift by the backoff, and at least clear of the wall that was hit.
        let wall_top = self
            .layout
            .boxes
            .get(box_index)
            .map_or(0.0, |b| b.centre[2] + b.half[2] + self.p.backoff);
        let lifted = Vector3::new(x.x, x.y, (x.z + self.p.backoff).max(wall_top));
        let mut pts = vec![x, lifted];
        if self.step == Step::Transport
            && let Some(d) = self.disc()
        {
            let b = &self.layout.boxes[self.layout.discs[d].1];
            // Only the via points still ahead (further along than the TCP from the start).
            let done = (x - Vector3::from(self.layout.start)).norm();
            for v in &b.via {
                let v = Vector3::from(*v);
                if (v - Vector3::from(self.layout.start)).norm() > done {
                    pts.push(v + self.bias * 0.5 + gauss3(rng, self.p.scatter_sd * 0.5));
                }
            }
            let nominal = Vector3::from(b.drop);
            end = nominal + (end - nominal) * 0.5;
            let top = b.via.last().map_or(lifted.z, |v| v[2]).max(lifted.z);
            pts.push(Vector3::new(end.x, end.y, top));
        }
        pts.push(end);
        // The rest of a medium transport's time, at least 0.8 s, after the pause.
        let dur = (self.p.transport_s[1] * rest).max(0.8);
        self.plan(t, pts, dur, Some((0.0, self.p.collision_pause_s)));
    }

    /// The hand's wrench on the TCP at time `t` (world frame, `[f; m]`), given the TCP pose
    /// and twist and the guide force felt (N), and advances the task.
    pub fn step(
        &mut self,
        t: f64,
        dt: f64,
        x: &shared::Pose<f64>,
        v: &Vector6<f64>,
        felt: f64,
        rng: &mut impl Rng,
    ) -> Vector6<f64> {
        let pos = x.position;
        self.advance(t, pos, rng);
        let (raw, v_ref) = match self.hold {
            Some(h) => (h, Vector3::zeros()),
            None => {
                let a = self.mv.at(t);
                let b = self.mv.at(t + 1e-3);
                (a, (b - a) / 1e-3)
            }
        };
        // Trust in the felt guide (first-order, 0.2 s).
        let target = (felt / self.p.f_trust).clamp(0.0, 1.0);
        self.trust += (target - self.trust) * (dt / 0.2).min(1.0);
        // Lateral: across the intended motion, or horizontal when the intent is at rest.
        let u = if v_ref.norm() > 1e-3 {
            v_ref.normalize()
        } else {
            Vector3::z()
        };
        let lateral = |e: Vector3<f64>| e - u * u.dot(&e);
        // Yielding: within the yield radius a trusting operator's intent follows the tool
        // laterally, where the guide holds it; further off, the guide is resisted.
        let lat = lateral(raw + self.adapt - pos);
        if lat.norm() < self.p.yield_radius {
            self.adapt -= lat * (self.trust * dt / self.p.yield_tau).min(1.0);
        }
        let x_ref = raw + self.adapt;
        let e = x_ref - pos;
        let f_spring = e * self.p.k_hand;
        // Pushing harder while held back beyond the dead zone once the intent has stopped (the
        // movement's time is up, or a grip/release dwell): a lag *during* a movement is not
        // being held back. The push decays otherwise.
        // While moving, only a lateral error beyond the yield radius (a guide pulling them
        // off their route) is pushed against.
        let stopped = self.hold.is_some() || t >= self.mv.end_time();
        let lat = lateral(e);
        let (dir, excess) = if stopped {
            (e, e.norm() - self.p.push_dead)
        } else {
            (lat, lat.norm() - self.p.yield_radius)
        };
        if excess > 0.0 {
            self.push += dir.normalize() * (self.p.push_gain * excess * dt);
        } else {
            self.push *= (-dt / self.p.push_tau).exp();
        }
        if self.push.norm() > self.p.push_max {
            self.push *= self.p.push_max / self.push.norm();
        }
        // Motor noise: OU with stationary sd `noise_force`.
        let a = (-dt / self.p.noise_tau).exp();
        self.noise = self.noise * a + gauss3(rng, self.p.noise_force * (1.0 - a * a).sqrt());
        let vel = v.fixed_rows::<3>(0).into_owned();
        let mut f = f_spring + self.push + (v_ref - vel) * self.p.d_hand + self.noise;
        if f.norm() > self.p.max_force {
            f *= self.p.max_force / f.norm();
        }
        // Hold the tool pointing down.
        let down = crate::scenario::cubesat::tcp_down();
        let r: UnitQuaternion<f64> = down * x.orientation.inverse();
        let m = r.scaled_axis() * self.p.k_rot[0] - v.fixed_rows::<3>(3) * self.p.k_rot[1];
        Vector6::new(f.x, f.y, f.z, m.x, m.y, m.z)
    }

    /// Phase transitions: a movement ends when its time is up and the TCP is near its end
    /// (or 1.5 s later regardless: the operator does not wait for ever).
    fn advance(&mut self, t: f64, pos: Vector3<f64>, rng: &mut impl Rng) {
        let end = *self.mv.pts.last().unwrap_or(&pos);
        let arrived_at = end + self.adapt;
        let arrived = t >= self.mv.end_time()
            && ((pos - arrived_at).norm() < 0.012 || t >= self.mv.end_time() + 1.5);
        match self.step {
            Step::Reach if arrived => {
                self.event(t, Step::Grip);
                self.dwell_until = t + self.p.dwell_s;
                self.hold = Some(end);
                self.push = Vector3::zeros();
            }
            Step::Grip if t >= self.dwell_until => {
                self.hold = None;
                let Some(d) = self.disc() else { return };
                let disc = Vector3::from(self.layout.discs[d].0);
                self.event(t, Step::Lift);
                self.plan(
                    t,
                    vec![pos, up(disc, 0.05), Vector3::from(self.layout.start)],
                    self.p.reach_s,
                    None,
                );
            }
            Step::Lift if arrived => self.begin_transport(t, pos, rng),
            Step::Transport if arrived => {
                self.event(t, Step::Release);
                self.dwell_until = t + self.p.dwell_s;
                self.hold = Some(end);
                self.push = Vector3::zeros();
            }
            Step::Release if t >= self.dwell_until => {
                self.hold = None;
                self.event(t, Step::Return);
                let mut pts = vec![pos];
                pts.extend(self.route.iter().rev().copied());
                pts.push(Vector3::from(self.layout.start));
                self.plan(t, pts, self.p.return_s, None);
            }
            Step::Return if arrived => {
                self.next += 1;
                self.begin_reach(t, pos);
            }
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn movement_pauses_and_ends_where_planned() {
        let m = Movement {
            pts: vec![Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0)],
            t0: 1.0,
            duration: 2.0,
            pause: Some((0.5, 0.5)),
        };
        assert!((m.at(1.0) - Vector3::zeros()).norm() < 1e-12);
        assert!(
            (m.at(2.0) - m.at(2.4)).norm() < 1e-12,
            "frozen during the pause"
        );
        assert!(m.at(2.6).x > m.at(2.4).x);
        assert!((m.at(3.5) - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
        assert!((m.end_time() - 3.5).abs() < 1e-12);
    }

    #[test]
    fn operator_is_seeded_and_pulls_towards_the_first_disc() {
        let layout = PickPlaceLayout::default();
        let x0 = Vector3::from(layout.start);
        let mk = |s| {
            let mut rng = ChaCha8Rng::seed_from_u64(s);
            let op = ComanipOperator::new(
                ComanipParams::default(),
                layout.clone(),
                vec![0, 2, 4, 1, 3, 5],
                x0,
                &mut rng,
            );
            (op.bias, op.speed)
        };
        assert_eq!(mk(3), mk(3));
        assert_ne!(mk(3), mk(4));
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut op = ComanipOperator::new(
            ComanipParams {
                noise_force: 0.0,
                ..ComanipParams::default()
            },
            layout.clone(),
            vec![0],
            x0,
            &mut rng,
        );
        let pose = shared::Pose::new(x0, crate::scenario::cubesat::tcp_down());
        let w = op.step(0.5, 1e-3, &pose, &Vector6::zeros(), 0.0, &mut rng);
        let towards = Vector3::from(layout.discs[0].0) - x0;
        assert!(w.fixed_rows::<3>(0).dot(&towards) > 0.0, "{w:?}");
        assert!(
            w.fixed_rows::<3>(3).norm() < 1e-9,
            "tool already down: no moment"
        );
        assert_eq!(op.step_kind(), Step::Reach);
    }
}
