//! The firmware binary and a test peer as separate processes on one bus, in lockstep:
//! configuration and trajectory-table uploads, camera frames of vision experts, joint states
//! in, torque commands out — for 10,000 ticks with nothing lost, and again behind a fault
//! injector (5 % drop, 5 % corruption) with every bad frame counted and the torques bounded.
//!
//! On the default userspace bus everywhere; on real SocketCAN when `VF_TEST_CAN=vcan0`
//! (`.ci/run` runs this binary inside the vcan VM that way).

use std::process::Command;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use shared::bus::fault::{DirectionFaults, FaultConfig, FaultInjector, Probability};
use shared::config::Config;
use shared::kinematics::ArmModel;
use shared::wire::Arm;
use shared::wire::messages::{
    JointState, Message, Sync, TableKind, VisionExpert, VisionFrameEnd, joint_flags,
};
use shared::wire::table::{self, TrajectorySample};
use shared_host::any::AnyBus;
use shared_host::harness::{
    FirmwareArgs, FirmwareProcess, LoopMode, Output, Peer, Polling, UploadPolicy, upload,
};
use shared_host::timing::TimingReport;
use tests::{firmware_binary, test_bus};

/// The test peer: the bus behind a fault injector that the fault run switches on.
type TestPeer = Peer<Polling<FaultInjector<AnyBus, 16>>>;

const JOINTS_REMOTE: [f32; 7] = [0.1, 0.6, -0.1, -1.2, 0.05, 1.0, 0.2];

struct Run {
    ticks: u32,
    torques: u64,
    missing_torques: u64,
    max_abs_tau: f32,
    report: TimingReport,
    faults: Option<shared::bus::fault::FaultStats>,
    peer_tx: u64,
    /// Upload frames of unanswered attempts, which the firmware may not have received (it
    /// may not have opened its socket yet: SocketCAN shows no peers).
    unanswered: u64,
    injected: u64,
}

fn joints(k: u32, offset: f32) -> ([f32; 7], [f32; 7]) {
    let t = k as f32 * 1e-3;
    let mut q = JOINTS_REMOTE;
    q[0] += 0.2 * (0.5 * t).sin() + offset;
    q[3] += 0.1 * (0.3 * t).sin();
    let mut dq = [0.0; 7];
    dq[0] = 0.1 * (0.5 * t).cos();
    dq[3] = 0.03 * (0.3 * t).cos();
    (q, dq)
}

/// What the peer sends for tick `k`, in order: every 33 ticks a camera frame (four experts
/// around the end effector `x0` and its frame end), then SYNC and both joint states.
fn tick_messages(k: u32, x0: &[f32; 7]) -> Vec<Message> {
    let time_us = u64::from(k) * 1000;
    let mut out = Vec::new();
    if k % 33 == 1 {
        for seq in 0..4u8 {
            let mut mean = *x0;
            mean[0] += 0.01 * f32::from(seq);
            let mut cov = [0.0f32; 21];
            for (j, i) in [0usize, 6, 11, 15, 18, 20].iter().enumerate() {
                cov[*i] = if j < 3 { 1e-6 } else { 1e-4 };
            }
            out.push(Message::VisionExpert(VisionExpert {
                id: 100 + u16::from(seq),
                seq,
                stamp_us: time_us,
                mean,
                cov_upper: cov,
            }));
        }
        out.push(Message::VisionFrameEnd(VisionFrameEnd {
            count: 4,
            stamp_us: time_us,
        }));
    }
    out.push(Message::Sync(Sync { tick: k, time_us }));
    for (arm, off) in [(Arm::Remote, 0.0), (Arm::Input, 0.01)] {
        let (q, dq) = joints(k, off);
        out.push(Message::JointState(JointState {
            arm,
            tick: k,
            q,
            dq,
            flags: joint_flags::VALID,
        }));
    }
    out
}

/// The fault run's configuration: 5 % drops, 5 % corruption with 1..=2 flipped bits.
fn fault_run_faults() -> DirectionFaults {
    DirectionFaults {
        drop: Probability::new(0.05).unwrap(),
        corrupt: Probability::new(0.05).unwrap(),
        max_flipped_bits: 2,
        ..DirectionFaults::NONE
    }
}

