//! The tick never panics and never outputs a non-finite or over-limit value, whatever it is
//! fed: random, extreme and malformed joint states, vision updates (NaN, non-unit quaternions,
//! huge, singular and negative covariances, capacity overflow), and clock jumps.
#![allow(clippy::needless_range_loop)] // index loops read like the equations

use firmware::controller::flags;
use firmware::vision::MAX_EXPERTS;
use firmware::{Config, Controller, Inputs, JointState, VisionInput};
use nalgebra::{Matrix6, Vector6};
use proptest::prelude::*;
use shared::kinematics::ArmModel;
use shared::wire::cov::pack6;

/// Floats that include every kind of trouble.
fn wild() -> impl Strategy<Value = f32> {
    prop_oneof![
        6 => -3.0f32..3.0,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
        1 => Just(1e30f32),
        1 => Just(-1e30f32),
        1 => Just(0.0f32),
        1 => Just(1e-30f32),
    ]
}

fn joint_state() -> impl Strategy<Value = Option<JointState>> {
    prop_oneof![
        1 => Just(None),
        4 => (prop::array::uniform7(-2.5f32..2.5), prop::array::uniform7(-3.0f32..3.0))
            .prop_map(|(q, dq)| Some(JointState { q, dq })),
        1 => (prop::array::uniform7(wild()), prop::array::uniform7(wild()))
            .prop_map(|(q, dq)| Some(JointState { q, dq })),
    ]
}

fn vision_input() -> impl Strategy<Value = VisionInput> {
    let good_mean = (
        prop::array::uniform3(-0.3f32..0.3),
        prop::array::uniform4(-1.0f32..1.0),
    )
        .prop_map(|(p, q)| {
            let n = (q.iter().map(|x| x * x).sum::<f32>()).sqrt().max(1e-3);
            [
                0.5 + p[0],
                p[1],
                0.2 + p[2],
                q[0] / n,
                q[1] / n,
                q[2] / n,
                q[3] / n,
            ]
        });
    let good_cov = prop::array::uniform6(1e-9f32..1e-1)
        .prop_map(|d| pack6(&Matrix6::from_diagonal(&Vector6::from(d))));
    let any_cov = prop::collection::vec(wild(), 21).prop_map(|v| {
        let mut u = [0.0f32; 21];
        u.copy_from_slice(&v);
        u
    });
    prop_oneof![
        6 => (0u16..40, good_mean.clone(), good_cov.clone())
            .prop_map(|(id, mean, cov_upper)| VisionInput::Upsert { id, mean, cov_upper }),
        2 => (0u16..40, prop::array::uniform7(wild()), any_cov)
            .prop_map(|(id, mean, cov_upper)| VisionInput::Upsert { id, mean, cov_upper }),
        1 => (0u16..40).prop_map(|id| VisionInput::Remove { id }),
        1 => Just(VisionInput::Clear),
    ]
}

#[derive(Debug, Clone)]
struct Tick {
    dt_us: i64,
    remote: Option<JointState>,
    input: Option<JointState>,
    vision: Vec<VisionInput>,
}

fn tick() -> impl Strategy<Value = Tick> {
    (
        prop_oneof![8 => Just(1000i64), 1 => -5_000_000i64..5_000_000, 1 => 0i64..3000],
        joint_state(),
        joint_state(),
        prop::collection::vec(vision_input(), 0..6),
    )
        .prop_map(|(dt_us, remote, input, vision)| Tick {
            dt_us,
            remote,
            input,
            vision,
        })
}

