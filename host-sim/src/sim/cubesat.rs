//! Seed 000's CubeSat insertion as a [`Scenario`] of the trial engine: the remote arm with the
//! backplane contact, the input device with the simulated operator's hand, the camera with
//! Alg. 1 sending vision experts, and the trial's report.
//!
//! 1. Initial configurations by IK ([`super::ik`]): the remote TCP at the scenario's start pose
//!    (with a seeded yaw offset of the grip), the input handle at the registered same pose, so
//!    the coupling of eq. (1) starts at rest.
//! 2. Uploads: the controller [`Config`] (the Table I condition in `enable`, `x_targ` of the
//!    scenario) and, for `multimodal`, the trajectory table.
//! 3. Every tick: a camera frame every 1/`camera_hz` s, then the engine's lockstep exchange;
//!    the drives apply the torques while the physics integrates one period.
//! 4. The trial ends at full insertion or at `--max-time` (failure `timeout`).

use anyhow::Context;
use nalgebra::{Matrix6, UnitQuaternion, Vector3, Vector6};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use shared::Pose;
use shared::config::Config;
use shared::kinematics::ArmModel;
use shared::wire::NodeRole;
use shared::wire::cov::{pack6, unpack6};
use shared::wire::messages::{Message, TableKind, VisionExpert, VisionFrameEnd};
use shared::wire::table::{self, TrajectorySample};
use shared_host::harness::encode_config;

use super::arm_node::{ArmNode, remote_tool};
use super::contact::{Backplane, ContactState, InsertionOutcome};
use super::engine::{Feedback, Flow, Scenario, Tick, TrialId, run_trial, stall_bound};
use super::frames::{FirmwareFrames, compose, inverse, to_f32};
use super::ik::{self, IkOptions};
use super::link::Link;
use super::operator::{Observation, Operator};
use super::options::{Fixtures, Mode, RunOptions};
use super::plots::Sample;
use super::report::{FixturesEnabled, JamRecord, TrialReport};
use super::sources::{Expert, VisionSource};
use super::streams::{self, Stream};
use crate::scenario::cubesat::{self, Connector};

/// The joint configurations a trial starts from.
struct Start {
    remote_q: [f64; 7],
    input_q: [f64; 7],
}

fn start_configuration(yaw: f64, reg: &Pose<f64>, fw: &FirmwareFrames) -> anyhow::Result<Start> {
    let s = cubesat::start_pose();
    let x = Pose::new(
        s.position,
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * s.orientation,
    );
    let bad = |e| anyhow::anyhow!("tool pose: {e:?}");
    let remote = ArmModel::lwr4().with_tool(remote_tool()).map_err(bad)?;
    let opt = IkOptions::default();
    let remote_q =
        ik::solve(&remote, &x, &ik::REST, &ik::REST, &opt).context("IK of the remote arm")?;
    // The input device where the firmware's coupling error is zero:
    // reg · x_input,fw = x_remote,fw (eq. (1) at rest).
    let x_fw = fw.to_fw(&x);
    let target = compose(&inverse(reg), &x_fw);
    let input_fw = ArmModel::lwr4().with_tool(fw.input_tool).map_err(bad)?;
    let input_q = ik::solve(&input_fw, &target, &ik::REST, &ik::REST, &opt)
        .context("IK of the input device")?;
    Ok(Start { remote_q, input_q })
}

/// The host-side estimate of the trajectory fixture's share of the fused wrench (eq. (16),
/// `Σ̂ Σ_PB⁻¹ w_PB`) at `x`: the nearest table sample stands in for the firmware's
/// interpolation and the target's expert covariance for `Σ_VS` (its gate is ≈ 1 inside the
/// dead zone). Telemetry carries only the fused wrench.
fn trajectory_share(
    cfg: &Config,
    x: &Pose<f64>,
    tab: &[TrajectorySample],
    vs: &Matrix6<f64>,
) -> Option<f64> {
    let s = tab.iter().min_by(|a, b| {
        let d = |s: &TrajectorySample| {
            (Vector3::new(
                f64::from(s.mean[0]),
                f64::from(s.mean[1]),
                f64::from(s.mean[2]),
            ) - x.position)
                .norm()
        };
        d(a).total_cmp(&d(b))
    })?;
    let mu = Pose::from_array(s.mean.map(f64::from)).ok()?;
    let cov_pb = unpack6::<f64>(&s.cov_upper);
    let l = x.log(&mu);
    let w = Vector6::from_fn(|i, _| f64::from(cfg.k_pb[i]) * l[i]);
    let p_pb = cov_pb.try_inverse()?;
    let p_vs = vs.try_inverse()?;
    let sigma = (p_pb + p_vs).try_inverse()?;
    let share = sigma * p_pb * w;
    Some(share.fixed_rows::<3>(0).norm())
}

