//! The firmware killed (SIGKILL) and restarted 20 times under a running `host-sim` trial: the
//! simulator must notice every restart, upload the configuration and the trajectory table again,
//! carry on in lockstep, and finish and report the trial; the node must never run a fixture
//! while it says it is unconfigured.
//!
//! `host-sim run --connect` (multimodal CubeSat, live camera and learned table) meets a
//! `vf-firmware --mode lockstep` that this test starts, on a userspace bus of its own. A third,
//! silent node on the bus — the observer — watches the controller's `Status` and the SYNC
//! ticks, so that each kill falls at a seeded random moment *after* the previous restart was
//! handled (the new node reported `NOT_CONFIGURED`, then configured): two kills inside one
//! detection window would legitimately count as one restart, and the count is asserted
//! exactly. Each moment is a random number of ticks after that, plus a random fraction of a
//! tick; each restart waits a random boot delay, sometimes shorter than the simulator's resend
//! interval (the new node catches the next tick), sometimes longer (the simulator must resend
//! the tick it is waiting for).
//!
//! Binaries: the vmtest profile ([`tests::optimised_binary`]); the test takes about 20 s once
//! they are built.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde_json::Value;
use shared::wire::NodeRole;
use shared::wire::messages::{Message, status_flags};
use shared_host::any::BusSpec;
use shared_host::harness::process::STOP_GRACE;
use shared_host::harness::{FirmwareArgs, FirmwareProcess, LoopMode, Output, Peer};
use tests::optimised_binary;

/// Kills and restarts.
const RESTARTS: u32 = 20;
/// The seed of the kill moments and boot delays (`VF_RESTART_SEED` overrides it, to replay a
/// failure or to try others).
const SEED: u64 = 0x5EED_0020;
/// Simulated time of the trial (s) at the default 1 kHz: long enough for 20 restarts at the
/// gaps below (at most 20 × (300 + ~20) ticks), short enough that the operator does not
/// insert and end the trial early (seed 0 inserts after 13 s).
const MAX_TIME_S: u32 = 8;
/// Ticks from a restart's recovery to the next kill: [MIN, MAX).
const GAP_TICKS: (u64, u64) = (30, 300);
/// Boot delay of a restarted firmware (ms): [0, MAX); the simulator resends a tick after
/// 200 ms without an answer.
const BOOT_DELAY_MS: u64 = 400;
/// The longest wait for any one step of the firmware or the simulator.
const STEP_TIMEOUT: Duration = Duration::from_secs(60);

use tests::SplitMix64 as Rng;

/// What the observer saw.
enum Seen {
    /// A SYNC of this tick.
    Sync(u32),
    /// A controller `Status`: its tick, and whether it said `NOT_CONFIGURED`.
    Controller { tick: u32, unconfigured: bool },
}

/// A silent node on the bus reporting SYNCs and controller statuses. It reads continuously,
/// so no sender ever finds its queue full.
struct Observer {
    rx: Receiver<Seen>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    /// Latest SYNC tick seen.
    sync: u32,
}

impl Observer {
    fn join(spec: &BusSpec) -> Self {
        let mut peer = Peer::new(spec.open().expect("observer joins the bus"));
        let (tx, rx) = mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::spawn(move || {
            while !flag.load(Ordering::Relaxed) {
                let seen = match peer.recv(Duration::from_millis(20)) {
                    Ok(Some(Message::Sync(s))) => Seen::Sync(s.tick),
                    Ok(Some(Message::Status(s))) if s.node == NodeRole::Controller => {
                        Seen::Controller {
                            tick: s.tick,
                            unconfigured: s.flags & status_flags::NOT_CONFIGURED != 0,
                        }
                    }
                    Ok(_) => continue,
                    Err(e) => panic!("observer: {e}"),
                };
                if tx.send(seen).is_err() {
                    return;
                }
            }
        });
        Self {
            rx,
            stop,
            thread: Some(thread),
            sync: 0,
        }
    }

    /// Waits for a controller status with `unconfigured` as given; its tick.
    fn status(&mut self, unconfigured: bool, sim: &mut Sim, what: &str) -> u32 {
        let deadline = Instant::now() + STEP_TIMEOUT;
        loop {
            match self.next(deadline, sim, what) {
                Seen::Sync(t) => self.sync = t,
                Seen::Controller {
                    tick,
                    unconfigured: u,
                } if u == unconfigured => return tick,
                Seen::Controller { .. } => {}
            }
        }
    }

