//! The library of virtual guides (seed 001) through the public API: [`Controller::step`] with
//! guides installed directly, and the [`Node`] with real encoded uploads.
//!
//! Reference values are closed forms computed here in `f64`, independently of the firmware's
//! `f32` implementation: straight rails (projection, eq. (7) force `K d`), the Gaussian
//! densities of eq. (15) with the 3×3 inverse by nalgebra's LU (the firmware uses Cholesky),
//! the responsibilities eq. (20) and the soft weights eq. (22)–(23), and a cubic curve that
//! the Hermite interpolation of the rail must reproduce exactly.
#![allow(clippy::needless_range_loop)] // index loops read like the equations

use firmware::controller::flags;
use firmware::envelope::Envelope;
use firmware::guides::{GuideError, GuideTable, MAX_GUIDES};
use firmware::node::Node;
use firmware::{Config, Controller, FixtureEnable, GuideWeighting, Inputs, JointState};
use nalgebra::{Matrix3, Vector3};
use proptest::prelude::*;
use shared::frame::Frame;
use shared::kinematics::ArmModel;
use shared::wire::codec::{Encoder, Reassembler};
use shared::wire::cov::{pack3, unpack3};
use shared::wire::messages::{
    Message, NackReason, TableKind, fixture_flags, status_flags, u16_to_unit,
};
use shared::wire::table::{self, GuideSample};

const Q0: [f32; 7] = [0.0, 0.5, 0.0, -1.0, 0.0, 1.0, 0.0];
const K: f32 = 10_000.0;
const B: f32 = 400.0;

fn cfg(weighting: GuideWeighting) -> Config {
    Config {
        enable: FixtureEnable::GUIDES,
        guide_weighting: weighting,
        guide_fade: 0.0,
        recover_ramp: 0.0,
        max_torque_rate: 1e9,
        // The equations without blending and without the tank (Envelope::UNBOUNDED).
        vf_slew_force: 1e30,
        vf_slew_moment: 1e30,
        tank_capacity: 1e30,
        ..Config::default()
    }
}

fn x_ee(q: &[f32; 7]) -> Vector3<f32> {
    ArmModel::<f32>::lwr4().fk(q).position
}

fn st(q: [f32; 7], dq: [f32; 7]) -> JointState {
    JointState { q, dq }
}

/// A straight rail from `a` to `b` with `n` samples and constant covariance `cov`.
fn line(a: Vector3<f32>, b: Vector3<f32>, n: usize, cov: Matrix3<f32>) -> Vec<GuideSample> {
    (0..n)
        .map(|i| {
            let s = i as f32 / (n - 1) as f32;
            let m = a + (b - a) * s;
            let d = b - a;
            GuideSample {
                s,
                mean: [m.x, m.y, m.z],
                dmean: [d.x, d.y, d.z],
                cov_upper: pack3(&cov),
            }
        })
        .collect()
}

fn controller(c: Config) -> Controller {
    let m = ArmModel::lwr4();
    Controller::with_envelope(c, m, m, Envelope::UNBOUNDED).unwrap()
}

fn step(c: &mut Controller, k: u64, js: Option<JointState>) -> firmware::Outputs {
    c.step(
        k * 1000,
        &Inputs {
            remote: js,
            input: Some(st(Q0, [0.0; 7])),
            vision: &[],
            hold: 0,
        },
    )
}

fn v3(a: &[f32]) -> Vector3<f32> {
    Vector3::new(a[0], a[1], a[2])
}

/// Unit vectors: `u` along the rail, `n` perpendicular to it.
fn frame_un() -> (Vector3<f32>, Vector3<f32>) {
    let u = Vector3::new(1.0, 2.0, -0.5).normalize();
    let n = u.cross(&Vector3::new(0.0, 0.0, 1.0)).normalize();
    (u, n)
}

/// A 10 cm rail along `u` with `samples` samples, centred 1 mm from the hand at [`Q0`] along
/// `n` ([`frame_un`]), covariance `1e-5 I`.
fn rail_beside_hand(samples: usize) -> Vec<GuideSample> {
    let (u, n) = frame_un();
    let foot = x_ee(&Q0) + n * 0.001;
    line(
        foot - u * 0.05,
        foot + u * 0.05,
        samples,
        Matrix3::identity() * 1e-5,
    )
}

