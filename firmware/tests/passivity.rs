//! The fixtures' energy tank (firmware/src/tank.rs) against the two ways a switching fixture
//! pumps energy into an arm: an attractor that keeps jumping ahead of the motion (rapid expert
//! switching) and a stiffness that is high while the arm moves towards the attractor and low
//! while it moves away (stiffness steps while deflected). The energy is measured here, from
//! the wrench the arm felt and its twist (an observer independent of the tank's own
//! bookkeeping); without the tank both scenarios deliver many times the capacity, with it the
//! net energy delivered stays within the capacity plus one period's worth. The input device
//! follows the remote arm, so the coupling neither acts nor dissipates (its dissipation would
//! refill the tank legitimately).

use firmware::envelope::Envelope;
use firmware::{Config, Controller, FixtureEnable, Inputs, JointState, VisionInput};
use nalgebra::{Matrix6, SVector, Vector3, Vector6};
use shared::Pose;
use shared::kinematics::ArmModel;
use shared::wire::cov::pack6;

const Q0: [f32; 7] = [0.0, 0.5, 0.0, -1.0, 0.0, 1.0, 0.0];
const DT: f32 = 1e-3;

/// The remote arm swings joint 1 by ±0.2 rad at 0.5 Hz.
fn motion(k: u32) -> JointState {
    let t = k as f32 * DT;
    let w = 2.0 * core::f32::consts::PI * 0.5;
    let mut q = Q0;
    let mut dq = [0.0; 7];
    q[0] += 0.2 * (w * t).sin();
    dq[0] = 0.2 * w * (w * t).cos();
    JointState { q, dq }
}

fn tcp(s: &JointState) -> (Pose<f32>, Vector6<f32>) {
    let (x, j) = ArmModel::<f32>::lwr4().fk_and_jacobian(&s.q);
    (x, j * SVector::<f32, 7>::from(s.dq))
}

fn cov() -> [f32; 21] {
    pack6(&Matrix6::from_diagonal(&Vector6::new(
        1e-6, 1e-6, 1e-6, 1e-4, 1e-4, 1e-4,
    )))
}

/// Net energy (J) the fixture delivered to the remote arm over `ticks`, and the tank's
/// lowest level, for a scenario that picks each tick's configuration and vision input.
fn run(
    base: Config,
    ticks: u32,
    mut scenario: impl FnMut(u32, &Pose<f32>, &Vector6<f32>) -> (Option<Config>, Vec<VisionInput>),
) -> (f32, f32) {
    let m = ArmModel::lwr4();
    let mut c = Controller::with_envelope(base, m, m, Envelope::UNBOUNDED).unwrap();
    let mut felt = Vector6::zeros();
    let (mut net, mut low) = (0.0f32, f32::INFINITY);
    for k in 0..ticks {
        let s = motion(k);
        let (x, v) = tcp(&s);
        // Energy of the last period: the wrench the arm felt times its twist now.
        net += felt.dot(&v) * DT;
        let (cfg, vision) = scenario(k, &x, &v);
        if let Some(cfg) = cfg {
            c.set_config(cfg).unwrap();
        }
        let out = c.step(
            u64::from(k) * 1000,
            &Inputs {
                remote: Some(s),
                // The input device follows the remote arm exactly: no coupling force and no
                // damper dissipation, so the tank has only what the fixture absorbs.
                input: Some(s),
                vision: &vision,
                hold: 0,
            },
        );
        felt = Vector6::from_column_slice(&out.telemetry.w_vf) * out.status.ramp;
        low = low.min(out.status.tank);
    }
    (net, low)
}

fn base(tank: f32) -> Config {
    Config {
        enable: FixtureEnable::VISION,
        x_targ: ArmModel::<f32>::lwr4().fk(&Q0).to_array(),
        tank_capacity: tank,
        ..Config::default()
    }
}

