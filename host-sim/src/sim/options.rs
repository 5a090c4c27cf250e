//! What a `host-sim run` is told: the firmware, the bus, the condition, the limits.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use shared::config::FixtureEnable;
use shared_host::any::BusSpec;

use super::frames::FirmwareFrames;
use super::operator::OperatorParams;
use super::sources::{TrajectorySource, VisionSource};
use crate::scenario::cubesat;

/// How the firmware is reached.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum FirmwareLaunch {
    /// Start this binary, one process per trial.
    Spawn(PathBuf),
    /// One is already running on the bus.
    Connect,
    /// The PIL image `vf-pil` on this QEMU board (`mps2-an386`, `mps2-an500`), one QEMU per
    /// trial, bridged to the bus over its UART (`docs/deploy.md, Processor in the loop`).
    Qemu {
        /// The QEMU machine.
        board: String,
        /// The image.
        elf: PathBuf,
        /// UARTs the simulator's bytes are striped over (1–4).
        lanes: u32,
    },
}

/// The key that authenticates the simulator's commands (`docs/security.md`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum RunKey {
    /// A fresh random key per run, handed to the firmware the run starts.
    Generate,
    /// A key file shared with the firmware (`--key`).
    File(PathBuf),
    /// The public all-zero key (`--insecure-no-auth`): nothing is authenticated.
    Insecure,
}

/// Who drives time (the firmware's `--mode`).
pub(crate) use shared_host::harness::LoopMode as Mode;

/// The conditions of seed 000 Table I.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Fixtures {
    /// No fixture.
    None,
    /// Probabilistic visual servoing.
    Vision,
    /// Probabilistic multi-modal (vision + trajectory, PoE).
    Multimodal,
}

impl Fixtures {
    pub(crate) fn name(self) -> &'static str {
        match self {
            Fixtures::None => "none",
            Fixtures::Vision => "vision",
            Fixtures::Multimodal => "multimodal",
        }
    }

    pub(crate) fn enable(self) -> FixtureEnable {
        match self {
            Fixtures::None => FixtureEnable::NONE,
            Fixtures::Vision => FixtureEnable::VISION,
            Fixtures::Multimodal => FixtureEnable::MULTIMODAL,
        }
    }
}

/// Everything a run needs.
pub(crate) struct RunOptions {
    /// Firmware process.
    pub firmware: FirmwareLaunch,
    /// The key.
    pub key: RunKey,
    /// The key once resolved ([`RunOptions::resolve_key`], at the start of a run).
    pub(crate) auth: Option<std::sync::Arc<super::auth::RunAuth>>,
    /// Bus.
    pub bus: BusSpec,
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
    /// How long to wait for a firmware answer before declaring it dead (in lockstep: for the
    /// commands of one tick, resends included).
    pub peer_timeout: Duration,
    /// Lockstep: send a tick's `Sync` and joint states again when the firmware has not
    /// answered them for this long (a restarted firmware joined after they went out).
    pub resend_after: Duration,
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
    /// How the trial's uploads wait for acknowledgements and resend.
    pub upload_policy: shared_host::harness::UploadPolicy,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            firmware: FirmwareLaunch::Connect,
            key: RunKey::Generate,
            auth: None,
            bus: BusSpec::Userspace("vfsim".into()),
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
            resend_after: Duration::from_millis(200),
            join_timeout: Duration::from_secs(15),
            firmware_idle_timeout_s: 30.0,
            stop: Arc::new(AtomicBool::new(false)),
            artifacts: true,
            firmware_frames: FirmwareFrames::sim_tools(),
            upload_policy: shared_host::harness::UploadPolicy::default(),
        }
    }
}

impl RunOptions {
    /// Slows the engine's waits to a firmware behind a slow link: the PIL image's UART takes
    /// about 10 kB/s (`docs/deploy.md, Processor in the loop`), so a camera-frame tick's 3 kB take a quarter of a
    /// second and an upload seconds. A resent tick would make the firmware run an extra tick
    /// (engine docs) and change the trial, so the resend waits longer than any tick takes.
    pub(crate) fn for_slow_link(&mut self) {
        self.peer_timeout = self.peer_timeout.max(std::time::Duration::from_secs(60));
        self.resend_after = self.resend_after.max(std::time::Duration::from_secs(30));
        self.join_timeout = self.join_timeout.max(std::time::Duration::from_secs(60));
        self.upload_policy.timeout = self
            .upload_policy
            .timeout
            .max(std::time::Duration::from_secs(120));
        self.upload_policy.resend = self
            .upload_policy
            .resend
            .max(std::time::Duration::from_secs(20));
        self.upload_policy.max_resend = self
            .upload_policy
            .max_resend
            .max(std::time::Duration::from_secs(40));
    }

    /// Resolves the run's key once (generating one where asked) and returns it.
    ///
    /// # Errors
    /// As [`super::auth::RunAuth::resolve`].
    pub(crate) fn resolve_key(&mut self) -> anyhow::Result<std::sync::Arc<super::auth::RunAuth>> {
        if let Some(a) = &self.auth {
            return Ok(a.clone());
        }
        let a = std::sync::Arc::new(super::auth::RunAuth::resolve(&self.key)?);
        self.auth = Some(a.clone());
        Ok(a)
    }
}

/// `vf-firmware` beside the running executable, built first under cargo
/// ([`shared_host::harness::workspace_binary`]), so the run command works on a fresh clone and
/// never runs a stale firmware.
///
/// # Errors
/// The executable's path cannot be read, or building the firmware failed.
pub(crate) fn default_firmware_path() -> anyhow::Result<PathBuf> {
    Ok(shared_host::harness::workspace_binary(
        "firmware-linux",
        "vf-firmware",
    )?)
}
