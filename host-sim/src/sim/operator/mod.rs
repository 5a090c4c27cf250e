//! The simulated operator holding the input device (seed 000 Fig. 2, §VI-C).
//!
//! **Hand.** The operator's hand is an impedance (Hogan 1985) that pulls the input device's
//! handle (the input arm's TCP) towards the pose the operator intends:
//! `w_hand = K_h log_{x_handle}(x_intent) + D_h (ẋ_intent − ẋ_handle)`. It is the only way the
//! operator acts on the system, and the way they *feel* the feedback: the firmware's input-side
//! torque (eq. (2)) moves the handle against this impedance, and the reaction `−w_hand` is the
//! force felt.
//!
//! **Intent.** Reaching is a sequence of submovements (the iterative-corrections model of
//! Meyer et al. 1988): each one is a minimum-jerk profile (Flash & Hogan 1985)
//! `s(τ) = 10τ³ − 15τ⁴ + 6τ⁵` from the current intent towards the operator's current goal,
//! with a Fitts-law duration `T = a + b log₂(1 + D/W)` and a multiplicative motor error; after
//! a reaction pause the operator looks at the remote TCP (camera views) and plans the next one.
//! On top: physiological tremor (two sinusoids at 8–12 Hz, ~0.1 mm) and a slow
//! Ornstein–Uhlenbeck drift.
//!
//! **Task.** The operator intends a target connector (F); with probability
//! [`OperatorParams::p_follow_trajectory`] they first head where the trajectory fixture leads
//! (the damaged E, §VI-C) and *change their mind* below a random height, switching to F. They
//! align position and yaw above the target (their estimate of the target pose is off by a
//! per-attempt error: they see through cameras), descend, press harder when blocked, and when
//! still stuck retreat, re-estimate (halving their error) and try again.
//!
//! **Feeling the guidance.** The hand feels one force, the sum of the coupling (the remote
//! arm's lag and the contact, reflected) and the fixtures. A person does not count all of it
//! as guidance: the part their own movement causes is predicted by an internal forward model
//! of the device from the motor command (efference copy; Wolpert, Ghahramani & Jordan 1995;
//! Kawato 1999) and perceived attenuated (Blakemore, Wolpert & Frith 1998; Shergill et al.
//! 2003), and a contact they see on the cameras explains itself. What is left, and what they
//! attribute to "the system pushing me", is the fixture wrench; the model takes it as the
//! telemetry reports it ([`Observation::guidance`]), so friction, contact and coupling lag
//! never count, and without fixtures it is zero. A lateral guidance force larger than
//! [`OperatorParams::f_trust`] makes the operator trust it (its part that agrees with what
//! they see, below): their planned corrections shrink in proportion, so they let the
//! fixture finish the alignment instead of fighting it towards their own biased estimate. They
//! also *yield* to it: laterally and in yaw their intent follows the handle where the guidance
//! moved it, at the rate `trust / τ_yield` (a hand that gives way to a force it trusts, instead
//! of a spring anchored at the operator's own estimate; reliance on an aid grows with its
//! perceived agreement, Lee & See 2004) — but only to guidance that agrees
//! with what they see: within [`OperatorParams::yield_radius`] of the connector they intend
//! any lateral force, farther away only one with a component towards it. Guidance towards a
//! neighbour is resisted with full corrections. `f_trust` = 3 N is several times the
//! hand's force detection threshold (≈ 0.3–0.5 N; the JND of force is ≈ 7–10 %, Jones 1989;
//! Pang, Tan & Durlach 1991).
//!
//! **Calibration.** The parameters below were set while the model was developed, on the
//! training seeds 0–1999 only (`docs/simulator.md`, "Operator model: training and held-out
//! seeds"); they are frozen, and campaigns report on seeds from 2000 on.
//!
//! Everything random comes from the caller's seeded RNG: a trial is reproducible.

use nalgebra::{UnitQuaternion, Vector3, Vector6};
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::Serialize;
use shared::{Pose, Tangent};