/// The fault run replayed without the firmware: the same frames through the same seeded
/// fault injector (its draws depend only on the sequence of frames sent while faults are on)
/// into a wire decoder, each corrupted frame classified by what the decoder made of it.
#[derive(Debug, Default, PartialEq, Eq)]
struct Replay {
    dropped: u64,
    corrupted: u64,
    /// Corrupted SYNC / joint-state frames, and how many of them the decoder rejected.
    fixed: (u64, u64),
    /// Corrupted expert fragments, the expert messages they belonged to, and how many of
    /// those messages were decoded anyway.
    expert: (u64, u64, u64),
    /// Corrupted `VisionFrameEnd` frames, how many the decoder rejected, and how many decoded
    /// as a frame end whose count or stamp differs from the one sent.
    frame_end: (u64, u64, u64),
}

fn replay_fault_run(ticks: u32, x0: &[f32; 7]) -> Replay {
    use shared::bus::CanBus;
    use shared::bus::loopback::Hub;
    use shared::wire::codec::{Encoder, Framing, Reassembler, framing};
    let hub: Hub<2, 8> = Hub::new();
    let mut rx = hub.attach().unwrap();
    let mut cfg = FaultConfig::none(7);
    cfg.tx = fault_run_faults();
    let mut tx = FaultInjector::<_, 16>::new(hub.attach().unwrap(), cfg).unwrap();
    // Signed and verified as between the simulator and the firmware (any key and boot: the
    // injector's draws do not depend on the bytes).
    use shared::wire::secoc::{Freshness, Key, Signer, Verifier};
    let key = Key::new([0x5A; 16]).unwrap();
    let mut enc = Encoder::with_signer(Signer::new(&key));
    enc.signer_mut().observe(Freshness { boot: 1, epoch: 0 });
    let mut dec = Reassembler::<4, Verifier>::with_verifier(
        shared::wire::codec::DEFAULT_TIMEOUT_US,
        Verifier::new(Some(&key), 1),
    );
    let mut rep = Replay::default();
    for k in 1..=ticks {
        let now_us = u64::from(k) * 1000;
        for m in tick_messages(k, x0) {
            let mut frames = Vec::new();
            enc.encode(&m, &mut |f| frames.push(f)).unwrap();
            let mut hit = false;
            for f in &frames {
                let before = tx.stats().tx.corrupted;
                tx.send(f).unwrap();
                let corrupted = tx.stats().tx.corrupted > before;
                hit |= corrupted;
                let Some(got) = rx.recv().unwrap() else {
                    continue; // dropped
                };
                let r = dec.push(&got, now_us);
                if let Ok(Some(d)) = &r
                    && hit
                {
                    match (&m, d) {
                        (Message::VisionExpert(_), _) => rep.expert.2 += 1,
                        (Message::VisionFrameEnd(a), Message::VisionFrameEnd(b))
                            if (a.count, a.stamp_us) != (b.count, b.stamp_us) =>
                        {
                            rep.frame_end.2 += 1
                        }
                        _ => panic!("corrupted {m:?} decoded as {d:?}"),
                    }
                }
                if !corrupted {
                    continue;
                }
                match framing(m.kind()) {
                    Framing::Fixed(_) => {
                        rep.fixed.0 += 1;
                        rep.fixed.1 += u64::from(r.is_err());
                    }
                    Framing::Fragmented(_) => rep.expert.0 += 1,
                    Framing::Single => {
                        rep.frame_end.0 += 1;
                        rep.frame_end.1 += u64::from(r.is_err());
                    }
                }
            }
            if hit && matches!(m, Message::VisionExpert(_)) {
                rep.expert.1 += 1;
            }
        }
    }
    let st = tx.stats().tx;
    (rep.dropped, rep.corrupted) = (st.dropped, st.corrupted);
    rep
}

fn table_bytes(x0: [f32; 7]) -> Vec<u8> {
    let mut cov = [0.0f32; 21];
    for (k, i) in [0usize, 6, 11, 15, 18, 20].iter().enumerate() {
        cov[*i] = if k < 3 { 1e-4 } else { 1e-2 };
    }
    let samples: Vec<TrajectorySample> = (0..16)
        .map(|d| {
            let mut mean = x0;
            mean[2] += 0.1 * (1.0 - d as f32 / 15.0);
            TrajectorySample {
                t: d as f32 / 15.0,
                mean,
                cov_upper: cov,
            }
        })
        .collect();
    let mut buf = vec![0u8; table::TRAJECTORY_TABLE_MAX_LEN];
    let n = table::encode_table(&samples, &mut buf).unwrap();
    buf.truncate(n);
    buf
}