/// The world of one CubeSat trial.
struct World<'a> {
    /// The operator's stream (`sim::streams`).
    operator_rng: ChaCha8Rng,
    /// The camera's stream.
    camera_rng: ChaCha8Rng,
    fwf: FirmwareFrames,
    cfg: &'a Config,
    target: Connector,
    operator: Operator,
    board: Backplane,
    vision: Option<&'a mut Box<dyn VisionSource>>,
    cam_every: u64,
    substeps: usize,
    table: Option<&'a [TrajectorySample]>,
    manip_z: f64,
    experts: Vec<Expert>,
    samples: Vec<Sample>,
    jams: Vec<JamRecord>,
    last_state: ContactState,
    traj_share: Option<f64>,
    manip_start: Option<f64>,
    max_contact: f64,
    outcome: Option<(InsertionOutcome, f64)>,
}

impl Scenario for World<'_> {
    fn before_sync(
        &mut self,
        tick: &Tick,
        arms: &[ArmNode],
        link: &mut Link,
    ) -> anyhow::Result<()> {
        let Some(v) = self.vision.as_mut() else {
            return Ok(());
        };
        if !(tick.k - 1).is_multiple_of(self.cam_every) {
            return Ok(());
        }
        let (x_remote, _) = arms[0].tcp();
        self.experts = v.step(&x_remote, tick.t, &mut self.camera_rng)?;
        for (seq, e) in self.experts.iter().enumerate() {
            link.send(&Message::VisionExpert(VisionExpert {
                id: e.id,
                seq: seq as u8,
                stamp_us: tick.t_us,
                mean: to_f32(self.fwf.to_fw(&e.mean).to_array()),
                cov_upper: pack6(&self.fwf.cov_to_fw(&e.mean, &e.cov)),
            }))?;
        }
        link.send(&Message::VisionFrameEnd(VisionFrameEnd {
            count: self.experts.len() as u8,
            stamp_us: tick.t_us,
        }))
    }

    fn step(&mut self, tick: &Tick, arms: &mut [ArmNode], fb: &Feedback) -> anyhow::Result<Flow> {
        let [remote, input] = arms else {
            anyhow::bail!("the CubeSat scenario has two arms");
        };
        let (t, k, period) = (tick.t, tick.k, tick.period);
        // Physics: operator on the input handle, contact on the remote TCP.
        let (x_remote, _) = remote.tcp();
        let (x_in, v_in) = input.tcp();
        let obs = Observation {
            t,
            remote: x_remote,
            handle: x_in,
            handle_twist: v_in,
            inserted: self.outcome.is_some(),
            guidance: fb.force_vf,
        };
        let w_hand = self.operator.step(&obs, period, &mut self.operator_rng);
        // One definition of the contact force for the report and the plot: `|f|` of the
        // backplane's wrench on the TCP.
        let mut contact_force = 0.0f64;
        let board = &mut self.board;
        let max_contact = &mut self.max_contact;
        remote.step(period, self.substeps, |x, v| {
            let w = board.wrench(x, v);
            contact_force = w.fixed_rows::<3>(0).norm();
            *max_contact = max_contact.max(contact_force);
            w
        });
        input.step(period, self.substeps, |_, _| w_hand);
        let (x_remote, _) = remote.tcp();

        if self.manip_start.is_none() && x_remote.position.z <= self.manip_z {
            self.manip_start = Some(t);
        }
        let state = self.board.state();
        if let ContactState::Jammed { connector, reason } = state
            && !matches!(self.last_state, ContactState::Jammed { .. })
        {
            self.jams.push(JamRecord {
                t,
                connector,
                reason,
            });
        }
        self.last_state = state;
        if let (Some(tab), false) = (self.table, self.experts.is_empty()) {
            let near = (x_remote.position - self.target.contact().position).norm() < 0.01;
            if near && k % 10 == 0 {
                let e = self.experts.iter().min_by(|a, b| {
                    (a.mean.position - x_remote.position)
                        .norm()
                        .total_cmp(&(b.mean.position - x_remote.position).norm())
                });
                if let Some(e) = e
                    && let Some(s) = trajectory_share(
                        self.cfg,
                        &self.fwf.to_fw(&x_remote),
                        tab,
                        &self.fwf.cov_to_fw(&e.mean, &e.cov),
                    )
                {
                    self.traj_share = Some(self.traj_share.map_or(s, |m: f64| m.max(s)));
                }
            }
        }
        if k % 10 == 0 {
            self.samples.push(Sample {
                t,
                p: x_remote.position.into(),
                f_vf: fb.f_vf,
                f_contact: contact_force,
                handle: input.tcp().0.position.into(),
                phase: self.operator.phase(),
            });
        }
        if let Some(o) = self.board.insertion(&x_remote) {
            self.outcome = Some((o, t));
            return Ok(Flow::Done);
        }
        Ok(Flow::Continue)
    }

    /// The perception PC, while a camera pipeline runs (the camera and its detector are a
    /// node of their own on the bus, seed 000 Fig. 2).
    fn simulated_nodes(&self) -> Vec<NodeRole> {
        if self.vision.is_some() {
            vec![NodeRole::Perception]
        } else {
            Vec::new()
        }
    }

    fn progress(&self, arms: &[ArmNode]) -> String {
        format!(
            "{:?} z={:.1} mm",
            self.operator.phase(),
            (arms[0].tcp().0.position.z - cubesat::BOARD_CENTRE[2]) * 1e3
        )
    }
}