use crate::scenario::cubesat::{self, Connector};

/// Parameters of the operator model (SI units).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct OperatorParams {
    /// Hand stiffness, translation (N/m) and rotation (N·m/rad).
    pub k_hand: [f64; 2],
    /// Hand damping, translation (N·s/m) and rotation (N·m·s/rad).
    pub d_hand: [f64; 2],
    /// Fitts intercept a (s).
    pub fitts_a: f64,
    /// Fitts slope b (s/bit).
    pub fitts_b: f64,
    /// Fitts target width W (m).
    pub fitts_w: f64,
    /// Reaction pause between submovements (s), uniform in this range.
    pub pause: [f64; 2],
    /// Motor error of a submovement: standard deviation relative to its amplitude.
    pub motor_noise: f64,
    /// Tremor amplitude per axis (m).
    pub tremor_amp: f64,
    /// Tremor frequency band (Hz).
    pub tremor_hz: [f64; 2],
    /// Drift standard deviation (m) and time constant (s) of the OU noise.
    pub drift: [f64; 2],
    /// Standard deviation of the operator's estimate of the target position (m, per axis).
    pub estimate_sigma_pos: f64,
    /// Standard deviation of the estimate of the target yaw (rad).
    pub estimate_sigma_yaw: f64,
    /// Height above the target's top face where the operator aligns (m).
    pub hover: f64,
    /// Lateral error the operator stops correcting below (m) and yaw (rad).
    pub deadband: [f64; 2],
    /// Most corrections before descending anyway.
    pub max_corrections: u32,
    /// Descent speed (m/s).
    pub descent_speed: f64,
    /// How far below the contact the operator first aims when descending (m), and the
    /// deepest they push when blocked (m).
    pub push_depth: [f64; 2],
    /// Rate at which they push deeper when blocked (m/s).
    pub push_rate: f64,
    /// Time without descent progress after which the operator gives up the attempt (s).
    pub jam_time: f64,
    /// Probability of heading first to where the trajectory fixture leads.
    pub p_follow_trajectory: f64,
    /// Height range above the board where the operator switches to the intended target (m).
    pub switch_height: [f64; 2],
    /// Felt force at which the operator fully trusts the guidance (N).
    pub f_trust: f64,
    /// Yaw offset of the initial grip (rad), uniform in ±this.
    pub initial_yaw: f64,
    /// Time constant with which a fully trusting operator's intent follows the handle
    /// laterally and in yaw (s).
    pub yield_tau: f64,
    /// Lateral distance from their estimate of the target within which they yield (m).
    pub yield_radius: f64,
}

impl Default for OperatorParams {
    fn default() -> Self {
        Self {
            k_hand: [400.0, 6.0],
            d_hand: [25.0, 0.3],
            // Teleoperated reaching is slower than direct reaching: a 0.25 m reach takes ~2 s.
            fitts_a: 0.4,
            fitts_b: 0.25,
            fitts_w: 2e-3,
            pause: [0.15, 0.35],
            motor_noise: 0.05,
            tremor_amp: 0.1e-3,
            tremor_hz: [8.0, 12.0],
            drift: [0.2e-3, 0.5],
            estimate_sigma_pos: 0.8e-3,
            estimate_sigma_yaw: 1.5f64.to_radians(),
            hover: 0.02,
            deadband: [0.3e-3, 1.0f64.to_radians()],
            max_corrections: 6,
            descent_speed: 0.01,
            push_depth: [0.008, 0.03],
            push_rate: 0.01,
            jam_time: 0.8,
            p_follow_trajectory: 0.7,
            switch_height: [0.04, 0.08],
            f_trust: 3.0,
            initial_yaw: 15f64.to_radians(),
            yield_tau: 0.25,
            yield_radius: 4e-3,
        }
    }
}

/// The operator's phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Reaching towards the board (possibly towards the trajectory's lead first).
    Approach,
    /// Aligning position and yaw above the target.
    Align,
    /// Descending and pressing.
    Descend,
    /// Lifting off after a failed attempt.
    Retreat,
    /// Inserted: holding still.
    Done,
}

