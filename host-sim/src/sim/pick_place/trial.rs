//! One pick-and-place trial as a [`Scenario`] of the trial engine: the arm pushed by the
//! co-manipulating operator, the collision detector, the guide weights from
//! `GuideTelemetry`, and the trial's report.

use anyhow::Context;
use nalgebra::Vector3;
use rand_chacha::ChaCha8Rng;
use shared::Pose;
use shared::config::{Config, FixtureEnable, GuideWeighting};
use shared::kinematics::ArmModel;
use shared::wire::messages::{Message, TableKind, u16_to_unit};
use shared_host::harness::encode_config;
use std::path::Path;

use super::collisions::{CollisionDetector, contact_points};
use super::library::GuideUpload;
use super::report::{DiscTime, PickPlaceTrial};
use super::{DISC_ORDER, DISC_RADIUS, GRIPPER_RADIUS, PickPlaceOptions};
use crate::scenario::pick_place::PickPlaceLayout;
use crate::sim::arm_node::{ArmNode, remote_tool};
use crate::sim::comanip_operator::{ComanipOperator, Step};
use crate::sim::engine::{Feedback, Flow, Scenario, Tick, TrialId, run_trial, stall_bound};
use crate::sim::frames::{FirmwareFrames, to_f32};
use crate::sim::ik::{self, IkOptions};
use crate::sim::link::Link;
use crate::sim::streams::{self, Stream};

/// One row of the guide-weight record.
pub(super) struct WeightRow {
    t: f64,
    disc: Option<usize>,
    step: Step,
    weights: Vec<f64>,
    phases: Vec<f64>,
    f_vf: f64,
    p: [f64; 3],
}

pub(super) struct TrialOut {
    pub(super) report: PickPlaceTrial,
    pub(super) rows: Vec<WeightRow>,
    pub(super) aborted: Option<String>,
}

/// The arm's joints with the TCP at the workstation start, pointing down. IK from the rest
/// posture alone can end in a local minimum this far from the CubeSat workspace, so the target
/// moves there in steps from the CubeSat start pose (solved from rest), each step seeded by
/// the previous solution.
fn start_configuration(layout: &PickPlaceLayout) -> anyhow::Result<[f64; 7]> {
    let down = crate::scenario::cubesat::tcp_down();
    let remote = ArmModel::lwr4()
        .with_tool(remote_tool())
        .map_err(|e| anyhow::anyhow!("tool pose: {e:?}"))?;
    let opt = IkOptions::default();
    let a = crate::scenario::cubesat::start_pose().position;
    let b = Vector3::from(layout.start);
    let mut q = ik::REST;
    const STEPS: usize = 10;
    for i in 0..=STEPS {
        let p = a + (b - a) * (i as f64 / STEPS as f64);
        q = ik::solve(&remote, &Pose::new(p, down), &q, &ik::REST, &opt).with_context(|| {
            format!("IK of the remote arm towards the workstation start, step {i}")
        })?;
    }
    Ok(q)
}

/// The world of one pick-and-place trial.
struct World {
    rng: ChaCha8Rng,
    operator: ComanipOperator,
    detector: CollisionDetector,
    substeps: usize,
    n_guides: usize,
    weights: Vec<f64>,
    phases: Vec<f64>,
    weight_sum: Vec<f64>,
    weight_n: u64,
    guide_msgs: u64,
    rows: Vec<WeightRow>,
}

impl Scenario for World {
    fn on_message(&mut self, m: &Message) {
        if let Message::GuideTelemetry(g) = m {
            self.guide_msgs += 1;
            for i in 0..self.n_guides {
                self.weights[i] = f64::from(u16_to_unit(g.weights[i]));
                self.phases[i] = f64::from(u16_to_unit(g.phases[i]));
            }
        }
    }

