//! Hand-derived cases for each equation of the controller (issue 3 acceptance).
#![allow(clippy::needless_range_loop)] // index loops read like the equations

use firmware::config::Config;
use firmware::envelope::Envelope;
use firmware::vision::{self, ExpertSet};
use firmware::{Controller, FixtureEnable, Inputs, JointState, VisionInput};
use nalgebra::{Matrix6, UnitQuaternion, Vector3, Vector6};
use shared::Pose;
use shared::kinematics::ArmModel;
use shared::wire::cov::pack6;

/// The inputs of a tick with these joint states and no vision update.
fn arms(remote: Option<JointState>, input: Option<JointState>) -> Inputs<'static> {
    Inputs {
        remote,
        input,
        vision: &[],
        hold: 0,
    }
}

/// Gripper pointing down: 180° about x.
fn down() -> UnitQuaternion<f32> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), core::f32::consts::PI)
}

fn pose(x: f32, y: f32, z: f32, q: UnitQuaternion<f32>) -> Pose<f32> {
    Pose::new(Vector3::new(x, y, z), q)
}

fn diag(p: f32, r: f32) -> Matrix6<f32> {
    Matrix6::from_diagonal(&Vector6::new(p, p, p, r, r, r))
}

fn set(experts: &[(u16, Pose<f32>, Matrix6<f32>)]) -> ExpertSet {
    let mut s = ExpertSet::new();
    for (id, p, c) in experts {
        s.upsert(*id, 0, &p.to_array(), &pack6(c)).unwrap();
    }
    s
}

/// A config whose initialisation expert is silent (end effector inside its dead zone).
fn cfg_near(x_targ: &Pose<f32>) -> Config {
    Config {
        x_targ: x_targ.to_array(),
        ..Config::default()
    }
}

#[test]
fn single_expert_reproduces_its_gaussian() {
    let mu = pose(0.5, 0.1, 0.2, down());
    let c = Matrix6::from_fn(|i, j| if i == j { 1e-6 } else { 1e-8 });
    let experts = set(&[(7, mu, c)]);
    let x_ee = pose(
        0.52,
        0.09,
        0.25,
        down() * UnitQuaternion::from_euler_angles(0.0, 0.0, 0.1),
    );
    let cfg = cfg_near(&mu);
    let m = vision::moe(&x_ee, &experts, &mu, 0, &cfg).unwrap();
    assert!(m.gaussian.mean().log(&mu).norm() < 1e-6);
    assert!((m.gaussian.cov() - c).norm() < 1e-9);
    assert_eq!(m.weights.as_slice(), &[1.0, 0.0]);
}

#[test]
fn two_symmetric_experts_give_midpoint_and_elongated_covariance() {
    // Fig. 6(b): end effector halfway between two connectors 4 cm apart along x.
    let (a, b) = (pose(0.48, 0.0, 0.2, down()), pose(0.52, 0.0, 0.2, down()));
    let c = diag(1e-6, 1e-4);
    let experts = set(&[(1, a, c), (2, b, c)]);
    let x_ee = pose(0.5, 0.0, 0.25, down());
    let cfg = cfg_near(&x_ee);
    let m = vision::moe(&x_ee, &experts, &x_ee, 0, &cfg).unwrap();
    let g = m.gaussian;
    assert!((g.mean().position - Vector3::new(0.5, 0.0, 0.2)).norm() < 1e-6);
    assert!((m.weights[0] - 0.5).abs() < 1e-6 && (m.weights[1] - 0.5).abs() < 1e-6);
    // Σ_xx = 1e-6 + (0.02)² from the outer-product term of eq. (10); y and z unchanged.
    assert!(
        (g.cov()[(0, 0)] - (1e-6 + 4e-4)).abs() < 1e-8,
        "{}",
        g.cov()[(0, 0)]
    );
    assert!((g.cov()[(1, 1)] - 1e-6).abs() < 1e-9);
    // …so the stiffness along x drops to zero (precision ≈ 2.5e3 < κ) while y keeps
    // η(1e6 − κ) = 0.997 of the full stiffness (eq. (11)).
    let k = vision::stiffness(&g.precision(), &cfg);
    assert_eq!(k[(0, 0)], 0.0);
    assert!(
        (k[(1, 1)] / cfg.k_vs[1] - 0.997).abs() < 1e-3,
        "{}",
        k[(1, 1)]
    );
}

