//! `host-sim run`: the arguments, and the summary printed at the end.
use std::path::PathBuf;

use clap::{Args, ValueEnum};

use shared::config::GuideWeighting;

use super::pick_place::{self, GuideSet, PickPlaceOptions};
use shared_host::any::BusSpec;

use super::frames::FirmwareFrames;
use super::operator::{OperatorParams, OperatorVariant};
use super::options::{self, FirmwareLaunch, Fixtures, Mode, RunKey, RunOptions};
use super::pick_place::PickPlaceReport;
use super::report::RunReport;
use super::runner;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

/// Arguments of `host-sim run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Which scenario: seed 000's CubeSat insertion (teleoperation) or seed 001's
    /// pick-and-place (direct co-manipulation with a library of guides).
    #[arg(long, value_enum, default_value_t = ScenarioArg::Cubesat)]
    pub scenario: ScenarioArg,
    /// `pick-place`: which guides are uploaded (seed 001 §7.1 pp1/pp2/pp3).
    #[arg(long, value_enum, default_value_t = GuidesArg::Default)]
    pub guides: GuidesArg,
    /// `pick-place`: hard (eq. (20)–(21)) or soft (eq. (22)–(23)) weighting of the guides.
    #[arg(long, value_enum, default_value_t = WeightingArg::Soft)]
    pub guide_weighting: WeightingArg,
    /// Path of the firmware host binary (default: `vf-firmware` next to this executable).
    #[arg(long, value_name = "PATH", conflicts_with = "connect")]
    pub firmware: Option<PathBuf>,
    /// Connect to a firmware already running on the bus instead of starting one (needs the
    /// firmware's `--key`).
    #[arg(long)]
    pub connect: bool,
    /// Which firmware the run starts: `process` (`vf-firmware`, the default) or the PIL image
    /// `vf-pil` under QEMU on a board, `qemu:mps2-an386` (Cortex-M4F) or `qemu:mps2-an500`
    /// (Cortex-M7), its CAN frames bridged over the emulated UART (`docs/deploy.md, Processor in the loop`). The PIL
    /// target writes `pil-timing.json` (instructions per tick) beside `report.json`.
    #[arg(long, value_name = "TARGET", default_value = "process", value_parser = firmware_target, conflicts_with = "connect")]
    pub firmware_target: FirmwareTarget,
    /// With `--firmware-target qemu:…`: the image (default
    /// `target/deploy/<board>/vf-pil.elf`, built by `scripts/deploy-build.sh <board>`).
    #[arg(long, value_name = "PATH")]
    pub pil_elf: Option<PathBuf>,
    /// With `--firmware-target qemu:…`: how many of the board's UARTs (1–4) carry the
    /// simulator's bytes to the image, striped byte by byte (QEMU takes one byte per UART at
    /// a time: four carry about twice as much as one). The image answers on UART0.
    #[arg(long, value_name = "N", default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=4))]
    pub pil_lanes: u32,
    /// The AES key file shared with the firmware (32 hex digits, mode 600). Default: a fresh
    /// key per run, handed to the firmware the run starts.
    #[arg(long, value_name = "FILE")]
    pub key: Option<PathBuf>,
    /// Sign commands with the public all-zero key (the firmware must run with
    /// `--insecure-no-auth`): anyone on the bus could command the robot.
    #[arg(long, conflicts_with = "key")]
    pub insecure_no_auth: bool,
    /// Name of the userspace bus (default: a fresh name per run; with --connect, "vf", the
    /// firmware's default).
    #[arg(long, value_name = "NAME", conflicts_with = "can")]
    pub bus: Option<String>,
    /// Use SocketCAN on this interface (e.g. vcan0) instead of the userspace bus.
    #[arg(long, value_name = "IFACE")]
    pub can: Option<String>,
    /// Run in real time (the firmware's clock drives the cycle) instead of lockstep.
    #[arg(long)]
    pub realtime: bool,
    /// Seed of the (first) trial: operator, noise, initial yaw.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Number of seeded trials (seeds `seed, seed+1, …`), at least one.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    pub trials: u32,
    /// Which fixtures are on (the conditions of seed 000 Table I).
    #[arg(long, value_enum, default_value_t = FixturesArg::Multimodal)]
    pub fixtures: FixturesArg,
    /// Output directory.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// Control rate (Hz), 100 to 20000: the firmware's compiled envelope allows control
    /// periods up to 10 ms and refuses a configuration with a longer one.
    #[arg(long, default_value_t = 1000.0, value_parser = control_rate)]
    pub rate: f64,
    /// Longest simulated time of one trial (s) before it fails with `timeout`.
    #[arg(long, default_value_t = 90.0)]
    pub max_time: f64,
    /// Vision detections to replay (JSON, see `sim::sources::FileVision`).
    #[arg(long, value_name = "FILE")]
    pub detections: Option<PathBuf>,
    /// Trajectory table to upload (`.bin` = encoded table bytes, `.json` = samples).
    #[arg(long, value_name = "FILE")]
    pub table: Option<PathBuf>,
    /// The connector the operator intends.
    #[arg(long, default_value_t = 'F')]
    pub target: char,
    /// Camera frame rate of the live perception (Hz). Lower rates make vision trials cheaper
    /// (rendering dominates their wall time) at the cost of staler experts.
    #[arg(long, default_value_t = 30.0, value_parser = positive_hz)]
    pub camera_hz: f64,
    /// Length scale `l_x = l_y = l_z` of the vision gates, eq. (8) of seed 000 (m). The
    /// default suits this board's 30 mm connector pitch (`scenario::cubesat::GATE_LENGTH`
    /// says why it is not the paper's 0.06 m).
    #[arg(long, default_value_t = crate::scenario::cubesat::GATE_LENGTH, value_parser = positive_length)]
    pub gate_length: f64,
    /// Integration substeps per control period.
    #[arg(long, default_value_t = 4)]
    pub substeps: usize,
    /// What the firmware takes as the arms' end effectors, sent in its configuration: `tool`
    /// (the simulator's tools: connector face and handle, where seed 000 defines the
    /// fixtures) or `flange` (identity tools; the simulator converts every pose it sends).
    #[arg(long, value_enum, default_value_t = FirmwareTcp::Tool)]
    pub firmware_tcp: FirmwareTcp,
    /// How long the firmware may leave a tick unanswered (s) before the run is aborted; in
    /// lockstep the tick is sent again every 200 ms meanwhile (a restarted firmware needs it).
    #[arg(long, default_value_t = 3.0, value_parser = positive_seconds)]
    pub peer_timeout: f64,
    /// Do not draw a progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// The simulated operator (CubeSat): the calibrated one, or a variant for a sensitivity
    /// analysis (`baseline`, `no-trust`, `noise-half`, `noise-double`, `slow`, `fast`).
    #[arg(long, default_value = "baseline", value_parser = OperatorVariant::parse)]
    pub operator_variant: OperatorVariant,
    /// Write only `report.json`: no `bus.log`, traces or plots of the first trial.
    #[arg(long)]
    pub no_artifacts: bool,
}

