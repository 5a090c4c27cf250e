//! The PIL image `vf-pil` under QEMU as the firmware of a run (`docs/deploy.md, Processor in the loop`): the launcher,
//! the serial bridge to the bus, and the image's timing summary.
//!
//! [`QemuFirmware::spawn`] provisions the key and a fresh boot counter through QEMU's generic
//! loader (the addresses of the `KEY` and `BOOT` regions of the MPS2 memory maps), connects
//! the board's UART0 to a Unix socket of its own, starts
//! `qemu-system-arm -M <board> -icount shift=0 -semihosting-config enable=on,target=native`,
//! and relays frames between that socket and the bus ([`crate::serial_bridge`]). Dropping it
//! stops it: the end marker, then SIGKILL after the grace period — no QEMU outlives a run.
//! [`QemuFirmware::stop`] parses the image's semihosting summary (`pil-…` lines) into a
//! [`PilReport`] and writes it as JSON where asked (`pil-timing.json`).

use std::collections::BTreeMap;
use std::fmt;
use std::fs::File;
use std::io;
use std::os::unix::net::UnixListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use super::process::{KeyArg, Stopped};
use crate::any::BusSpec;
use crate::serial_bridge::{Bridge, BridgeStats};

/// Address of the key region (`__vf_key`, `firmware/cortex-m/memory/mps2-*.x`).
pub const KEY_ADDR: u32 = 0x003F_F000;
/// Address of the boot counter word (`__vf_boot`, same files).
pub const BOOT_ADDR: u32 = 0x003F_E000;
/// Address of the receive lanes word (`__vf_lanes`, the word after the boot counter).
pub const LANES_ADDR: u32 = BOOT_ADDR + 4;
/// Receive lanes at most (UARTs 0–3 of the MPS2 boards).
pub const MAX_LANES: u32 = 4;
/// The QEMU machines the image runs on.
pub const BOARDS: [&str; 2] = ["mps2-an386", "mps2-an500"];

/// How to start the PIL image.
#[derive(Debug, Clone, PartialEq)]
pub struct QemuArgs {
    /// QEMU machine (one of [`BOARDS`]).
    pub board: String,
    /// The image (`target/deploy/<board>/vf-pil.elf`).
    pub elf: PathBuf,
    /// The bus the bridge joins.
    pub bus: BusSpec,
    /// The key (a file; the image has no insecure mode: an all-zero key reads as none).
    pub key: KeyArg,
    /// Boot counter; `None`: the wall clock in milliseconds (new on every start).
    pub boot: Option<u32>,
    /// Where the [`PilReport`] goes (JSON).
    pub timing_out: Option<PathBuf>,
    /// QEMU's output (the image's semihosting lines).
    pub log: PathBuf,
    /// The QEMU binary.
    pub qemu: PathBuf,
    /// UARTs the host's bytes are striped over (1..=[`MAX_LANES`]; the target answers on
    /// UART0).
    pub lanes: u32,
}

impl QemuArgs {
    /// The image for `board` from `elf` on `bus` with `key`, its output into `log`.
    pub fn new(board: &str, elf: PathBuf, bus: BusSpec, key: KeyArg, log: PathBuf) -> Self {
        Self {
            board: board.into(),
            elf,
            bus,
            key,
            boot: None,
            timing_out: None,
            log,
            qemu: PathBuf::from("qemu-system-arm"),
            lanes: MAX_LANES,
        }
    }
}

/// The image's default place: `target/deploy/<board>/vf-pil.elf` under `workspace`.
pub fn default_elf(workspace: &Path, board: &str) -> PathBuf {
    workspace
        .join("target/deploy")
        .join(board)
        .join("vf-pil.elf")
}

/// Why the PIL image could not be started.
#[derive(Debug)]
#[non_exhaustive]
pub enum QemuError {
    /// Not one of [`BOARDS`].
    UnknownBoard(String),
    /// `qemu-system-arm` is not installed (or not where asked).
    QemuMissing(PathBuf, io::Error),
    /// The image is not built.
    ElfMissing(PathBuf, String),
    /// The key cannot be read, or is the insecure one (the image treats all-zero as none).
    Key(String),
    /// The socket of the UART could not be made or QEMU did not connect to it.
    Socket(io::Error),
    /// QEMU could not be started, or exited before it connected.
    Start(String),
    /// The bus could not be joined.
    Bridge(io::Error),
}

