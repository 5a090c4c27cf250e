//! `host-sim run`: the firmware as its own process, the bus, the uploads, the trial loop, the
//! report and the plots.
//!
//! ## One trial (lockstep, the default)
//! 1. Initial configurations by IK ([`super::ik`]): the remote TCP at the scenario's start pose
//!    (with a seeded yaw offset of the grip), the input handle at the registered same pose, so
//!    the coupling of eq. (1) starts at rest.
//! 2. Uploads over CAN: the controller [`Config`] (kind `Config`, the Table I condition in
//!    `enable`, `x_targ` of the scenario) and, for `multimodal`, the trajectory table; each must
//!    be answered by a `TableAck` of the same version, or the run stops.
//! 3. Every tick `k`: camera frame (every 1/30 s: `VisionExpert × n`, `VisionFrameEnd`), then
//!    `Sync{k, time}` and both `JointState{tick: k}`; the firmware answers two
//!    `TorqueCommand`s (matched by arm, in arrival order); the drives apply them while the
//!    physics integrates one period: remote arm with the backplane contact, input arm with the
//!    operator's hand.
//! 4. The trial ends at full insertion, at `--max-time` (failure `timeout`), on Ctrl-C, or when
//!    the firmware dies or stops answering (the run is then aborted with the reason).
//!
//! In `--realtime` the firmware's clock drives the cycle: there is no `Sync`, each pair of
//! torque commands is the cycle marker, and the simulator answers with the next joint states
//! (it counts the cycles it answered late).
//!
//! All simulator nodes (both arms' drives, the perception PC, the host) share one bus endpoint,
//! so their frames keep one deterministic order; the firmware sees the same identifiers it
//! would see from separate controllers.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::{Matrix6, UnitQuaternion, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared::Pose;
use shared::bus::CanBus;
use shared::config::{Config, FixtureEnable};
use shared::frame::Frame;
use shared::kinematics::ArmModel;
use shared::wire::codec::{Encoder, Reassembler};
use shared::wire::messages::{Message, Sync, TableKind, VisionExpert, VisionFrameEnd};
use shared::wire::table::{self, TrajectorySample};
use shared::wire::{Arm, NodeRole};
use shared_host::candump::LoggingBus;
use shared_host::socketcan::SocketCanBus;
use shared_host::userspace::UserspaceBus;

use super::arm_node::{ArmNode, remote_tool};
use super::contact::{Backplane, ContactState};
use super::ik::{self, IkOptions};
use super::operator::{Observation, Operator, OperatorParams};
use super::plots::{self, Sample};
use super::report::{FirmwareTiming, FixturesEnabled, JamRecord, RunReport, TrialReport};
use super::sources::{
    Expert, FileTrajectory, FileVision, TrajectorySource, VisionSource, cov_upper,
};
use crate::scenario::cubesat;

/// How the firmware is reached.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FirmwareLaunch {
    /// Start this binary, one process per trial.
    Spawn(PathBuf),
    /// One is already running on the bus.
    Connect,
}

/// Which bus.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BusChoice {
    /// The project's userspace bus with this name (`shared_host::userspace`).
    Userspace(String),
    /// SocketCAN on this interface.
    SocketCan(String),
}

impl BusChoice {
    pub(crate) fn label(&self) -> String {
        match self {
            BusChoice::Userspace(n) => format!("userspace:{n}"),
            BusChoice::SocketCan(i) => format!("socketcan:{i}"),
        }
    }
}

/// Who drives time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The simulator: `Sync` per tick, deterministic.
    Lockstep,
    /// The firmware's clock.
    Realtime,
}

/// The conditions of seed 000 Table I.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fixtures {
    /// No fixture.
    None,
    /// Probabilistic visual servoing.
    Vision,
    /// Probabilistic multi-modal (vision + trajectory, PoE).
    Multimodal,
}

impl Fixtures {
    fn name(self) -> &'static str {
        match self {
            Fixtures::None => "none",
            Fixtures::Vision => "vision",
            Fixtures::Multimodal => "multimodal",
        }
    }

    fn enable(self) -> FixtureEnable {
        match self {
            Fixtures::None => FixtureEnable::NONE,
            Fixtures::Vision => FixtureEnable::VISION,
            Fixtures::Multimodal => FixtureEnable::MULTIMODAL,
        }
    }
}

/// What the firmware takes as each arm's end effector: the tool transforms of *its*
/// kinematic models (flange → end effector), sent in the configuration upload
/// (`Config::remote_tool`, `Config::input_tool`). The simulator's physical TCPs are the
/// subsystem's connector face ([`remote_tool`]) and the handle ([`input_tool`]), so every pose
/// it hands the firmware — vision expert means and covariances, `x_targ`, trajectory samples —
/// is re-expressed in the firmware's end-effector frame ([`FirmwareFrames::to_fw`],
/// [`FirmwareFrames::cov_to_fw`]), and the initial input-device configuration makes the
/// *firmware's* coupling error of eq. (1) zero. When the firmware uses the same tools, set
/// them here and the conversion is the identity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FirmwareFrames {
    /// The firmware's remote-arm tool, flange frame.
    pub remote_tool: Pose<f64>,
    /// The firmware's input-device tool, flange frame.
    pub input_tool: Pose<f64>,
}

impl Default for FirmwareFrames {
    fn default() -> Self {
        Self {
            remote_tool: Pose::identity(),
            input_tool: Pose::identity(),
        }
    }
}