/// Something the operator did, for the report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OperatorEvent {
    /// Time (s).
    pub t: f64,
    /// What.
    pub what: EventKind,
}

/// Kinds of [`OperatorEvent`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EventKind {
    /// Now heading for this connector.
    Target {
        /// Connector letter.
        connector: char,
    },
    /// Entered a phase.
    Phase {
        /// The phase.
        phase: Phase,
    },
    /// Gave up an attempt (blocked).
    Retry {
        /// Attempt number that failed (1-based).
        attempt: u32,
    },
}

#[derive(Debug, Clone, Copy)]
struct Submovement {
    start: Pose<f64>,
    delta: Tangent<f64>,
    t0: f64,
    duration: f64,
}

impl Submovement {
    fn at(&self, t: f64) -> (Pose<f64>, Tangent<f64>) {
        let tau = ((t - self.t0) / self.duration).clamp(0.0, 1.0);
        let s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
        let ds = if (0.0..1.0).contains(&tau) {
            30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / self.duration
        } else {
            0.0
        };
        (self.start.exp(&(self.delta * s)), self.delta * ds)
    }

    fn done(&self, t: f64) -> bool {
        t >= self.t0 + self.duration
    }
}

/// What the operator observes each tick.
#[derive(Debug, Clone, Copy)]
pub struct Observation {
    /// Time (s).
    pub t: f64,
    /// The remote TCP (seen through the cameras), remote frame.
    pub remote: Pose<f64>,
    /// The handle (input TCP) pose, input frame.
    pub handle: Pose<f64>,
    /// The handle's twist, input frame.
    pub handle_twist: Vector6<f64>,
    /// The remote TCP is fully inserted.
    pub inserted: bool,
    /// The guidance the operator attributes to the fixtures: the force of the fused fixture
    /// wrench the latest telemetry reports, remote frame (module doc, "Feeling the
    /// guidance"). Zero without fixtures.
    pub guidance: Vector3<f64>,
}

/// The simulated operator.
#[derive(Debug, Clone)]
pub struct Operator {
    p: OperatorParams,
    /// Registration input → remote (the firmware's `input_to_remote`).
    reg: Pose<f64>,
    target: Connector,
    switch_z: f64,
    heading: Connector,
    phase: Phase,
    estimate_err: Tangent<f64>,
    sub: Submovement,
    next_plan: f64,
    corrections: u32,
    attempt: u32,
    push: f64,
    best_z: f64,
    best_z_t: f64,
    tremor: [(f64, f64, Vector3<f64>); 2],
    drift: Vector3<f64>,
    trust: f64,
    felt: Vector6<f64>,
    events: Vec<OperatorEvent>,
}

fn uniform<R: Rng>(rng: &mut R, r: [f64; 2]) -> f64 {
    if r[1] > r[0] {
        rng.gen_range(r[0]..r[1])
    } else {
        r[0]
    }
}

fn gauss<R: Rng>(rng: &mut R, sigma: f64) -> f64 {
    Normal::new(0.0, sigma.max(0.0)).map_or(0.0, |n| n.sample(rng))
}