#[test]
fn single_straight_guide_is_stiff_across_and_free_along() {
    let x = x_ee(&Q0);
    let (u, n) = frame_un();
    let cov = Matrix3::identity() * 1e-4;
    for d in [0.0005f32, 0.001, 0.002] {
        // The rail passes at distance d from the end effector; the foot of the perpendicular
        // is at phase 0.3.
        let foot = x + n * d;
        let (a, b) = (foot - u * 0.03, foot + u * 0.07);
        let mut c = controller(cfg(GuideWeighting::Hard));
        c.set_guide(
            0,
            GuideTable::from_samples(1, &line(a, b, 21, cov)).unwrap(),
        )
        .unwrap();
        for k in 0..5 {
            let out = step(&mut c, k, Some(st(Q0, [0.0; 7])));
            let f = v3(&out.telemetry.w_guides);
            // Eq. (7) at rest on the projection: F = K d n.
            let want = n * (K * d);
            assert!((f - want).norm() < 2e-3 * K * d, "d={d} f={f:?}");
            assert!(
                f.dot(&u).abs() < 1e-3 * K * d,
                "along-rail force {}",
                f.dot(&u)
            );
            assert!((out.telemetry.guide_phase[0] - 0.3).abs() < 1e-4);
            assert_eq!(out.telemetry.guide_weights[0], 1.0);
            assert_ne!(out.status.flags & flags::GUIDES_ACTIVE, 0);
            // The guide force is the fixture wrench (vision and trajectory are off).
            assert_eq!(&out.telemetry.w_vf[..3], &out.telemetry.w_guides[..]);
        }
    }
}

#[test]
fn moving_along_the_rail_gives_no_along_force_and_the_phase_follows() {
    // The end effector moves with twist v = J q̇; the rail runs along v through x_ee. Eq. (6)
    // moves the cart with the hand, so eq. (7) leaves only the damping of the perpendicular
    // velocity, −B v⊥ (zero here: v is along the rail), and no spring or damper along it.
    let model = ArmModel::<f32>::lwr4();
    let dq = [0.05, -0.04, 0.03, 0.05, 0.0, 0.02, 0.0];
    let mut c = controller(cfg(GuideWeighting::Hard));
    let (p0, jac) = model.fk_and_jacobian(&Q0);
    let v = (jac * nalgebra::SVector::<f32, 7>::from_column_slice(&dq))
        .fixed_rows::<3>(0)
        .into_owned();
    let u = v.normalize();
    let (a, b) = (p0.position - u * 0.02, p0.position + u * 0.08);
    c.set_guide(
        0,
        GuideTable::from_samples(1, &line(a, b, 33, Matrix3::identity() * 1e-4)).unwrap(),
    )
    .unwrap();
    // Integrate q with q̇ constant for 50 ms; the hand's path curves slightly away from the
    // straight rail, so the perpendicular force grows as K times that deviation.
    let mut q = Q0;
    for k in 0..50u64 {
        let out = step(&mut c, k, Some(st(q, dq)));
        let f = v3(&out.telemetry.w_guides);
        let x = model.fk(&q).position;
        let s_proj = (x - a).dot(&u) / (b - a).norm();
        let s = out.telemetry.guide_phase[0];
        assert!(
            (s - s_proj).abs() < 2e-3,
            "tick {k}: s={s} projection={s_proj}"
        );
        // Along: no more than the one-tick lag of the explicit cart (K·|v|·dt ≈ K·1e-4 m).
        assert!(
            f.dot(&u).abs() < 0.2 * B * v.norm(),
            "tick {k}: along {}",
            f.dot(&u)
        );
        let perp = (x - a) - u * (x - a).dot(&u);
        assert!(
            (f + perp * K).norm() < 0.5 + 0.2 * K * perp.norm(),
            "tick {k}"
        );
        for i in 0..7 {
            q[i] += dq[i] * 1e-3;
        }
    }
}

/// `g(x; μ, Σ)` of eq. (15) (D = 3) and `h` of eq. (22), in f64.
fn density(d: &Vector3<f64>, cov: &Matrix3<f64>) -> (f64, f64) {
    let inv = cov.lu().try_inverse().unwrap();
    let m2 = d.dot(&(inv * d));
    let g = (-0.5 * m2).exp() / ((2.0 * std::f64::consts::PI).powi(3) * cov.determinant()).sqrt();
    (g, (-0.5 * m2).exp())
}

fn f64v(v: &Vector3<f32>) -> Vector3<f64> {
    v.cast()
}