/// `a ∘ b` for poses (b expressed in a's frame).
fn compose(a: &Pose<f64>, b: &Pose<f64>) -> Pose<f64> {
    Pose::new(
        a.position + a.orientation * b.position,
        a.orientation * b.orientation,
    )
}

fn inverse(a: &Pose<f64>) -> Pose<f64> {
    let qi = a.orientation.inverse();
    Pose::new(-(qi * a.position), qi)
}

impl FirmwareFrames {
    /// The simulator's own tools (connector face, handle): no conversion of poses needed.
    pub fn sim_tools() -> Self {
        Self {
            remote_tool: remote_tool(),
            input_tool: super::arm_node::input_tool(),
        }
    }

    /// `D = T_phys⁻¹ T_fw`: the firmware's end effector in the physical TCP frame.
    fn offset(&self) -> Pose<f64> {
        compose(&inverse(&remote_tool()), &self.remote_tool)
    }

    /// A remote TCP pose (physical) as the firmware's end-effector pose: `x · D`.
    pub fn to_fw(&self, x_tcp: &Pose<f64>) -> Pose<f64> {
        compose(x_tcp, &self.offset())
    }

    /// A tangent covariance at the TCP pose `x_tcp` moved to the firmware's end effector: a
    /// rotation `δθ` (world) moves the end-effector point by `δθ × r`, `r = R_tcp d`, so
    /// `Σ' = A Σ Aᵀ` with `A = [[I, −[r]×], [0, I]]`.
    pub fn cov_to_fw(&self, x_tcp: &Pose<f64>, cov: &Matrix6<f64>) -> Matrix6<f64> {
        let r = x_tcp.orientation * self.offset().position;
        let mut a = Matrix6::identity();
        a.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(-shared::kinematics::adjoint::skew(&r)));
        a * cov * a.transpose()
    }

    /// A trajectory sample (TCP frame) in the firmware's frame.
    fn sample_to_fw(&self, s: &TrajectorySample) -> TrajectorySample {
        let Ok(mean) = Pose::from_array(s.mean.map(f64::from)) else {
            return *s;
        };
        let cov = super::sources::cov_from_upper(&s.cov_upper);
        TrajectorySample {
            t: s.t,
            mean: to_f32(self.to_fw(&mean).to_array()),
            cov_upper: cov_upper(&self.cov_to_fw(&mean, &cov)),
        }
    }
}

/// Everything a run needs.
pub struct RunOptions {
    /// Firmware process.
    pub firmware: FirmwareLaunch,
    /// Bus.
    pub bus: BusChoice,
    /// Lockstep or real time.
    pub mode: Mode,
    /// First seed.
    pub seed: u64,
    /// Trials.
    pub trials: u32,
    /// Table I condition.
    pub fixtures: Fixtures,
    /// Output directory.
    pub out: PathBuf,
    /// Control rate (Hz).
    pub rate_hz: f64,
    /// Trial time limit (s).
    pub max_time_s: f64,
    /// Detections file for [`FileVision`].
    pub detections: Option<PathBuf>,
    /// Table file for [`FileTrajectory`].
    pub table: Option<PathBuf>,
    /// A vision source object (overrides `detections`; how perception is wired in).
    pub vision_source: Option<Box<dyn VisionSource>>,
    /// A trajectory source object (overrides `table`; how learning is wired in).
    pub trajectory_source: Option<Box<dyn TrajectorySource>>,
    /// The connector the operator intends.
    pub target: char,
    /// Integration substeps per period.
    pub substeps: usize,
    /// Draw progress bars.
    pub progress: bool,
    /// Operator model.
    pub operator: OperatorParams,
    /// Camera frame rate (Hz).
    pub camera_hz: f64,
    /// Gating length scale `l_x = l_y = l_z` of eq. (8) sent in the configuration (m).
    pub gate_length: f64,
    /// How long to wait for a firmware answer before declaring it dead.
    pub peer_timeout: Duration,
    /// How long to wait for the firmware to appear on the bus.
    pub join_timeout: Duration,
    /// `--idle-timeout` passed to the firmware (s). Generous: in lockstep the firmware waits
    /// for the simulator, which may stall for seconds on a loaded machine (camera frames).
    pub firmware_idle_timeout_s: f64,
    /// Set to stop the run (Ctrl-C sets it too).
    pub stop: Arc<AtomicBool>,
    /// Write `bus.log` and the plots (first trial).
    pub artifacts: bool,
    /// The firmware's end-effector frames.
    pub firmware_frames: FirmwareFrames,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            firmware: FirmwareLaunch::Connect,
            bus: BusChoice::Userspace("vfsim".into()),
            mode: Mode::Lockstep,
            seed: 0,
            trials: 1,
            fixtures: Fixtures::Multimodal,
            out: PathBuf::from("out"),
            rate_hz: 1000.0,
            max_time_s: 90.0,
            detections: None,
            table: None,
            vision_source: None,
            trajectory_source: None,
            target: 'F',
            substeps: 4,
            progress: true,
            operator: OperatorParams::default(),
            camera_hz: 30.0,
            gate_length: cubesat::GATE_LENGTH,
            peer_timeout: Duration::from_secs(3),
            join_timeout: Duration::from_secs(15),
            firmware_idle_timeout_s: 30.0,
            stop: Arc::new(AtomicBool::new(false)),
            artifacts: true,
            firmware_frames: FirmwareFrames::sim_tools(),
        }
    }
}