#[test]
fn rotated_connector_is_not_chosen_for_proximity_alone() {
    // Fig. 6(d): D is closest but rotated by 180° about z; C, 1 cm further, matches the
    // end-effector orientation, and wins the gate.
    let rz = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), core::f32::consts::PI);
    let c_pose = pose(0.5, 0.02, 0.2, down());
    let d_pose = pose(0.5, -0.01, 0.2, rz * down());
    let cov = diag(1e-6, 1e-4);
    let experts = set(&[(3, c_pose, cov), (4, d_pose, cov)]);
    let x_ee = pose(0.5, 0.0, 0.22, down());
    let cfg = cfg_near(&x_ee);
    let m = vision::moe(&x_ee, &experts, &x_ee, 0, &cfg).unwrap();
    assert!(m.weights[0] > 0.999, "C gate {}", m.weights[0]);
    assert!(m.gaussian.mean().log(&c_pose).norm() < 1e-3);
}

#[test]
fn dead_zone_flattens_the_gate_near_a_connector() {
    // eq. (17): within l_dead in x/y the gate equals the value at the connector.
    let mu = pose(0.5, 0.0, 0.2, down());
    let cfg = Config::default();
    let at = vision::gate(&pose(0.5, 0.0, 0.2, down()), &mu, &cfg);
    let inside = vision::gate(&pose(0.503, 0.003, 0.2, down()), &mu, &cfg);
    assert!((at - 1.0).abs() < 1e-6 && (inside - 1.0).abs() < 1e-6);
    // Outside: exp(−½ (d − l_dead)² / l²) along x.
    let out = vision::gate(&pose(0.535, 0.0, 0.2, down()), &mu, &cfg);
    let want = (-0.5f32 * (0.03 / 0.06) * (0.03 / 0.06)).exp();
    assert!((out - want).abs() < 1e-5, "{out} vs {want}");
}

#[test]
fn init_expert_activation_eq18() {
    let cfg = Config::default();
    let targ = pose(0.5, 0.0, 0.2, down());
    // Inside its 9 cm dead zone (x, y and z): zero.
    assert_eq!(
        vision::init_gate(&pose(0.5, 0.05, 0.27, down()), &targ, &cfg),
        0.0
    );
    // 1.09 m away: 1 − exp(−½ λ 1²).
    let g = vision::init_gate(&pose(0.5, 0.0, 1.29, down()), &targ, &cfg);
    let want = 1.0 - (-0.5f32 * 1e-2).exp();
    assert!((g - want).abs() < 1e-6, "{g} vs {want}");
    // No detections, end effector far: the MoE is the init expert at x_ee — no force.
    let x_ee = pose(0.5, 0.0, 1.29, down());
    let m = vision::moe(&x_ee, &ExpertSet::new(), &targ, 0, &cfg).unwrap();
    let (w, _) = vision::wrench(&x_ee, &m, &cfg);
    assert!(w.norm() < 1e-6);
    // No detections, inside the dead zone: nothing at all.
    assert!(vision::moe(&targ, &ExpertSet::new(), &targ, 0, &cfg).is_none());
}

#[test]
fn stiffness_clamps_at_kappa_and_one_over_eta_plus_kappa() {
    let cfg = Config {
        free_insertion_axis: false,
        ..Config::default()
    };
    let k_of = |p: f32| vision::stiffness(&(Matrix6::identity() * p), &cfg)[(0, 0)] / cfg.k_vs[0];
    assert_eq!(k_of(cfg.kappa * 0.5), 0.0);
    assert_eq!(k_of(cfg.kappa), 0.0);
    assert!((k_of(cfg.kappa + 0.5 / cfg.eta) - 0.5).abs() < 1e-6);
    assert_eq!(k_of(cfg.kappa + 1.0 / cfg.eta), 1.0);
    assert_eq!(k_of(1e12), 1.0);
    // The insertion axis (row 3) is free by default.
    let k = vision::stiffness(&(Matrix6::identity() * 1e9), &Config::default());
    assert_eq!(k.row(2).norm(), 0.0);
    assert_eq!(k[(0, 0)], Config::default().k_vs[0]);
}

