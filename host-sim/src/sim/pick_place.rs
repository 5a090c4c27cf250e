//! `host-sim run --scenario pick-place`: seed 001's evaluation (§7) in direct co-manipulation,
//! against the real `vf-firmware` process over the bus.
//!
//! ## World
//! The layout of [`crate::learning::guides::demos::PickPlaceLayout`] (§7.2, Fig. 11): six
//! discs at the workstation, two per box, three open boxes of increasing difficulty (blue,
//! brown, black). ONE arm: the remote LWR4 of [`super::arm_node`] (its TCP 0.20 m below the
//! flange stands for the gripper), pushed at its TCP by the simulated operator of
//! [`super::comanip_operator`]. There is no input device: the configuration sets
//! `Config::comanipulation`, so the firmware commands the guides' force alone, `τ = Jᵀ F_res`
//! (seed 001 eq. (21)/(23)), with every saturation and rate limit of the controller.
//!
//! ## Collisions
//! The box walls are volumes ([`PlaceBox::wall_contains`]: the outer box minus its opening,
//! walls 1 cm thick). The detector tests the TCP and 8 points of a circle around it — the
//! carried disc's rim ([`DISC_RADIUS`]) while a disc is held, the gripper's outline
//! ([`GRIPPER_RADIUS`]) otherwise — and counts a collision each time some point enters a
//! box's walls after all were out of them. The walls are *not* physical in this simulator (no
//! contact force): the operator reacts to a detected collision (stops, lifts, re-plans).
//!
//! ## Guides
//! `--guides none` uploads none; `default` uploads the library of
//! [`crate::learning::guides::init_default`] (the expert's guides, one per box, written to
//! `OUT/default-guides/`); `personal` uploads the library the simulated user of each trial
//! built with the incremental workflow (`Library::add_demonstration`: the clustering of
//! eq. (36)–(40) decides refine or create) from their own, noisier demonstrations, written to
//! `OUT/personal-guides/seed-N/`. Each guide goes as `TableKind::Guide(i)`: its GMR table
//! (means, `df/ds`, eq. (17) covariances) of [`TABLE_SAMPLES`] samples.
//!
//! ## Figures (report.json)
//! Seed 001 §7.1: the total task time `T` (first grip to last release), the pick-and-place
//! time `t_i` of each disc (its grip to its release), the collisions (per box), and the weight
//! of each guide over time from `GuideTelemetry` (`guide_weights.csv`, `guide_weights.svg`,
//! first trial).

use std::fs::File;
use std::io::{self, BufWriter};
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use shared::Pose;
use shared::config::{Config, FixtureEnable, GuideWeighting};
use shared::kinematics::ArmModel;
use shared::wire::NodeRole;
use shared::wire::messages::{Message, Sync, TableKind, u16_to_unit};

use super::arm_node::{ArmNode, remote_tool};
use super::comanip_operator::{ComanipOperator, ComanipParams, Step, TaskEvent};
use super::ik::{self, IkOptions};
use super::report::{FirmwareTiming, Percentiles};
use super::runner::{self, Firmware, FirmwareLaunch, Link, Mode, RunOptions};
use crate::learning::guides::demos::{PathDemoConfig, PickPlaceLayout, PlaceBox, demonstration};
use crate::learning::guides::gmr4::{self, GuideOptions};
use crate::learning::guides::library::Library;
use crate::learning::guides::{cluster, init_default};

/// Radius of a carried disc (m).
pub const DISC_RADIUS: f64 = 0.03;
/// Radius of the gripper's outline without a disc (m).
pub const GRIPPER_RADIUS: f64 = 0.015;
/// Samples of each uploaded guide table (the firmware's capacity, `GUIDE_CAPACITY`).
pub const TABLE_SAMPLES: usize = shared::wire::table::GUIDE_CAPACITY;
/// Order the discs are placed in: blue, brown, black, then again (two repetitions per box,
/// seed 001 §7.3 `r1`, `r2`).
pub const DISC_ORDER: [usize; 6] = [0, 2, 4, 1, 3, 5];