/// `vf-firmware` next to the running executable (`target/<profile>/`), also from a test or
/// example binary one directory further down (`target/<profile>/deps/`). When it is missing
/// and this process was started by cargo (`cargo run -p host-sim -- run`: `CARGO` is set), it
/// is built first with the same profile, so the run command works on a fresh clone.
///
/// # Errors
/// The executable's path cannot be read, or building the firmware failed.
pub fn default_firmware_path() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the host-sim executable")?;
    let mut dir = exe.parent().map(Path::to_path_buf).unwrap_or_default();
    if dir.file_name().is_some_and(|n| n == "deps")
        && let Some(up) = dir.parent()
    {
        dir = up.to_path_buf();
    }
    let here = dir.join("vf-firmware");
    // Under cargo (`cargo run`, `cargo test`) the firmware is (re)built with the same profile
    // every time — a no-op when it is fresh — so a trial never runs a stale firmware against
    // a newer simulator. Outside cargo the installed binary beside host-sim is used as is.
    if let Ok(cargo) = std::env::var("CARGO") {
        let profile = dir.file_name().and_then(|n| n.to_str()).unwrap_or("debug");
        let mut c = Command::new(cargo);
        c.current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."));
        c.args([
            "build",
            "-q",
            "-p",
            "firmware-linux",
            "--profile",
            if profile == "debug" { "dev" } else { profile },
        ]);
        let st = c
            .status()
            .context("running cargo build -p firmware-linux")?;
        if !st.success() {
            bail!("cargo build -p firmware-linux failed ({st})");
        }
    }
    if !here.exists() {
        bail!(
            "{} not found: build it with `cargo build -p firmware-linux` or pass --firmware",
            here.display()
        );
    }
    Ok(here)
}

// ---------------------------------------------------------------------------------------------
// Bus

enum Backend {
    User(Box<UserspaceBus>),
    Can(SocketCanBus),
}

/// A backend whose `recv` waits up to `wait` (the lockstep loop's blocking receive), so that
/// shared's [`LoggingBus`] can wrap it and log every frame either way.
struct Waiting {
    b: Backend,
    wait: Duration,
}

impl CanBus for Waiting {
    type Error = io::Error;

    fn send(&mut self, f: &Frame) -> io::Result<()> {
        match &mut self.b {
            Backend::User(b) => b.send(f),
            Backend::Can(b) => b.send(f),
        }
    }

    fn recv(&mut self) -> io::Result<Option<Frame>> {
        match (&mut self.b, self.wait.is_zero()) {
            (Backend::User(b), true) => b.recv(),
            (Backend::User(b), false) => b.recv_timeout(self.wait),
            (Backend::Can(b), true) => b.recv(),
            (Backend::Can(b), false) => b.recv_timeout(self.wait),
        }
    }
}

type LogSink = Box<dyn Write + Send>;

/// The simulator's bus endpoint: encoder, decoder and counters.
pub(crate) struct Link {
    bus: Option<LoggingBus<Waiting, LogSink>>,
    clock_us: Arc<AtomicU64>,
    enc: Encoder,
    pub(crate) reasm: Reassembler<4>,
    t0: Instant,
    pub(crate) tx: u64,
    pub(crate) rx: u64,
}

impl Link {
    pub(crate) fn open(choice: &BusChoice) -> anyhow::Result<Self> {
        let b = match choice {
            BusChoice::Userspace(name) => Backend::User(Box::new(
                UserspaceBus::join(name)
                    .with_context(|| format!("joining userspace bus {name}"))?,
            )),
            BusChoice::SocketCan(iface) => Backend::Can(
                SocketCanBus::open(iface).with_context(|| format!("opening SocketCAN {iface}"))?,
            ),
        };
        let clock_us = Arc::new(AtomicU64::new(0));
        let mut link = Self {
            bus: None,
            clock_us,
            enc: Encoder::new(),
            reasm: Reassembler::default(),
            t0: Instant::now(),
            tx: 0,
            rx: 0,
        };
        link.bus = Some(link.logging(
            Waiting {
                b,
                wait: Duration::ZERO,
            },
            Box::new(io::sink()),
        ));
        Ok(link)
    }

    fn logging(&self, w: Waiting, sink: LogSink) -> LoggingBus<Waiting, LogSink> {
        let clock = self.clock_us.clone();
        LoggingBus::new(w, sink, "vcan0")
            .with_clock(move || Duration::from_micros(clock.load(Ordering::Relaxed)))
    }

    /// Replaces the log writer (flushing the old one).
    pub(crate) fn set_log(&mut self, sink: LogSink) -> anyhow::Result<()> {
        let Some(bus) = self.bus.take() else {
            bail!("bus closed")
        };
        let (inner, mut old) = bus.into_parts();
        old.flush().context("flushing bus.log")?;
        self.bus = Some(self.logging(inner, sink));
        Ok(())
    }

    fn bus(&mut self) -> &mut LoggingBus<Waiting, LogSink> {
        // Always Some outside `set_log`.
        self.bus.as_mut().expect("bus present")
    }

    pub(crate) fn set_clock(&self, us: u64) {
        self.clock_us.store(us, Ordering::Relaxed);
    }