/// An attractor 2 cm ahead of the motion every tick: the expert "switches" to wherever the
/// arm is going, so the fixture pushes along the velocity all the time.
fn jumping_expert(k: u32, x: &Pose<f32>, v: &Vector6<f32>) -> (Option<Config>, Vec<VisionInput>) {
    let _ = k;
    let vel = Vector3::new(v[0], v[1], v[2]);
    let mut mean = *x;
    if vel.norm() > 1e-3 {
        mean.position += vel.normalize() * 0.02;
    }
    (
        None,
        vec![VisionInput::Upsert {
            id: 1,
            mean: mean.to_array(),
            cov_upper: cov(),
        }],
    )
}

#[test]
fn rapid_expert_switching_is_bounded_by_the_tank() {
    let capacity = 8.0;
    let (free, _) = run(base(1e30), 20_000, jumping_expert);
    let (tanked, low) = run(base(capacity), 20_000, jumping_expert);
    println!(
        "jumping expert, 20 s: without the tank {free:.2} J, with it {tanked:.2} J (tank low {low:.3} J)"
    );
    assert!(
        free > 5.0 * capacity,
        "the scenario pumps energy ({free} J)"
    );
    // Capacity plus one period of the largest fixture wrench at the fastest TCP speed.
    assert!(tanked <= capacity + 0.05, "{tanked} J");
    assert!(low < 0.01, "the tank emptied");
}

#[test]
fn stiffness_steps_while_deflected_are_bounded_by_the_tank() {
    // A fixed attractor 3 cm off the path; the stiffness is high while the arm approaches it
    // and low while it moves away, switched every 20 ms.
    let x0 = ArmModel::<f32>::lwr4().fk(&Q0);
    let mut target = x0;
    target.position.y += 0.03;
    let stiff = |base: Config, high: bool| {
        let (l, r) = if high { (3000.0, 100.0) } else { (100.0, 5.0) };
        Config {
            k_vs: [l, l, l, r, r, r],
            max_vf_force: 50.0,
            ..base
        }
    };
    let scenario = |b: Config| {
        let mut high = false;
        move |k: u32, x: &Pose<f32>, v: &Vector6<f32>| {
            let towards = (target.position - x.position).dot(&Vector3::new(v[0], v[1], v[2])) > 0.0;
            let cfg = if k.is_multiple_of(20) && towards != high {
                high = towards;
                Some(stiff(b, high))
            } else {
                None
            };
            (
                cfg,
                vec![VisionInput::Upsert {
                    id: 1,
                    mean: target.to_array(),
                    cov_upper: cov(),
                }],
            )
        }
    };
    let capacity = 8.0;
    let (free, _) = run(base(1e30), 20_000, scenario(base(1e30)));
    let (tanked, low) = run(base(capacity), 20_000, scenario(base(capacity)));
    println!(
        "stiffness steps, 20 s: without the tank {free:.2} J, with it {tanked:.2} J (tank low {low:.3} J)"
    );
    assert!(
        free > 2.0 * capacity,
        "the scenario pumps energy ({free} J)"
    );
    assert!(tanked <= capacity + 0.05, "{tanked} J");
}

#[test]
fn a_fixed_fixture_is_not_scaled() {
    // A fixed attractor and fixed stiffness, the arm swinging through it. The MoE field is
    // not exactly conservative (the gates move with the end effector) and blending lags the
    // force by up to a few ticks, so the tank drifts; the coupling damper's dissipation
    // refills it, and the fixture is never scaled down.
    let x0 = ArmModel::<f32>::lwr4().fk(&Q0);
    let mut target = x0;
    target.position.y += 0.01;
    let (net, low) = run(base(8.0), 20_000, |_, _, _| {
        (
            None,
            vec![VisionInput::Upsert {
                id: 1,
                mean: target.to_array(),
                cov_upper: cov(),
            }],
        )
    });
    println!("fixed spring, 20 s: net {net:.3} J, tank low {low:.3} J");
    assert!(low > base(8.0).tank_low, "{low}");
}