/// Two parallel rails on either side of the hand with different, non-diagonal covariances.
fn two_guides(
    weighting: GuideWeighting,
    d1: f32,
    d2: f32,
) -> (Controller, [Vector3<f32>; 2], [Matrix3<f32>; 2]) {
    let x = x_ee(&Q0);
    let (u, n) = frame_un();
    let c1 = Matrix3::new(4e-6, 1e-6, 0.0, 1e-6, 3e-6, 5e-7, 0.0, 5e-7, 2e-6);
    let c2 = Matrix3::new(9e-6, -2e-6, 1e-6, -2e-6, 6e-6, 0.0, 1e-6, 0.0, 5e-6);
    let offs = [n * d1, -n * d2];
    let mut c = controller(cfg(weighting));
    for (i, (o, cv)) in offs.iter().zip([c1, c2]).enumerate() {
        let foot = x + o;
        let t =
            GuideTable::from_samples(1, &line(foot - u * 0.05, foot + u * 0.05, 17, cv)).unwrap();
        c.set_guide(i, t).unwrap();
    }
    (c, offs, [c1, c2])
}

#[test]
fn two_guides_weights_match_eq_20_to_23() {
    for weighting in [GuideWeighting::Hard, GuideWeighting::Soft] {
        for (d1, d2) in [(0.002f32, 0.003f32), (0.001, 0.001), (0.004, 0.0015)] {
            let (mut c, offs, covs) = two_guides(weighting, d1, d2);
            let out = step(&mut c, 0, Some(st(Q0, [0.0; 7])));
            // Closed form: x_vm,n = x_r + offset_n, Σ_vm,n constant along the rail.
            let (g1, h1) = density(&f64v(&offs[0]), &covs[0].cast());
            let (g2, h2) = density(&f64v(&offs[1]), &covs[1].cast());
            let p = [g1 / (g1 + g2), g2 / (g1 + g2)];
            let w = match weighting {
                GuideWeighting::Hard => p,                      // eq. (21)
                GuideWeighting::Soft => [h1 * p[0], h2 * p[1]], // eq. (23)
            };
            for i in 0..2 {
                let got = f64::from(out.telemetry.guide_weights[i]);
                assert!(
                    (got - w[i]).abs() < 1e-4 * w[i].max(1e-3),
                    "{weighting:?} d=({d1},{d2}) guide {i}: {got} vs {}",
                    w[i]
                );
            }
            let f_want =
                f64v(&offs[0]) * (f64::from(K) * w[0]) + f64v(&offs[1]) * (f64::from(K) * w[1]);
            let f = f64v(&v3(&out.telemetry.w_guides));
            assert!(
                (f - f_want).norm() < 1e-3 * f_want.norm().max(1.0),
                "{f:?} vs {f_want:?}"
            );
        }
    }
}

#[test]
fn far_from_every_guide_soft_gives_zero_force_and_hard_picks_the_max() {
    // The hand is 10 cm and 15 cm from the rails, σ ≈ 2 mm: every density underflows f32.
    let (mut c, _, _) = two_guides(GuideWeighting::Soft, 0.10, 0.15);
    let out = step(&mut c, 0, Some(st(Q0, [0.0; 7])));
    assert_eq!(out.telemetry.w_guides, [0.0; 3]);
    assert_eq!(&out.telemetry.w_vf[..], &[0.0; 6]);
    assert!(out.telemetry.guide_weights.iter().all(|w| *w == 0.0));
    assert_eq!(
        out.status.flags & (flags::GUIDES_ACTIVE | flags::NONFINITE),
        0
    );

    let (mut c, offs, covs) = two_guides(GuideWeighting::Hard, 0.10, 0.15);
    let out = step(&mut c, 0, Some(st(Q0, [0.0; 7])));
    // ln g of eq. (15) in f64: the two differ by hundreds, so eq. (20) gives 1 and 0 (in f32)
    // for the more likely guide, computed in the log domain although g underflows for both.
    let ln_g = |d: &Vector3<f32>, c: &Matrix3<f32>| {
        let (d, c): (Vector3<f64>, Matrix3<f64>) = (d.cast(), c.cast());
        let inv = c.lu().try_inverse().unwrap();
        -0.5 * d.dot(&(inv * d)) - 0.5 * c.determinant().ln()
    };
    let (l0, l1) = (ln_g(&offs[0], &covs[0]), ln_g(&offs[1], &covs[1]));
    assert!((l0 - l1).abs() > 100.0, "{l0} {l1}");
    let best = if l0 > l1 { 0 } else { 1 };
    assert_eq!(out.telemetry.guide_weights[best], 1.0);
    assert_eq!(out.telemetry.guide_weights[1 - best], 0.0);
    let f = v3(&out.telemetry.w_guides);
    assert!((f - offs[best] * K).norm() < 1e-3 * K * 0.1);
    // The fixture wrench is saturated like every other fixture's.
    let w = v3(&out.telemetry.w_vf[..3]);
    assert!((w.norm() - Config::default().max_vf_force).abs() < 1e-3);
    assert_ne!(out.status.flags & flags::VF_SATURATED, 0);
}

