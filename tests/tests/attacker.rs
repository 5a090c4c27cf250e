//! A keyless attacker on the bus of a running lockstep trial (`docs/security.md`).
//!
//! Run A: the firmware and the test's legitimate sender (the simulator's part: uploads, SYNC,
//! joint states, camera frames) run a short trial while the attacker records every
//! authenticated frame. The firmware is restarted (a new boot counter, the same key). Run B:
//! the same trial again; the attacker joins it, records what it can, and then sends
//! [`FORGED_PER_KIND`] forged frames of every authenticated kind (framed correctly, signed with
//! keys of its own for the freshness the controller announces: the best a sender without the
//! key can do), [`REPLAYS`] replays of frames recorded earlier in run B and [`REPLAYS`] frames
//! recorded in run A. Meanwhile the legitimate sender goes on ticking and uploads
//! configurations through 5 % frame loss.
//!
//! Checked from the firmware's own counters (its timing report): not one attack frame is
//! accepted — for every single-frame kind the firmware accepted exactly the legitimate frames
//! the attacker saw on the bus and rejected exactly the attack frames of that kind, counted
//! as MAC failures; vision experts (fragmented) accepted no more than were legitimately sent;
//! every tick was answered, every upload acknowledged, and the configuration in force is the
//! last legitimate one.
//!
//! On the userspace bus everywhere; on vcan0 when `VF_TEST_CAN=vcan0` (inside the vcan VM).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use shared::bus::CanBus;
use shared::bus::fault::{DirectionFaults, FaultConfig, FaultInjector, Probability};
use shared::config::Config;
use shared::frame::Frame;
use shared::kinematics::ArmModel;
use shared::wire::codec::encode_frames_signed;
use shared::wire::messages::{
    FreshnessSync, JointState, Message, Sync, TableBegin, TableChunk, TableCommit, TableKind,
    VisionClear, VisionExpert, VisionFrameEnd, VisionRemove, joint_flags,
};
use shared::wire::secoc::{self, AUTH_IDS, AUTHENTICATED_IDS, Freshness, Key, Signer};
use shared::wire::{Arm, NodeRole, ids, table};
use shared_host::any::{AnyBus, BusSpec};
use shared_host::harness::{
    FirmwareArgs, FirmwareProcess, KeyArg, LoopMode, Output, Peer, Polling, UploadPolicy, upload,
};
use shared_host::timing::TimingReport;
use tests::{optimised_binary, test_bus, test_key};

/// Forged frames per authenticated kind (`VF_ATTACK_FRAMES` overrides).
const FORGED_PER_KIND: u32 = 10_000;
/// Replays of each origin (this run, the run before the restart).
const REPLAYS: usize = 1_000;
/// Legitimate configuration uploads during the attack, each through 5 % frame loss.
const UPLOADS: u16 = 8;

const Q: [f32; 7] = [0.1, 0.6, -0.1, -1.2, 0.05, 1.0, 0.2];

type LegitPeer = Peer<Polling<FaultInjector<AnyBus, 16>>>;