/// Stale experts fade out smoothly: the vision force decays monotonically, without a jump,
/// once the expert is older than `expert_max_age`, and the expert is finally dropped.
#[test]
fn stale_expert_fades_without_jump() {
    let mu = pose(0.5, 0.0, 0.2, down());
    let x_ee = pose(0.505, 0.004, 0.21, down());
    let cfg = cfg_near(&mu);
    let mut experts = set(&[(1, mu, diag(1e-7, 1e-5))]);
    let mut last = f32::INFINITY;
    let mut max_jump = 0.0f32;
    for ms in (0..=1500).step_by(1) {
        let now = ms as u64 * 1000;
        experts.prune(now, &cfg);
        let f = vision::moe(&x_ee, &experts, &mu, now, &cfg)
            .map(|m| vision::wrench(&x_ee, &m, &cfg).0.norm())
            .unwrap_or(0.0);
        assert!(f <= last + 1e-4, "force grew at {ms} ms");
        if last.is_finite() {
            max_jump = max_jump.max(last - f);
        }
        last = f;
    }
    assert!(experts.is_empty(), "faded expert still held");
    assert_eq!(last, 0.0);
    // Full force ≈ 1500 N/m × 6.4 mm ≈ 9.6 N fades over ~100 ms: no step above 10 % per ms.
    assert!(max_jump < 1.0, "largest 1 ms drop {max_jump} N");
}

/// The PoE setup of seed 000 §VI-D: the trajectory attractor 3 cm off the connector with a
/// covariance 10⁴× that of the vision expert (vision σ = 1 mm, trajectory σ = 10 cm), end
/// effector on the connector, trajectory stiffness K_PB = 10⁴ N/m. The trajectory expert alone
/// would pull with 300 N; its share of the fused wrench is Σ̂ Σ_PB⁻¹ w_PB ≈ 10⁻⁴ · 300 N = 0.03 N.
#[test]
fn poe_suppresses_an_imprecise_trajectory_expert() {
    use shared::gaussian::{cov, product};
    let w_vs = Vector6::zeros();
    let s_vs = diag(1e-6, 1e-4);
    let s_pb = s_vs * 1e4;
    let w_pb = Vector6::new(1e4 * 0.03, 0.0, 0.0, 0.0, 0.0, 0.0);
    let (w, sigma) = product::product_6d(&[w_vs, w_pb], &[s_vs, s_pb]).unwrap();
    let share = sigma * cov::spd_inverse(&s_pb).unwrap() * w_pb;
    assert!(
        (share[0] - 0.03).abs() < 1e-4,
        "trajectory share {} N",
        share[0]
    );
    assert!((w[0] - 0.03).abs() < 1e-4);
}