#[test]
fn singular_rail_gives_finite_point_attraction() {
    // Zero dmean and equal means: J_vm = 0 everywhere, the singular case of footnote 2.
    let x = x_ee(&Q0);
    let p = x + Vector3::new(0.001, -0.0005, 0.0002);
    let samples: Vec<_> = (0..8)
        .map(|i| GuideSample {
            s: i as f32 / 7.0,
            mean: [p.x, p.y, p.z],
            dmean: [0.0; 3],
            cov_upper: pack3(&(Matrix3::identity() * 1e-4)),
        })
        .collect();
    let mut c = controller(cfg(GuideWeighting::Soft));
    c.set_guide(3, GuideTable::from_samples(1, &samples).unwrap())
        .unwrap();
    let dq = [0.3, -0.2, 0.1, 0.2, -0.1, 0.3, 0.1];
    let mut s0 = None;
    for k in 0..20 {
        let out = step(&mut c, k, Some(st(Q0, dq)));
        assert_eq!(out.status.flags & flags::NONFINITE, 0);
        assert!(out.telemetry.w_guides.iter().all(|f| f.is_finite()));
        assert!(out.tau_remote.iter().all(|t| t.is_finite()));
        let s = out.telemetry.guide_phase[3];
        assert_eq!(
            *s0.get_or_insert(s),
            s,
            "the cart cannot move on a rail without tangent"
        );
    }
}

#[test]
fn hermite_rail_reproduces_a_cubic_and_its_derivative() {
    // f(s) = c0 + c1 s + c2 s² + c3 s³ sampled with its analytic derivative: the cubic
    // Hermite interpolation is exact for a cubic, at the knots and between them.
    let c = [
        Vector3::new(0.4f32, -0.1, 0.3),
        Vector3::new(0.2, 0.1, -0.05),
        Vector3::new(-0.3, 0.15, 0.1),
        Vector3::new(0.1, -0.2, 0.05),
    ];
    let f = |s: f32| c[0] + c[1] * s + c[2] * (s * s) + c[3] * (s * s * s);
    let df = |s: f32| c[1] + c[2] * (2.0 * s) + c[3] * (3.0 * s * s);
    let phases = [0.0f32, 0.1, 0.15, 0.4, 0.4, 0.7, 1.0]; // uneven, with a repeated phase
    let samples: Vec<_> = phases
        .iter()
        .map(|&s| {
            let (m, d) = (f(s), df(s));
            GuideSample {
                s,
                mean: [m.x, m.y, m.z],
                dmean: [d.x, d.y, d.z],
                cov_upper: [1e-4, 0.0, 0.0, 2e-4, 0.0, 3e-4],
            }
        })
        .collect();
    let t = GuideTable::from_samples(2, &samples).unwrap();
    for i in 0..=200 {
        let s = i as f32 / 200.0;
        let p = t.eval(s);
        assert!((p.x - f(s)).norm() < 2e-6, "s={s}");
        assert!((p.j - df(s)).norm() < 2e-5, "s={s}");
        // Projection of a point on the curve returns its phase.
        let sp = t.project(&f(s), 1e-3);
        assert!((f(sp) - f(s)).norm() < 1e-5, "projection of f({s}) → {sp}");
    }
    // Out of range phases clamp to the ends.
    assert_eq!(t.eval(-1.0).x, t.eval(0.0).x);
    assert_eq!(t.eval(2.0).x, t.eval(1.0).x);
    let want = unpack3::<f32>(&[1e-4, 0.0, 0.0, 2e-4, 0.0, 3e-4]);
    assert!((t.eval(0.5).cov - want).norm() < 1e-10);
}

