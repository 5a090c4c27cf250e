//! `vf-firmware` as a child process: typed arguments, start, SIGTERM then kill, exit status.
//! Every host program that starts the firmware (the simulator, the tests) goes through here,
//! so a new option is added once and a stuck firmware is always reaped.

use std::ffi::OsString;
use std::fmt;
use std::fs::File;
use std::io;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use crate::any::BusSpec;
use crate::timing::{TimingError, TimingReport};

/// Who drives the firmware's ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopMode {
    /// The simulator's `Sync` frames (deterministic).
    Lockstep,
    /// The firmware's own clock at its rate.
    Realtime,
}

impl LoopMode {
    /// The `--mode` value (also the report's `mode`).
    pub fn as_str(self) -> &'static str {
        match self {
            LoopMode::Lockstep => "lockstep",
            LoopMode::Realtime => "realtime",
        }
    }
}

/// Faults the firmware injects into the frames it receives (tests only).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RxFaults {
    /// Probability of dropping a frame.
    pub drop: f64,
    /// Probability of corrupting a frame.
    pub corrupt: f64,
    /// Probability of delivering a frame twice.
    pub duplicate: f64,
    /// Probability of swapping a frame with the next one.
    pub reorder: f64,
    /// Probability of delaying a frame.
    pub delay: f64,
    /// Longest delay, ticks of the firmware's clock.
    pub delay_ticks: u32,
    /// Seed of the injector.
    pub seed: u64,
}

/// How the firmware authenticates commands (`--key FILE` or `--insecure-no-auth`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum KeyArg {
    /// `--key FILE`: the shared AES key ([`crate::keyfile`]).
    File(PathBuf),
    /// `--insecure-no-auth`: the public all-zero key — anyone on the bus can command it.
    InsecureNoAuth,
}

/// The command line of `vf-firmware`, typed.
#[derive(Debug, Clone, PartialEq)]
pub struct FirmwareArgs {
    /// The bus (`--bus NAME` or `--can IFACE`).
    pub bus: BusSpec,
    /// `--mode`.
    pub mode: LoopMode,
    /// `--rate` (Hz).
    pub rate_hz: f64,
    /// `--timing-out`: where the [`TimingReport`] goes on exit.
    pub timing_out: Option<PathBuf>,
    /// `--idle-timeout` (s); the firmware's default when `None`.
    pub idle_timeout_s: Option<f64>,
    /// `--duration` (s, realtime).
    pub duration_s: Option<f64>,
    /// `--log`: the firmware's own candump log.
    pub log: Option<PathBuf>,
    /// `--trace`: the controller trace CSV.
    pub trace: Option<PathBuf>,
    /// `--trace-every`: ticks between two trace rows (the firmware's default when `None`).
    pub trace_every: Option<u64>,
    /// `--fault-drop`, `--fault-corrupt`, `--fault-duplicate`, `--fault-reorder`,
    /// `--fault-delay`, `--fault-delay-ticks`, `--fault-seed`.
    pub faults: Option<RxFaults>,
    /// `--boot-file`: the persistent boot counter.
    pub boot_file: Option<PathBuf>,
    /// `--key` / `--insecure-no-auth`.
    pub key: KeyArg,
}

impl FirmwareArgs {
    /// The firmware on `bus` in `mode` at 1 kHz with `key`, everything else at its defaults.
    pub fn new(bus: BusSpec, mode: LoopMode, key: KeyArg) -> Self {
        Self {
            bus,
            mode,
            rate_hz: 1000.0,
            timing_out: None,
            idle_timeout_s: None,
            duration_s: None,
            log: None,
            trace: None,
            trace_every: None,
            faults: None,
            boot_file: None,
            key,
        }
    }

    /// The arguments as passed to the process.
    pub fn to_args(&self) -> Vec<OsString> {
        let mut a: Vec<OsString> = Vec::new();
        let mut push = |k: &str, v: OsString| {
            a.push(k.into());
            a.push(v);
        };
        match &self.bus {
            BusSpec::Userspace(n) => push("--bus", n.into()),
            BusSpec::SocketCan(i) => push("--can", i.into()),
        }
        push("--mode", self.mode.as_str().into());
        push("--rate", self.rate_hz.to_string().into());
        if let Some(p) = &self.timing_out {
            push("--timing-out", p.into());
        }
        if let Some(s) = self.idle_timeout_s {
            push("--idle-timeout", s.to_string().into());
        }
        if let Some(s) = self.duration_s {
            push("--duration", s.to_string().into());
        }
        if let Some(p) = &self.log {
            push("--log", p.into());
        }
        if let Some(p) = &self.trace {
            push("--trace", p.into());
        }
        if let Some(n) = self.trace_every {
            push("--trace-every", n.to_string().into());
        }
        if let Some(f) = &self.faults {
            push("--fault-drop", f.drop.to_string().into());
            push("--fault-corrupt", f.corrupt.to_string().into());
            push("--fault-duplicate", f.duplicate.to_string().into());
            push("--fault-reorder", f.reorder.to_string().into());
            push("--fault-delay", f.delay.to_string().into());
            push("--fault-delay-ticks", f.delay_ticks.to_string().into());
            push("--fault-seed", f.seed.to_string().into());
        }
        if let Some(p) = &self.boot_file {
            push("--boot-file", p.into());
        }
        match &self.key {
            KeyArg::File(p) => push("--key", p.into()),
            KeyArg::InsecureNoAuth => a.push("--insecure-no-auth".into()),
        }
        a
    }
}