    /// Waits until the simulator has sent the SYNC of `tick` (or a later one).
    fn sync_at(&mut self, tick: u32, sim: &mut Sim, what: &str) {
        let deadline = Instant::now() + STEP_TIMEOUT;
        while self.sync < tick {
            if let Seen::Sync(t) = self.next(deadline, sim, what) {
                self.sync = t;
            }
        }
    }

    fn next(&mut self, deadline: Instant, sim: &mut Sim, what: &str) -> Seen {
        loop {
            if let Some(st) = sim.child.try_wait().expect("host-sim status") {
                panic!(
                    "host-sim ended ({st}) while waiting for {what}; its output:\n{}",
                    sim.output()
                );
            }
            let left = deadline.saturating_duration_since(Instant::now());
            assert!(!left.is_zero(), "no {what} within {STEP_TIMEOUT:?}");
            match self.rx.recv_timeout(left.min(Duration::from_millis(100))) {
                Ok(s) => return s,
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => panic!("the observer stopped"),
            }
        }
    }
}

impl Drop for Observer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The `host-sim run` child; killed if the test fails before it ends.
struct Sim {
    child: Child,
    out: PathBuf,
}

impl Sim {
    fn output(&self) -> String {
        ["host-sim.out", "host-sim.err"]
            .iter()
            .map(|f| std::fs::read_to_string(self.out.join(f)).unwrap_or_default())
            .collect::<Vec<_>>()
            .join("\n")
    }
}

