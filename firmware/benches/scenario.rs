//! A representative tick workload shared by the criterion benchmark and the callgrind counter:
//! `n` connector experts scattered around the remote end effector, a 64-sample trajectory
//! table, both arms moving, all fixtures on (the most expensive configuration); optionally
//! `m` guides of seed 001 ([`add_guides`]) of 64 samples each, all within reach of the hand
//! so every one is evaluated and weighted every tick.

use firmware::trajectory::{MAX_TABLE, TrajectoryTable};
use firmware::{Config, Controller, Inputs, JointState, VisionInput};
use nalgebra::{Matrix6, UnitQuaternion, Vector3, Vector6};
use shared::Pose;
use shared::kinematics::ArmModel;
use shared::wire::cov::pack6;

/// Joint configuration of the remote arm at tick `k` (a slow sinusoidal sweep).
pub fn joints(k: u32) -> JointState {
    let t = k as f32 * 1e-3;
    let s = |f: f32, a: f32| a * libm::sinf(f * t);
    JointState {
        q: [
            s(0.5, 0.3),
            0.6 + s(0.7, 0.1),
            s(0.3, 0.2),
            -1.2 + s(0.4, 0.1),
            s(0.9, 0.3),
            1.0 + s(0.6, 0.2),
            s(0.8, 0.5),
        ],
        dq: [0.15, 0.07, 0.06, 0.04, 0.27, 0.12, 0.4],
    }
}

/// A controller with `n` experts around the end effector and a full trajectory table.
pub fn setup(n: usize) -> (Controller, Vec<VisionInput>) {
    let model = ArmModel::<f32>::lwr4();
    let x_ee = model.fk(&joints(0).q);
    // Experts never go stale here, so every tick pays for all `n` of them.
    let cfg = Config {
        x_targ: x_ee.to_array(),
        expert_max_age: 1e9,
        ..Config::default()
    };
    let mut c = Controller::new(cfg, model, model).unwrap();
    let cov = Matrix6::from_diagonal(&Vector6::new(1e-6, 1e-6, 4e-6, 1e-4, 1e-4, 4e-4));
    let samples = (0..MAX_TABLE).map(|d| {
        let u = d as f32 / (MAX_TABLE - 1) as f32;
        let p = Pose::new(
            x_ee.position + Vector3::new(0.05 * u, -0.02 * u, 0.1 * (1.0 - u)),
            x_ee.orientation,
        );
        (u, p.to_array(), cov * 100.0)
    });
    c.set_table(TrajectoryTable::from_samples(1, samples).unwrap());
    let vision = (0..n)
        .map(|m| {
            let a = m as f32 * 2.399; // golden-angle spiral
            let r = 0.004 * (m as f32 + 1.0).sqrt();
            let rot = UnitQuaternion::from_axis_angle(
                &Vector3::z_axis(),
                if m % 3 == 0 {
                    core::f32::consts::PI
                } else {
                    0.0
                },
            );
            let p = Pose::new(
                x_ee.position + Vector3::new(r * libm::cosf(a), r * libm::sinf(a), -0.01),
                rot * x_ee.orientation,
            );
            VisionInput::Upsert {
                id: m as u16,
                mean: p.to_array(),
                cov_upper: pack6(&cov),
            }
        })
        .collect();
    (c, vision)
}

/// Installs `m` (≤ 8) guides of 64 samples each, curved rails through the end effector in
/// different directions, and switches the guide fixture on (soft weighting, the default).
pub fn add_guides(c: &mut Controller, m: usize) {
    use shared::wire::table::GuideSample;
    let x = ArmModel::<f32>::lwr4().fk(&joints(0).q).position;
    let mut cfg = *c.config();
    cfg.enable.guides = true;
    c.set_config(cfg).unwrap();
    for g in 0..m {
        let a = g as f32 * 0.785;
        let dir = Vector3::new(libm::cosf(a), libm::sinf(a), 0.3);
        let bend = Vector3::new(0.0, 0.0, 0.02 * (g as f32 - 3.5));
        let samples: Vec<GuideSample> = (0..64)
            .map(|d| {
                let s = d as f32 / 63.0;
                let u = s - 0.5;
                // x(s) = x_ee + 0.2 u dir + 4 u² bend, and its derivative.
                let p = x + dir * (0.2 * u) + bend * (4.0 * u * u);
                let dp = dir * 0.2 + bend * (8.0 * u);
                GuideSample {
                    s,
                    mean: [p.x, p.y, p.z],
                    dmean: [dp.x, dp.y, dp.z],
                    cov_upper: [4e-4, 0.0, 0.0, 4e-4, 0.0, 4e-4],
                }
            })
            .collect();
        let t = firmware::guides::GuideTable::from_samples(1, &samples).unwrap();
        c.set_guide(g, t).unwrap();
    }
}

/// Runs `ticks` ticks; vision updates arrive with the first tick.
pub fn run(
    c: &mut Controller,
    vision: &[VisionInput],
    first: u32,
    ticks: u32,
    mut each: impl FnMut(&mut Controller, u64, &Inputs<'_>),
) {
    for k in first..first + ticks {
        let js = joints(k);
        let v: &[VisionInput] = if k == first { vision } else { &[] };
        each(
            c,
            k as u64 * 1000,
            &Inputs {
                remote: Some(js),
                input: Some(js),
                vision: v,
                hold: 0,
            },
        );
    }
}