/// The cross-covariance between translation and rotation does not leak into the fused
/// wrench (`controller::decouple`): a trajectory expert with only a position error and a
/// strongly correlated Σ_PB gives a fused wrench without torque, and the position share is
/// that of the diagonal blocks.
#[test]
fn poe_does_not_turn_force_into_torque() {
    use firmware::controller::decouple;
    use shared::gaussian::product;
    let s_vs = diag(1e-6, 1e-4);
    let mut s_pb = diag(1e-5, 1e-3);
    // ρ = 0.9 between x and rotation about y (a path that tilts as it moves along x).
    s_pb[(0, 4)] = 0.9 * (1e-5f32 * 1e-3).sqrt();
    s_pb[(4, 0)] = s_pb[(0, 4)];
    let w_vs = Vector6::zeros();
    let w_pb = Vector6::new(12.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let (full, _) = product::product_6d(&[w_vs, w_pb], &[s_vs, s_pb]).unwrap();
    assert!(full[4].abs() > 1e-3, "the full product does leak: {full}");
    let (w, _) = product::product_6d(&[w_vs, w_pb], &[decouple(&s_vs), decouple(&s_pb)]).unwrap();
    assert_eq!(
        &w.fixed_rows::<3>(3).into_owned(),
        &nalgebra::Vector3::zeros()
    );
    let expect = 12.0 * 1e-6 / (1e-6 + 1e-5);
    assert!((w[0] - expect).abs() < 1e-4, "{} vs {expect}", w[0]);
    // Block-diagonal covariances are left as they are.
    assert_eq!(decouple(&s_vs), s_vs);
}

fn arm_state_for(model: &ArmModel<f32>, q: [f32; 7]) -> (JointState, Pose<f32>) {
    (JointState { q, dq: [0.0; 7] }, model.fk(&q))
}

/// The whole tick: the same PoE case through `Controller::step`, with the fixture wrench and
/// the trajectory's share reported in telemetry, and τ = Jᵀw checked by virtual work.
#[test]
fn controller_fuses_vision_and_trajectory() {
    let model = ArmModel::<f32>::lwr4();
    let q = [0.1, 0.6, -0.1, -1.2, 0.05, 1.0, 0.2];
    let (js, x_ee) = arm_state_for(&model, q);
    let cfg = Config {
        x_targ: x_ee.to_array(),
        k_pb: [1e4, 1e4, 1e4, 10.0, 10.0, 10.0],
        max_vf_force: 1e3,
        recover_ramp: 0.0,
        max_torque_rate: 1e9,
        ..Config::default()
    };
    let mut c = Controller::with_envelope(cfg, model, model, Envelope::UNBOUNDED).unwrap();
    // Trajectory table: two samples 3 cm off in x, covariance 10⁴× the vision one.
    let off = |dz: f32| {
        let mut a = x_ee.to_array();
        a[0] += 0.03;
        a[2] += dz;
        a
    };
    let table = firmware::trajectory::TrajectoryTable::from_samples(
        1,
        [
            (0.0, off(0.05), diag(1e-2, 1.0)),
            (1.0, off(-0.05), diag(1e-2, 1.0)),
        ],
    )
    .unwrap();
    c.set_table(table);
    let vision_in = [VisionInput::Upsert {
        id: 9,
        mean: x_ee.to_array(),
        cov_upper: pack6(&diag(1e-6, 1e-4)),
    }];
    let inputs = Inputs {
        remote: Some(js),
        input: Some(js),
        vision: &vision_in,
        hold: 0,
    };
    // The first tick has no measured period, so its torques cannot step yet: take the second.
    let _ = c.step(0, &inputs);
    let out = c.step(1000, &inputs);
    assert_eq!(out.status.mode, firmware::Mode::Running, "{:?}", out.status);
    let t = &out.telemetry;
    assert!((t.w_pb[0] - 300.0).abs() < 0.5, "w_pb {:?}", t.w_pb);
    assert!(
        (t.w_pb_in_poe[0] - 0.03).abs() < 2e-3,
        "share {:?}",
        t.w_pb_in_poe
    );
    assert!(t.w_vf[0].abs() < 0.05, "w_vf {:?}", t.w_vf);
    // τ = Jᵀ w: the virtual work of any joint motion agrees.
    let j = model.jacobian(&q);
    let w = Vector6::from_column_slice(&t.w_remote);
    let dq = nalgebra::SVector::<f32, 7>::from_column_slice(&[0.3, -0.2, 0.1, 0.5, -0.4, 0.2, 0.1]);
    let tau = nalgebra::SVector::<f32, 7>::from_column_slice(&out.tau_remote);
    assert!((tau.dot(&dq) - w.dot(&(j * dq))).abs() < 1e-4);

    // Vision off (Table I "no fixture"): only the trajectory… and with both off, nothing.
    let mut cfg2 = cfg;
    cfg2.enable = FixtureEnable::NONE;
    c.set_config(cfg2).unwrap();
    // The fixture blends out at its slew rate (1 N per tick); it was below 0.05 N.
    let out = c.step(2000, &arms(Some(js), Some(js)));
    assert_eq!(out.telemetry.w_vf, [0.0; 6]);
}

#[test]
fn coupling_pulls_remote_towards_input_and_reflects_opposite() {
    let model = ArmModel::<f32>::lwr4();
    let q_r = [0.0, 0.5, 0.0, -1.0, 0.0, 1.0, 0.0];
    let mut q_i = q_r;
    q_i[0] = 0.01; // input rotated slightly about the base axis
    let cfg = Config {
        enable: FixtureEnable::NONE,
        recover_ramp: 0.0,
        max_torque_rate: 1e9,
        ..Config::default()
    };
    let mut c = Controller::with_envelope(cfg, model, model, Envelope::UNBOUNDED).unwrap();
    let st = |q| JointState { q, dq: [0.0; 7] };
    let out = c.step(0, &arms(Some(st(q_r)), Some(st(q_i))));
    let dx = model.fk(&q_r).log(&model.fk(&q_i));
    let w_r = Vector6::from_column_slice(&out.telemetry.w_remote);
    let w_i = Vector6::from_column_slice(&out.telemetry.w_input);
    // Remote force along Δx, input force opposite (α = 1, identity registration).
    assert!(w_r.fixed_rows::<3>(0).dot(&dx.fixed_rows::<3>(0)) > 0.0);
    assert!((w_r + w_i).norm() < 1e-4);
}

#[test]
fn safe_state_on_missing_joint_state_and_recovery() {
    let model = ArmModel::<f32>::lwr4();
    let q = [0.0, 0.5, 0.0, -1.0, 0.0, 1.0, 0.0];
    let mut q_i = q;
    q_i[1] += 0.02;
    let cfg = Config::default();
    let mut c = Controller::new(cfg, model, model).unwrap();
    let st = |q| JointState { q, dq: [0.1; 7] };
    let mut now = 0u64;
    let mut tick = |c: &mut Controller, r: Option<JointState>| {
        now += 1000;
        c.step(now, &arms(r, Some(st(q_i))))
    };
    for _ in 0..600 {
        tick(&mut c, Some(st(q)));
    }
    let running = tick(&mut c, Some(st(q)));
    assert_eq!(running.status.mode, firmware::Mode::Running);
    assert_eq!(running.status.ramp, 1.0);
    // Remote joint states stop: held for timeout−1 ticks, then safe state.
    let mut last = running.clone();
    for k in 1..=cfg.joint_timeout_ticks {
        last = tick(&mut c, None);
        let want = if k < cfg.joint_timeout_ticks {
            firmware::Mode::Running
        } else {
            firmware::Mode::Safe
        };
        assert_eq!(last.status.mode, want, "tick {k}");
    }
    assert_eq!(last.telemetry.w_vf, [0.0; 6]);
    // The torque decays at the rate limit, no jump.
    let step = cfg.max_torque_rate * cfg.period + 1e-3;
    let mut prev = last.tau_input;
    for _ in 0..50 {
        let o = tick(&mut c, None);
        for j in 0..7 {
            assert!((o.tau_input[j] - prev[j]).abs() <= step);
        }
        // Input arm still fresh: damping only, −d q̇.
        prev = o.tau_input;
    }
    for j in 0..7 {
        assert!((prev[j] + cfg.safe_damping * 0.1).abs() < 1e-4, "{prev:?}");
    }
    assert!(c.counters().safe_entries == 1);
    // Data returns: running again, wrenches ramped in.
    let o = tick(&mut c, Some(st(q)));
    assert_eq!(o.status.mode, firmware::Mode::Running);
    assert!(o.status.ramp < 0.01 && o.status.flags & firmware::controller::flags::RAMPING != 0);
}

/// §V-A: the trajectory expert interpolates between the nearest mean and its nearer time
/// neighbour at the projection of the end effector, position and orientation on the geodesic.
#[test]
fn trajectory_expert_interpolates_on_the_manifold() {
    use firmware::trajectory::{TableError, TrajectoryTable, expert};
    let rz = |a: f32| UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a) * down();
    let samples = [
        (
            0.0,
            pose(0.0, 0.0, 0.3, rz(0.0)).to_array(),
            diag(1e-4, 1e-2),
        ),
        (
            0.5,
            pose(0.1, 0.0, 0.3, rz(0.4)).to_array(),
            diag(4e-4, 1e-2),
        ),
        (
            1.0,
            pose(0.2, 0.0, 0.3, rz(0.8)).to_array(),
            diag(1e-4, 1e-2),
        ),
    ];
    let table = TrajectoryTable::from_samples(3, samples).unwrap();
    // End effector above x = 0.125: nearest is sample 1, its nearer neighbour sample 2, u = 0.25.
    let (mu, cov, t) = expert(&table, &pose(0.125, 0.02, 0.35, down())).unwrap();
    assert!((mu.position - Vector3::new(0.125, 0.0, 0.3)).norm() < 1e-6);
    assert!(mu.log(&pose(0.125, 0.0, 0.3, rz(0.5))).norm() < 1e-5);
    assert!((t - 0.625).abs() < 1e-6);
    assert!((cov[(0, 0)] - (0.75 * 4e-4 + 0.25 * 1e-4)).abs() < 1e-9);
    // Beyond the ends the expert clamps to the end sample.
    let (mu, _, t) = expert(&table, &pose(-0.3, 0.0, 0.3, down())).unwrap();
    assert!(mu.position.norm() - 0.3 < 1e-6 && t == 0.0);
    // Bad tables are rejected with the reason.
    let bad = [(0.0, [0.0; 7], diag(1e-4, 1e-2))];
    assert!(matches!(
        TrajectoryTable::from_samples(1, bad),
        Err(TableError::BadSample { index: 0, .. })
    ));
    let unordered = [samples[1], samples[0]];
    assert_eq!(
        TrajectoryTable::from_samples(1, unordered).unwrap_err(),
        TableError::TimesNotIncreasing
    );
    assert_eq!(
        TrajectoryTable::from_samples(1, []).unwrap_err(),
        TableError::Empty
    );
}