/// The slowest control rate the firmware's envelope accepts: its longest period is 10 ms.
const MIN_RATE_HZ: f64 = 100.0;
/// The fastest rate `vf-firmware` runs (its own `--rate` limit).
const MAX_RATE_HZ: f64 = 20_000.0;

/// A control rate in [100, 20000] Hz.
fn control_rate(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && (MIN_RATE_HZ..=MAX_RATE_HZ).contains(&v) => Ok(v),
        Ok(v) if v.is_finite() && v > 0.0 && v < MIN_RATE_HZ => Err(format!(
            "{v} Hz is below {MIN_RATE_HZ} Hz: the firmware's envelope allows control periods up to 10 ms, so it would refuse the configuration"
        )),
        Ok(v) => Err(format!(
            "{v} is not a control rate in [{MIN_RATE_HZ}, {MAX_RATE_HZ}] Hz"
        )),
        Err(e) => Err(e.to_string()),
    }
}

/// `--firmware-target`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FirmwareTarget {
    /// `vf-firmware`, a Linux process.
    Process,
    /// The PIL image on this QEMU board.
    Qemu(String),
}

fn firmware_target(s: &str) -> Result<FirmwareTarget, String> {
    match s {
        "process" => Ok(FirmwareTarget::Process),
        _ => match s.strip_prefix("qemu:") {
            Some(b) if shared_host::harness::qemu::BOARDS.contains(&b) => {
                Ok(FirmwareTarget::Qemu(b.into()))
            }
            _ => Err(format!(
                "{s:?} is not a firmware target: `process` or `qemu:<board>` with a board of {:?}",
                shared_host::harness::qemu::BOARDS
            )),
        },
    }
}