/// Uploads a table and waits for its ack (the harness's resend policy, chunks paced a little:
/// the firmware drains its queue between polls). Returns the frames sent in attempts that got
/// no ack: the firmware may have missed some or all of them, so frame accounting allows for
/// them.
fn upload_table(peer: &mut TestPeer, kind: TableKind, version: u16, bytes: &[u8]) -> u64 {
    let policy = UploadPolicy {
        timeout: Duration::from_secs(10),
        resend: Duration::from_secs(1),
        max_resend: Duration::from_secs(1),
        pace: Duration::from_micros(50),
    };
    match upload(peer, kind, version, bytes, &policy, &AtomicBool::new(false)) {
        Ok(s) => s.unanswered_frames,
        Err(e) => panic!("{e}"),
    }
}

/// Malformed frames, in cansend syntax, injected mid-run by [`run`] when asked: each one is
/// rejected by the firmware's decoder with exactly one counted wire error.
const MALFORMED: [&str; 6] = [
    "030#0102030405060708",   // joint-state id, classic 8 bytes: bad length
    "7F0##1DEADBEEF",         // unassigned identifier
    "12345678##1AA",          // 29-bit identifier
    "031##10000000000000000", // joint-state id, FD 8 bytes: bad length
    "100##100",               // vision-expert fragment with an impossible header
    "204#01",                 // status id, 1 byte: bad length
];

/// Injects [`MALFORMED`] `rounds` times: with `cansend` on SocketCAN when
/// `VF_TEST_CANSEND=1` (inside the vcan VM), else as raw frames from the peer.
fn inject_malformed(spec: &shared_host::any::BusSpec, peer: &mut TestPeer, rounds: usize) -> u64 {
    let use_cansend = std::env::var("VF_TEST_CANSEND").is_ok_and(|v| v == "1");
    let mut n = 0;
    for _ in 0..rounds {
        for m in MALFORMED {
            match spec {
                shared_host::any::BusSpec::SocketCan(iface) if use_cansend => {
                    let st = Command::new("cansend")
                        .args([iface.as_str(), m])
                        .status()
                        .expect("cansend");
                    assert!(st.success(), "cansend {m} failed");
                }
                _ => {
                    let (f, _) =
                        shared_host::candump::parse_frame(m).expect("malformed-frame spec");
                    peer.send_frame(&f).unwrap();
                }
            }
            n += 1;
        }
    }
    n
}

fn run(ticks: u32, faults: Option<DirectionFaults>) -> Run {
    run_with(ticks, faults, 0)
}