impl fmt::Display for QemuError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            QemuError::UnknownBoard(b) => {
                write!(f, "no PIL image for board {b:?} (one of {BOARDS:?})")
            }
            QemuError::QemuMissing(p, e) => write!(
                f,
                "{} cannot be run ({e}): install QEMU (Debian: apt-get install qemu-system-arm)",
                p.display()
            ),
            QemuError::ElfMissing(p, board) => write!(
                f,
                "the PIL image {} is not built: run `scripts/deploy-build.sh {board}`",
                p.display()
            ),
            QemuError::Key(e) => write!(f, "PIL key: {e}"),
            QemuError::Socket(e) => write!(f, "PIL UART socket: {e}"),
            QemuError::Start(e) => write!(f, "starting QEMU: {e}"),
            QemuError::Bridge(e) => write!(f, "PIL serial bridge: {e}"),
        }
    }
}

impl std::error::Error for QemuError {}

/// One timing figure set of the image, in instructions (SysTick counts × 40 under
/// `-icount shift=0`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PilTiming {
    /// Samples (ticks).
    pub n: u64,
    /// Largest.
    pub max: u64,
    /// Median.
    pub p50: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// Mean.
    pub mean: u64,
    /// The worst one and what it contained (`tick`, `camera_frame`, `experts`, …).
    pub worst: BTreeMap<String, u64>,
    /// Histogram bin width (instructions).
    pub bin_width: u64,
    /// `(bin start, count)`, nonzero bins.
    pub histogram: Vec<(u64, u64)>,
}

/// What a PIL run measured: `pil-timing.json`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PilReport {
    /// QEMU machine.
    pub board: String,
    /// The image's boot counter.
    pub boot: u64,
    /// Receive lanes the image used (UARTs).
    #[serde(default)]
    pub lanes: u64,
    /// Counters of the image's end line (`ticks`, `rx_frames`, `serial_errors`, …).
    pub end: BTreeMap<String, u64>,
    /// `Node::tick`, each tick.
    pub tick: PilTiming,
    /// `Node::receive` work between two ticks (the frames before each tick).
    pub receive: PilTiming,
    /// Deepest stack (bytes).
    pub stack_bytes: Option<u64>,
    /// The bridge's figures.
    pub bridge: BridgeStats,
    /// Bytes per second to the target, averaged over the bridge's wall time (QEMU's start and
    /// the simulator's own computing included: a lower bound of the UART's throughput).
    pub to_target_bytes_per_s: f64,
    /// Whether the image printed its summary (`pil-done`).
    pub complete: bool,
}

fn kv(line: &str) -> BTreeMap<String, String> {
    line.split_whitespace()
        .filter_map(|t| t.split_once('='))
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
}

fn nums(m: &BTreeMap<String, String>) -> BTreeMap<String, u64> {
    m.iter()
        .filter_map(|(k, v)| v.parse().ok().map(|n| (k.clone(), n)))
        .collect()
}