/// What one CubeSat trial produced.
pub(crate) struct TrialOut {
    pub(crate) report: TrialReport,
    pub(crate) samples: Vec<Sample>,
    pub(crate) experts: Vec<Expert>,
    pub(crate) cfg: Config,
    pub(crate) aborted: Option<String>,
}

/// The names of the run's sources, for the report.
pub(crate) struct SourceNames {
    pub(crate) vision: Option<String>,
    pub(crate) trajectory: Option<String>,
}

/// Runs one CubeSat trial.
///
/// # Errors
/// Setup failures (IK, firmware, uploads) and the sources'.
pub(crate) fn trial(
    opts: &mut RunOptions,
    link: &mut Link,
    id: TrialId,
    table_samples: Option<&[TrajectorySample]>,
    names: &SourceNames,
) -> anyhow::Result<TrialOut> {
    let mut scene_rng = streams::rng(id.seed, Stream::Scene);
    let mut operator_rng = streams::rng(id.seed, Stream::Operator);
    let target = cubesat::connector(opts.target)
        .with_context(|| format!("no connector {} in the scenario", opts.target))?;
    let period = 1.0 / opts.rate_hz;
    let reg = Pose::identity();
    let yaw0 = scene_rng.gen_range(-opts.operator.initial_yaw..=opts.operator.initial_yaw);
    let fwf = opts.firmware_frames;
    let start = start_configuration(yaw0, &reg, &fwf)?;
    let mut arms = [
        ArmNode::remote(start.remote_q),
        ArmNode::input(start.input_q),
    ];
    let lead = if opts.fixtures == Fixtures::Multimodal {
        cubesat::connectors().into_iter().find(|c| c.damaged)
    } else {
        None
    };
    let operator = Operator::new(
        opts.operator,
        reg,
        target,
        lead,
        arms[1].tcp().0,
        &mut operator_rng,
    );

    let enable = opts.fixtures.enable();
    let cfg = Config {
        enable,
        x_targ: to_f32(fwf.to_fw(&cubesat::x_targ()).to_array()),
        input_to_remote: to_f32(reg.to_array()),
        remote_tool: to_f32(fwf.remote_tool.to_array()),
        input_tool: to_f32(fwf.input_tool.to_array()),
        period: period as f32,
        stall_bound: stall_bound(opts.rate_hz),
        l_xyz: opts.gate_length as f32,
        ..Config::default()
    };
    let mut uploads = vec![(
        TableKind::Config,
        encode_config(&cfg).map_err(|e| anyhow::anyhow!("encoding config: {e}"))?,
    )];
    let table_used: Option<Vec<TrajectorySample>> = match (enable.trajectory, table_samples) {
        (true, Some(t)) => {
            let t: Vec<TrajectorySample> = t.iter().map(|s| fwf.sample_to_fw(s)).collect();
            let mut buf = vec![0u8; table::TRAJECTORY_TABLE_MAX_LEN + 16];
            let n = table::encode_table(&t, &mut buf)
                .map_err(|e| anyhow::anyhow!("encoding table: {e}"))?;
            buf.truncate(n);
            uploads.push((TableKind::Trajectory, buf));
            Some(t)
        }
        _ => None,
    };

    let mut vision = opts.vision_source.take();
    let mut world = World {
        operator_rng,
        camera_rng: streams::rng(id.seed, Stream::Perception),
        fwf,
        cfg: &cfg,
        target,
        operator,
        board: Backplane::default(),
        vision: vision.as_mut(),
        cam_every: (opts.rate_hz / opts.camera_hz).round().max(1.0) as u64,
        substeps: opts.substeps,
        table: table_used.as_deref(),
        manip_z: cubesat::BOARD_CENTRE[2] + cubesat::MANIPULATION_START_HEIGHT,
        experts: Vec::new(),
        samples: Vec::new(),
        jams: Vec::new(),
        last_state: ContactState::Free,
        traj_share: None,
        manip_start: None,
        max_contact: 0.0,
        outcome: None,
    };
    let ran = run_trial(opts, link, id, &uploads, &mut arms, &mut world);
    let World {
        operator,
        samples,
        experts,
        jams,
        traj_share,
        manip_start,
        max_contact,
        outcome,
        ..
    } = world;
    opts.vision_source = vision;
    let ran = ran?;

    let aborted = ran.aborted;
    let (inserted, inserted_connector, within, pos_mm, ang_deg, yaw_deg, tilt_deg, manip) =
        match &outcome {
            Some((o, t_end)) => (
                true,
                Some(o.connector.to_string()),
                Some(o.within_tolerance),
                Some(o.entry.lateral_norm * 1e3),
                Some(o.entry.angle_error().to_degrees()),
                Some(o.entry.yaw.abs().to_degrees()),
                Some(o.entry.tilt.to_degrees()),
                manip_start.map(|s| t_end - s),
            ),
            None => (false, None, None, None, None, None, None, None),
        };
    let success =
        matches!(&outcome, Some((o, _)) if o.connector == target.name && o.within_tolerance);
    let failure = if aborted.is_none() {
        match &outcome {
            Some((o, _)) if o.connector != target.name => {
                Some(format!("wrong connector: inserted into {}", o.connector))
            }
            Some((o, _)) if !o.within_tolerance => Some(format!(
                "out of tolerance: {:.2} mm, {:.2}°",
                o.entry.lateral_norm * 1e3,
                o.entry.angle_error().to_degrees()
            )),
            Some(_) => None,
            None => Some(match jams.last() {
                Some(j) => {
                    format!("timeout: last jam at {} ({:?})", j.connector, j.reason).to_lowercase()
                }
                None => "timeout: never touched a connector".into(),
            }),
        }
    } else {
        aborted.clone().map(|a| format!("aborted: {a}"))
    };
    let report = TrialReport {
        scenario: "cubesat".into(),
        seed: id.seed,
        bus: opts.bus.to_string(),
        mode: if opts.mode == Mode::Lockstep { "lockstep" } else { "realtime" }.into(),
        fixtures: opts.fixtures.name().into(),
        fixtures_enabled: FixturesEnabled {
            vision: enable.vision,
            trajectory: enable.trajectory,
        },
        vision_source: names.vision.clone(),
        trajectory_source: table_used.as_ref().and(names.trajectory.clone()),
        target_connector: target.name.to_string(),
        inserted,
        inserted_connector,
        success,
        within_tolerance: within,
        failure,
        position_error_mm: pos_mm,
        angle_error_deg: ang_deg,
        yaw_error_deg: yaw_deg,
        tilt_error_deg: tilt_deg,
        manipulation_time_s: manip,
        final_position_error_mm: outcome.as_ref().map(|(o, _)| o.alignment.lateral_norm * 1e3),
        final_angle_error_deg: outcome.as_ref().map(|(o, _)| o.alignment.angle_error().to_degrees()),
        max_vf_force_n: ran.feedback.max_vf,
        trajectory_force_near_target_n: traj_share,
        trajectory_force_source: "host estimate of eq. (16): Σ̂ Σ_PB⁻¹ w_PB with the nearest table sample and the nearest expert's covariance, within 1 cm of the target (telemetry carries only the fused wrench)".into(),
        max_contact_force_n: max_contact,
        attempts: operator.attempts(),
        jams,
        operator_events: operator.events().to_vec(),
        link: ran.link,
    };
    Ok(TrialOut {
        report,
        samples,
        experts,
        cfg,
        aborted,
    })
}