fn run_with(ticks: u32, faults: Option<DirectionFaults>, malformed_rounds: usize) -> Run {
    let spec = test_bus(if faults.is_some() { "faults" } else { "clean" });
    let mut bus = spec.open().unwrap();
    let dir = std::env::temp_dir().join(format!("vf-lockstep-{}-{}", std::process::id(), ticks));
    std::fs::create_dir_all(&dir).unwrap();
    let timing = dir.join("timing.json");
    let (key, key_arg) = tests::test_key(&dir);
    let mut args = FirmwareArgs::new(spec.clone(), LoopMode::Lockstep, key_arg);
    args.idle_timeout_s = Some(10.0);
    args.timing_out = Some(timing);
    let mut fw = FirmwareProcess::spawn(&firmware_binary(), &args, &Output::Inherit).unwrap();
    assert!(
        bus.wait_for_peer(Duration::from_secs(10)).unwrap(),
        "firmware did not join the bus"
    );
    if matches!(spec, shared_host::any::BusSpec::SocketCan(_)) {
        std::thread::sleep(Duration::from_millis(500)); // let the firmware open its socket
    }
    let inj = FaultInjector::<_, 16>::new(bus, FaultConfig::none(7)).unwrap();
    let mut peer = Peer::with_key(Polling(inj), &key);
    peer.await_controller(Duration::from_secs(10))
        .expect("the firmware announces itself");

    // Uploads (before any fault is switched on): configuration, then the trajectory table.
    let model = ArmModel::<f32>::lwr4();
    let x0 = model.fk(&JOINTS_REMOTE).to_array();
    let cfg = Config {
        x_targ: x0,
        ..Config::default()
    };
    let mut cbuf = vec![0u8; table::CONFIG_MAX_LEN];
    let n = table::encode_config(&cfg, &mut cbuf).unwrap();
    let unanswered = upload_table(&mut peer, TableKind::Config, 3, &cbuf[..n])
        + upload_table(&mut peer, TableKind::Trajectory, 4, &table_bytes(x0));

    if let Some(f) = faults {
        let mut c = FaultConfig::none(7);
        c.tx = f;
        peer.bus_mut().0.set_config(c).unwrap();
    }

    let limit: Vec<f32> = (0..7)
        .map(|i| cfg.max_torque[i].min(model.limits().torque_max[i]))
        .collect();
    let (mut torques, mut missing, mut max_abs) = (0u64, 0u64, 0.0f32);
    let mut injected = 0;
    let wait = if faults.is_some() {
        Duration::from_millis(30)
    } else {
        Duration::from_secs(5)
    };
    for k in 1..=ticks {
        if malformed_rounds > 0 && k == ticks / 2 {
            injected = inject_malformed(&spec, &mut peer, malformed_rounds);
        }
        for m in tick_messages(k, &x0) {
            peer.send(&m).unwrap();
        }
        let mut got = 0;
        let ok = peer
            .recv_until(wait, |m| {
                if let Message::TorqueCommand(t) = m {
                    for (j, &v) in t.tau.iter().enumerate() {
                        assert!(v.is_finite(), "non-finite torque {t:?}");
                        assert!(v.abs() <= limit[j] + 0.01, "torque over limit {t:?}");
                        max_abs = max_abs.max(v.abs());
                    }
                    got += 1;
                }
                got == 2
            })
            .unwrap();
        torques += got;
        if !ok {
            missing += 2 - got;
        }
    }
    // Let the last tick's frames reach the firmware before it is stopped: the peer's
    // userspace bus may still hold some in its sender queue (flushed by `recv`), and the
    // firmware reads its socket only between ticks. Without this, a firmware that fell a few
    // frames behind (e.g. both tests running on two busy cores) is stopped with frames
    // unread, and the accounting below would call them lost.
    peer.recv_until(Duration::from_millis(200), |_| false)
        .unwrap();
    let faults_stats = faults.map(|_| peer.bus().0.stats());
    let peer_tx = peer.tx();
    assert!(fw.running(), "firmware died during the run");
    let stopped = fw.stop(Duration::from_secs(5));
    assert!(
        matches!(stopped, shared_host::harness::Stopped::Terminated(s) if s.success()),
        "firmware did not stop cleanly on SIGTERM: {stopped}"
    );
    let report = fw.timing().expect("timing report asked for").unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    Run {
        ticks,
        torques,
        missing_torques: missing,
        max_abs_tau: max_abs,
        report,
        faults: faults_stats,
        peer_tx,
        unanswered,
        injected,
    }
}

#[test]
fn ten_thousand_ticks_lockstep_nothing_lost() {
    let r = run(10_000, None);
    let rep = &r.report;
    println!(
        "clean: ticks {} torques {} missing {} max |tau| {:.3} N·m; firmware rx {} tx {} errors {}; compute p50 {} µs p99 {} µs",
        r.ticks,
        r.torques,
        r.missing_torques,
        r.max_abs_tau,
        rep.frames_rx,
        rep.frames_tx,
        rep.frame_errors,
        rep.compute_us.p50,
        rep.compute_us.p99
    );
    assert_eq!(r.missing_torques, 0);
    assert_eq!(r.torques, 2 * u64::from(r.ticks));
    assert_eq!(rep.frame_errors, 0, "{rep:?}");
    let rx = u64::from(rep.frames_rx);
    assert!(
        rx <= r.peer_tx && rx + r.unanswered >= r.peer_tx,
        "frames lost on the way to the firmware: rx {rx}, sent {}, of which {} in unanswered uploads",
        r.peer_tx,
        r.unanswered
    );
    assert_eq!(rep.ticks, u64::from(r.ticks));
    assert_eq!(rep.node.counters.uploads_ok, 2);
    assert_eq!(rep.node.config_version, 3);
    assert_eq!(rep.node.counters.vision_frames, r.ticks.div_ceil(33));
    assert_eq!(rep.node.counters.vision_frames_dropped, 0);
    assert_eq!(rep.controller.safe_entries, 0);
    assert!(
        r.max_abs_tau > 0.01,
        "the controller produced no torque at all"
    );
}

