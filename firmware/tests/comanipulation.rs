//! `Config::comanipulation` (seed 001 §2, §7: the operator pushes the remote arm directly, no
//! input device): the controller must not enter the safe state for the missing input device,
//! must command no input torque and no coupling, and the guides' force must be the remote
//! arm's only commanded wrench, `τ = Jᵀ F_res`. Without the flag the same inputs are a missing
//! arm and end in the safe state (the watchdog of the teleoperation mode is unchanged).

use firmware::controller::{Mode, flags};
use firmware::envelope::Envelope;
use firmware::guides::GuideTable;
use firmware::{Config, Controller, FixtureEnable, GuideWeighting, Inputs, JointState};
use nalgebra::{SVector, Vector3, Vector6};
use shared::kinematics::ArmModel;
use shared::wire::table::GuideSample;

const Q0: [f32; 7] = [0.0, 0.5, 0.0, -1.0, 0.0, 1.0, 0.0];

fn cfg(comanipulation: bool) -> Config {
    Config {
        enable: FixtureEnable::GUIDES,
        comanipulation,
        guide_weighting: GuideWeighting::Hard,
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

/// A straight rail 2 mm beside the end effector at `Q0`, along x.
fn rail() -> GuideTable {
    let x = ArmModel::<f32>::lwr4().fk(&Q0).position;
    let foot = x + Vector3::new(0.0, 0.002, 0.0);
    let samples: Vec<GuideSample> = (0..11)
        .map(|i| {
            let s = i as f32 / 10.0;
            let m = foot + Vector3::new(-0.05 + 0.1 * s, 0.0, 0.0);
            GuideSample {
                s,
                mean: [m.x, m.y, m.z],
                dmean: [0.1, 0.0, 0.0],
                cov_upper: [1e-4, 0.0, 0.0, 1e-4, 0.0, 1e-4],
            }
        })
        .collect();
    GuideTable::from_samples(1, &samples).unwrap()
}

fn run(c: Config, ticks: u64) -> (Controller, firmware::Outputs) {
    let m = ArmModel::lwr4();
    let mut ctl = Controller::with_envelope(c, m, m, Envelope::UNBOUNDED).unwrap();
    ctl.set_guide(0, rail()).unwrap();
    let mut out = firmware::Outputs::default();
    for k in 0..ticks {
        out = ctl.step(
            k * 1000,
            &Inputs {
                remote: Some(JointState {
                    q: Q0,
                    dq: [0.0; 7],
                }),
                input: None,
                vision: &[],
                hold: 0,
            },
        );
    }
    (ctl, out)
}

#[test]
fn comanipulation_runs_without_an_input_device_and_commands_only_the_guide_force() {
    let (ctl, out) = run(cfg(true), 50);
    assert_eq!(out.status.mode, Mode::Running);
    assert_eq!(ctl.counters().safe_entries, 0);
    assert_eq!(out.status.flags & flags::INPUT_STALE, 0);
    assert_ne!(out.status.flags & flags::GUIDES_ACTIVE, 0);
    assert_eq!(out.tau_input, [0.0; 7]);
    assert_eq!(out.telemetry.w_input, [0.0; 6]);
    // Eq. (7) of seed 001 at rest on the projection: F = K d towards the rail (+y, 2 mm).
    let f = Vector3::from(out.telemetry.w_guides);
    assert!((f - Vector3::new(0.0, 20.0, 0.0)).norm() < 0.2, "{f:?}");
    // The remote wrench is the guide force alone (no coupling), and τ = Jᵀ w.
    let w = Vector6::from(out.telemetry.w_remote);
    assert!((w.fixed_rows::<3>(0) - f).norm() < 1e-3, "{w:?}");
    assert!(w.fixed_rows::<3>(3).norm() < 1e-3);
    let (_, j) = ArmModel::<f32>::lwr4().fk_and_jacobian(&Q0);
    let tau = j.transpose() * w;
    let got = SVector::<f32, 7>::from(out.tau_remote);
    assert!(
        (got - tau).norm() < 1e-3 * tau.norm().max(1.0),
        "{got:?} vs {tau:?}"
    );
}

#[test]
fn comanipulation_still_saturates_the_guide_force() {
    let c = Config {
        max_vf_force: 5.0,
        ..cfg(true)
    };
    let (_, out) = run(c, 20);
    let f = Vector6::from(out.telemetry.w_vf).fixed_rows::<3>(0).norm();
    assert!((f - 5.0).abs() < 1e-3, "{f}");
    assert_ne!(out.status.flags & flags::VF_SATURATED, 0);
}

#[test]
fn without_the_flag_a_missing_input_device_is_the_safe_state() {
    let (ctl, out) = run(cfg(false), 50);
    assert_eq!(out.status.mode, Mode::Safe);
    assert_ne!(out.status.flags & flags::INPUT_STALE, 0);
    assert_eq!(out.telemetry.w_guides, [0.0; 3]);
    // Never left the initial safe state (it is the default mode): no entry counted, no force.
    assert_eq!(ctl.counters().safe_entries, 0);
    assert_eq!(out.tau_remote, [0.0; 7]);
}

#[test]
fn comanipulation_keeps_the_remote_watchdog() {
    let m = ArmModel::lwr4();
    let mut ctl = Controller::with_envelope(cfg(true), m, m, Envelope::UNBOUNDED).unwrap();
    let js = Some(JointState {
        q: Q0,
        dq: [0.0; 7],
    });
    for k in 0..5 {
        let o = ctl.step(
            k * 1000,
            &Inputs {
                remote: js,
                input: None,
                vision: &[],
                hold: 0,
            },
        );
        assert_eq!(o.status.mode, Mode::Running);
    }
    let mut last = None;
    for k in 5..40 {
        last = Some(ctl.step(k * 1000, &Inputs::default()));
    }
    assert_eq!(last.unwrap().status.mode, Mode::Safe);
    assert_eq!(ctl.counters().safe_entries, 1);
}

/// The node's lockstep event: with `comanipulation` the remote arm's joint state alone
/// completes tick `k` (there is no input device to wait for); without it, both are needed.
#[test]
fn node_completes_a_tick_on_the_remote_state_alone_in_comanipulation() {
    use firmware::node::{Event, Node};
    use shared::frame::Frame;
    use shared::wire::codec::Encoder;
    use shared::wire::messages::{JointState as WireState, Message};

    for comanipulation in [true, false] {
        let m = ArmModel::lwr4();
        let key = shared::wire::secoc::Key::new([9; 16]).unwrap();
        let mut node = Node::new(
            Controller::with_envelope(cfg(comanipulation), m, m, Envelope::UNBOUNDED).unwrap(),
            1,
            Some(&key),
        );
        let mut enc = Encoder::with_signer(shared::wire::secoc::Signer::new(&key));
        enc.signer_mut().observe(node.freshness());
        let mut frames = Vec::new();
        // The SYNC of tick 7 makes a state of tick 7 fresh (lockstep).
        for msg in [
            Message::Sync(shared::wire::messages::Sync {
                tick: 7,
                time_us: 7000,
            }),
            Message::JointState(WireState {
                arm: shared::wire::Arm::Remote,
                tick: 7,
                q: Q0,
                dq: [0.0; 7],
                flags: shared::wire::messages::joint_flags::VALID,
            }),
        ] {
            enc.encode(&msg, &mut |f: Frame| frames.push(f)).unwrap();
        }
        let mut last = Event::None;
        for f in &frames {
            last = node.receive(f, 0, &mut |_: &Frame| {});
        }
        if comanipulation {
            assert_eq!(last, Event::StatesComplete { tick: 7 });
        } else {
            assert_eq!(last, Event::None);
        }
    }
}