fn forged_per_kind() -> u32 {
    std::env::var("VF_ATTACK_FRAMES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(FORGED_PER_KIND)
}

/// The attacker's own random numbers (the test's outcome does not depend on them).
use tests::SplitMix64 as Rng;

fn slot_of(id: u32) -> Option<usize> {
    u16::try_from(id).ok().and_then(secoc::slot)
}

/// What the attacker recorded and did.
#[derive(Default)]
struct Seen {
    /// Authenticated frames on the bus that were not the attacker's, per data id.
    legit: [u64; AUTH_IDS],
    /// Authenticated frames recorded (for replays).
    recorded: Vec<Frame>,
    /// Forged frames sent, per data id.
    forged: [u64; AUTH_IDS],
    /// Replayed frames sent, per data id (this run, the run before the restart).
    replayed: [u64; AUTH_IDS],
    /// The controller's last announced freshness.
    fresh: Option<Freshness>,
    /// Copies of the attacker's frames its bus dropped for a full receiver queue.
    dropped: u64,
}

impl Seen {
    /// Takes one frame seen on the bus; true for a SYNC.
    fn take(&mut self, f: &Frame, keep: bool) -> bool {
        if let Some(i) = slot_of(f.id()) {
            self.legit[i] += 1;
            if keep && self.recorded.len() < 50_000 {
                self.recorded.push(*f);
            }
        } else if let Ok(Some(Message::Status(st))) = shared::wire::codec::decode_single(f)
            && st.node == NodeRole::Controller
        {
            self.fresh = Some(Freshness {
                boot: st.boot,
                epoch: st.epoch,
            });
        }
        f.id() == u32::from(ids::SYNC)
    }
}

/// Attack frames sent per legitimate SYNC seen: the attack keeps pace with the trial (about
/// 12 000 frames/s at its 1 kHz, twice what a CAN FD bus carries of 64-byte frames), so no
/// receive queue overflows and every attack frame reaches the firmware (checked: the bus
/// reports no dropped copy).
const BURST: usize = 12;

/// Where an attack frame came from.
#[derive(Clone, Copy)]
enum Origin {
    Forged(usize),
    Replayed(usize),
}

/// One message of authenticated kind `id` with plausible content.
fn attack_message(id: u16, rng: &mut Rng, fresh: Freshness) -> Message {
    let r = rng.next();
    let t = (r >> 8) as u32 % 1_000_000;
    let stamp = u64::from(t) * 1000;
    match id {
        ids::SYNC => Message::Sync(Sync {
            tick: t,
            time_us: stamp,
        }),
        ids::VISION_EXPERT => Message::VisionExpert(VisionExpert {
            id: (r % 64) as u16,
            seq: 0,
            stamp_us: stamp,
            mean: [0.5, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0],
            cov_upper: [1e-4; 21],
        }),
        ids::VISION_FRAME_END => Message::VisionFrameEnd(VisionFrameEnd {
            count: (r % 4) as u8,
            stamp_us: stamp,
        }),
        ids::VISION_REMOVE => Message::VisionRemove(VisionRemove {
            id: (r % 64) as u16,
            stamp_us: stamp,
        }),
        ids::VISION_CLEAR => Message::VisionClear(VisionClear { stamp_us: stamp }),
        ids::TABLE_BEGIN => Message::TableBegin(TableBegin {
            kind: TableKind::Config,
            version: 0x7000 | (r % 0x0FFF) as u16,
            total_len: 364,
            crc32: r as u32,
        }),
        ids::TABLE_CHUNK => {
            let chunk = table::upload(TableKind::Config, 0x7000 | (r % 0x0FFF) as u16, &[0xAB; 52])
                .unwrap()
                .find_map(|m| match m {
                    Message::TableChunk(c) => Some(c),
                    _ => None,
                })
                .unwrap();
            Message::TableChunk(TableChunk {
                seq: (r % 7) as u16,
                ..chunk
            })
        }
        ids::TABLE_COMMIT => Message::TableCommit(TableCommit {
            version: 0x7000 | (r % 0x0FFF) as u16,
        }),
        _ => Message::FreshnessSync(FreshnessSync {
            boot: fresh.boot,
            epoch: fresh.epoch,
        }),
    }
}

/// Sends `f`, retrying while the bus pushes back (a full queue); false when it never went.
fn send(bus: &mut AnyBus, f: &Frame) -> bool {
    for _ in 0..1000 {
        if bus.send(f).is_ok() {
            return true;
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    false
}

/// Takes everything queued; returns the SYNCs among it.
fn drain(bus: &mut AnyBus, seen: &mut Seen, keep: bool) -> usize {
    let mut syncs = 0;
    while let Ok(Some(f)) = bus.recv() {
        syncs += usize::from(seen.take(&f, keep));
    }
    syncs
}

/// The attacker: records until `attack` is set, then (if `before` holds the frames of the run
/// before the restart) attacks — [`BURST`] frames per legitimate SYNC — and keeps counting
/// the legitimate frames until `stop`.
fn attacker(
    spec: BusSpec,
    before: Option<Vec<Frame>>,
    attack: Arc<AtomicBool>,
    done: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
) -> JoinHandle<Seen> {
    let mut bus = spec.open().expect("the attacker joins the bus");
    std::thread::spawn(move || {
        let mut seen = Seen::default();
        let mut rng = Rng(0xA77A_C4E5);
        let mut plan: Option<std::vec::IntoIter<(Frame, Origin)>> = None;
        let mut owed = 0usize;
        while !stop.load(Ordering::Relaxed) {
            let syncs = drain(&mut bus, &mut seen, plan.is_none());
            if plan.is_none()
                && attack.load(Ordering::Relaxed)
                && let Some(before) = &before
            {
                plan = Some(attack_plan(&mut seen, &mut rng, before).into_iter());
            }
            // Back pressure: a new burst only once the receivers took the last one (the
            // userspace bus queues refused frames in the sender; SocketCAN has no such queue).
            let backlog = match &bus {
                AnyBus::Userspace(u) => u.peers().iter().map(|p| p.queued).sum::<usize>(),
                AnyBus::SocketCan(_) => 0,
            };
            owed += syncs * BURST;
            if let Some(p) = plan.as_mut()
                && backlog == 0
            {
                let n = std::mem::take(&mut owed).min(4 * BURST);
                for _ in 0..n {
                    let Some((f, origin)) = p.next() else {
                        done.store(true, Ordering::Relaxed);
                        break;
                    };
                    if send(&mut bus, &f) {
                        match origin {
                            Origin::Forged(i) => seen.forged[i] += 1,
                            Origin::Replayed(i) => seen.replayed[i] += 1,
                        }
                    }
                }
                if p.len() == 0 {
                    done.store(true, Ordering::Relaxed);
                }
            }
            // Frames the receivers' kernel queues refused wait in this sender: push them on.
            bus.flush();
            if std::env::var("VF_ATTACK_DEBUG").is_ok() && bus.dropped() != seen.dropped {
                eprintln!("drops {} at sync {}", bus.dropped(), seen.legit[0]);
                seen.dropped = bus.dropped();
            }
            std::thread::sleep(Duration::from_micros(20));
        }
        drain(&mut bus, &mut seen, false);
        bus.flush();
        seen.dropped = bus.dropped();
        if let AnyBus::Userspace(u) = &bus {
            eprintln!("attacker's peers: {:?}", u.peers());
        }
        seen
    })
}

/// The attack: forged frames of every kind interleaved, then the replays (recorded earlier in
/// this run, then in the run before the restart).
fn attack_plan(seen: &mut Seen, rng: &mut Rng, before: &[Frame]) -> Vec<(Frame, Origin)> {
    let fresh = seen.fresh.expect("the attacker has heard the controller");
    let n = forged_per_kind();
    let mut signer = Signer::new(&Key::new([0x13; 16]).unwrap());
    signer.observe(fresh);
    let mut plan = Vec::new();
    let mut left = [n; AUTH_IDS];
    while left.iter().any(|&l| l > 0) {
        for (i, &id) in AUTHENTICATED_IDS.iter().enumerate() {
            if left[i] == 0 {
                continue;
            }
            if rng.next().is_multiple_of(50) {
                // Another key now and then: any key but the right one.
                let mut k = [0u8; 16];
                k.iter_mut().for_each(|b| *b = rng.next() as u8);
                k[0] = 0x99;
                signer = Signer::new(&Key::new(k).unwrap());
                signer.observe(fresh);
            }
            let m = attack_message(id, rng, fresh);
            let frames = encode_frames_signed(&m, (rng.next() % 16) as u8, &mut signer)
                .expect("the attacker's framing");
            for f in frames.iter().take(left[i] as usize) {
                plan.push((*f, Origin::Forged(i)));
                left[i] -= 1;
            }
        }
    }
    let now: Vec<Frame> = seen.recorded.clone();
    for src in [&now[..], before] {
        assert!(!src.is_empty(), "nothing recorded to replay");
        for _ in 0..REPLAYS {
            let f = src[(rng.next() % src.len() as u64) as usize];
            if let Some(i) = slot_of(f.id()) {
                plan.push((f, Origin::Replayed(i)));
            }
        }
    }
    plan
}

fn joint_states(k: u32) -> [Message; 2] {
    let mut q = Q;
    q[0] += 0.1 * (k as f32 * 1e-3).sin();
    [Arm::Remote, Arm::Input].map(|arm| {
        Message::JointState(JointState {
            arm,
            tick: k,
            q,
            dq: [0.0; 7],
            flags: joint_flags::VALID,
        })
    })
}

fn camera_frame(k: u32, x0: &[f32; 7]) -> Vec<Message> {
    let stamp_us = u64::from(k) * 1000;
    let mut cov = [0.0f32; 21];
    for (j, i) in [0usize, 6, 11, 15, 18, 20].iter().enumerate() {
        cov[*i] = if j < 3 { 1e-6 } else { 1e-4 };
    }
    let mut v: Vec<Message> = (0..2u8)
        .map(|seq| {
            let mut mean = *x0;
            mean[0] += 0.01 * f32::from(seq);
            Message::VisionExpert(VisionExpert {
                id: 100 + u16::from(seq),
                seq,
                stamp_us,
                mean,
                cov_upper: cov,
            })
        })
        .collect();
    v.push(Message::VisionFrameEnd(VisionFrameEnd {
        count: 2,
        stamp_us,
    }));
    v
}

fn config(k: f32, x0: [f32; 7]) -> Vec<u8> {
    let cfg = Config {
        enable: shared::config::FixtureEnable::VISION,
        x_targ: x0,
        k_vs: [k, k, k, 40.0, 40.0, 40.0],
        ..Config::default()
    };
    shared_host::harness::encode_config(&cfg).unwrap()
}

/// What one run of the legitimate sender gave.
struct Trial {
    /// Frames signed per authenticated data id (the freshness counters of its only epoch).
    signed: [u64; AUTH_IDS],
    /// Frames the 5 % loss took from the uploads.
    upload_frames_lost: u64,
    ticks: u32,
    missing_torques: u64,
    uploads_acked: u16,
    last_version: u16,
    report: TimingReport,
}

/// Where a trial runs.
struct Setup {
    spec: BusSpec,
    key: Key,
    key_arg: KeyArg,
    dir: std::path::PathBuf,
}

/// One lockstep trial: a configuration, then ticks with camera frames until `until` says
/// stop; when `uploads` holds, a configuration upload through 5 % loss every 500 ticks.
fn trial(
    setup: &Setup,
    tag: &str,
    min_ticks: u32,
    uploads: bool,
    mut until: impl FnMut(u32) -> bool,
) -> Trial {
    let Setup {
        spec,
        key,
        key_arg,
        dir,
    } = setup;
    let mut bus = spec.open().unwrap();
    let mut args = FirmwareArgs::new(spec.clone(), LoopMode::Lockstep, key_arg.clone());
    args.idle_timeout_s = Some(20.0);
    args.timing_out = Some(dir.join(format!("timing-{tag}.json")));
    let mut fw = FirmwareProcess::spawn(
        &optimised_binary("firmware-linux", "vf-firmware"),
        &args,
        &Output::File(dir.join(format!("firmware-{tag}.out"))),
    )
    .unwrap();
    assert!(bus.wait_for_peer(Duration::from_secs(10)).unwrap());
    if matches!(spec, BusSpec::SocketCan(_)) {
        std::thread::sleep(Duration::from_millis(500));
    }
    let inj = FaultInjector::<_, 16>::new(bus, FaultConfig::none(5)).unwrap();
    let mut peer: LegitPeer = Peer::with_key(Polling(inj), key);
    peer.await_controller(Duration::from_secs(10))
        .expect("the firmware announces itself");
    let x0 = ArmModel::<f32>::lwr4().fk(&Q).to_array();
    let policy = UploadPolicy {
        timeout: Duration::from_secs(20),
        resend: Duration::from_millis(300),
        max_resend: Duration::from_secs(1),
        pace: Duration::from_micros(50),
    };
    let stop = AtomicBool::new(false);
    upload(
        &mut peer,
        TableKind::Config,
        1,
        &config(1500.0, x0),
        &policy,
        &stop,
    )
    .unwrap();
    let (mut version, mut acked) = (1u16, 1u16);
    let mut missing = 0u64;
    let mut lost = 0u64;
    let mut k = 0u32;
    while k < min_ticks || !until(k) {
        k += 1;
        if uploads && k.is_multiple_of(500) && version <= UPLOADS {
            version += 1;
            let mut c = FaultConfig::none(u64::from(version));
            c.tx = DirectionFaults {
                drop: Probability::new(0.05).unwrap(),
                ..DirectionFaults::NONE
            };
            peer.bus_mut().0.set_config(c).unwrap();
            let gain = 1000.0 + 100.0 * f32::from(version);
            match upload(
                &mut peer,
                TableKind::Config,
                version,
                &config(gain, x0),
                &policy,
                &stop,
            ) {
                Ok(_) => acked += 1,
                Err(e) => panic!("legitimate upload {version} under 5 % loss: {e}"),
            }
            lost = peer.bus().0.stats().tx.dropped;
            peer.bus_mut().0.set_config(FaultConfig::none(5)).unwrap();
        }
        let mut msgs = Vec::new();
        if k % 33 == 1 {
            msgs.extend(camera_frame(k, &x0));
        }
        msgs.push(Message::Sync(Sync {
            tick: k,
            time_us: u64::from(k) * 1000,
        }));
        msgs.extend(joint_states(k));
        for m in &msgs {
            peer.send(m).unwrap();
        }
        let mut got = 0;
        let answered = peer
            .recv_until(Duration::from_secs(5), |m| {
                if matches!(m, Message::TorqueCommand(c) if c.tick == (k as u16)) {
                    got += 1;
                }
                got == 2
            })
            .unwrap();
        if !answered {
            missing += 2 - got;
        }
        // Everything else queued for this peer (the attacker's frames reach it too): read it
        // now, so its receive queue never overflows.
        peer.drain().unwrap();
    }
    peer.recv_until(Duration::from_millis(300), |_| false)
        .unwrap();
    let signer = peer.signer().expect("a keyed peer");
    let signed = AUTHENTICATED_IDS.map(|id| u64::from(signer.counter(id).unwrap_or(0)));
    assert!(fw.running(), "the firmware died");
    let _ = fw.stop(Duration::from_secs(10));
    Trial {
        signed,
        upload_frames_lost: lost,
        ticks: k,
        missing_torques: missing,
        uploads_acked: acked,
        last_version: version,
        report: fw.timing().expect("timing report").unwrap(),
    }
}

#[test]
fn a_keyless_attacker_gets_nothing_accepted_and_the_trial_goes_on() {
    let spec = test_bus("attacker");
    let dir = std::env::temp_dir().join(format!("vf-attacker-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (key, key_arg) = test_key(&dir);
    let setup = Setup {
        spec: spec.clone(),
        key,
        key_arg,
        dir: dir.clone(),
    };
    let started = Instant::now();

    // Run A: recorded by the attacker, then the firmware stops (and restarts for run B).
    let (attack_a, done_a, stop_a) = (
        Arc::new(AtomicBool::new(false)),
        Arc::new(AtomicBool::new(false)),
        Arc::new(AtomicBool::new(false)),
    );
    let rec = attacker(spec.clone(), None, attack_a, done_a, stop_a.clone());
    let a = trial(&setup, "a", 600, false, |_| true);
    stop_a.store(true, Ordering::Relaxed);
    let before = rec.join().unwrap().recorded;
    eprintln!(
        "run A: {} ticks, {} authenticated frames recorded, boot {}",
        a.ticks,
        before.len(),
        a.report.node.boot
    );

    // Run B: the attack starts once 1,000 frames of this run are recorded.
    let (attack, done, stop) = (
        Arc::new(AtomicBool::new(false)),
        Arc::new(AtomicBool::new(false)),
        Arc::new(AtomicBool::new(false)),
    );
    let att = attacker(
        spec.clone(),
        Some(before),
        attack.clone(),
        done.clone(),
        stop.clone(),
    );
    let mut done_at: Option<u32> = None;
    let b = trial(&setup, "b", 1000, true, |k| {
        if k >= 300 {
            attack.store(true, Ordering::Relaxed);
        }
        if done.load(Ordering::Relaxed) && done_at.is_none() {
            done_at = Some(k);
        }
        // 300 more ticks after the attack, and all uploads done.
        done_at.is_some_and(|d| k >= d + 300 && k >= 500 * u32::from(UPLOADS) + 100) || k > 200_000
    });
    stop.store(true, Ordering::Relaxed);
    let seen = att.join().unwrap();
    let auth = &b.report.node.auth;
    let wire = &b.report.wire;
    let forged: u64 = seen.forged.iter().sum();
    let replayed: u64 = seen.replayed.iter().sum();
    eprintln!("attacker's bus dropped {} copies", seen.dropped);
    eprintln!(
        "run B: {} ticks in {:.1} s total; {forged} forged and {replayed} replayed frames; \
         auth {auth:?}; wire unauthentic {} duplicate {} out of order {} missing {} buffer full {}",
        b.ticks,
        started.elapsed().as_secs_f64(),
        wire.unauthentic,
        wire.duplicate,
        wire.out_of_order,
        wire.missing_fragment,
        wire.buffer_full
    );
    for (i, id) in AUTHENTICATED_IDS.iter().enumerate() {
        eprintln!(
            "  {id:#05x}: signed {:>6} accepted {:>6} | forged {:>6} replayed {:>5} rejected {:>6}",
            b.signed[i],
            auth.accepted_by_id[i],
            seen.forged[i],
            seen.replayed[i],
            auth.rejected_by_id[i]
        );
    }

    // The attack happened in full, and every frame of it reached the firmware.
    assert_eq!(
        seen.dropped, 0,
        "the attack outran a receive queue: the accounting below needs every frame delivered"
    );
    let n = u64::from(forged_per_kind());
    assert!(seen.forged.iter().all(|&f| f == n), "{:?}", seen.forged);
    assert_eq!(replayed, 2 * REPLAYS as u64);
    // The trial went on: every tick answered, every upload (through 5 % loss) acknowledged,
    // the last legitimate configuration in force, camera frames applied; one freshness epoch.
    assert_eq!(b.missing_torques, 0);
    assert_eq!(b.uploads_acked, UPLOADS + 1);
    assert!(
        b.upload_frames_lost > 0,
        "the 5 % loss took no upload frame"
    );
    assert_eq!(b.report.node.config_version, b.last_version);
    assert!(b.report.node.counters.vision_frames > 0);
    assert_eq!(b.report.node.epoch, 0);
    assert_eq!(
        auth.resyncs, 0,
        "a forged or replayed freshness sync was accepted"
    );
    // Nothing of the attacker's accepted: per single-frame kind the firmware accepted exactly
    // the legitimate frames (those of the uploads less what the loss took) and rejected exactly
    // the attack frames, each as a MAC failure.
    let expert = secoc::slot(ids::VISION_EXPERT).unwrap();
    let uploads =
        [ids::TABLE_BEGIN, ids::TABLE_CHUNK, ids::TABLE_COMMIT].map(|id| secoc::slot(id).unwrap());
    for (i, &id) in AUTHENTICATED_IDS.iter().enumerate() {
        let accepted = u64::from(auth.accepted_by_id[i]);
        if i == expert {
            // Two fragments per expert: at most the legitimate messages.
            assert!(
                accepted <= b.signed[i],
                "{id:#x}: {accepted} > {}",
                b.signed[i]
            );
            continue;
        }
        if uploads.contains(&i) {
            assert!(
                accepted <= b.signed[i] && accepted + b.upload_frames_lost >= b.signed[i],
                "{id:#x}: accepted {accepted} of {} signed, {} lost",
                b.signed[i],
                b.upload_frames_lost
            );
        } else {
            assert_eq!(
                accepted, b.signed[i],
                "{id:#x}: accepted other than the legitimate frames"
            );
        }
        assert_eq!(
            u64::from(auth.rejected_by_id[i]),
            seen.forged[i] + seen.replayed[i],
            "{id:#x}: not every attack frame rejected by its MAC"
        );
    }
    // The attacker's expert fragments are rejected by the MAC or by the reassembly rules.
    let expert_rejections = u64::from(auth.rejected_by_id[expert])
        + u64::from(wire.duplicate + wire.out_of_order + wire.missing_fragment + wire.buffer_full);
    assert!(
        expert_rejections >= (seen.forged[expert] + seen.replayed[expert]) / 2,
        "{expert_rejections} expert rejections for {} attack fragments",
        seen.forged[expert] + seen.replayed[expert]
    );
    assert_eq!(auth.unkeyed, 0);
    assert_eq!(
        u64::from(auth.mac_failed) + u64::from(auth.exhausted),
        u64::from(auth.rejected_by_id.iter().sum::<u32>())
    );
    let _ = std::fs::remove_dir_all(&dir);
}