/// A duration in (0, 3600] s.
fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 3600.0 => Ok(v),
        Ok(v) => Err(format!("{v} is not a duration in (0, 3600] s")),
        Err(e) => Err(e.to_string()),
    }
}

fn positive_hz(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 1000.0 => Ok(v),
        Ok(v) => Err(format!("{v} is not a frame rate in (0, 1000] Hz")),
        Err(e) => Err(e.to_string()),
    }
}

/// A length in (0, 1] m.
fn positive_length(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 1.0 => Ok(v),
        Ok(v) => Err(format!("{v} is not a length in (0, 1] m")),
        Err(e) => Err(e.to_string()),
    }
}

/// `--scenario`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ScenarioArg {
    /// Seed 000: CubeSat subsystem insertion by teleoperation.
    Cubesat,
    /// Seed 001 §7: pick-and-place by co-manipulation with guides.
    PickPlace,
}

/// `--guides`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum GuidesArg {
    /// No guide.
    None,
    /// The expert's default library (one guide per box).
    Default,
    /// A library the simulated user builds with the incremental workflow.
    Personal,
}

/// `--guide-weighting`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum WeightingArg {
    /// Hard guides, eq. (20)–(21).
    Hard,
    /// Soft guides, eq. (22)–(23).
    Soft,
}

/// `--firmware-tcp`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FirmwareTcp {
    /// The firmware's end effector is the flange.
    Flange,
    /// The firmware uses `sim::arm_node::{remote_tool, input_tool}`.
    Tool,
}

/// `--fixtures`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FixturesArg {
    /// No fixture: plain teleoperation.
    None,
    /// Probabilistic visual servoing (seed 000 §IV, Table I).
    Vision,
    /// Probabilistic multi-modal: vision and trajectory fused by the PoE (§V).
    Multimodal,
}

impl RunArgs {
    /// The runner's options.
    ///
    /// # Errors
    /// A firmware path that cannot be derived.
    pub(crate) fn options(self) -> anyhow::Result<RunOptions> {
        let firmware = match (&self.firmware_target, self.connect) {
            (_, true) => FirmwareLaunch::Connect,
            (FirmwareTarget::Qemu(board), false) => {
                if self.firmware.is_some() {
                    anyhow::bail!(
                        "--firmware is the vf-firmware binary; the PIL image is --pil-elf"
                    );
                }
                let elf = self.pil_elf.clone().unwrap_or_else(|| {
                    shared_host::harness::qemu::default_elf(
                        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(".."),
                        board,
                    )
                });
                FirmwareLaunch::Qemu {
                    board: board.clone(),
                    elf,
                    lanes: self.pil_lanes,
                }
            }
            (FirmwareTarget::Process, false) => FirmwareLaunch::Spawn(match self.firmware {
                Some(p) => p,
                None => options::default_firmware_path()?,
            }),
        };
        let slow_link = matches!(firmware, FirmwareLaunch::Qemu { .. });
        let bus = match self.can {
            Some(i) => BusSpec::SocketCan(i),
            None => BusSpec::Userspace(self.bus.unwrap_or_else(|| {
                if self.connect {
                    "vf".into()
                } else {
                    format!("vfsim-{}-{}", std::process::id(), self.seed)
                }
            })),
        };
        let key = match (self.key, self.insecure_no_auth) {
            (Some(p), _) => RunKey::File(p),
            (None, true) => RunKey::Insecure,
            (None, false) if self.connect => anyhow::bail!(
                "--connect needs the running firmware's key: --key FILE (or --insecure-no-auth for a firmware started with it)"
            ),
            (None, false) => RunKey::Generate,
        };
        let mut opts = RunOptions {
            firmware,
            key,
            bus,
            mode: if self.realtime {
                Mode::Realtime
            } else {
                Mode::Lockstep
            },
            seed: self.seed,
            trials: self.trials,
            fixtures: match self.fixtures {
                FixturesArg::None => Fixtures::None,
                FixturesArg::Vision => Fixtures::Vision,
                FixturesArg::Multimodal => Fixtures::Multimodal,
            },
            out: self.out,
            rate_hz: self.rate,
            max_time_s: self.max_time,
            detections: self.detections,
            table: self.table,
            target: self.target.to_ascii_uppercase(),
            substeps: self.substeps.max(1),
            camera_hz: self.camera_hz,
            gate_length: self.gate_length,
            progress: !self.quiet,
            peer_timeout: std::time::Duration::from_secs_f64(self.peer_timeout),
            firmware_frames: match self.firmware_tcp {
                FirmwareTcp::Flange => FirmwareFrames::default(),
                FirmwareTcp::Tool => FirmwareFrames::sim_tools(),
            },
            operator: self.operator_variant.apply(OperatorParams::default()),
            artifacts: !self.no_artifacts,
            ..RunOptions::default()
        };
        if slow_link {
            opts.for_slow_link();
        }
        Ok(opts)
    }
}