#[test]
fn invalid_guide_tables_are_rejected_with_a_reason() {
    let good = line(
        Vector3::zeros(),
        Vector3::x(),
        4,
        Matrix3::identity() * 1e-4,
    );
    assert_eq!(
        GuideTable::from_samples(0, &good[..1]).err(),
        Some(GuideError::TooFewSamples)
    );
    assert_eq!(
        GuideTable::from_samples(0, &[]).err(),
        Some(GuideError::TooFewSamples)
    );
    let mut bad = good.clone();
    bad[2].s = 0.1;
    assert_eq!(
        GuideTable::from_samples(0, &bad).err(),
        Some(GuideError::PhaseDecreasing { index: 2 })
    );
    let mut bad = good.clone();
    bad[3].s = 1.5;
    assert_eq!(
        GuideTable::from_samples(0, &bad).err(),
        Some(GuideError::PhaseOutOfRange { index: 3 })
    );
    let mut bad = good.clone();
    bad[1].dmean[1] = f32::NAN;
    assert_eq!(
        GuideTable::from_samples(0, &bad).err(),
        Some(GuideError::NonFinite { index: 1 })
    );
    let mut bad = good.clone();
    bad[2].cov_upper = [1e-4, 2e-4, 0.0, 1e-4, 0.0, 1e-4]; // |ρ| > 1: indefinite
    assert_eq!(
        GuideTable::from_samples(0, &bad).err(),
        Some(GuideError::NotSpd { index: 2 })
    );
    let mut bad = good.clone();
    for g in &mut bad {
        g.s = 0.5;
    }
    assert_eq!(
        GuideTable::from_samples(0, &bad).err(),
        Some(GuideError::ZeroLength)
    );
    let mut c = controller(cfg(GuideWeighting::Soft));
    let t = GuideTable::from_samples(0, &good).unwrap();
    assert!(c.set_guide(MAX_GUIDES, t).is_err());
    assert!(c.remove_guide(MAX_GUIDES).is_err());
}

/// Regression (fuzz target `guide_table`): a table of finite, in-range values whose rail
/// overflows `f32` was accepted — means near ±1.3e38 with their derivative (the fuzzer's
/// case: `eval` gave z = −1.27e38 and a tangent of −∞), or a phase step of a subnormal, where
/// `d00 / h` is ∞ and equal means give NaN. Such a guide could never act (every tick flagged
/// it non-finite) yet was acknowledged; it is now refused, and every accepted rail evaluates
/// finite everywhere.
#[test]
fn rails_that_overflow_f32_are_rejected() {
    let good = line(
        Vector3::zeros(),
        Vector3::x(),
        4,
        Matrix3::identity() * 1e-4,
    );
    let mut huge = good.clone();
    huge[1].mean[2] = -1.3e38;
    huge[1].dmean[2] = -1.0e38;
    assert_eq!(
        GuideTable::from_samples(0, &huge).err(),
        Some(GuideError::Unrepresentable { index: 0 })
    );
    let mut short = good.clone();
    short[1].s = short[0].s + f32::from_bits(1); // 1.4e-45 after 0
    assert_eq!(short[1].s - short[0].s, f32::from_bits(1));
    assert_eq!(
        GuideTable::from_samples(0, &short).err(),
        Some(GuideError::Unrepresentable { index: 0 })
    );
    let mut big_cov = good.clone();
    big_cov[3].cov_upper = [3e38, 0.0, 0.0, 3e38, 0.0, 3e38];
    assert_eq!(
        GuideTable::from_samples(0, &big_cov).err(),
        Some(GuideError::Unrepresentable { index: 2 })
    );
    // Large but representable (kilometres, a phase step of 1e-6) is still a rail, and it
    // evaluates finite everywhere.
    let mut far = good.clone();
    far[2].mean = [1e3, -1e3, 1e3];
    far[2].s = far[1].s + 1e-6;
    let t = GuideTable::from_samples(0, &far).unwrap();
    for i in 0..=1000 {
        let p = t.eval(i as f32 / 1000.0);
        assert!(
            p.x.iter()
                .chain(p.j.iter())
                .chain(p.cov.iter())
                .all(|v| v.is_finite())
        );
    }
}