impl Drop for Sim {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn start_firmware(bin: &Path, bus: &BusSpec, out: &Path, n: u32) -> FirmwareProcess {
    let key = shared_host::harness::KeyArg::File(out.join("vf.key"));
    let mut args = FirmwareArgs::new(bus.clone(), LoopMode::Lockstep, key);
    // Generous: the simulator spends seconds learning the table before its first frame.
    args.idle_timeout_s = Some(120.0);
    args.timing_out = Some(out.join(format!("timing-{n}.json")));
    let output = Output::File(out.join(format!("firmware-{n}.out")));
    FirmwareProcess::spawn(bin, &args, &output).expect("starting vf-firmware")
}

fn field(r: &Value, key: &str) -> u64 {
    r[key]
        .as_u64()
        .unwrap_or_else(|| panic!("report.json: no number {key}: {}", r[key]))
}

#[test]
fn the_simulator_survives_twenty_firmware_restarts() {
    let seed = std::env::var("VF_RESTART_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(SEED);
    let mut rng = Rng(seed);
    let fw_bin = optimised_binary("firmware-linux", "vf-firmware");
    let sim_bin = optimised_binary("host-sim", "host-sim");
    let out = std::env::temp_dir().join(format!("vf-restart-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&out).expect("output directory");
    let name = format!("it-restart-{}", std::process::id());
    let bus = BusSpec::Userspace(name.clone());
    eprintln!("seed {seed:#x}, bus {name}, output in {}", out.display());

    let started = Instant::now();
    // One key for the simulator and every restart of the firmware.
    let _ = tests::test_key(&out);
    let mut observer = Observer::join(&bus);
    let mut fw = start_firmware(&fw_bin, &bus, &out, 0);
    let file = |f: &str| std::fs::File::create(out.join(f)).expect("host-sim output file");
    let child = Command::new(&sim_bin)
        .args([
            "run",
            "--connect",
            "--bus",
            &name,
            "--key",
            &out.join("vf.key").to_string_lossy(),
            "--fixtures",
            "multimodal",
        ])
        .args(["--max-time", &MAX_TIME_S.to_string()])
        .args(["--peer-timeout", "30", "--quiet", "--out"])
        .arg(&out)
        .stdin(Stdio::null())
        .stdout(file("host-sim.out"))
        .stderr(file("host-sim.err"))
        .spawn()
        .expect("starting host-sim");
    let mut sim = Sim {
        child,
        out: out.clone(),
    };

    // The first firmware is configured before the first tick: its statuses say so.
    let mut recovered = observer.status(false, &mut sim, "the first configured status");
    let mut kills = Vec::new();
    for n in 1..=RESTARTS {
        let at = u64::from(recovered) + rng.range(GAP_TICKS.0, GAP_TICKS.1);
        observer.sync_at(at as u32, &mut sim, "the tick of the next kill");
        // Somewhere inside the tick: while the firmware computes, answers, or waits.
        std::thread::sleep(Duration::from_micros(rng.range(0, 1500)));
        assert!(
            fw.kill().is_some(),
            "firmware {} had exited by itself",
            n - 1
        );
        kills.push(observer.sync);
        std::thread::sleep(Duration::from_millis(rng.range(0, BOOT_DELAY_MS)));
        fw = start_firmware(&fw_bin, &bus, &out, n);
        // A new node starts unconfigured, says so, and is configured again by the simulator.
        observer.status(
            true,
            &mut sim,
            &format!("restart {n} announcing NOT_CONFIGURED"),
        );
        recovered = observer.status(false, &mut sim, &format!("restart {n} reconfigured"));
    }
    eprintln!(
        "{RESTARTS} kills at ticks {kills:?}, the last recovered at tick {recovered}, after {:.1} s",
        started.elapsed().as_secs_f64()
    );

    // The trial runs to its end and is reported.
    let deadline = Instant::now() + STEP_TIMEOUT;
    let status = loop {
        if let Some(s) = sim.child.try_wait().expect("host-sim status") {
            break s;
        }
        assert!(
            Instant::now() < deadline,
            "host-sim did not finish within {STEP_TIMEOUT:?} of the last restart"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "host-sim: {status}\n{}", sim.output());
    let stopped = fw.stop(STOP_GRACE);
    assert!(stopped.success(), "last firmware: {stopped}");
    drop(observer);
    eprintln!(
        "host-sim finished after {:.1} s:\n{}",
        started.elapsed().as_secs_f64(),
        std::fs::read_to_string(out.join("host-sim.out")).unwrap_or_default()
    );

    let text = std::fs::read_to_string(out.join("report.json")).expect("report.json");
    let r: Value = serde_json::from_str(&text).expect("report JSON");
    assert!(r["aborted"].is_null(), "aborted: {}", r["aborted"]);
    let ticks = field(&r, "ticks");
    assert!(
        ticks == u64::from(MAX_TIME_S) * 1000 || r["inserted"] == true,
        "the trial ended after {ticks} ticks without inserting"
    );
    assert_eq!(field(&r, "restarts"), u64::from(RESTARTS), "restarts seen");
    assert_eq!(field(&r, "reuploads"), u64::from(RESTARTS), "re-uploads");
    assert_eq!(
        field(&r, "unconfigured_fixture_ticks"),
        0,
        "ticks with a fixture on while NOT_CONFIGURED (first at tick {})",
        r["first_unconfigured_fixture_tick"]
    );
    // Since SYNC is authenticated, a restarted firmware runs no tick before the simulator has
    // heard its new boot counter (the SYNCs in flight are signed for the old one and fail its
    // MAC check), and the simulator re-uploads as soon as it hears it: unconfigured ticks are
    // rare now (the check above holds for those there are), and the restarts were seen by
    // their announcements (`restarts` above).
    eprintln!(
        "unconfigured ticks paired with telemetry: {}",
        field(&r, "unconfigured_ticks")
    );
    // The fixtures did run while configured, so "no fixture while unconfigured" is not a
    // trial without fixtures.
    assert!(
        r["max_vf_force_n"].as_f64().expect("max_vf_force_n") > 1.0,
        "the fixtures never engaged"
    );
    // Heartbeats of the simulated nodes went on; the firmware never missed one.
    assert!(field(&r, "heartbeats_sent") > 0);
    assert_eq!(field(&r, "heartbeat_lost"), 0, "heartbeat_lost bits");

    // The last firmware was configured by the simulator's re-upload: configuration and table.
    let timing = fw
        .timing()
        .expect("timing report asked for")
        .expect("the last firmware's timing report");
    let node = timing.node;
    assert_eq!(node.config_version, 1, "configuration version in force");
    assert_eq!(node.counters.uploads_ok, 2, "configuration and table");
    assert_eq!(node.counters.heartbeats_lost, 0, "heartbeats lost");
    let _ = std::fs::remove_dir_all(&out);
}