    /// How a lockstep tick starts in both trial loops (the CubeSat one here and
    /// `pick_place`'s): a Ctrl-C or a firmware that has exited ends the trial, with the reason
    /// for the report's `aborted`; otherwise the bus clock moves to tick `k` and the tick's
    /// time is returned as `(seconds, microseconds)`.
    pub(crate) fn begin_tick(
        &self,
        stop: &AtomicBool,
        fw: &mut Option<Firmware>,
        k: u64,
        period: f64,
    ) -> Result<(f64, u64), String> {
        if stop.load(Ordering::Relaxed) {
            return Err("interrupted (SIGINT/SIGTERM)".into());
        }
        if let Some(s) = fw.as_mut().and_then(Firmware::exited) {
            return Err(format!("firmware exited during the trial: {s}"));
        }
        let t = k as f64 * period;
        let t_us = (t * 1e6).round() as u64;
        self.set_clock(t_us);
        Ok((t, t_us))
    }

    pub(crate) fn send(&mut self, msg: &Message) -> anyhow::Result<()> {
        let mut frames: Vec<Frame> = Vec::new();
        self.enc
            .encode(msg, &mut |f| frames.push(f))
            .map_err(|e| anyhow::anyhow!("encoding {:?}: {e}", msg.kind()))?;
        for f in &frames {
            self.bus().send(f).context("bus send")?;
            self.tx += 1;
        }
        Ok(())
    }

    /// The next complete message, waiting up to `wait`.
    pub(crate) fn recv(&mut self, wait: Duration) -> anyhow::Result<Option<Message>> {
        let deadline = Instant::now() + wait;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            self.bus().inner_mut().wait = left;
            let f = self.bus().recv().context("bus receive")?;
            let Some(f) = f else { return Ok(None) };
            self.rx += 1;
            let now = self.t0.elapsed().as_micros() as u64;
            if let Ok(Some(m)) = self.reasm.push(&f, now) {
                return Ok(Some(m));
            }
            if left.is_zero() {
                return Ok(None);
            }
        }
    }

    /// Discards whatever is queued (frames of a previous trial's firmware).
    pub(crate) fn drain(&mut self) -> anyhow::Result<()> {
        while self.recv(Duration::ZERO)?.is_some() {}
        Ok(())
    }

    pub(crate) fn wait_for_peer(&mut self, timeout: Duration) -> anyhow::Result<bool> {
        match &mut self.bus().inner_mut().b {
            Backend::User(b) => Ok(b.wait_for_peers(1, timeout)?),
            // SocketCAN cannot see peers; the upload's ack tells.
            Backend::Can(_) => Ok(true),
        }
    }

    pub(crate) fn dropped(&mut self) -> u64 {
        match &mut self.bus().inner_mut().b {
            Backend::User(b) => b.stats().dropped,
            Backend::Can(_) => 0,
        }
    }

    pub(crate) fn flush_log(&mut self) {
        let _ = self.bus().flush_log();
    }
}

// ---------------------------------------------------------------------------------------------
// Firmware process

pub(crate) struct Firmware {
    child: Option<Child>,
    pub(crate) timing: PathBuf,
}

impl Firmware {
    pub(crate) fn spawn(
        path: &Path,
        opts: &RunOptions,
        timing: PathBuf,
        log: Option<(PathBuf, PathBuf)>,
        out: PathBuf,
    ) -> anyhow::Result<Self> {
        if !path.exists() {
            bail!(
                "firmware binary {} not found (build it with `cargo build -p firmware-linux`, or pass --firmware PATH / --connect)",
                path.display()
            );
        }
        let mut cmd = Command::new(path);
        match &opts.bus {
            BusChoice::Userspace(n) => cmd.args(["--bus", n]),
            BusChoice::SocketCan(i) => cmd.args(["--can", i]),
        };
        cmd.args([
            "--mode",
            if opts.mode == Mode::Lockstep {
                "lockstep"
            } else {
                "realtime"
            },
        ])
        .args(["--rate", &format!("{}", opts.rate_hz)])
        .arg("--timing-out")
        .arg(&timing)
        .args([
            "--idle-timeout",
            &format!("{}", opts.firmware_idle_timeout_s),
        ])
        .stdin(Stdio::null());
        // The firmware's own candump log and its controller trace: for the trials that keep
        // artifacts only (both grow by ~1 MB per simulated second).
        if let Some((log, trace)) = &log {
            cmd.arg("--log").arg(log).arg("--trace").arg(trace);
        }
        let out_file = File::create(&out).with_context(|| format!("creating {}", out.display()))?;
        let err_file = out_file.try_clone()?;
        cmd.stdout(out_file).stderr(err_file);
        let child = cmd
            .spawn()
            .with_context(|| format!("starting {}", path.display()))?;
        Ok(Self {
            child: Some(child),
            timing,
        })
    }

    /// `Some(status)` once the process has exited.
    pub(crate) fn exited(&mut self) -> Option<String> {
        let c = self.child.as_mut()?;
        match c.try_wait() {
            Ok(Some(s)) => {
                self.child = None;
                Some(s.to_string())
            }
            _ => None,
        }
    }