impl Operator {
    /// An operator who intends `target`, knowing that the trajectory fixture leads to `lead`,
    /// holding the handle at `handle` (input frame) at time 0.
    pub fn new<R: Rng>(
        p: OperatorParams,
        reg: Pose<f64>,
        target: Connector,
        lead: Option<Connector>,
        handle: Pose<f64>,
        rng: &mut R,
    ) -> Self {
        // Drawn whether or not a fixture leads anywhere: the same seed is the same operator
        // in every condition (common random numbers, `sim::streams`).
        let follows = rng.gen_bool(p.p_follow_trajectory.clamp(0.0, 1.0));
        let lead = lead.filter(|_| follows);
        let switch_z = cubesat::BOARD_CENTRE[2] + uniform(rng, p.switch_height);
        let mut tremor = [(0.0, 0.0, Vector3::zeros()); 2];
        for t in &mut tremor {
            let dir = Vector3::new(gauss(rng, 1.0), gauss(rng, 1.0), gauss(rng, 1.0));
            *t = (
                uniform(rng, p.tremor_hz),
                rng.gen_range(0.0..core::f64::consts::TAU),
                dir.normalize() * p.tremor_amp,
            );
        }
        let mut op = Self {
            p,
            reg,
            target,
            switch_z,
            heading: lead.unwrap_or(target),
            phase: Phase::Approach,
            estimate_err: Tangent::zeros(),
            sub: Submovement {
                start: handle,
                delta: Tangent::zeros(),
                t0: 0.0,
                duration: 1.0,
            },
            next_plan: 0.2,
            corrections: 0,
            attempt: 1,
            push: p.push_depth[0],
            best_z: f64::INFINITY,
            best_z_t: 0.0,
            tremor,
            drift: Vector3::zeros(),
            trust: 0.0,
            felt: Vector6::zeros(),
            events: Vec::new(),
        };
        op.new_estimate(rng, 1.0);
        op.events.push(OperatorEvent {
            t: 0.0,
            what: EventKind::Target {
                connector: op.heading.name,
            },
        });
        op
    }

    /// The phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The connector the operator is heading for now.
    pub fn heading(&self) -> char {
        self.heading.name
    }

    /// What happened so far.
    pub fn events(&self) -> &[OperatorEvent] {
        &self.events
    }

    /// Number of insertion attempts begun.
    pub(crate) fn attempts(&self) -> u32 {
        self.attempt
    }

    /// The force the operator felt last tick (reaction of the hand wrench), input frame.
    pub fn felt(&self) -> Vector6<f64> {
        self.felt
    }

    fn new_estimate<R: Rng>(&mut self, rng: &mut R, scale: f64) {
        let s = self.p.estimate_sigma_pos * scale;
        let prev = self.estimate_err * 0.5;
        let fresh = Tangent::new(
            gauss(rng, s),
            gauss(rng, s),
            0.0,
            0.0,
            0.0,
            gauss(rng, self.p.estimate_sigma_yaw * scale),
        );
        self.estimate_err = if scale < 1.0 {
            prev + fresh * 0.5
        } else {
            fresh
        };
    }

    fn set_phase(&mut self, t: f64, phase: Phase) {
        if self.phase != phase {
            self.phase = phase;
            self.events.push(OperatorEvent {
                t,
                what: EventKind::Phase { phase },
            });
        }
    }