/// Where the child's stdout and stderr go.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Output {
    /// This process's own (shown with a failing test).
    Inherit,
    /// Both into this file (created or truncated).
    File(PathBuf),
}

/// How a [`FirmwareProcess`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stopped {
    /// It had already exited and its status was taken before.
    AlreadyExited,
    /// It exited by itself before the stop.
    ByItself(ExitStatus),
    /// It exited on SIGTERM within the grace period.
    Terminated(ExitStatus),
    /// It ignored SIGTERM for the grace period and was killed.
    Killed(ExitStatus),
}

impl Stopped {
    /// Whether the process ended cleanly (exit code 0 on its own or on SIGTERM).
    pub fn success(&self) -> bool {
        matches!(self, Stopped::ByItself(s) | Stopped::Terminated(s) if s.success())
    }
}

impl fmt::Display for Stopped {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Stopped::AlreadyExited => write!(f, "already exited"),
            Stopped::ByItself(s) => write!(f, "exited by itself: {s}"),
            Stopped::Terminated(s) => write!(f, "stopped by SIGTERM: {s}"),
            Stopped::Killed(s) => write!(f, "killed after SIGTERM timeout: {s}"),
        }
    }
}

/// A running `vf-firmware`. Dropping it stops it (SIGTERM, then SIGKILL), so no path out of a
/// run or a failing test leaves a process behind.
pub struct FirmwareProcess {
    child: Option<Child>,
    timing: Option<PathBuf>,
}

/// How long a stop waits after SIGTERM before it kills: long enough for the firmware to
/// command its safe state, drain the bus and write its timing report.
pub const STOP_GRACE: Duration = Duration::from_secs(3);

impl FirmwareProcess {
    /// Starts `binary` with `args`.
    ///
    /// # Errors
    /// The binary is missing (the message says how to build it) or cannot be started, or the
    /// output file cannot be created.
    pub fn spawn(binary: &Path, args: &FirmwareArgs, output: &Output) -> io::Result<Self> {
        if !binary.exists() {
            return Err(io::Error::new(
                io::ErrorKind::NotFound,
                format!(
                    "firmware binary {} not found (build it with `cargo build -p firmware-linux`)",
                    binary.display()
                ),
            ));
        }
        let mut cmd = Command::new(binary);
        cmd.args(args.to_args()).stdin(Stdio::null());
        if let Output::File(p) = output {
            let f = File::create(p)
                .map_err(|e| io::Error::new(e.kind(), format!("creating {}: {e}", p.display())))?;
            cmd.stderr(f.try_clone()?).stdout(f);
        }
        let child = cmd
            .spawn()
            .map_err(|e| io::Error::new(e.kind(), format!("starting {}: {e}", binary.display())))?;
        Ok(Self {
            child: Some(child),
            timing: args.timing_out.clone(),
        })
    }

    /// The process id, while it runs.
    pub fn id(&self) -> Option<u32> {
        self.child.as_ref().map(Child::id)
    }

    /// `Some(status)` the first time it is seen to have exited.
    pub fn exited(&mut self) -> Option<ExitStatus> {
        reap_if_exited(&mut self.child)
    }

    /// Whether it is still running.
    pub fn running(&mut self) -> bool {
        self.child.is_some() && self.exited().is_none()
    }