    /// SIGTERM, up to 3 s for it to write its timing JSON and exit, then SIGKILL.
    pub(crate) fn stop(&mut self) -> String {
        let Some(mut c) = self.child.take() else {
            return "already exited".into();
        };
        if let Ok(Some(s)) = c.try_wait() {
            return format!("exited by itself: {s}");
        }
        let pid = nix::unistd::Pid::from_raw(c.id() as i32);
        let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(3) {
            if let Ok(Some(s)) = c.try_wait() {
                return format!("stopped by SIGTERM: {s}");
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = c.kill();
        let s = c
            .wait()
            .map(|s| s.to_string())
            .unwrap_or_else(|e| e.to_string());
        format!("killed after SIGTERM timeout: {s}")
    }
}

impl Drop for Firmware {
    fn drop(&mut self) {
        // Never leave a process behind, whatever path left the run.
        if self.child.is_some() {
            let _ = self.stop();
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Uploads

pub(crate) fn config_bytes(cfg: &Config) -> anyhow::Result<Vec<u8>> {
    let mut buf = vec![0u8; 4096];
    let n =
        table::encode_config(cfg, &mut buf).map_err(|e| anyhow::anyhow!("encoding config: {e}"))?;
    buf.truncate(n);
    Ok(buf)
}

pub(crate) fn upload(
    link: &mut Link,
    kind: TableKind,
    version: u16,
    bytes: &[u8],
    timeout: Duration,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    let msgs: Vec<Message> = table::upload(kind, version, bytes)
        .map_err(|e| anyhow::anyhow!("preparing {kind:?} upload: {e}"))?
        .collect();
    // The whole upload is sent again every RESEND until an answer: on SocketCAN nobody can
    // tell whether the just-started firmware has opened its socket yet (frames before that
    // are lost), and a lost frame on a real bus costs one resend, not the trial. A repeated
    // upload of the same version is harmless: the receiver restarts on every TableBegin.
    const RESEND: Duration = Duration::from_millis(1000);
    let deadline = Instant::now() + timeout;
    let mut next_send = Instant::now();
    while Instant::now() < deadline && !stop.load(Ordering::Relaxed) {
        if Instant::now() >= next_send {
            for m in &msgs {
                link.send(m)?;
            }
            next_send = Instant::now() + RESEND;
        }
        match link.recv(Duration::from_millis(50))? {
            Some(Message::TableAck(a)) if a.version == version && a.kind == kind => return Ok(()),
            Some(Message::TableNack(n)) if n.version == version => {
                bail!(
                    "firmware rejected the {kind:?} upload v{version}: {:?}",
                    n.reason
                )
            }
            _ => {}
        }
    }
    bail!("no answer to the {kind:?} upload v{version} within {timeout:?}")
}

// ---------------------------------------------------------------------------------------------
// The trial

/// The poses and joint configurations a trial starts from.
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

struct TrialOut {
    report: TrialReport,
    samples: Vec<Sample>,
    experts: Vec<Expert>,
    cfg: Config,
    aborted: Option<String>,
}

pub(crate) fn to_f32<const N: usize>(a: [f64; N]) -> [f32; N] {
    a.map(|x| x as f32)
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
    let cov_pb = super::sources::cov_from_upper(&s.cov_upper);
    let l = x.log(&mu);
    let w = Vector6::from_fn(|i, _| f64::from(cfg.k_pb[i]) * l[i]);
    let p_pb = cov_pb.try_inverse()?;
    let p_vs = vs.try_inverse()?;
    let sigma = (p_pb + p_vs).try_inverse()?;
    let share = sigma * p_pb * w;
    Some(share.fixed_rows::<3>(0).norm())
}

/// Takes one message from the firmware: torque commands to the drives, telemetry and status
/// into the trial's figures.
fn handle(
    m: &Message,
    remote: &mut ArmNode,
    input: &mut ArmNode,
    f_vf: &mut f64,
    max_vf: &mut f64,
    fw_errors: &mut Option<u32>,
) {
    match m {
        Message::TorqueCommand(_) => {
            remote.receive(m);
            input.receive(m);
        }
        Message::Telemetry(t) => {
            let f = Vector3::new(
                f64::from(t.wrench[0]),
                f64::from(t.wrench[1]),
                f64::from(t.wrench[2]),
            );
            *f_vf = f.norm();
            *max_vf = max_vf.max(*f_vf);
        }
        Message::Status(s) if s.node == NodeRole::Controller => *fw_errors = Some(s.errors),
        _ => {}
    }
}

#[allow(clippy::too_many_lines)]
fn run_trial(
    opts: &mut RunOptions,
    link: &mut Link,
    index: u32,
    seed: u64,
    table_samples: Option<&[TrajectorySample]>,
    vision_name: Option<String>,
    trajectory_name: Option<String>,
) -> anyhow::Result<TrialOut> {
    let stop = opts.stop.clone();
    // The link lives across trials: count this trial's share only.
    let (tx0, rx0, err0, drop0) = (
        link.tx,
        link.rx,
        link.reasm.counters().errors(),
        link.dropped(),
    );
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let target = cubesat::connector(opts.target)
        .with_context(|| format!("no connector {} in the scenario", opts.target))?;
    let period = 1.0 / opts.rate_hz;
    let reg = Pose::identity();
    let yaw0 = rng.gen_range(-opts.operator.initial_yaw..=opts.operator.initial_yaw);
    let fwf = opts.firmware_frames;
    let start = start_configuration(yaw0, &reg, &fwf)?;
    let mut remote = ArmNode::remote(start.remote_q);
    let mut input = ArmNode::input(start.input_q);
    let mut board = Backplane::default();
    let lead = if opts.fixtures == Fixtures::Multimodal {
        cubesat::connectors().into_iter().find(|c| c.damaged)
    } else {
        None
    };
    let mut operator = Operator::new(opts.operator, reg, target, lead, input.tcp().0, &mut rng);

    // Firmware process for this trial.
    let out = opts.out.clone();
    let tag = if index == 0 {
        String::new()
    } else {
        format!("-{seed}")
    };
    let mut fw = match &opts.firmware {
        FirmwareLaunch::Spawn(path) => Some(Firmware::spawn(
            path,
            opts,
            out.join(format!("timing{tag}.json")),
            (index == 0 && opts.artifacts)
                .then(|| (out.join("firmware.log"), out.join("trace.csv"))),
            out.join(format!("firmware{tag}.out")),
        )?),
        FirmwareLaunch::Connect => None,
    };
    if !link.wait_for_peer(opts.join_timeout)? {
        bail!(
            "the firmware did not join the bus within {:?}",
            opts.join_timeout
        );
    }
    link.drain()?;

    // Configuration and table uploads.
    let enable = opts.fixtures.enable();
    let cfg = Config {
        enable,
        x_targ: to_f32(fwf.to_fw(&cubesat::x_targ()).to_array()),
        input_to_remote: to_f32(reg.to_array()),
        remote_tool: to_f32(fwf.remote_tool.to_array()),
        input_tool: to_f32(fwf.input_tool.to_array()),
        period: period as f32,
        l_xyz: opts.gate_length as f32,
        ..Config::default()
    };
    let version = (index % 0xFFFE) as u16 + 1;
    let upload_timeout = Duration::from_secs(15);
    upload(
        link,
        TableKind::Config,
        version,
        &config_bytes(&cfg)?,
        upload_timeout,
        &stop,
    )?;
    let table_used = match (enable.trajectory, table_samples) {
        (true, Some(t)) => {
            let t: Vec<TrajectorySample> = t.iter().map(|s| fwf.sample_to_fw(s)).collect();
            let mut buf = vec![0u8; table::TRAJECTORY_TABLE_MAX_LEN + 16];
            let n = table::encode_table(&t, &mut buf)
                .map_err(|e| anyhow::anyhow!("encoding table: {e}"))?;
            upload(
                link,
                TableKind::Trajectory,
                version,
                &buf[..n],
                upload_timeout,
                &stop,
            )?;
            Some(t)
        }
        _ => None,
    };

    let max_ticks = (opts.max_time_s * opts.rate_hz).ceil() as u64;
    let cam_every = (opts.rate_hz / opts.camera_hz).round().max(1.0) as u64;
    let bar = if opts.progress && opts.trials == 1 {
        let b = ProgressBar::new(max_ticks);
        b.set_style(
            ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} ticks {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b.set_prefix(format!("seed {seed}"));
        b
    } else {
        ProgressBar::hidden()
    };

    let mut samples = Vec::new();
    let mut experts: Vec<Expert> = Vec::new();
    let mut jams: Vec<JamRecord> = Vec::new();
    let mut last_state = ContactState::Free;
    let mut f_vf = 0.0f64;
    let mut max_vf = 0.0f64;
    let mut traj_share: Option<f64> = None;
    let mut fw_errors: Option<u32> = None;
    let mut manip_start: Option<f64> = None;
    let mut outcome = None;
    let mut aborted: Option<String> = None;
    let mut late = 0u64;
    let mut ticks = 0u64;
    let mut last_cmd_tick = 0u32;
    let manip_z = cubesat::BOARD_CENTRE[2] + cubesat::MANIPULATION_START_HEIGHT;
    let mut vision = opts.vision_source.take();

    for k in 1..=max_ticks {
        let (t, t_us) = match link.begin_tick(&stop, &mut fw, k, period) {
            Ok(tick) => tick,
            Err(why) => {
                aborted = Some(why);
                break;
            }
        };
        ticks = k;
        let (x_remote, _) = remote.tcp();

        // Camera frame.
        if let Some(v) = vision.as_mut()
            && (k - 1) % cam_every == 0
        {
            experts = v.step(&x_remote, t, &mut rng)?;
            for (seq, e) in experts.iter().enumerate() {
                link.send(&Message::VisionExpert(VisionExpert {
                    id: e.id,
                    seq: seq as u8,
                    stamp_us: t_us,
                    mean: to_f32(fwf.to_fw(&e.mean).to_array()),
                    cov_upper: cov_upper(&fwf.cov_to_fw(&e.mean, &e.cov)),
                }))?;
            }
            link.send(&Message::VisionFrameEnd(VisionFrameEnd {
                count: experts.len() as u8,
                stamp_us: t_us,
            }))?;
        }

        match opts.mode {
            Mode::Lockstep => {
                link.send(&Message::Sync(Sync {
                    tick: k as u32,
                    time_us: t_us,
                }))?;
                link.send(&remote.joint_state(k as u32))?;
                link.send(&input.joint_state(k as u32))?;
                let deadline = Instant::now() + opts.peer_timeout;
                while !(remote.has_fresh_command() && input.has_fresh_command()) {
                    let left = deadline.saturating_duration_since(Instant::now());
                    if left.is_zero() || stop.load(Ordering::Relaxed) {
                        break;
                    }
                    if let Some(m) = link.recv(left.min(Duration::from_millis(100)))? {
                        handle(
                            &m,
                            &mut remote,
                            &mut input,
                            &mut f_vf,
                            &mut max_vf,
                            &mut fw_errors,
                        );
                    } else if let Some(s) = fw.as_mut().and_then(Firmware::exited) {
                        aborted = Some(format!("firmware exited: {s}"));
                        break;
                    }
                }
                if aborted.is_some() {
                    break;
                }
                if !(remote.has_fresh_command() && input.has_fresh_command()) {
                    if stop.load(Ordering::Relaxed) {
                        continue;
                    }
                    aborted = Some(format!(
                        "the firmware stopped answering (no torque commands for tick {k} within {:?})",
                        opts.peer_timeout
                    ));
                    break;
                }
            }
            Mode::Realtime => {
                // Wait for the cycle marker: the input arm's command (sent after the remote's).
                let deadline = Instant::now() + opts.peer_timeout;
                let mut got = false;
                while Instant::now() < deadline && !stop.load(Ordering::Relaxed) {
                    if let Some(m) = link.recv(Duration::from_millis(50))? {
                        if let Message::TorqueCommand(c) = &m {
                            let low = u32::from(c.tick) & 0xFFFF;
                            let delta =
                                (low.wrapping_sub(last_cmd_tick & 0xFFFF) & 0xFFFF) as u16 as i16;
                            last_cmd_tick = last_cmd_tick.wrapping_add_signed(i32::from(delta));
                            got = c.arm == Arm::Input;
                        }
                        handle(
                            &m,
                            &mut remote,
                            &mut input,
                            &mut f_vf,
                            &mut max_vf,
                            &mut fw_errors,
                        );
                        if got {
                            break;
                        }
                    }
                }
                // Catch up: take everything already queued, so the newest command is applied
                // (a simulator that falls behind the firmware's clock must not work through a
                // growing backlog of stale commands; the cycles it skips count as late).
                while got && let Some(m) = link.recv(Duration::ZERO)? {
                    if let Message::TorqueCommand(c) = &m
                        && c.arm == Arm::Input
                    {
                        late += 1;
                    }
                    if let Message::TorqueCommand(c) = &m {
                        let low = u32::from(c.tick) & 0xFFFF;
                        let delta =
                            (low.wrapping_sub(last_cmd_tick & 0xFFFF) & 0xFFFF) as u16 as i16;
                        last_cmd_tick = last_cmd_tick.wrapping_add_signed(i32::from(delta));
                    }
                    handle(
                        &m,
                        &mut remote,
                        &mut input,
                        &mut f_vf,
                        &mut max_vf,
                        &mut fw_errors,
                    );
                }
                if !got {
                    if stop.load(Ordering::Relaxed) {
                        continue;
                    }
                    aborted = Some(format!(
                        "no torque command from the firmware within {:?}",
                        opts.peer_timeout
                    ));
                    break;
                }
            }
        }
        let cycle_start = Instant::now();

        // Physics: operator on the input handle, contact on the remote TCP.
        let (x_in, v_in) = input.tcp();
        let obs = Observation {
            t,
            remote: x_remote,
            handle: x_in,
            handle_twist: v_in,
            inserted: outcome.is_some(),
        };
        let w_hand = operator.step(&obs, period, &mut rng);
        let mut contact_force = 0.0f64;
        remote.step(period, opts.substeps, |x, v| {
            let w = board.wrench(x, v);
            contact_force = w[2].max(0.0);
            w
        });
        input.step(period, opts.substeps, |_, _| w_hand);
        let (x_remote, _) = remote.tcp();

        if manip_start.is_none() && x_remote.position.z <= manip_z {
            manip_start = Some(t);
        }
        let state = board.state();
        if let ContactState::Jammed { connector, reason } = state
            && !matches!(last_state, ContactState::Jammed { .. })
        {
            jams.push(JamRecord {
                t,
                connector,
                reason,
            });
        }
        last_state = state;
        if let (Some(tab), false) = (table_used.as_deref(), experts.is_empty()) {
            let near = (x_remote.position - target.contact().position).norm() < 0.01;
            if near && k % 10 == 0 {
                let e = experts.iter().min_by(|a, b| {
                    (a.mean.position - x_remote.position)
                        .norm()
                        .total_cmp(&(b.mean.position - x_remote.position).norm())
                });
                if let Some(e) = e
                    && let Some(s) = trajectory_share(
                        &cfg,
                        &fwf.to_fw(&x_remote),
                        tab,
                        &fwf.cov_to_fw(&e.mean, &e.cov),
                    )
                {
                    traj_share = Some(traj_share.map_or(s, |m: f64| m.max(s)));
                }
            }
        }
        if k % 10 == 0 {
            let fc = match state {
                ContactState::Free => 0.0,
                _ => contact_force,
            };
            samples.push(Sample {
                t,
                p: x_remote.position.into(),
                f_vf,
                f_contact: fc,
                handle: input.tcp().0.position.into(),
                phase: operator.phase(),
            });
        }
        if k % 100 == 0 {
            bar.set_position(k);
            bar.set_message(format!(
                "{:?} z={:.1} mm",
                operator.phase(),
                (x_remote.position.z - cubesat::BOARD_CENTRE[2]) * 1e3
            ));
        }
        if opts.mode == Mode::Realtime {
            if cycle_start.elapsed().as_secs_f64() > period {
                late += 1;
            }
            link.send(&remote.joint_state(last_cmd_tick))?;
            link.send(&input.joint_state(last_cmd_tick))?;
        }
        if let Some(o) = board.insertion(&x_remote) {
            outcome = Some((o, t));
            break;
        }
    }
    bar.finish_and_clear();
    opts.vision_source = vision;

    // Stop the firmware and read its timing.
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

    let sim_time = ticks as f64 * period;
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
    let dropped = link.dropped().saturating_sub(drop0);
    let report = TrialReport {
        scenario: "cubesat".into(),
        seed,
        bus: opts.bus.label(),
        mode: if opts.mode == Mode::Lockstep { "lockstep" } else { "realtime" }.into(),
        fixtures: opts.fixtures.name().into(),
        fixtures_enabled: FixturesEnabled {
            vision: enable.vision,
            trajectory: enable.trajectory,
        },
        vision_source: vision_name,
        trajectory_source: table_used.as_ref().and(trajectory_name),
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
        sim_time_s: sim_time,
        max_vf_force_n: max_vf,
        trajectory_force_near_target_n: traj_share,
        trajectory_force_source: "host estimate of eq. (16): Σ̂ Σ_PB⁻¹ w_PB with the nearest table sample and the nearest expert's covariance, within 1 cm of the target (telemetry carries only the fused wrench)".into(),
        max_contact_force_n: board.max_normal_force,
        ticks,
        deadline_misses: timing.deadline_misses.unwrap_or(0) + late,
        frames_tx: link.tx - tx0,
        frames_rx: link.rx - rx0,
        frame_errors: u64::from(link.reasm.counters().errors().wrapping_sub(err0))
            + u64::from(fw_errors.unwrap_or(0)),
        firmware_frame_errors: fw_errors,
        bus_dropped: dropped,
        tick_compute_us: timing.tick_compute_us,
        attempts: operator.attempts(),
        jams,
        operator_events: operator.events().to_vec(),
        firmware_exit,
    };
    Ok(TrialOut {
        report,
        samples,
        experts,
        cfg,
        aborted,
    })
}

/// Runs all trials and writes `report.json`, `bus.log` (first trial) and the plots into
/// `opts.out`.
///
/// # Errors
/// Setup failures: output directory, bus, firmware binary, rejected uploads.
pub fn run(opts: &mut RunOptions) -> anyhow::Result<RunReport> {
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating {}", opts.out.display()))?;
    signal_hook::flag::register(signal_hook::consts::SIGINT, opts.stop.clone())?;
    signal_hook::flag::register(signal_hook::consts::SIGTERM, opts.stop.clone())?;
    if opts.vision_source.is_none()
        && let Some(p) = &opts.detections
    {
        opts.vision_source = Some(Box::new(FileVision::open(p)?));
    }
    if opts.trajectory_source.is_none()
        && let Some(p) = &opts.table
    {
        opts.trajectory_source = Some(Box::new(FileTrajectory::new(p)));
    }
    // Without files: the real pipelines (rendered camera + Alg. 1; learned GMR table).
    let wanted = opts.fixtures.enable();
    if wanted.vision && opts.vision_source.is_none() {
        opts.vision_source = Some(Box::new(super::live_sources::PerceptionVision::with_rate(
            opts.camera_hz,
        )));
    }
    if wanted.trajectory && opts.trajectory_source.is_none() {
        opts.trajectory_source = Some(Box::new(super::live_sources::LearnedTrajectory::new(
            shared::wire::table::TRAJECTORY_CAPACITY,
        )));
    }
    let enable = opts.fixtures.enable();
    if !enable.vision {
        opts.vision_source = None;
    } else if opts.vision_source.is_none() {
        eprintln!(
            "host-sim: no vision source (--detections FILE): the visual-servoing fixture gets no experts in this run"
        );
    }
    if enable.trajectory && opts.trajectory_source.is_none() {
        eprintln!(
            "host-sim: no trajectory table (--table FILE): the trajectory fixture is inactive in this run"
        );
    }
    let vision_name = opts.vision_source.as_ref().map(|v| v.name());
    let trajectory_name = opts.trajectory_source.as_ref().map(|t| t.name());

    let mut link = Link::open(&opts.bus)?;
    let bar = if opts.progress && opts.trials > 1 {
        let b = ProgressBar::new(u64::from(opts.trials));
        b.set_style(
            ProgressStyle::with_template("trials [{bar:30}] {pos}/{len} {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b
    } else {
        ProgressBar::hidden()
    };
    let mut reports = Vec::new();
    let mut aborted = None;
    let mut successes = 0;
    for i in 0..opts.trials {
        let seed = opts.seed.wrapping_add(u64::from(i));
        let table = match opts.trajectory_source.as_mut() {
            Some(t) if enable.trajectory => Some(t.table(seed)?),
            _ => None,
        };
        let log_this = i == 0 && opts.artifacts;
        if log_this {
            let f = File::create(opts.out.join("bus.log")).context("creating bus.log")?;
            link.set_log(Box::new(BufWriter::new(f)))?;
        }
        let t = run_trial(
            opts,
            &mut link,
            i,
            seed,
            table.as_deref(),
            vision_name.clone(),
            trajectory_name.clone(),
        );
        if log_this {
            link.set_log(Box::new(io::sink()))?;
        }
        let t = t?;
        if log_this {
            plots::write_all(&opts.out, &t.samples, opts.target, &t.cfg, &t.experts)?;
        }
        successes += usize::from(t.report.success);
        reports.push(t.report);
        bar.inc(1);
        bar.set_message(format!("{successes} inserted"));
        if t.aborted.is_some() {
            aborted = t.aborted;
            break;
        }
    }
    bar.finish_and_clear();
    let report = RunReport::new(reports, aborted).context("no trial ran")?;
    let json = serde_json::to_string_pretty(&report)?;
    std::fs::write(opts.out.join("report.json"), json).context("writing report.json")?;
    Ok(report)
}