/// `--guides`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GuideSet {
    /// No guide (seed 001 `pp1`).
    None,
    /// The expert's default guides (`pp2`).
    Default,
    /// The guides the simulated user made with the incremental workflow (`pp3`).
    Personal,
}

impl GuideSet {
    /// The CLI name.
    pub fn name(self) -> &'static str {
        match self {
            GuideSet::None => "none",
            GuideSet::Default => "default",
            GuideSet::Personal => "personal",
        }
    }
}

/// Options of a pick-and-place run.
pub struct PickPlaceOptions {
    /// Firmware, bus, seeds, trials, output, rate, time limit, progress.
    pub run: RunOptions,
    /// Which guides.
    pub guides: GuideSet,
    /// Hard (eq. (20)–(21)) or soft (eq. (22)–(23)) weighting.
    pub weighting: GuideWeighting,
    /// The operator model.
    pub operator: ComanipParams,
    /// Expert demonstrations per box for the default library.
    pub default_demos_per_box: usize,
    /// The user's demonstrations per box for the personal library.
    pub personal_demos_per_box: usize,
    /// The user's via-point scatter (m): novices demonstrate less precisely than the expert.
    pub personal_via_sd: f64,
    /// Samples per demonstration (seed 001 §7: M = 2000).
    pub demo_samples: usize,
}