    fn step(&mut self, tick: &Tick, arms: &mut [ArmNode], fb: &Feedback) -> anyhow::Result<Flow> {
        let [arm] = arms else {
            anyhow::bail!("the pick-and-place scenario has one arm");
        };
        let (t, k, period) = (tick.t, tick.k, tick.period);
        let (x, v) = arm.tcp();
        let w_hand = self
            .operator
            .step(t, period, &x, &v, fb.f_vf, &mut self.rng);
        arm.step(period, self.substeps, |_, _| w_hand);
        let (x, _) = arm.tcp();
        let r = if self.operator.carrying() {
            DISC_RADIUS
        } else {
            GRIPPER_RADIUS
        };
        if let Some(b) = self
            .detector
            .update(t, x.position, &contact_points(x.position, r))
        {
            self.operator.collided(t, x.position, b, &mut self.rng);
        }
        for (s, w) in self.weight_sum.iter_mut().zip(&self.weights) {
            *s += w;
        }
        self.weight_n += 1;
        if k % 20 == 0 {
            self.rows.push(WeightRow {
                t,
                disc: self.operator.disc(),
                step: self.operator.step_kind(),
                weights: self.weights.clone(),
                phases: self.phases.clone(),
                f_vf: fb.f_vf,
                p: x.position.into(),
            });
        }
        Ok(if self.operator.step_kind() == Step::Done {
            Flow::Done
        } else {
            Flow::Continue
        })
    }

    fn progress(&self, _arms: &[ArmNode]) -> String {
        format!(
            "{:?} disc {:?}",
            self.operator.step_kind(),
            self.operator.disc()
        )
    }
}

/// Runs one pick-and-place trial with `guides` (none: no guide fixture).
///
/// # Errors
/// Setup failures (IK, firmware, uploads).
pub(super) fn trial(
    opts: &PickPlaceOptions,
    link: &mut Link,
    id: TrialId,
    guides: Option<&GuideUpload>,
) -> anyhow::Result<TrialOut> {
    let ro = &opts.run;
    let mut rng = streams::rng(id.seed, Stream::Operator);
    let layout = PickPlaceLayout::default();
    let period = 1.0 / ro.rate_hz;
    let q0 = start_configuration(&layout)?;
    let mut arms = [ArmNode::remote(q0)];
    let operator = ComanipOperator::new(
        opts.operator,
        layout.clone(),
        DISC_ORDER.to_vec(),
        arms[0].tcp().0.position,
        &mut rng,
    );

    // Configuration: co-manipulation, the guides (or nothing), the simulator's TCP as the
    // firmware's end effector (the guides are paths of the TCP).
    let frames = FirmwareFrames::sim_tools();
    let enable = if guides.is_some() {
        FixtureEnable::GUIDES
    } else {
        FixtureEnable::NONE
    };
    let cfg = Config {
        enable,
        comanipulation: true,
        guide_weighting: opts.weighting,
        remote_tool: to_f32(frames.remote_tool.to_array()),
        input_tool: to_f32(frames.input_tool.to_array()),
        period: period as f32,
        stall_bound: stall_bound(ro.rate_hz),
        ..Config::default()
    };
    let mut uploads = vec![(
        TableKind::Config,
        encode_config(&cfg).map_err(|e| anyhow::anyhow!("encoding config: {e}"))?,
    )];
    let n_guides = guides.map_or(0, |g| g.tables.len());
    if let Some(g) = guides {
        for (i, bytes) in g.tables.iter().enumerate() {
            uploads.push((TableKind::Guide(i as u8), bytes.clone()));
        }
    }
    let mut world = World {
        rng,
        operator,
        detector: CollisionDetector::new(&layout.boxes),
        substeps: ro.substeps,
        n_guides,
        weights: vec![0.0; n_guides],
        phases: vec![0.0; n_guides],
        weight_sum: vec![0.0; n_guides],
        weight_n: 0,
        guide_msgs: 0,
        rows: Vec::new(),
    };
    let ran = run_trial(ro, link, id, &uploads, &mut arms, &mut world)?;
    let World {
        operator,
        detector,
        weight_sum,
        weight_n,
        guide_msgs,
        rows,
        ..
    } = world;
    let aborted = ran.aborted;

    // Figures from the task events.
    let ev = operator.events();
    let mut disc_times = Vec::new();
    for &d in &DISC_ORDER {
        let grip = ev.iter().find(|e| e.disc == d && e.step == Step::Grip);
        let rel = ev.iter().find(|e| e.disc == d && e.step == Step::Release);
        if let (Some(g), Some(r)) = (grip, rel) {
            disc_times.push(DiscTime {
                disc: d,
                box_name: layout.boxes[layout.discs[d].1].name.to_string(),
                time_s: r.t - g.t,
            });
        }
    }
    let completed = operator.step_kind() == Step::Done && aborted.is_none();
    let first_grip = ev.iter().find(|e| e.step == Step::Grip).map(|e| e.t);
    let last_release = ev
        .iter()
        .rev()
        .find(|e| e.step == Step::Release)
        .map(|e| e.t);
    let total = match (completed, first_grip, last_release) {
        (true, Some(a), Some(b)) => Some(b - a),
        _ => None,
    };
    let failure = match (&aborted, completed) {
        (Some(a), _) => Some(format!("aborted: {a}")),
        (None, false) => Some(format!(
            "timeout: {} of 6 discs placed in {:.0} s",
            disc_times.len(),
            ro.max_time_s
        )),
        (None, true) => None,
    };
    let per_box = detector.per_box();
    let report = PickPlaceTrial {
        scenario: "pick-place".into(),
        seed: id.seed,
        bus: ro.bus.to_string(),
        mode: ro.mode.as_str().into(),
        guides: opts.guides.name().into(),
        guide_weighting: match opts.weighting {
            GuideWeighting::Hard => "hard",
            GuideWeighting::Soft => "soft",
        }
        .into(),
        fixtures_enabled: enable,
        guide_names: guides.map(|g| g.names.clone()).unwrap_or_default(),
        guide_library: guides.map(|g| g.folder.display().to_string()),
        guide_decisions: guides.map(|g| g.decisions.clone()).unwrap_or_default(),
        completed,
        failure,
        total_time_s: total,
        disc_times_s: disc_times,
        collisions: detector.events.len() as u32,
        collisions_per_box: per_box,
        collision_events: detector.events.clone(),
        replans: operator.replans(),
        operator_speed: operator.speed(),
        max_guide_force_n: ran.feedback.max_vf,
        mean_guide_weight: weight_sum
            .iter()
            .map(|s| s / weight_n.max(1) as f64)
            .collect(),
        guide_telemetry_messages: guide_msgs,
        events: ev.to_vec(),
        link: ran.link,
    };
    Ok(TrialOut {
        report,
        rows,
        aborted,
    })
}