/// The configured tool is the end effector the fixtures act on: `x_ee` in telemetry is the
/// flange pose composed with `Config::remote_tool` (forward kinematics of `shared`), and an
/// invalid tool is rejected with the old configuration kept.
#[test]
fn configured_tool_is_the_end_effector() {
    let tool = [0.01f32, -0.02, 0.12, 0.0, 0.0, 0.0, 1.0];
    let cfg = Config {
        remote_tool: tool,
        ..Config::default()
    };
    let mut c = Controller::new(cfg, ArmModel::lwr4(), ArmModel::lwr4()).unwrap();
    let q = [0.1f32, 0.5, -0.2, -1.2, 0.3, 0.7, 0.2];
    let js = JointState { q, dq: [0.0; 7] };
    let out = c.step(1000, &arms(Some(js), Some(js)));
    let with_tool = ArmModel::<f32>::lwr4()
        .with_tool(Pose::from_array(tool).unwrap())
        .unwrap();
    let want = with_tool.fk(&q).to_array();
    for (a, b) in out.telemetry.x_ee.iter().zip(want.iter()) {
        assert!((a - b).abs() < 1e-5, "{:?} vs {want:?}", out.telemetry.x_ee);
    }
    // The flange is 12 cm away from that TCP.
    let flange = ArmModel::<f32>::lwr4().fk(&q).to_array();
    let d: f32 = (0..3)
        .map(|i| (flange[i] - want[i]).powi(2))
        .sum::<f32>()
        .sqrt();
    assert!((d - 0.1221).abs() < 1e-3, "{d}");
    let bad = Config {
        input_tool: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ..cfg
    };
    assert!(c.set_config(bad).is_err());
    assert_eq!(c.config().remote_tool, tool);
}