#[test]
fn faults_are_counted_and_torques_stay_bounded() {
    let r = run(3_000, Some(fault_run_faults()));
    let rep = &r.report;
    let st = r.faults.unwrap();
    println!(
        "faults: injected drops {} corruptions {}; firmware rx {} errors {} (by kind {:?}); torques {} missing {}; safe entries {}",
        st.tx.dropped,
        st.tx.corrupted,
        rep.frames_rx,
        rep.frame_errors,
        rep.wire,
        r.torques,
        r.missing_torques,
        rep.controller.safe_entries
    );
    // The replay of the same fault sequence explains every corruption (see
    // `the_fault_run_replayed_every_corruption_is_caught`); it must be this run's sequence.
    let model = ArmModel::<f32>::lwr4();
    let replay = replay_fault_run(r.ticks, &model.fk(&JOINTS_REMOTE).to_array());
    println!("faults replayed: {replay:?}");
    assert_eq!(
        (replay.dropped, replay.corrupted),
        (st.tx.dropped, st.tx.corrupted)
    );
    // Every frame that reached the firmware is accounted for: delivered = sent − dropped.
    let rx = u64::from(rep.frames_rx);
    let delivered = r.peer_tx - st.tx.dropped;
    assert!(
        rx <= delivered && rx + r.unanswered >= delivered,
        "rx {rx}, delivered {delivered}, unanswered upload frames {}",
        r.unanswered
    );
    // Every corrupted frame is detected and counted as a wire error (E2E CRCs on the cyclic
    // frames, CRC-32C on fragmented messages); drops of fragments add missing-fragment errors.
    let errors = u64::from(rep.frame_errors);
    assert!(
        errors >= st.tx.corrupted,
        "{errors} errors counted for {} corrupted frames",
        st.tx.corrupted
    );
    assert!(r.torques > 0);
}

/// Malformed frames sent onto the bus during a run (with `cansend` inside the vcan VM) are
/// rejected and counted one by one, and the run goes on without a lost tick.
#[test]
fn malformed_frames_are_rejected_counted_and_the_run_goes_on() {
    let r = run_with(2_000, None, 5);
    let rep = &r.report;
    println!(
        "malformed: injected {} frames; firmware errors {} ({:?})",
        r.injected, rep.frame_errors, rep.wire
    );
    assert_eq!(r.injected, 30);
    assert_eq!(u64::from(rep.frame_errors), r.injected, "{rep:?}");
    assert_eq!(r.missing_torques, 0);
    assert_eq!(rep.ticks, u64::from(r.ticks));
}

/// Where each corruption of the fault run ends up, without the firmware: every corrupted
/// joint state is rejected by its end-to-end CRC-16, every corrupted SYNC by its CRC-16 or
/// its MAC, every vision expert with a corrupted fragment and every corrupted
/// `VisionFrameEnd` by its MAC (`docs/security.md`): since the authentication, no corruption
/// of the fault run gets through the wire decoder.
#[test]
fn the_fault_run_replayed_every_corruption_is_caught() {
    let model = ArmModel::<f32>::lwr4();
    let r = replay_fault_run(3_000, &model.fk(&JOINTS_REMOTE).to_array());
    println!("faults replayed: {r:?}");
    assert_eq!(r.fixed.0, r.fixed.1, "a corrupted fixed frame was accepted");
    assert_eq!(r.expert.2, 0, "a corrupted vision expert was accepted");
    assert_eq!(r.frame_end.2, 0, "a corrupted frame end was accepted");
    assert_eq!(r.frame_end.0, r.frame_end.1);
    assert_eq!(r.corrupted, r.fixed.0 + r.expert.0 + r.frame_end.0);
    assert!(r.fixed.0 > 300 && r.expert.0 > 10, "{r:?}");
}