/// What a run produced, per scenario.
pub(crate) enum Ran {
    /// The CubeSat insertion.
    Cubesat(RunReport),
    /// Pick-and-place.
    PickPlace(PickPlaceReport),
}

/// Runs the trials `args` describe (Ctrl-C / SIGTERM: `stop`) and writes `report.json`.
///
/// # Errors
/// Setup failures (no firmware, no bus, rejected uploads) and I/O errors; a failed insertion
/// is a result, not an error.
pub(crate) fn run_report(args: RunArgs, stop: Arc<AtomicBool>) -> anyhow::Result<Ran> {
    if args.scenario == ScenarioArg::PickPlace {
        let guides = match args.guides {
            GuidesArg::None => GuideSet::None,
            GuidesArg::Default => GuideSet::Default,
            GuidesArg::Personal => GuideSet::Personal,
        };
        let weighting = match args.guide_weighting {
            WeightingArg::Hard => GuideWeighting::Hard,
            WeightingArg::Soft => GuideWeighting::Soft,
        };
        let mut opts = PickPlaceOptions {
            run: RunOptions {
                stop,
                ..args.options()?
            },
            guides,
            weighting,
            ..PickPlaceOptions::default()
        };
        return Ok(Ran::PickPlace(pick_place::run(&mut opts)?));
    }
    let mut opts = RunOptions {
        stop,
        ..args.options()?
    };
    Ok(Ran::Cubesat(runner::run(&mut opts)?))
}

/// Runs `host-sim run`: the trials, the report, the summary on stdout.
///
/// # Errors
/// Setup failures (no firmware, no bus, rejected uploads) and I/O errors; a failed insertion
/// is a result, not an error.
pub fn run(args: RunArgs) -> anyhow::Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGINT, stop.clone())?;
    signal_hook::flag::register(signal_hook::consts::SIGTERM, stop.clone())?;
    let aborted = match run_report(args, stop)? {
        Ran::PickPlace(report) => {
            crate::outln!("{}", report.summary())?;
            report.aborted
        }
        Ran::Cubesat(report) => {
            crate::outln!("{}", report.summary())?;
            report.aborted
        }
    };
    if let Some(why) = &aborted {
        anyhow::bail!("run aborted: {why}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn firmware_targets_parse_and_bad_ones_say_what_is_allowed() {
        assert_eq!(firmware_target("process"), Ok(FirmwareTarget::Process));
        assert_eq!(
            firmware_target("qemu:mps2-an386"),
            Ok(FirmwareTarget::Qemu("mps2-an386".into()))
        );
        assert_eq!(
            firmware_target("qemu:mps2-an500"),
            Ok(FirmwareTarget::Qemu("mps2-an500".into()))
        );
        let e = firmware_target("qemu:stm32f405").expect_err("no PIL image there");
        assert!(e.contains("mps2-an386"), "{e}");
        assert!(firmware_target("linux").is_err());
    }

    #[test]
    fn rates_outside_the_firmware_envelope_are_refused_with_the_reason() {
        assert_eq!(control_rate("100"), Ok(100.0));
        assert_eq!(control_rate("1000"), Ok(1000.0));
        let e = control_rate("50").expect_err("50 Hz");
        assert!(e.contains("below 100 Hz") && e.contains("10 ms"), "{e}");
        for bad in ["0", "-5", "inf", "NaN", "20001"] {
            assert!(control_rate(bad).is_err(), "{bad}");
        }
        assert!(control_rate("fast").is_err());
    }
}