impl PilReport {
    /// Parses the image's semihosting output.
    pub fn parse(log: &str) -> Self {
        let mut r = PilReport::default();
        for line in log.lines() {
            let m = kv(line);
            let num = |k: &str| m.get(k).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0);
            let kind = m.get("kind").map(String::as_str);
            fn slot<'a>(r: &'a mut PilReport, kind: Option<&str>) -> Option<&'a mut PilTiming> {
                match kind {
                    Some("tick") => Some(&mut r.tick),
                    Some("receive") => Some(&mut r.receive),
                    _ => None,
                }
            }
            if line.starts_with("vf-pil ") {
                // The banner (`board=… boot=…`) and the lane count come on separate lines.
                if let Some(b) = m.get("board") {
                    r.board = b.clone();
                    r.boot = num("boot");
                }
                if m.contains_key("lanes") {
                    r.lanes = num("lanes");
                }
            } else if line.starts_with("pil-end ") {
                r.end = nums(&m);
            } else if line.starts_with("pil-timing ")
                && let Some(t) = slot(&mut r, kind)
            {
                t.n = num("n");
                t.max = num("max");
                t.p50 = num("p50");
                t.p99 = num("p99");
                t.p999 = num("p999");
                t.mean = num("mean");
            } else if line.starts_with("pil-worst ")
                && let Some(t) = slot(&mut r, kind)
            {
                t.worst = nums(&m);
            } else if line.starts_with("pil-hist ")
                && let Some(t) = slot(&mut r, kind)
            {
                t.bin_width = num("width");
                t.histogram = line
                    .split_whitespace()
                    .filter_map(|b| b.split_once(':'))
                    .filter_map(|(a, b)| Some((a.parse().ok()?, b.parse().ok()?)))
                    .collect();
            } else if line.starts_with("pil-stack ") {
                r.stack_bytes = Some(num("used"));
            } else if line.starts_with("pil-done") {
                r.complete = true;
            }
        }
        r
    }

    /// Writes it as JSON.
    ///
    /// # Errors
    /// I/O.
    pub fn write(&self, p: &Path) -> io::Result<()> {
        let s = serde_json::to_string_pretty(self).map_err(io::Error::other)?;
        std::fs::write(p, s)
    }

    /// Reads one back.
    ///
    /// # Errors
    /// I/O, or JSON that is not a report.
    pub fn read(p: &Path) -> io::Result<Self> {
        serde_json::from_str(&std::fs::read_to_string(p)?).map_err(io::Error::other)
    }
}

/// A running PIL image and its bridge. Dropping it stops both.
pub struct QemuFirmware {
    child: Option<Child>,
    bridge: Option<Bridge>,
    dir: PathBuf,
    args: QemuArgs,
    report: Option<PilReport>,
}

/// How long QEMU may take to connect to the UART socket.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(20);