#[test]
fn config_validation_covers_the_guide_parameters() {
    for (name, c) in [
        (
            "guide_k",
            Config {
                guide_k: f32::NAN,
                ..Config::default()
            },
        ),
        (
            "guide_k",
            Config {
                guide_k: -1.0,
                ..Config::default()
            },
        ),
        (
            "guide_b",
            Config {
                guide_b: 0.0,
                ..Config::default()
            },
        ),
        (
            "guide_j_min",
            Config {
                guide_j_min: 0.0,
                ..Config::default()
            },
        ),
        (
            "guide_fade",
            Config {
                guide_fade: -0.1,
                ..Config::default()
            },
        ),
    ] {
        let e = c.validate().unwrap_err();
        assert!(format!("{e}").contains(name), "{e} should name {name}");
    }
    let d = Config::default();
    assert_eq!((d.guide_k, d.guide_b), (10_000.0, 400.0)); // seed 001 §7
}

// ---- through the node, with encoded uploads ----

struct Bus {
    node: Node,
    enc: Encoder<shared::wire::secoc::Signer>,
    rx: Reassembler<4>,
    now: u64,
    ticks: u32,
    got: Vec<Message>,
}

impl Bus {
    fn new(c: Config) -> Self {
        let key = shared::wire::secoc::Key::new([5; 16]).unwrap();
        let mut node = Node::new(controller(c), 1, Some(&key));
        node.configure(c).unwrap();
        let mut enc = Encoder::with_signer(shared::wire::secoc::Signer::new(&key));
        enc.signer_mut().observe(node.freshness());
        Self {
            node,
            enc,
            rx: Reassembler::default(),
            now: 0,
            ticks: 0,
            got: Vec::new(),
        }
    }

    fn deliver(&mut self, msg: &Message) {
        let mut frames = Vec::new();
        self.enc
            .encode(msg, &mut |f: Frame| frames.push(f))
            .unwrap();
        for f in frames {
            let mut out = Vec::new();
            self.node
                .receive(&f, self.now, &mut |f: &Frame| out.push(*f));
            self.collect(&out);
        }
    }

    fn collect(&mut self, frames: &[Frame]) {
        for f in frames {
            if let Ok(Some(m)) = self.rx.push(f, self.now) {
                self.got.push(m);
            }
        }
    }

    fn upload(&mut self, index: u8, version: u16, bytes: &[u8]) -> Message {
        self.got.clear();
        for m in table::upload(TableKind::Guide(index), version, bytes).unwrap() {
            self.deliver(&m);
        }
        self.got
            .iter()
            .rev()
            .find(|m| matches!(m, Message::TableAck(_) | Message::TableNack(_)))
            .cloned()
            .expect("an answer")
    }

    fn tick(&mut self) -> firmware::Outputs {
        self.now += 1000;
        // The drives answer the node's last command (tick `ticks`), valid and fresh.
        for arm in shared::wire::Arm::ALL {
            let m = Message::JointState(shared::wire::messages::JointState {
                arm,
                tick: self.ticks,
                q: Q0,
                dq: [0.0; 7],
                flags: shared::wire::messages::joint_flags::VALID,
            });
            self.deliver(&m);
        }
        let mut out = Vec::new();
        let o = self
            .node
            .tick(self.now, &mut |f: &Frame| out.push(*f))
            .clone();
        self.got.clear();
        self.collect(&out);
        self.ticks += 1;
        o
    }
}

fn encode(samples: &[GuideSample]) -> Vec<u8> {
    let mut buf = vec![0u8; table::GUIDE_TABLE_MAX_LEN];
    let n = table::encode_table(samples, &mut buf).unwrap();
    buf.truncate(n);
    buf
}

/// Encodes like [`table::encode_table`] but without its checks (for malformed tables).
fn encode_unchecked(samples: &[GuideSample]) -> Vec<u8> {
    let mut v = table::GuideTable::new();
    v.extend_from_slice(samples).unwrap();
    let mut buf = vec![0u8; table::GUIDE_TABLE_MAX_LEN];
    let n = postcard::to_slice(&v, &mut buf).unwrap().len();
    buf.truncate(n);
    buf
}

fn nack_reason(m: &Message) -> Option<NackReason> {
    match m {
        Message::TableNack(n) => Some(n.reason),
        _ => None,
    }
}