    /// Sends SIGTERM, waits up to `grace` for the exit, then kills.
    pub fn stop(&mut self, grace: Duration) -> Stopped {
        let Some(mut c) = self.child.take() else {
            return Stopped::AlreadyExited;
        };
        if let Ok(Some(s)) = c.try_wait() {
            return Stopped::ByItself(s);
        }
        if let Ok(pid) = libc::pid_t::try_from(c.id()) {
            // SAFETY: kill(2) on our own child's pid (not yet reaped, so not reused).
            unsafe {
                libc::kill(pid, libc::SIGTERM);
            }
        }
        let t = Instant::now();
        while t.elapsed() < grace {
            if let Ok(Some(s)) = c.try_wait() {
                return Stopped::Terminated(s);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = c.kill();
        match c.wait() {
            Ok(s) => Stopped::Killed(s),
            // wait(2) after kill only fails if the child was reaped elsewhere.
            Err(_) => Stopped::AlreadyExited,
        }
    }

    /// Kills it at once (SIGKILL) and reaps it: a crash or a power cut, for the tests of what
    /// its peers do when the firmware vanishes without a word (no safe-state commands, no
    /// timing report). `None` when it had already exited.
    pub fn kill(&mut self) -> Option<ExitStatus> {
        let mut c = self.child.take()?;
        if let Ok(Some(s)) = c.try_wait() {
            return Some(s);
        }
        let _ = c.kill();
        c.wait().ok()
    }

    /// The timing report it wrote on exit (`--timing-out`), `None` when it was not asked for.
    pub fn timing(&self) -> Option<Result<TimingReport, TimingError>> {
        self.timing.as_deref().map(TimingReport::read)
    }
}

impl Drop for FirmwareProcess {
    fn drop(&mut self) {
        if self.child.is_some() {
            let _ = self.stop(STOP_GRACE);
        }
    }
}

/// A binary of this workspace beside the running executable (`target/<profile>/`, also from a
/// test or example binary in `target/<profile>/deps/`). Under cargo (`CARGO` set: `cargo run`,
/// `cargo test`) its package is built first with the same profile — a no-op when fresh — so a
/// run never uses a stale binary against newer code, and a fresh clone needs no extra step.
/// Outside cargo (installed, or copied into the vcan VM) the binary found there is used as is.
///
/// # Errors
/// The executable's path cannot be read, the build failed, or the binary is not there.
pub fn workspace_binary(package: &str, bin: &str) -> io::Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let mut dir = exe.parent().map(Path::to_path_buf).unwrap_or_default();
    if dir.file_name().is_some_and(|n| n == "deps")
        && let Some(up) = dir.parent()
    {
        dir = up.to_path_buf();
    }
    let path = dir.join(bin);
    if let Ok(cargo) = std::env::var("CARGO") {
        let profile = dir.file_name().and_then(|n| n.to_str()).unwrap_or("debug");
        let mut c = Command::new(cargo);
        c.current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join("../.."));
        c.args(["build", "-q", "-p", package, "--profile"]);
        c.arg(if profile == "debug" { "dev" } else { profile });
        let st = c.status()?;
        if !st.success() {
            return Err(io::Error::other(format!(
                "cargo build -p {package} failed ({st})"
            )));
        }
    }
    if !path.exists() {
        return Err(io::Error::new(
            io::ErrorKind::NotFound,
            format!(
                "{} not found: build it with `cargo build -p {package}`",
                path.display()
            ),
        ));
    }
    Ok(path)
}

/// `Some(status)` if the child in `slot` has exited, which then empties the slot (so the
/// status is reported once and the child is not waited for again).
pub(super) fn reap_if_exited(slot: &mut Option<Child>) -> Option<ExitStatus> {
    match slot.as_mut()?.try_wait() {
        Ok(Some(s)) => {
            *slot = None;
            Some(s)
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arguments_name_every_option_set() {
        let mut a = FirmwareArgs::new(
            BusSpec::SocketCan("vcan0".into()),
            LoopMode::Lockstep,
            KeyArg::File("vf.key".into()),
        );
        a.timing_out = Some(PathBuf::from("t.json"));
        a.idle_timeout_s = Some(30.0);
        a.faults = Some(RxFaults {
            drop: 0.05,
            corrupt: 0.01,
            duplicate: 0.01,
            reorder: 0.02,
            delay: 0.01,
            delay_ticks: 5,
            seed: 7,
        });
        a.boot_file = Some(PathBuf::from("boot"));
        let got: Vec<String> = a
            .to_args()
            .iter()
            .map(|s| s.to_string_lossy().into_owned())
            .collect();
        let want = [
            "--can",
            "vcan0",
            "--mode",
            "lockstep",
            "--rate",
            "1000",
            "--timing-out",
            "t.json",
            "--idle-timeout",
            "30",
            "--fault-drop",
            "0.05",
            "--fault-corrupt",
            "0.01",
            "--fault-duplicate",
            "0.01",
            "--fault-reorder",
            "0.02",
            "--fault-delay",
            "0.01",
            "--fault-delay-ticks",
            "5",
            "--fault-seed",
            "7",
            "--boot-file",
            "boot",
            "--key",
            "vf.key",
        ];
        assert_eq!(got, want);
    }
}