impl QemuFirmware {
    /// Starts QEMU with the image and the bridge.
    ///
    /// # Errors
    /// [`QemuError`]: unknown board, QEMU or the image missing (with how to get them), the
    /// key, the socket, QEMU exiting before it connected, the bus.
    pub fn spawn(args: &QemuArgs) -> Result<Self, QemuError> {
        if !BOARDS.contains(&args.board.as_str()) {
            return Err(QemuError::UnknownBoard(args.board.clone()));
        }
        if let Err(e) = Command::new(&args.qemu)
            .arg("--version")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
        {
            return Err(QemuError::QemuMissing(args.qemu.clone(), e));
        }
        if !args.elf.is_file() {
            return Err(QemuError::ElfMissing(args.elf.clone(), args.board.clone()));
        }
        let key = match &args.key {
            KeyArg::File(p) => {
                crate::keyfile::load(p).map_err(|e| QemuError::Key(e.to_string()))?
            }
            KeyArg::InsecureNoAuth => {
                return Err(QemuError::Key(
                    "the PIL image has no insecure mode (an all-zero key reads as none): give it a key".into(),
                ));
            }
        };
        static RUN: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let dir = std::env::temp_dir().join(format!(
            "vf-pil-{}-{}",
            std::process::id(),
            RUN.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
        ));
        std::fs::create_dir_all(&dir).map_err(QemuError::Socket)?;
        let mut me = Self {
            child: None,
            bridge: None,
            dir: dir.clone(),
            args: args.clone(),
            report: None,
        };
        let key_bin = dir.join("key.bin");
        write_private(&key_bin, key.bytes()).map_err(|e| QemuError::Key(e.to_string()))?;
        let lanes = args.lanes.clamp(1, MAX_LANES);
        let mut listeners = Vec::new();
        for k in 0..lanes {
            let sock = dir.join(format!("uart{k}.sock"));
            let l = UnixListener::bind(&sock).map_err(QemuError::Socket)?;
            l.set_nonblocking(true).map_err(QemuError::Socket)?;
            listeners.push((sock, l));
        }
        let boot = args.boot.unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(1, |d| (d.as_millis() as u32).max(1))
        });
        let out = File::create(&args.log)
            .map_err(|e| QemuError::Start(format!("creating {}: {e}", args.log.display())))?;
        let err = out
            .try_clone()
            .map_err(|e| QemuError::Start(e.to_string()))?;
        let mut cmd = Command::new(&args.qemu);
        cmd.args(["-M", &args.board, "-nographic", "-monitor", "none"])
            .args(["-icount", "shift=0"])
            .args(["-semihosting-config", "enable=on,target=native"])
            .arg("-kernel")
            .arg(&args.elf);
        for (k, (sock, _)) in listeners.iter().enumerate() {
            cmd.arg("-chardev")
                .arg(format!("socket,id=uart{k},path={}", sock.display()))
                .arg("-serial")
                .arg(format!("chardev:uart{k}"));
        }
        cmd.arg("-device")
            .arg(format!(
                "loader,file={},addr={KEY_ADDR:#x},force-raw=on",
                key_bin.display()
            ))
            .arg("-device")
            .arg(format!("loader,addr={BOOT_ADDR:#x},data={boot},data-len=4"))
            .arg("-device")
            .arg(format!(
                "loader,addr={LANES_ADDR:#x},data={lanes},data-len=4"
            ))
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err);
        // The image never stops by itself: should this process die without its Drop (a
        // SIGKILL), the kernel kills QEMU with it instead of leaving it spinning. (Tied to the
        // spawning thread: the run's main thread, or a test's.)
        {
            use std::os::unix::process::CommandExt;
            // SAFETY: prctl(2) is async-signal-safe and touches no memory of the parent; the
            // closure runs in the child between fork and exec.
            unsafe {
                cmd.pre_exec(|| {
                    if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                        return Err(io::Error::last_os_error());
                    }
                    Ok(())
                });
            }
        }
        let child = cmd
            .spawn()
            .map_err(|e| QemuError::Start(format!("{}: {e}", args.qemu.display())))?;
        me.child = Some(child);
        let t = Instant::now();
        let mut streams = Vec::new();
        for (sock, listener) in &listeners {
            let stream = loop {
                match listener.accept() {
                    Ok((s, _)) => break s,
                    Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                        if let Some(s) = me.child.as_mut().and_then(|c| c.try_wait().ok().flatten())
                        {
                            me.child = None;
                            let log = std::fs::read_to_string(&args.log).unwrap_or_default();
                            return Err(QemuError::Start(format!(
                                "QEMU exited ({s}) before it connected the UART: {}",
                                log.trim()
                            )));
                        }
                        if t.elapsed() > CONNECT_TIMEOUT {
                            return Err(QemuError::Socket(io::Error::new(
                                io::ErrorKind::TimedOut,
                                format!(
                                    "QEMU did not connect to {} within {CONNECT_TIMEOUT:?}",
                                    sock.display()
                                ),
                            )));
                        }
                        std::thread::sleep(Duration::from_millis(5));
                    }
                    Err(e) => return Err(QemuError::Socket(e)),
                }
            };
            streams.push(stream);
        }
        me.bridge = Some(Bridge::start(streams, &args.bus).map_err(QemuError::Bridge)?);
        Ok(me)
    }

    /// QEMU's process id, while it runs.
    pub fn id(&self) -> Option<u32> {
        self.child.as_ref().map(Child::id)
    }

    /// `Some(status)` the first time QEMU is seen to have exited.
    pub fn exited(&mut self) -> Option<std::process::ExitStatus> {
        super::process::reap_if_exited(&mut self.child)
    }

    /// Ends the run: the end marker through the bridge (the image commands its safe state,
    /// prints its summary and exits), QEMU reaped — killed when it has not exited `grace`
    /// after the bridge finished. Parses the summary and writes it to `timing_out`.
    pub fn stop(&mut self, grace: Duration) -> Stopped {
        let stats = self.bridge.take().map(Bridge::finish);
        let stopped = match self.child.take() {
            None => Stopped::AlreadyExited,
            Some(mut c) => {
                let t = Instant::now();
                loop {
                    if let Ok(Some(s)) = c.try_wait() {
                        break Stopped::ByItself(s);
                    }
                    if t.elapsed() > grace {
                        let _ = c.kill();
                        break match c.wait() {
                            Ok(s) => Stopped::Killed(s),
                            Err(_) => Stopped::AlreadyExited,
                        };
                    }
                    std::thread::sleep(Duration::from_millis(10));
                }
            }
        };
        let log = std::fs::read_to_string(&self.args.log).unwrap_or_default();
        let mut r = PilReport::parse(&log);
        if let Some(Ok(s)) = stats {
            r.to_target_bytes_per_s = if s.wall_s > 0.0 {
                s.to_target_bytes as f64 / s.wall_s
            } else {
                0.0
            };
            r.bridge = s;
        } else if let Some(Err(e)) = stats {
            eprintln!("vf-pil bridge: {e}");
        }
        if let Some(p) = &self.args.timing_out
            && let Err(e) = r.write(p)
        {
            eprintln!("writing {}: {e}", p.display());
        }
        self.report = Some(r);
        stopped
    }

    /// What the image reported, after [`QemuFirmware::stop`].
    pub fn report(&self) -> Option<&PilReport> {
        self.report.as_ref()
    }
}