    /// The operator's estimate of the heading connector's contact pose (remote frame): the
    /// contact pose displaced by their current estimate error (yaw about world z).
    fn estimated_contact(&self) -> Pose<f64> {
        let c = self.heading.contact();
        let e = &self.estimate_err;
        let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), e[5]);
        Pose::new(
            c.position + Vector3::new(e[0], e[1], e[2]),
            yaw * c.orientation,
        )
    }

    /// The goal of the remote TCP in the current phase (remote frame).
    fn goal(&self) -> Pose<f64> {
        let mut g = self.estimated_contact();
        match self.phase {
            Phase::Approach => {
                g.position.z += self.p.hover;
                if self.heading.name != self.target.name {
                    // Heading for the trajectory's lead: down to just below the switch height.
                    g.position.z = g.position.z.max(self.switch_z - 0.01);
                }
            }
            Phase::Align => g.position.z += self.p.hover,
            Phase::Retreat => g.position.z += 0.005,
            Phase::Descend => g.position.z -= self.push,
            Phase::Done => {}
        }
        g
    }

    fn plan<R: Rng>(&mut self, t: f64, remote: &Pose<f64>, rng: &mut R) {
        // The visual error, remote frame, rotated into the input frame.
        let e_remote = remote.log(&self.goal());
        let r = self.reg.orientation.inverse();
        let lin = r * Vector3::new(e_remote[0], e_remote[1], e_remote[2]);
        let ang = r * Vector3::new(e_remote[3], e_remote[4], e_remote[5]);
        let mut delta = Tangent::new(lin.x, lin.y, lin.z, ang.x, ang.y, ang.z);
        // Trusting felt guidance: laterally and in yaw only (the fixture frees the insertion axis).
        if matches!(self.phase, Phase::Align | Phase::Descend) {
            let keep = 1.0 - self.trust;
            for i in [0, 1, 3, 4, 5] {
                delta[i] *= keep;
            }
        }
        let amp = delta.fixed_rows::<3>(0).norm();
        for d in delta.iter_mut() {
            *d *= 1.0 + gauss(rng, self.p.motor_noise);
        }
        let rot = delta.fixed_rows::<3>(3).norm();
        let mut duration =
            self.p.fitts_a + self.p.fitts_b * (1.0 + (amp + 0.05 * rot) / self.p.fitts_w).log2();
        if self.phase == Phase::Descend {
            duration = duration.max(amp / self.p.descent_speed);
        }
        let (start, _) = self.sub.at(t);
        self.sub = Submovement {
            start,
            delta,
            t0: t,
            duration,
        };
        self.next_plan = t + duration + uniform(rng, self.p.pause);
    }

    /// Advances the operator to `o.t` and returns the hand wrench on the handle
    /// (`[force; moment about the handle]`, input frame).
    pub fn step<R: Rng>(&mut self, o: &Observation, dt: f64, rng: &mut R) -> Vector6<f64> {
        let t = o.t;
        self.update_task(o, dt, rng);
        if t >= self.next_plan && self.phase != Phase::Done {
            self.plan(t, &o.remote, rng);
        }
        // Where the operator sees their target, laterally, from the remote TCP (remote frame),
        // and how much of the guidance they felt last tick points there: near the target any
        // lateral guidance agrees (they cannot tell sub-millimetre directions by eye), farther
        // away only the part of it towards the target. A pull towards a neighbour (the
        // trajectory fixture's lead, a neighbour's vision expert) is fought, not trusted.
        let c = self.estimated_contact().position - o.remote.position;
        let c_lat = Vector3::new(c.x, c.y, 0.0);
        let g = o.guidance;
        let f_lat = (g.x * g.x + g.y * g.y).sqrt();
        let f_agree = if c_lat.norm() < self.p.yield_radius {
            f_lat
        } else {
            Vector3::new(g.x, g.y, 0.0).dot(&c_lat.normalize()).max(0.0)
        };
        if matches!(self.phase, Phase::Align | Phase::Descend) && f_agree > 0.0 {
            // They give way only to guidance that agrees with what they see.
            self.yield_to_handle(t, &o.handle, dt);
        }
        // Intent with drift and tremor.
        let (mut intent, v) = self.sub.at(t);
        let a = (-dt / self.p.drift[1]).exp();
        let s = self.p.drift[0] * (1.0 - a * a).sqrt();
        self.drift = self.drift * a + Vector3::new(gauss(rng, s), gauss(rng, s), gauss(rng, s));
        let mut trem = Vector3::zeros();
        for (f, ph, dir) in &self.tremor {
            trem += dir * (core::f64::consts::TAU * f * t + ph).sin();
        }
        intent.position += self.drift + trem;
        let e = o.handle.log(&intent);
        let dv = Vector6::new(v[0], v[1], v[2], v[3], v[4], v[5]) - o.handle_twist;
        let (k, d) = (self.p.k_hand, self.p.d_hand);
        let w = Vector6::from_fn(|i, _| {
            let j = usize::from(i >= 3);
            k[j] * e[i] + d[j] * dv[i]
        });
        self.felt = -w;
        // Trust grows with the agreeing part of the lateral guidance (low-pass, ~0.3 s).
        let target_trust = (f_agree / self.p.f_trust).min(0.9);
        self.trust += (target_trust - self.trust) * (dt / 0.3).min(1.0);
        w
    }

    /// Yielding to trusted guidance: moves the current submovement (and so the intent)
    /// towards the handle, laterally and about the board normal only, by `trust · dt / τ_yield`
    /// of the way. The insertion axis stays the operator's own.
    fn yield_to_handle(&mut self, t: f64, handle: &Pose<f64>, dt: f64) {
        if self.trust <= 0.0 || self.p.yield_tau <= 0.0 {
            return;
        }
        let g = (self.trust * dt / self.p.yield_tau).min(1.0);
        let (intent, _) = self.sub.at(t);
        // The board normal in the input frame.
        let n = self.reg.orientation.inverse() * Vector3::z();
        let dp = handle.position - intent.position;
        let dp_lat = dp - n * dp.dot(&n);
        self.sub.start.position += dp_lat * g;
        let e = intent.log(handle);
        let yaw = Vector3::new(e[3], e[4], e[5]).dot(&n);
        if yaw.is_finite() {
            let r = UnitQuaternion::from_scaled_axis(n * (yaw * g));
            self.sub.start.orientation = r * self.sub.start.orientation;
        }
    }

    fn update_task<R: Rng>(&mut self, o: &Observation, dt: f64, rng: &mut R) {
        let t = o.t;
        if o.inserted {
            if self.phase != Phase::Done {
                self.set_phase(t, Phase::Done);
                let (start, _) = self.sub.at(t);
                self.sub = Submovement {
                    start,
                    delta: Tangent::zeros(),
                    t0: t,
                    duration: 1.0,
                };
            }
            return;
        }
        let z = o.remote.position.z;
        match self.phase {
            Phase::Approach => {
                if self.heading.name != self.target.name && z < self.switch_z {
                    // Change of mind: from the trajectory's lead to the intended connector.
                    self.heading = self.target;
                    self.events.push(OperatorEvent {
                        t,
                        what: EventKind::Target {
                            connector: self.heading.name,
                        },
                    });
                    self.next_plan = t;
                } else if self.heading.name == self.target.name
                    && self.sub.done(t)
                    && t >= self.next_plan
                {
                    self.set_phase(t, Phase::Align);
                    self.corrections = 0;
                }
            }
            Phase::Align => {
                if self.sub.done(t) && t >= self.next_plan {
                    let e = o.remote.log(&self.goal());
                    let lat = (e[0] * e[0] + e[1] * e[1]).sqrt();
                    let yaw = e[5].abs();
                    let settled = lat < self.p.deadband[0] && yaw < self.p.deadband[1];
                    self.corrections += 1;
                    if settled || self.corrections >= self.p.max_corrections {
                        self.set_phase(t, Phase::Descend);
                        self.push = self.p.push_depth[0];
                        self.best_z = z;
                        self.best_z_t = t;
                        self.next_plan = t;
                    }
                }
            }
            Phase::Descend => {
                if z < self.best_z - 0.2e-3 {
                    self.best_z = z;
                    self.best_z_t = t;
                }
                let blocked_for = t - self.best_z_t;
                let near = z < self.heading.contact().position.z + 2e-3;
                if near && blocked_for > 0.2 && self.push < self.p.push_depth[1] {
                    // Blocked: press harder.
                    self.push = (self.push + self.p.push_rate * dt).min(self.p.push_depth[1]);
                    if t >= self.next_plan {
                        self.next_plan = t;
                    }
                }
                if near && blocked_for > self.p.jam_time + 0.2 && self.push >= self.p.push_depth[1]
                {
                    self.events.push(OperatorEvent {
                        t,
                        what: EventKind::Retry {
                            attempt: self.attempt,
                        },
                    });
                    self.attempt += 1;
                    self.new_estimate(rng, 0.7);
                    self.set_phase(t, Phase::Retreat);
                    self.next_plan = t;
                }
            }
            Phase::Retreat => {
                if self.sub.done(t) && t >= self.next_plan {
                    self.set_phase(t, Phase::Align);
                    self.corrections = 0;
                }
            }
            Phase::Done => {}
        }
    }
}

mod variant;
pub use variant::OperatorVariant;

#[cfg(test)]
mod tests;