#[test]
fn node_accepts_guides_rejects_bad_ones_and_keeps_the_old() {
    let (_, n) = frame_un();
    let good = rail_beside_hand(64);
    let mut bus = Bus::new(cfg(GuideWeighting::Hard));
    assert!(
        matches!(bus.upload(0, 7, &encode(&good)), Message::TableAck(a) if a.kind == TableKind::Guide(0))
    );
    assert_eq!(
        bus.node.controller().guides().table(0).map(|t| t.version()),
        Some(7)
    );
    let out = bus.tick();
    assert!((v3(&out.telemetry.w_guides) - n * (K * 0.001)).norm() < 0.05);
    // Telemetry and status on the wire say so.
    let tel = bus.got.iter().find_map(|m| match m {
        Message::Telemetry(t) => Some(*t),
        _ => None,
    });
    assert_ne!(tel.unwrap().active & fixture_flags::GUIDES, 0);
    let status = bus.got.iter().find_map(|m| match m {
        Message::Status(s) => Some(*s),
        _ => None,
    });
    assert_ne!(status.unwrap().flags & status_flags::GUIDES_LOADED, 0);
    let gt = bus.got.iter().find_map(|m| match m {
        Message::GuideTelemetry(g) => Some(*g),
        _ => None,
    });
    let gt = gt.expect("guide telemetry while a guide is loaded");
    assert_eq!(gt.present, 0b1);
    assert_eq!(gt.weights[0], 65535);
    let s = out.telemetry.guide_phase[0];
    assert!((u16_to_unit(gt.phases[0]) - s).abs() <= 0.5 / 65535.0 + 1e-7);
    assert!(
        gt.weights[1..]
            .iter()
            .chain(&gt.phases[1..])
            .all(|&v| v == 0)
    );

    // Malformed tables: each nacked, guide 0 (version 7) stays in force.
    let mut decreasing = good.clone();
    decreasing[10].s = 0.0;
    let mut not_spd = good.clone();
    not_spd[5].cov_upper[0] = -1e-5;
    let mut out_of_range = good.clone();
    out_of_range[63].s = 1.01;
    let one = good[..1].to_vec();
    let mut truncated = encode(&good);
    truncated.pop();
    for (what, bytes) in [
        ("decreasing phase", encode_unchecked(&decreasing)),
        ("indefinite covariance", encode_unchecked(&not_spd)),
        ("phase out of range", encode_unchecked(&out_of_range)),
        ("one sample", encode_unchecked(&one)),
        ("truncated", truncated),
    ] {
        let answer = bus.upload(0, 8, &bytes);
        assert_eq!(
            nack_reason(&answer),
            Some(NackReason::DecodeFailed),
            "{what}"
        );
        assert_eq!(
            bus.node.controller().guides().table(0).map(|t| t.version()),
            Some(7),
            "{what}"
        );
        let out = bus.tick();
        assert!(
            (v3(&out.telemetry.w_guides) - n * (K * 0.001)).norm() < 0.05,
            "{what}"
        );
    }
    // A guide index outside the library is refused at TableBegin (the host-side encoder
    // refuses to produce it, so hand-build the begin message).
    bus.got.clear();
    let begin = Message::TableBegin(shared::wire::messages::TableBegin {
        kind: TableKind::Guide(MAX_GUIDES as u8 - 1),
        version: 9,
        total_len: 1,
        crc32: 0,
    });
    bus.deliver(&begin);
    assert!(
        bus.got.is_empty(),
        "a valid index starts an upload silently"
    );
    assert!(table::upload(TableKind::Guide(MAX_GUIDES as u8), 9, &[0]).is_err());
}

#[test]
fn zero_sample_upload_removes_the_guide_with_a_fade() {
    let good = rail_beside_hand(16);
    let fade = 0.05; // 50 ticks
    let mut bus = Bus::new(Config {
        guide_fade: fade,
        ..cfg(GuideWeighting::Hard)
    });
    for _ in 0..60 {
        bus.tick();
    }
    assert!(matches!(
        bus.upload(2, 1, &encode(&good)),
        Message::TableAck(_)
    ));
    // It fades in over 50 ticks, linearly (the library's own gain faded in before the upload).
    let mut last = 0.0f32;
    for k in 1..=60 {
        let w = bus.tick().telemetry.guide_weights[2];
        let want = (k as f32 / 50.0).min(1.0);
        assert!((w - want).abs() < 1e-4, "fade-in tick {k}: {w}");
        assert!(w >= last);
        last = w;
    }
    // Removal: zero samples. The force falls linearly over 50 ticks, never jumps.
    assert!(matches!(
        bus.upload(2, 2, &encode(&[])),
        Message::TableAck(_)
    ));
    assert!(!bus.node.controller().guides().is_loaded(2));
    let mut prev = v3(&bus.node.last_outputs().telemetry.w_guides).norm();
    let full = K * 0.001;
    for k in 1..=55 {
        let out = bus.tick();
        let f = v3(&out.telemetry.w_guides).norm();
        assert!(prev - f <= full / 50.0 + 1e-2, "tick {k}: {prev} → {f}");
        assert!(f <= prev + 1e-3);
        prev = f;
    }
    assert_eq!(prev, 0.0);
    assert!(
        bus.node.controller().guides().table(2).is_none(),
        "slot freed"
    );
    assert_eq!(bus.node.controller().guides().loaded_mask(), 0);
    // Removing an empty slot is acknowledged too (idempotent).
    assert!(matches!(
        bus.upload(2, 3, &encode(&[])),
        Message::TableAck(_)
    ));
}