impl Default for PickPlaceOptions {
    fn default() -> Self {
        Self {
            run: RunOptions {
                max_time_s: 120.0,
                ..RunOptions::default()
            },
            guides: GuideSet::Default,
            weighting: GuideWeighting::Soft,
            operator: ComanipParams::default(),
            default_demos_per_box: 3,
            personal_demos_per_box: 2,
            personal_via_sd: 0.012,
            demo_samples: 2000,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Collisions

/// The TCP and 8 points on a horizontal circle of `radius` around it.
pub fn contact_points(tcp: Vector3<f64>, radius: f64) -> [Vector3<f64>; 9] {
    let mut p = [tcp; 9];
    for (i, q) in p.iter_mut().skip(1).enumerate() {
        let a = i as f64 * std::f64::consts::FRAC_PI_4;
        *q = tcp + Vector3::new(radius * a.cos(), radius * a.sin(), 0.0);
    }
    p
}

/// One detected collision.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CollisionEvent {
    /// Time (s).
    pub t: f64,
    /// Box index.
    pub box_index: usize,
    /// The TCP then (m).
    pub tcp: [f64; 3],
}

/// Counts entries of the tool (or carried disc) into box walls (module doc).
#[derive(Debug, Clone)]
pub struct CollisionDetector {
    boxes: Vec<PlaceBox>,
    inside: Vec<bool>,
    /// Every collision, in order.
    pub events: Vec<CollisionEvent>,
}

impl CollisionDetector {
    /// A detector for these boxes.
    pub fn new(boxes: &[PlaceBox]) -> Self {
        Self {
            boxes: boxes.to_vec(),
            inside: vec![false; boxes.len()],
            events: Vec::new(),
        }
    }

    /// Tests the points; returns the box of a new collision, if one began.
    pub fn update(&mut self, t: f64, tcp: Vector3<f64>, points: &[Vector3<f64>]) -> Option<usize> {
        let mut new = None;
        for (bi, b) in self.boxes.iter().enumerate() {
            let hit = points.iter().any(|p| b.wall_contains([p.x, p.y, p.z]));
            if hit && !self.inside[bi] {
                self.events.push(CollisionEvent {
                    t,
                    box_index: bi,
                    tcp: tcp.into(),
                });
                new = Some(bi);
            }
            self.inside[bi] = hit;
        }
        new
    }

    /// Collisions per box.
    pub fn per_box(&self) -> Vec<u32> {
        let mut n = vec![0u32; self.boxes.len()];
        for e in &self.events {
            n[e.box_index] += 1;
        }
        n
    }
}

/// Collisions of a tool of `radius` moved along `path` (positions, m) — the detector of a
/// trial applied to a recorded path.
pub fn path_collisions(layout: &PickPlaceLayout, path: &[[f64; 3]], radius: f64) -> usize {
    let mut d = CollisionDetector::new(&layout.boxes);
    for (i, p) in path.iter().enumerate() {
        let x = Vector3::from(*p);
        d.update(i as f64, x, &contact_points(x, radius));
    }
    d.events.len()
}

// ---------------------------------------------------------------------------------------------
// Guide libraries

/// A library to upload: its guides' names and table bytes, and where it is stored.
#[derive(Debug, Clone)]
pub struct GuideUpload {
    /// Folder of the library.
    pub folder: PathBuf,
    /// Guide names, slot order.
    pub names: Vec<String>,
    /// Encoded `GuideSample` tables, slot order.
    pub tables: Vec<Vec<u8>>,
    /// What the incremental workflow did (personal libraries): one line per demonstration.
    pub decisions: Vec<String>,
}

fn fresh_folder(dir: &Path) -> anyhow::Result<Library> {
    if dir.exists() {
        std::fs::remove_dir_all(dir).with_context(|| format!("clearing {}", dir.display()))?;
    }
    Library::open(dir).with_context(|| format!("opening library {}", dir.display()))
}

fn tables_of(lib: &Library, folder: &Path, decisions: Vec<String>) -> anyhow::Result<GuideUpload> {
    let max = usize::from(shared::wire::messages::MAX_GUIDES);
    if lib.entries().len() > max {
        bail!(
            "library {} holds {} guides, the firmware takes {max}",
            folder.display(),
            lib.entries().len()
        );
    }
    let mut names = Vec::new();
    let mut tables = Vec::new();
    for e in lib.entries() {
        let t = gmr4::guide_table(&e.gmm, TABLE_SAMPLES)?;
        tables.push(gmr4::encode_table(&t)?);
        names.push(e.file.name.clone());
    }
    Ok(GuideUpload {
        folder: folder.to_path_buf(),
        names,
        tables,
        decisions,
    })
}

/// The expert's default library (seed 001 §7.1 `pp2`, Fig. 10) in `dir` (recreated).
///
/// # Errors
/// Library and learning errors.
pub fn default_library(dir: &Path, opts: &PickPlaceOptions) -> anyhow::Result<GuideUpload> {
    let mut lib = fresh_folder(dir)?;
    let layout = PickPlaceLayout::default();
    let cfg = PathDemoConfig {
        samples: opts.demo_samples,
        ..PathDemoConfig::default()
    };
    init_default(
        &mut lib,
        &layout,
        opts.default_demos_per_box,
        &cfg,
        &GuideOptions::default(),
    )?;
    tables_of(&lib, dir, Vec::new())
}

/// The personal library of the user with `seed` (seed 001 §7.1 `tr`, `pp3`) in `dir`
/// (recreated): their demonstrations, box by box, each handed to
/// `Library::add_demonstration` (incremental clustering, eq. (36)–(40), threshold `c = 1/3`);
/// a new guide is named after its box when that name is free.
///
/// # Errors
/// Library and learning errors.
pub fn personal_library(
    dir: &Path,
    seed: u64,
    opts: &PickPlaceOptions,
) -> anyhow::Result<GuideUpload> {
    let mut lib = fresh_folder(dir)?;
    let layout = PickPlaceLayout::default();
    let cfg = PathDemoConfig {
        samples: opts.demo_samples,
        via_sd: opts.personal_via_sd,
        seed: seed ^ 0x5EED_0001,
        ..PathDemoConfig::default()
    };
    let mut decisions = Vec::new();
    for (bi, b) in layout.boxes.iter().enumerate() {
        for i in 0..opts.personal_demos_per_box.max(1) {
            let d = demonstration(&layout, bi, &cfg, i)?;
            let name = lib.get(b.name).is_err().then_some(b.name);
            let o = lib.add_demonstration(
                &d.points(),
                &d.name,
                name,
                &GuideOptions::default(),
                cluster::DEFAULT_THRESHOLD,
            )?;
            decisions.push(format!(
                "{}: {} {} (v{})",
                d.name,
                if o.created { "created" } else { "refined" },
                o.name,
                o.version
            ));
        }
    }
    tables_of(&lib, dir, decisions)
}

// ---------------------------------------------------------------------------------------------
// Report

/// Pick-and-place time of one disc (seed 001 §7.1 `t_i`).
#[derive(Debug, Clone, Serialize)]
pub struct DiscTime {
    /// Disc index in the layout.
    pub disc: usize,
    /// Its box.
    pub box_name: String,
    /// Grip to release (s).
    pub time_s: f64,
}

/// One pick-and-place trial.
#[derive(Debug, Clone, Serialize)]
pub struct PickPlaceTrial {
    /// `pick-place`.
    pub scenario: String,
    /// Seed (operator, noise, personal library).
    pub seed: u64,
    /// Bus.
    pub bus: String,
    /// `lockstep`.
    pub mode: String,
    /// `none`, `default`, `personal`.
    pub guides: String,
    /// `hard` or `soft`.
    pub guide_weighting: String,
    /// Which fixtures the uploaded configuration enabled (`guides` only, or none).
    pub fixtures_enabled: FixtureEnable,
    /// The uploaded guides, slot order.
    pub guide_names: Vec<String>,
    /// Library folder.
    pub guide_library: Option<String>,
    /// The incremental workflow's decisions (personal).
    pub guide_decisions: Vec<String>,
    /// All six discs placed.
    pub completed: bool,
    /// Why not, if not.
    pub failure: Option<String>,
    /// First grip to last release (s), seed 001 `T_j`.
    pub total_time_s: Option<f64>,
    /// Per disc.
    pub disc_times_s: Vec<DiscTime>,
    /// Collisions with box walls.
    pub collisions: u32,
    /// Per box (blue, brown, black).
    pub collisions_per_box: Vec<u32>,
    /// Every collision.
    pub collision_events: Vec<CollisionEvent>,
    /// Movements the operator re-planned after a collision.
    pub replans: u32,
    /// The operator's speed factor.
    pub operator_speed: f64,
    /// Largest `|w_VF|` (telemetry), i.e. the guide force (N).
    pub max_guide_force_n: f64,
    /// Mean weight of each guide over the trial (GuideTelemetry).
    pub mean_guide_weight: Vec<f64>,
    /// `GuideTelemetry` messages received.
    pub guide_telemetry_messages: u64,
    /// Task events (reach, grip, lift, transport, release, return per disc).
    pub events: Vec<TaskEvent>,
    /// Simulated time (s).
    pub sim_time_s: f64,
    /// Control ticks.
    pub ticks: u64,
    /// Firmware's deadline misses.
    pub deadline_misses: u64,
    /// Frames sent.
    pub frames_tx: u64,
    /// Frames received.
    pub frames_rx: u64,
    /// Malformed frames (simulator decoder + firmware's count).
    pub frame_errors: u64,
    /// The firmware's own count.
    pub firmware_frame_errors: Option<u32>,
    /// Frames the userspace bus dropped.
    pub bus_dropped: u64,
    /// Tick compute time (µs).
    pub tick_compute_us: Option<Percentiles>,
    /// How the firmware process ended.
    pub firmware_exit: String,
}

/// Mean and sample standard deviation.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct MeanSd {
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (0 for one value).
    pub sd: f64,
    /// Values.
    pub n: usize,
}

impl MeanSd {
    /// Of `v`; `None` when empty.
    pub fn of(v: &[f64]) -> Option<Self> {
        if v.is_empty() {
            return None;
        }
        let n = v.len();
        let mean = v.iter().sum::<f64>() / n as f64;
        let sd = if n > 1 {
            (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
        } else {
            0.0
        };
        Some(Self { mean, sd, n })
    }
}

/// The run: the first trial flattened (like the CubeSat report), the summary, every trial.
#[derive(Debug, Clone, Serialize)]
pub struct PickPlaceReport {
    /// First trial.
    #[serde(flatten)]
    pub first: PickPlaceTrial,
    /// Trials.
    pub trials: u32,
    /// Fraction with all discs placed.
    pub completed_rate: f64,
    /// Total task time of the completed trials (s).
    pub total_time: Option<MeanSd>,
    /// Disc time, all discs of all trials (s).
    pub disc_time: Option<MeanSd>,
    /// Disc time per box (blue, brown, black) (s).
    pub disc_time_per_box: Vec<Option<MeanSd>>,
    /// Collisions per trial.
    pub collisions: Option<MeanSd>,
    /// Trials with at least one collision.
    pub trials_with_collision: u32,
    /// Collisions per box, summed over trials.
    pub collisions_per_box: Vec<u32>,
    /// Why the run stopped early, if it did.
    pub aborted: Option<String>,
    /// Every trial.
    pub per_trial: Vec<PickPlaceTrial>,
}

impl PickPlaceReport {
    fn new(trials: Vec<PickPlaceTrial>, aborted: Option<String>) -> Option<Self> {
        let first = trials.first()?.clone();
        let n = trials.len();
        let totals: Vec<f64> = trials.iter().filter_map(|t| t.total_time_s).collect();
        let discs: Vec<f64> = trials
            .iter()
            .flat_map(|t| t.disc_times_s.iter().map(|d| d.time_s))
            .collect();
        let layout = PickPlaceLayout::default();
        let per_box = layout
            .boxes
            .iter()
            .map(|b| {
                let v: Vec<f64> = trials
                    .iter()
                    .flat_map(|t| t.disc_times_s.iter())
                    .filter(|d| d.box_name == b.name)
                    .map(|d| d.time_s)
                    .collect();
                MeanSd::of(&v)
            })
            .collect();
        let coll: Vec<f64> = trials.iter().map(|t| f64::from(t.collisions)).collect();
        let mut cpb = vec![0u32; layout.boxes.len()];
        for t in &trials {
            for (c, x) in cpb.iter_mut().zip(&t.collisions_per_box) {
                *c += x;
            }
        }
        Some(Self {
            first,
            trials: n as u32,
            completed_rate: trials.iter().filter(|t| t.completed).count() as f64 / n as f64,
            total_time: MeanSd::of(&totals),
            disc_time: MeanSd::of(&discs),
            disc_time_per_box: per_box,
            collisions: MeanSd::of(&coll),
            trials_with_collision: trials.iter().filter(|t| t.collisions > 0).count() as u32,
            collisions_per_box: cpb,
            aborted,
            per_trial: trials,
        })
    }

