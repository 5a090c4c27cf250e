//! The compiled envelope holds whatever the bus sends: a property test over arbitrary
//! configurations (uploaded as postcard bytes, accepted or not) and arbitrary joint states
//! (positions anywhere, velocities up to 1e30, NaN and ∞, any flags), through real frames.
//!
//! Every tick: all torques and wrenches finite; torques within the compiled ceilings
//! (`envelope::MAX_TORQUE`), torque steps within `MAX_TORQUE_RATE · dt`; the fixture wrench
//! within `MAX_VF_FORCE`/`MAX_VF_MOMENT`, the end-effector wrenches within `MAX_EE_*`; and a
//! tick whose joint state carries FAULT, lacks VALID or is implausible (the test's own check
//! against the LWR4's limits) is in the safe state — the same tick, 0 ticks of delay. A state
//! with a NaN or ∞ never passes the wire decoder (a lost frame): after
//! `MAX_JOINT_TIMEOUT_TICKS` of them in a row the arm is in the safe state.
//!
//! Cases: `VF_ENVELOPE_CASES` (default 2000 in CI). The documented run is 100 000 cases:
//! `VF_ENVELOPE_CASES=100000 cargo test --release -p firmware --test envelope_prop`.

#![allow(clippy::needless_range_loop)] // joint loops read like the checks

mod common;

use common::{Q0, Rig, x0};
use firmware::Config;
use firmware::Mode;
use firmware::envelope as env;
use proptest::prelude::*;
use shared::kinematics::lwr4;
use shared::wire::Arm;
use shared::wire::messages::{Message, Sync, TableKind, joint_flags};

fn cases() -> u32 {
    std::env::var("VF_ENVELOPE_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2000)
}

/// Every `f32` of a configuration, in declaration order.
fn floats(c: &mut Config) -> Vec<&mut f32> {
    let mut v: Vec<&mut f32> = vec![
        &mut c.l_xyz,
        &mut c.l_w,
        &mut c.gamma,
        &mut c.kappa,
        &mut c.eta,
        &mut c.l_dead,
        &mut c.lambda,
        &mut c.l_dead_init,
        &mut c.init_var_pos,
        &mut c.init_var_rot,
    ];
    v.extend(c.x_targ.iter_mut());
    v.extend(c.k_vs.iter_mut());
    v.extend(c.k_pb.iter_mut());
    v.extend(c.k_couple.iter_mut());
    v.extend(c.d_couple.iter_mut());
    v.push(&mut c.alpha);
    v.extend(c.input_to_remote.iter_mut());
    v.extend(c.remote_tool.iter_mut());
    v.extend(c.input_tool.iter_mut());
    v.extend([
        &mut c.guide_k,
        &mut c.guide_b,
        &mut c.guide_j_min,
        &mut c.guide_fade,
        &mut c.max_vf_force,
        &mut c.max_vf_moment,
        &mut c.max_ee_force,
        &mut c.max_ee_moment,
    ]);
    v.extend(c.max_torque.iter_mut());
    v.extend([
        &mut c.max_torque_rate,
        &mut c.safe_damping,
        &mut c.expert_max_age,
        &mut c.expert_fade_tau,
        &mut c.recover_ramp,
        &mut c.period,
        &mut c.vf_slew_force,
        &mut c.vf_slew_moment,
        &mut c.tank_capacity,
        &mut c.tank_low,
        &mut c.stall_bound,
    ]);
    v
}

fn wild() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => -10.0f32..10.0,
        2 => (-12i32..12, -1.0f32..1.0).prop_map(|(e, m)| m * 10f32.powi(e)),
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(-f32::INFINITY),
        1 => Just(1e30f32),
        1 => Just(0.0f32),
    ]
}