fn check(cfg: &Config, model: &ArmModel<f32>, ticks: &[Tick]) -> Result<(), TestCaseError> {
    let mut c = Controller::new(*cfg, *model, *model).unwrap();
    let limit: Vec<f32> = (0..7)
        .map(|i| cfg.max_torque[i].min(model.limits().torque_max[i]))
        .collect();
    let mut now: u64 = 10_000_000;
    let mut prev = [[0.0f32; 7]; 2];
    for t in ticks {
        now = now.saturating_add_signed(t.dt_us);
        let out = c.step(
            now,
            &Inputs {
                remote: t.remote,
                input: t.input,
                vision: &t.vision,
                hold: 0,
            },
        );
        let max_step = cfg.max_torque_rate * 4.0 * cfg.period * (1.0 + 1e-5);
        for (k, tau) in [out.tau_remote, out.tau_input].iter().enumerate() {
            for j in 0..7 {
                prop_assert!(tau[j].is_finite(), "non-finite torque {tau:?}");
                prop_assert!(
                    tau[j].abs() <= limit[j] * (1.0 + 1e-6),
                    "over limit {tau:?}"
                );
                prop_assert!(
                    (tau[j] - prev[k][j]).abs() <= max_step,
                    "jump {:?} -> {tau:?}",
                    prev[k]
                );
            }
            prev[k] = *tau;
        }
        let tel = &out.telemetry;
        for w in [&tel.w_vf, &tel.w_remote, &tel.w_input] {
            prop_assert!(w.iter().all(|x| x.is_finite()));
        }
        let f = (tel.w_vf[0].powi(2) + tel.w_vf[1].powi(2) + tel.w_vf[2].powi(2)).sqrt();
        let m = (tel.w_vf[3].powi(2) + tel.w_vf[4].powi(2) + tel.w_vf[5].powi(2)).sqrt();
        prop_assert!(f <= cfg.max_vf_force * 1.0001 && m <= cfg.max_vf_moment * 1.0001);
        prop_assert!(c.experts().len() <= MAX_EXPERTS);
        prop_assert!((0.0..=1.0).contains(&out.status.ramp));
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn step_is_total_and_bounded(ticks in prop::collection::vec(tick(), 1..120)) {
        let model = ArmModel::<f32>::lwr4();
        check(&Config::default(), &model, &ticks)?;
    }

    #[test]
    fn step_is_bounded_with_aggressive_gains(ticks in prop::collection::vec(tick(), 1..60)) {
        let model = ArmModel::<f32>::lwr4();
        // The most a configuration from the bus may ask for: every gain and limit at its
        // compiled ceiling.
        use firmware::envelope as env;
        let (lin, rot) = (env::MAX_STIFFNESS_LIN, env::MAX_STIFFNESS_ROT);
        let k = [lin, lin, lin, rot, rot, rot];
        let cfg = Config {
            k_vs: k,
            k_pb: k,
            k_couple: k,
            d_couple: [
                env::MAX_DAMPING_LIN,
                env::MAX_DAMPING_LIN,
                env::MAX_DAMPING_LIN,
                env::MAX_DAMPING_ROT,
                env::MAX_DAMPING_ROT,
                env::MAX_DAMPING_ROT,
            ],
            alpha: env::MAX_ALPHA,
            reflect_vf: true,
            recover_ramp: env::MIN_RECOVER_RAMP,
            max_vf_force: env::MAX_VF_FORCE,
            max_vf_moment: env::MAX_VF_MOMENT,
            max_ee_force: env::MAX_EE_FORCE,
            max_ee_moment: env::MAX_EE_MOMENT,
            max_torque: env::MAX_TORQUE,
            max_torque_rate: env::MAX_TORQUE_RATE,
            vf_slew_force: env::MAX_VF_SLEW_FORCE,
            vf_slew_moment: env::MAX_VF_SLEW_MOMENT,
            tank_capacity: env::MAX_TANK,
            ..Config::default()
        };
        check(&cfg, &model, &ticks)?;
    }
}

/// More experts than capacity: extras are rejected and counted, the tick goes on.
#[test]
fn capacity_overflow_is_counted() {
    let model = ArmModel::<f32>::lwr4();
    let mut c = Controller::new(Config::default(), model, model).unwrap();
    let u = pack6(&Matrix6::from_diagonal(&Vector6::new(
        1e-6, 1e-6, 1e-6, 1e-4, 1e-4, 1e-4,
    )));
    let v: Vec<VisionInput> = (0..40u16)
        .map(|id| VisionInput::Upsert {
            id,
            mean: [0.5, 0.0, 0.2, 0.0, 1.0, 0.0, 0.0],
            cov_upper: u,
        })
        .collect();
    let js = JointState {
        q: [0.0, 0.5, 0.0, -1.0, 0.0, 1.0, 0.0],
        dq: [0.0; 7],
    };
    let out = c.step(
        0,
        &Inputs {
            remote: Some(js),
            input: Some(js),
            vision: &v,
            hold: 0,
        },
    );
    assert_eq!(c.experts().len(), MAX_EXPERTS);
    assert_eq!(c.counters().experts_full, 40 - MAX_EXPERTS as u32);
    assert!(out.status.flags & flags::EXPERT_REJECTED != 0);
}

/// A singular covariance is rejected as invalid and counted; the previous estimate stays.
#[test]
fn singular_covariance_is_rejected() {
    let model = ArmModel::<f32>::lwr4();
    let mut c = Controller::new(Config::default(), model, model).unwrap();
    let v = [VisionInput::Upsert {
        id: 1,
        mean: [0.5, 0.0, 0.2, 0.0, 1.0, 0.0, 0.0],
        cov_upper: [0.0; 21],
    }];
    let out = c.step(
        0,
        &Inputs {
            remote: None,
            input: None,
            vision: &v,
            hold: 0,
        },
    );
    assert_eq!(c.experts().len(), 0);
    assert_eq!(c.counters().experts_invalid, 1);
    assert!(out.status.flags & flags::EXPERT_REJECTED != 0);
}