#[test]
fn stale_remote_state_fades_the_guides_and_freezes_the_phase() {
    let mut c = controller(Config {
        guide_fade: 0.02,
        joint_timeout_ticks: 1000,
        ..cfg(GuideWeighting::Soft)
    });
    c.set_guide(
        0,
        GuideTable::from_samples(1, &rail_beside_hand(16)).unwrap(),
    )
    .unwrap();
    let dq = [0.1; 7];
    let mut k = 0;
    for _ in 0..40 {
        step(&mut c, k, Some(st(Q0, dq)));
        k += 1;
    }
    let before = step(&mut c, k, Some(st(Q0, dq)));
    k += 1;
    let f0 = v3(&before.telemetry.w_guides).norm();
    let s0 = c.guides().phase(0).unwrap();
    let mut prev = f0;
    for _ in 0..25 {
        let out = step(&mut c, k, None);
        k += 1;
        let f = v3(&out.telemetry.w_guides).norm();
        assert!(
            f <= prev + 1e-4 && prev - f <= 1.25 * f0 / 20.0,
            "f0={f0} prev={prev} f={f}"
        );
        assert_eq!(c.guides().phase(0), Some(s0), "phase frozen on held data");
        prev = f;
    }
    assert_eq!(prev, 0.0);
}

fn wild() -> impl Strategy<Value = f32> {
    prop_oneof![
        6 => -1.0f32..1.0,
        1 => Just(0.0f32),
        1 => Just(1e-30f32),
        1 => Just(1e6f32),
    ]
}

fn guide_sample() -> impl Strategy<Value = GuideSample> {
    (
        prop::array::uniform3(-1.0f32..1.0),
        prop::array::uniform3(wild()),
        prop::array::uniform3(1e-9f32..1.0),
    )
        .prop_map(|(m, d, v)| GuideSample {
            s: 0.0,
            mean: m,
            dmean: d,
            cov_upper: [v[0], 0.0, 0.0, v[1], 0.0, v[2]],
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn random_guides_and_states_give_finite_limited_torques(
        guides in prop::collection::vec(prop::collection::vec(guide_sample(), 2..12), 1..=MAX_GUIDES),
        hard in any::<bool>(),
        states in prop::collection::vec(
            (prop::array::uniform7(-2.5f32..2.5), prop::array::uniform7(-3.0f32..3.0), any::<bool>()),
            1..30,
        ),
    ) {
        let w = if hard { GuideWeighting::Hard } else { GuideWeighting::Soft };
        let mut c = controller(Config { guide_fade: 0.01, ..cfg(w) });
        for (i, g) in guides.iter().enumerate() {
            let mut g = g.clone();
            let n = g.len();
            for (j, x) in g.iter_mut().enumerate() {
                x.s = j as f32 / (n - 1) as f32;
            }
            c.set_guide(i, GuideTable::from_samples(1, &g).unwrap()).unwrap();
        }
        let lim = ArmModel::<f32>::lwr4().limits().torque_max;
        for (k, (q, dq, present)) in states.iter().enumerate() {
            let out = step(&mut c, k as u64, present.then_some(st(*q, *dq)));
            for (t, l) in out.tau_remote.iter().zip(lim.iter().zip(Config::default().max_torque)) {
                prop_assert!(t.is_finite());
                prop_assert!(t.abs() <= l.0.min(l.1) + 1e-4);
            }
            prop_assert!(out.telemetry.guide_weights.iter().all(|w| w.is_finite() && (0.0..=1.0).contains(w)));
            let f = v3(&out.telemetry.w_vf[..3]).norm();
            prop_assert!(f <= Config::default().max_vf_force * (1.0 + 1e-5));
        }
    }
}