/// A configuration: the vision default with some fields replaced by arbitrary values.
fn config() -> impl Strategy<Value = Config> {
    (
        prop_oneof![
            3 => Just(vec![]),
            2 => prop::collection::vec((0usize..90, wild()), 1..4),
        ],
        any::<[bool; 5]>(),
        prop_oneof![4 => Just(10u32), 1 => 0u32..40, 1 => Just(u32::MAX)],
        // Scale a default gain or limit by 0.5…4: often just beyond the envelope.
        prop::collection::vec((0usize..90, 0.5f32..4.0), 0..3),
    )
        .prop_map(|(set, b, timeout, scale)| {
            let mut c = common::vision_cfg();
            c.enable.vision = b[0] || !b[1];
            c.enable.trajectory = false;
            c.enable.guides = b[1];
            c.reflect_vf = b[2];
            c.comanipulation = b[3];
            c.free_insertion_axis = b[4];
            c.joint_timeout_ticks = timeout;
            let mut f = floats(&mut c);
            let n = f.len();
            for (i, v) in set {
                *f[i % n] = v;
            }
            for (i, k) in scale {
                *f[i % n] *= k;
            }
            c
        })
}

fn joint_value(nominal: f32) -> impl Strategy<Value = f32> {
    prop_oneof![
        8 => (-0.05f32..0.05).prop_map(move |d| nominal + d),
        1 => -4.0f32..4.0,
        1 => wild(),
    ]
}

#[derive(Debug, Clone)]
struct State {
    q: [f32; 7],
    dq: [f32; 7],
    flags: u8,
}

fn state() -> impl Strategy<Value = State> {
    let q = [0, 1, 2, 3, 4, 5, 6].map(|i| joint_value(Q0[i]));
    let dq = [0; 7].map(|_| {
        prop_oneof![
            8 => -0.5f32..0.5,
            1 => -10.0f32..10.0,
            1 => wild(),
        ]
    });
    let flags = prop_oneof![
        8 => Just(joint_flags::VALID | joint_flags::ENABLED),
        2 => any::<u8>(),
    ];
    (q, dq, flags).prop_map(|(q, dq, flags)| State { q, dq, flags })
}

/// The test's own plausibility check: finite, within the LWR4's position limits + 0.1 rad,
/// velocities within 1.5× its limits.
fn plausible(s: &State) -> bool {
    let ok_q = s.q.iter().enumerate().all(|(i, &q)| {
        let lim = (lwr4::POSITION_LIMIT_DEG[i].to_radians() as f32) + 0.1;
        q.is_finite() && q.abs() <= lim
    });
    let ok_dq = s.dq.iter().enumerate().all(|(i, &v)| {
        v.is_finite() && v.abs() <= 1.5 * lwr4::VELOCITY_LIMIT_DEG_S[i].to_radians() as f32
    });
    ok_q && ok_dq
}

fn finite(s: &State) -> bool {
    s.q.iter().chain(s.dq.iter()).all(|x| x.is_finite())
}

fn faulty(s: &State) -> bool {
    s.flags & joint_flags::VALID == 0 || s.flags & joint_flags::FAULT != 0
}

fn norm3(w: &[f32], off: usize) -> f32 {
    (w[off] * w[off] + w[off + 1] * w[off + 1] + w[off + 2] * w[off + 2]).sqrt()
}