impl Drop for QemuFirmware {
    fn drop(&mut self) {
        if self.child.is_some() || self.bridge.is_some() {
            let _ = self.stop(super::process::STOP_GRACE);
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Writes `bytes` to a new file only its owner can read.
fn write_private(p: &Path, bytes: &[u8]) -> io::Result<()> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(p)?;
    f.write_all(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loader_addresses_are_those_of_the_memory_maps() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../firmware/cortex-m/memory");
        for b in BOARDS {
            let x = std::fs::read_to_string(dir.join(format!("{b}.x"))).expect("memory map");
            assert!(
                x.contains(&format!("KEY   : ORIGIN = {KEY_ADDR:#010X}").replace("0X", "0x")),
                "{b}"
            );
            assert!(
                x.contains(&format!("BOOT  : ORIGIN = {BOOT_ADDR:#010X}").replace("0X", "0x")),
                "{b}"
            );
            assert!(x.contains("__vf_lanes = ORIGIN(BOOT) + 4;"), "{b}");
            assert_eq!(LANES_ADDR, BOOT_ADDR + 4);
        }
    }

    #[test]
    fn the_summary_lines_parse() {
        let log = "vf-pil board=mps2-an386 boot=7 key=provisioned instr_per_count_milli=40000\n\
vf-pil lanes=4\n\
pil-ready\n\
pil-end ticks=3 rx_frames=10 tx_frames=8 serial_errors=0\n\
pil-timing kind=tick n=3 max=52000 p50=40000 p99=52000 p999=52000 mean=44000\n\
pil-worst kind=tick tick=2 time_us=2000 instructions=52000 camera_frame=1 experts=16\n\
pil-hist kind=tick width=2000 40000:2 52000:1\n\
pil-timing kind=receive n=3 max=700000 p50=20000 p99=700000 p999=700000 mean=250000\n\
pil-worst kind=receive tick=2 instructions=700000\n\
pil-hist kind=receive width=50000 0:2 700000:1\n\
pil-stack used=1000 region=2000\npil-done\n";
        let r = PilReport::parse(log);
        assert_eq!(
            (r.board.as_str(), r.boot, r.lanes, r.complete),
            ("mps2-an386", 7, 4, true)
        );
        assert_eq!(r.end["ticks"], 3);
        assert_eq!((r.tick.max, r.tick.p999, r.tick.n), (52000, 52000, 3));
        assert_eq!(r.tick.worst["camera_frame"], 1);
        assert_eq!(r.tick.histogram, [(40000, 2), (52000, 1)]);
        assert_eq!((r.receive.max, r.receive.bin_width), (700000, 50000));
        assert_eq!(r.stack_bytes, Some(1000));
    }

    #[test]
    fn a_missing_image_says_how_to_build_it() {
        let mut a = QemuArgs::new(
            "mps2-an386",
            PathBuf::from("/nonexistent/vf-pil.elf"),
            BusSpec::Userspace("x".into()),
            KeyArg::InsecureNoAuth,
            std::env::temp_dir().join("vf-pil-test.log"),
        );
        a.qemu = PathBuf::from("true");
        let e = QemuFirmware::spawn(&a).err().expect("fails");
        assert!(
            e.to_string().contains("scripts/deploy-build.sh mps2-an386"),
            "{e}"
        );
        a.board = "stm32f405".into();
        assert!(matches!(
            QemuFirmware::spawn(&a),
            Err(QemuError::UnknownBoard(_))
        ));
        a.board = "mps2-an386".into();
        a.qemu = PathBuf::from("/nonexistent/qemu-system-arm");
        assert!(matches!(
            QemuFirmware::spawn(&a),
            Err(QemuError::QemuMissing(..))
        ));
    }
}