    /// A few human-readable lines.
    pub fn summary(&self) -> String {
        let f = &self.first;
        let ms = |m: &Option<MeanSd>| {
            m.map_or_else(|| "-".into(), |m| format!("{:.2} (sd {:.2})", m.mean, m.sd))
        };
        let mut s = format!(
            "scenario pick-place | guides {} ({}) | bus {} | {} trials (seeds {}…)\n",
            f.guides, f.guide_weighting, f.bus, self.trials, f.seed
        );
        s += &format!(
            "completed {:.0} % | total time {} s | disc time {} s | collisions/trial {} | trials with a collision {}/{} | per box {:?}\n",
            self.completed_rate * 100.0,
            ms(&self.total_time),
            ms(&self.disc_time),
            ms(&self.collisions),
            self.trials_with_collision,
            self.trials,
            self.collisions_per_box,
        );
        let ticks: u64 = self.per_trial.iter().map(|t| t.ticks).sum();
        let err: u64 = self.per_trial.iter().map(|t| t.frame_errors).sum();
        let gt: u64 = self
            .per_trial
            .iter()
            .map(|t| t.guide_telemetry_messages)
            .sum();
        s += &format!(
            "ticks {ticks} | frame errors {err} | GuideTelemetry {gt} | max guide force {:.1} N",
            self.per_trial
                .iter()
                .map(|t| t.max_guide_force_n)
                .fold(0.0, f64::max)
        );
        if let Some(a) = &self.aborted {
            s += &format!("\naborted: {a}");
        }
        s
    }
}

// ---------------------------------------------------------------------------------------------
// The trial

/// One row of the guide-weight record.
struct WeightRow {
    t: f64,
    disc: Option<usize>,
    step: Step,
    weights: Vec<f64>,
    phases: Vec<f64>,
    f_vf: f64,
    p: [f64; 3],
}

struct TrialOut {
    report: PickPlaceTrial,
    rows: Vec<WeightRow>,
    aborted: Option<String>,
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

#[allow(clippy::too_many_lines)]
fn run_trial(
    opts: &PickPlaceOptions,
    link: &mut Link,
    index: u32,
    seed: u64,
    guides: Option<&GuideUpload>,
) -> anyhow::Result<TrialOut> {
    let ro = &opts.run;
    let stop = ro.stop.clone();
    let (tx0, rx0, err0, drop0) = (
        link.tx,
        link.rx,
        link.reasm.counters().errors(),
        link.dropped(),
    );
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let layout = PickPlaceLayout::default();
    let period = 1.0 / ro.rate_hz;
    let q0 = start_configuration(&layout)?;
    let mut arm = ArmNode::remote(q0);
    let mut operator = ComanipOperator::new(
        opts.operator,
        layout.clone(),
        DISC_ORDER.to_vec(),
        arm.tcp().0.position,
        &mut rng,
    );
    let mut detector = CollisionDetector::new(&layout.boxes);

    let tag = if index == 0 {
        String::new()
    } else {
        format!("-{seed}")
    };
    let mut fw = match &ro.firmware {
        FirmwareLaunch::Spawn(path) => Some(Firmware::spawn(
            path,
            ro,
            ro.out.join(format!("timing{tag}.json")),
            (index == 0 && ro.artifacts)
                .then(|| (ro.out.join("firmware.log"), ro.out.join("trace.csv"))),
            ro.out.join(format!("firmware{tag}.out")),
        )?),
        FirmwareLaunch::Connect => None,
    };
    if !link.wait_for_peer(ro.join_timeout)? {
        bail!(
            "the firmware did not join the bus within {:?}",
            ro.join_timeout
        );
    }
    link.drain()?;

    // Configuration: co-manipulation, the guides (or nothing), the simulator's TCP as the
    // firmware's end effector (the guides are paths of the TCP).
    let frames = runner::FirmwareFrames::sim_tools();
    let enable = if guides.is_some() {
        FixtureEnable::GUIDES
    } else {
        FixtureEnable::NONE
    };
    let cfg = Config {
        enable,
        comanipulation: true,
        guide_weighting: opts.weighting,
        remote_tool: runner::to_f32(frames.remote_tool.to_array()),
        input_tool: runner::to_f32(frames.input_tool.to_array()),
        period: period as f32,
        ..Config::default()
    };
    let version = (index % 0xFFFE) as u16 + 1;
    let timeout = Duration::from_secs(5);
    runner::upload(
        link,
        TableKind::Config,
        version,
        &runner::config_bytes(&cfg)?,
        timeout,
        &stop,
    )?;
    let n_guides = guides.map_or(0, |g| g.tables.len());
    if let Some(g) = guides {
        for (i, bytes) in g.tables.iter().enumerate() {
            runner::upload(
                link,
                TableKind::Guide(i as u8),
                version,
                bytes,
                timeout,
                &stop,
            )?;
        }
    }

    let max_ticks = (ro.max_time_s * ro.rate_hz).ceil() as u64;
    let mut rows = Vec::new();
    let mut weights = vec![0.0f64; n_guides];
    let mut phases = vec![0.0f64; n_guides];
    let mut weight_sum = vec![0.0f64; n_guides];
    let mut weight_n = 0u64;
    let mut f_vf = 0.0f64;
    let mut max_vf = 0.0f64;
    let mut fw_errors: Option<u32> = None;
    let mut guide_msgs = 0u64;
    let mut aborted: Option<String> = None;
    let mut ticks = 0u64;
    for k in 1..=max_ticks {
        let (t, t_us) = match link.begin_tick(&stop, &mut fw, k, period) {
            Ok(tick) => tick,
            Err(why) => {
                aborted = Some(why);
                break;
            }
        };
        ticks = k;
        if ro.mode != Mode::Lockstep {
            bail!("the pick-place scenario runs in lockstep only");
        }
        link.send(&Message::Sync(Sync {
            tick: k as u32,
            time_us: t_us,
        }))?;
        link.send(&arm.joint_state(k as u32))?;
        let deadline = Instant::now() + ro.peer_timeout;
        while !arm.has_fresh_command() {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() || stop.load(Ordering::Relaxed) {
                break;
            }
            match link.recv(left.min(Duration::from_millis(100)))? {
                Some(m) => match &m {
                    Message::TorqueCommand(_) => {
                        arm.receive(&m);
                    }
                    Message::Telemetry(tl) => {
                        f_vf = Vector3::new(
                            f64::from(tl.wrench[0]),
                            f64::from(tl.wrench[1]),
                            f64::from(tl.wrench[2]),
                        )
                        .norm();
                        max_vf = max_vf.max(f_vf);
                    }
                    Message::GuideTelemetry(g) => {
                        guide_msgs += 1;
                        for i in 0..n_guides {
                            weights[i] = f64::from(u16_to_unit(g.weights[i]));
                            phases[i] = f64::from(u16_to_unit(g.phases[i]));
                        }
                    }
                    Message::Status(s) if s.node == NodeRole::Controller => {
                        fw_errors = Some(s.errors);
                    }
                    _ => {}
                },
                None => {
                    if let Some(s) = fw.as_mut().and_then(Firmware::exited) {
                        aborted = Some(format!("firmware exited: {s}"));
                        break;
                    }
                }
            }
        }
        if aborted.is_some() {
            break;
        }
        if !arm.has_fresh_command() {
            if stop.load(Ordering::Relaxed) {
                continue;
            }
            aborted = Some(format!(
                "the firmware stopped answering (no torque command for tick {k} within {:?})",
                ro.peer_timeout
            ));
            break;
        }

        let (x, v) = arm.tcp();
        let w_hand = operator.step(t, period, &x, &v, f_vf, &mut rng);
        arm.step(period, ro.substeps, |_, _| w_hand);
        let (x, _) = arm.tcp();
        let r = if operator.carrying() {
            DISC_RADIUS
        } else {
            GRIPPER_RADIUS
        };
        if let Some(b) = detector.update(t, x.position, &contact_points(x.position, r)) {
            operator.collided(t, x.position, b, &mut rng);
        }
        for (s, w) in weight_sum.iter_mut().zip(&weights) {
            *s += w;
        }
        weight_n += 1;
        if k % 20 == 0 {
            rows.push(WeightRow {
                t,
                disc: operator.disc(),
                step: operator.step_kind(),
                weights: weights.clone(),
                phases: phases.clone(),
                f_vf,
                p: x.position.into(),
            });
        }
        if operator.step_kind() == Step::Done {
            break;
        }
    }

    let firmware_exit = match fw.as_mut() {
        Some(f) => f.stop(),
        None => "not started by the simulator (--connect)".into(),
    };
    let timing = fw
        .as_ref()
        .and_then(|f| std::fs::read_to_string(&f.timing).ok())
        .map(|s| FirmwareTiming::parse(&s))
        .unwrap_or_default();
    link.flush_log();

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
        seed,
        bus: ro.bus.label(),
        mode: "lockstep".into(),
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
        max_guide_force_n: max_vf,
        mean_guide_weight: weight_sum
            .iter()
            .map(|s| s / weight_n.max(1) as f64)
            .collect(),
        guide_telemetry_messages: guide_msgs,
        events: ev.to_vec(),
        sim_time_s: ticks as f64 * period,
        ticks,
        deadline_misses: timing.deadline_misses.unwrap_or(0),
        frames_tx: link.tx - tx0,
        frames_rx: link.rx - rx0,
        frame_errors: u64::from(link.reasm.counters().errors().wrapping_sub(err0))
            + u64::from(fw_errors.unwrap_or(0)),
        firmware_frame_errors: fw_errors,
        bus_dropped: link.dropped().saturating_sub(drop0),
        tick_compute_us: timing.tick_compute_us,
        firmware_exit,
    };
    Ok(TrialOut {
        report,
        rows,
        aborted,
    })
}

fn write_weights(dir: &Path, rows: &[WeightRow], names: &[String]) -> anyhow::Result<()> {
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
        super::plots::guide_weights(&dir.join("guide_weights.svg"), &t, &ws, names)
            .context("guide_weights.svg")?;
    }
    Ok(())
}

/// Runs all trials and writes `report.json`, `bus.log` (first trial), `guide_weights.csv`
/// and `guide_weights.svg` (first trial) and the guide libraries into `opts.run.out`.
///
/// # Errors
/// Setup failures: output directory, bus, firmware, rejected uploads, guide learning.
pub fn run(opts: &mut PickPlaceOptions) -> anyhow::Result<PickPlaceReport> {
    let out = opts.run.out.clone();
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    signal_hook::flag::register(signal_hook::consts::SIGINT, opts.run.stop.clone())?;
    signal_hook::flag::register(signal_hook::consts::SIGTERM, opts.run.stop.clone())?;
    let default = match opts.guides {
        GuideSet::Default => Some(default_library(&out.join("default-guides"), opts)?),
        _ => None,
    };
    let mut link = Link::open(&opts.run.bus)?;
    let mut trials = Vec::new();
    let mut aborted = None;
    for i in 0..opts.run.trials.max(1) {
        let seed = opts.run.seed.wrapping_add(u64::from(i));
        let personal = match opts.guides {
            GuideSet::Personal => Some(personal_library(
                &out.join("personal-guides").join(format!("seed-{seed}")),
                seed,
                opts,
            )?),
            _ => None,
        };
        let guides = default.as_ref().or(personal.as_ref());
        let log_this = i == 0 && opts.run.artifacts;
        if log_this {
            let f = File::create(out.join("bus.log")).context("creating bus.log")?;
            link.set_log(Box::new(BufWriter::new(f)))?;
        }
        let t = run_trial(opts, &mut link, i, seed, guides);
        if log_this {
            link.set_log(Box::new(io::sink()))?;
        }
        let t = t?;
        if log_this {
            write_weights(&out, &t.rows, &t.report.guide_names)?;
        }
        if opts.run.progress {
            eprintln!(
                "seed {seed}: {} total {} s, collisions {}",
                if t.report.completed {
                    "completed"
                } else {
                    "NOT completed"
                },
                t.report
                    .total_time_s
                    .map_or_else(|| "-".into(), |x| format!("{x:.2}")),
                t.report.collisions
            );
        }
        trials.push(t.report);
        if t.aborted.is_some() {
            aborted = t.aborted;
            break;
        }
    }
    let report = PickPlaceReport::new(trials, aborted).context("no trial ran")?;
    std::fs::write(
        out.join("report.json"),
        serde_json::to_string_pretty(&report)?,
    )
    .context("writing report.json")?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_sd_matches_the_textbook() {
        let m = MeanSd::of(&[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert!((m.mean - 2.5).abs() < 1e-12);
        assert!((m.sd - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!(MeanSd::of(&[]).is_none());
    }

    #[test]
    fn contact_points_lie_on_the_circle() {
        let c = Vector3::new(0.1, 0.2, 0.3);
        let p = contact_points(c, 0.03);
        assert_eq!(p[0], c);
        for q in &p[1..] {
            assert!(((q - c).norm() - 0.03).abs() < 1e-12);
            assert!((q.z - c.z).abs() < 1e-15);
        }
    }
}