fn check(cfg: &Config, ticks: &[(State, State, bool)]) -> Result<(), TestCaseError> {
    let mut r = Rig::new();
    let mut raw = vec![0u8; 1024];
    let n = postcard::to_slice(cfg, &mut raw).unwrap().len();
    let answer = r.upload(TableKind::Config, 1, &raw[..n]);
    prop_assert!(matches!(
        answer,
        Some(Message::TableAck(_)) | Some(Message::TableNack(_))
    ));
    let accepted = matches!(answer, Some(Message::TableAck(_)));
    if accepted {
        // Accepted means inside the envelope.
        prop_assert!(env::check(cfg).is_ok());
    }
    let comanipulation = accepted && cfg.comanipulation;
    let mut prev = [[0.0f32; 7]; 2];
    let mut lost_run = 0u32;
    for (remote, input, camera) in ticks {
        if *camera {
            let mut m = x0();
            m.position.x += 0.02;
            r.camera_frame(1, m.to_array());
        }
        let k = r.k;
        r.got.clear();
        r.deliver(&Message::Sync(Sync {
            tick: k,
            time_us: r.now(),
        }));
        for (arm, s) in [(Arm::Remote, remote), (Arm::Input, input)] {
            // Through the wire as raw bytes: a non-finite value is the decoder's to reject.
            r.deliver_state_raw(arm, k, s.q, s.dq, s.flags);
        }
        let o = r.tick_only();
        let dt = 1e-3f32;
        for (a, tau) in [o.tau_remote, o.tau_input].iter().enumerate() {
            for j in 0..7 {
                prop_assert!(tau[j].is_finite());
                prop_assert!(tau[j].abs() <= env::MAX_TORQUE[j] * (1.0 + 1e-6), "{tau:?}");
                let step = (tau[j] - prev[a][j]).abs();
                prop_assert!(
                    step <= env::MAX_TORQUE_RATE * dt * (1.0 + 1e-4),
                    "torque step {step} N·m"
                );
            }
            prev[a] = *tau;
        }
        let t = &o.telemetry;
        for w in [&t.w_vf, &t.w_remote, &t.w_input] {
            prop_assert!(w.iter().all(|x| x.is_finite()));
        }
        prop_assert!(norm3(&t.w_vf, 0) <= env::MAX_VF_FORCE * 1.0001);
        prop_assert!(norm3(&t.w_vf, 3) <= env::MAX_VF_MOMENT * 1.0001);
        for w in [&t.w_remote, &t.w_input] {
            prop_assert!(norm3(w, 0) <= env::MAX_EE_FORCE * 1.0001);
            prop_assert!(norm3(w, 3) <= env::MAX_EE_MOMENT * 1.0001);
        }
        // The torque commands on the wire carry the same (quantised) torques.
        for m in &r.got {
            if let Message::TorqueCommand(c) = m {
                let tau = if c.arm == Arm::Remote {
                    o.tau_remote
                } else {
                    o.tau_input
                };
                for j in 0..7 {
                    prop_assert!((c.tau[j] - tau[j]).abs() <= 0.0051);
                }
            }
        }
        let watched: &[&State] = if comanipulation {
            &[remote]
        } else {
            &[remote, input]
        };
        // A state the decoder rejects (not finite) is a lost frame: the watchdog's ceiling
        // bounds how long the arm runs on the held state. Any other bad state: this tick.
        let lost = watched.iter().any(|s| !finite(s));
        lost_run = if lost { lost_run + 1 } else { 0 };
        if watched
            .iter()
            .any(|s| finite(s) && (faulty(s) || !plausible(s)))
            || lost_run >= env::MAX_JOINT_TIMEOUT_TICKS
        {
            prop_assert_eq!(o.status.mode, Mode::Safe, "fault not acted on");
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(), ..ProptestConfig::default() })]

    #[test]
    fn the_envelope_holds_for_any_configuration_and_joint_state(
        cfg in config(),
        ticks in prop::collection::vec((state(), state(), prop::bool::weighted(0.1)), 1..40),
    ) {
        check(&cfg, &ticks)?;
    }
}

/// The strategy is not vacuous: some configurations are accepted, some nacked.
#[test]
fn the_configuration_strategy_reaches_both_answers() {
    use proptest::strategy::ValueTree;
    use proptest::test_runner::TestRunner;
    let mut runner = TestRunner::deterministic();
    let (mut ok, mut bad) = (0, 0);
    for _ in 0..400 {
        let c = config().new_tree(&mut runner).unwrap().current();
        if c.validate().is_ok() && env::check(&c).is_ok() {
            ok += 1;
        } else {
            bad += 1;
        }
    }
    println!("accepted {ok}, refused {bad} of 400");
    assert!(ok > 40 && bad > 40, "accepted {ok}, refused {bad}");
}