pub(super) fn write_weights(
    dir: &Path,
    rows: &[WeightRow],
    names: &[String],
) -> anyhow::Result<()> {
    let mut w =
        csv::Writer::from_path(dir.join("guide_weights.csv")).context("guide_weights.csv")?;
    let mut head = vec![
        "t_s".to_string(),
        "disc".into(),
        "step".into(),
        "x_m".into(),
        "y_m".into(),
        "z_m".into(),
        "f_vf_n".into(),
    ];
    head.extend(names.iter().map(|n| format!("w_{n}")));
    head.extend(names.iter().map(|n| format!("s_{n}")));
    w.write_record(&head)?;
    for r in rows {
        let mut rec = vec![
            format!("{:.3}", r.t),
            r.disc.map_or_else(String::new, |d| d.to_string()),
            format!("{:?}", r.step),
            format!("{:.5}", r.p[0]),
            format!("{:.5}", r.p[1]),
            format!("{:.5}", r.p[2]),
            format!("{:.3}", r.f_vf),
        ];
        rec.extend(r.weights.iter().map(|x| format!("{x:.4}")));
        rec.extend(r.phases.iter().map(|x| format!("{x:.4}")));
        w.write_record(&rec)?;
    }
    w.flush()?;
    if !names.is_empty() {
        let t: Vec<f64> = rows.iter().map(|r| r.t).collect();
        let ws: Vec<Vec<f64>> = rows.iter().map(|r| r.weights.clone()).collect();
        crate::sim::plots::guide_weights(&dir.join("guide_weights.svg"), &t, &ws, names)
            .context("guide_weights.svg")?;
    }
    Ok(())
}
