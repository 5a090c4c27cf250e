//! Soak of `vf-firmware` as a process, in lockstep behind its own fault injector (5 % loss,
//! 1 % corruption, 2 % reordering, 1 % duplicates, 1 % delays of up to 5 ticks on everything
//! it receives), for `VF_SOAK_TICKS` ticks (default 100 000; the documented long run is
//! `VF_SOAK_TICKS=1000000 cargo test --release -p tests --test soak -- --nocapture`). On the
//! userspace bus by default, on SocketCAN with `VF_TEST_CAN=vcan0` (the vcan VM).
//!
//! Every state the peer sends carries its tick in joint 7's position; the firmware's trace
//! (`--trace-every 1`) shows the pose each tick computed, so the test sees which state the
//! controller used: a tick that says it used a fresh state must have used one newer than
//! every state used before, at most 3 ticks old (or one ahead: its SYNC was lost). The fixture force may not step by more
//! than its slew bound per tick. A configuration is re-uploaded every 10 s; each must be acked
//! within 5 s. At the end every injected fault must show in `timing.json`.

use std::collections::HashMap;
use std::io::BufRead;
use std::time::{Duration, Instant};

use shared::config::{Config, FixtureEnable};
use shared::kinematics::ArmModel;
use shared::wire::Arm;
use shared::wire::messages::{
    JointState, Message, Sync, TableKind, VisionExpert, VisionFrameEnd, joint_flags,
};
use shared_host::harness::{
    FirmwareArgs, FirmwareProcess, LoopMode, Output, Peer, RxFaults, UploadPolicy, upload,
};
use tests::{optimised_binary, test_bus};

const Q0: [f32; 7] = [0.0, 0.5, 0.0, -1.0, 0.0, 1.0, 0.0];
/// REMOTE_STALE of the controller's status flags (firmware::controller::flags).
const REMOTE_STALE: u32 = 1;

fn q_of(k: u32) -> [f32; 7] {
    let mut q = Q0;
    q[6] += 1e-4 * (k % 500) as f32;
    q
}

fn ticks() -> u32 {
    std::env::var("VF_SOAK_TICKS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100_000)
}

fn config_bytes(c: &Config) -> Vec<u8> {
    shared_host::harness::encode_config(c).unwrap()
}

#[test]
fn the_firmware_process_stays_fresh_and_counts_every_fault() {
    let n_ticks = ticks();
    let spec = test_bus("soak");
    let mut bus = spec.open().unwrap();
    let dir = std::env::temp_dir().join(format!("vf-soak-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (key, key_arg) = tests::test_key(&dir);
    let mut args = FirmwareArgs::new(spec.clone(), LoopMode::Lockstep, key_arg);
    args.idle_timeout_s = Some(10.0);
    args.timing_out = Some(dir.join("timing.json"));
    args.trace = Some(dir.join("trace.csv"));
    args.trace_every = Some(1);
    args.faults = Some(RxFaults {
        drop: 0.05,
        corrupt: 0.01,
        duplicate: 0.01,
        reorder: 0.02,
        delay: 0.01,
        delay_ticks: 5,
        seed: 11,
    });
    let mut fw = FirmwareProcess::spawn(
        &optimised_binary("firmware-linux", "vf-firmware"),
        &args,
        &Output::Inherit,
    )
    .unwrap();
    assert!(bus.wait_for_peer(Duration::from_secs(10)).unwrap());
    if matches!(spec, shared_host::any::BusSpec::SocketCan(_)) {
        std::thread::sleep(Duration::from_millis(500));
    }
    let mut peer = Peer::with_key(shared_host::harness::Polling(bus), &key);
    peer.await_controller(Duration::from_secs(10))
        .expect("the firmware announces itself");
    let model = ArmModel::<f32>::lwr4();
    let x0 = model.fk(&Q0);
    let cfg = |k: f32| Config {
        enable: FixtureEnable::VISION,
        x_targ: x0.to_array(),
        k_vs: [k, k, k, 40.0, 40.0, 40.0],
        ..Config::default()
    };
    // All faults at once leave an attempt (9 frames) a 40 % chance to arrive whole: resend
    // often enough that 5 s hold many attempts.
    let policy = UploadPolicy {
        timeout: Duration::from_secs(5),
        resend: Duration::from_millis(100),
        max_resend: Duration::from_millis(250),
        pace: Duration::from_micros(50),
    };
    let stop = std::sync::atomic::AtomicBool::new(false);
    let mut version = 1u16;
    let mut upload_times = Vec::new();
    let send_upload = |peer: &mut Peer<_>, version: u16, k: f32, times: &mut Vec<f64>| {
        let t = Instant::now();
        upload(
            peer,
            TableKind::Config,
            version,
            &config_bytes(&cfg(k)),
            &policy,
            &stop,
        )
        .unwrap_or_else(|e| panic!("upload v{version}: {e}"));
        times.push(t.elapsed().as_secs_f64());
    };
    send_upload(&mut peer, version, 1500.0, &mut upload_times);

    let mut expert = x0;
    expert.position.x += 0.02;
    // How long a tick waits for its torque commands (a skipped tick costs this much):
    // `VF_SOAK_WAIT_MS`, 5 ms by default (the VM, emulated, needs more).
    let wait = Duration::from_millis(
        std::env::var("VF_SOAK_WAIT_MS")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(5),
    );
    let (mut commands, mut missing) = (0u64, 0u64);
    for k in 1..=n_ticks {
        let now = u64::from(k) * 1000;
        if k % 10_000 == 0 {
            version += 1;
            let gain = if version.is_multiple_of(2) {
                1200.0
            } else {
                1500.0
            };
            send_upload(&mut peer, version, gain, &mut upload_times);
        }
        if k % 33 == 1 {
            peer.send(&Message::VisionExpert(VisionExpert {
                id: 1,
                seq: 0,
                stamp_us: now,
                mean: expert.to_array(),
                cov_upper: [
                    1e-6, 0.0, 0.0, 0.0, 0.0, 0.0, 1e-6, 0.0, 0.0, 0.0, 0.0, 1e-6, 0.0, 0.0, 0.0,
                    1e-4, 0.0, 0.0, 1e-4, 0.0, 1e-4,
                ],
            }))
            .unwrap();
            peer.send(&Message::VisionFrameEnd(VisionFrameEnd {
                count: 1,
                stamp_us: now,
            }))
            .unwrap();
        }
        peer.send(&Message::Sync(Sync {
            tick: k,
            time_us: now,
        }))
        .unwrap();
        for arm in Arm::ALL {
            peer.send(&Message::JointState(JointState {
                arm,
                tick: k,
                q: q_of(k),
                dq: [0.0; 7],
                flags: joint_flags::VALID | joint_flags::ENABLED,
            }))
            .unwrap();
        }
        let mut got = 0;
        // A lost SYNC or state skips the tick (lockstep): wait briefly, then go on.
        peer.recv_until(wait, |m| {
            if matches!(m, Message::TorqueCommand(_)) {
                got += 1;
            }
            got == 2
        })
        .unwrap();
        commands += got;
        missing += 2 - got.min(2);
    }
    peer.recv_until(Duration::from_millis(200), |_| false)
        .unwrap();
    let stopped = fw.stop(Duration::from_secs(5));
    assert!(
        matches!(stopped, shared_host::harness::Stopped::Terminated(s) if s.success()),
        "{stopped}"
    );
    let rep = fw.timing().expect("timing report").unwrap();
    let inj = rep.injected.expect("injected faults in timing.json");

    // Which state did each tick use? The trace's pose, matched against the poses sent.
    let poses: HashMap<[u32; 7], u32> = (0..500u32)
        .map(|k| (model.fk(&q_of(k)).to_array().map(f32::to_bits), k))
        .collect();
    let f = std::fs::File::open(dir.join("trace.csv")).unwrap();
    let mut lines = std::io::BufReader::new(f).lines();
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .unwrap()
        .split(',')
        .map(String::from)
        .collect();
    let col = |n: &str| header.iter().position(|h| h == n).unwrap();
    let (c_t, c_mode, c_flags, c_x) = (col("t_us"), col("mode"), col("flags"), col("x_ee_x"));
    let c_f = col("w_vf_x");
    let (mut last_used, mut fresh, mut prev_f) = (None::<u32>, 0u32, [0.0f32; 3]);
    let slew = Config::default().vf_slew_force * 1e-3;
    for line in lines {
        let line = line.unwrap();
        let v: Vec<&str> = line.split(',').collect();
        let k = (v[c_t].parse::<u64>().unwrap() / 1000) as u32;
        let flags = u32::from_str_radix(v[c_flags].trim_start_matches("0x"), 16).unwrap();
        let f: Vec<f32> = (0..3).map(|i| v[c_f + i].parse().unwrap()).collect();
        let d =
            ((f[0] - prev_f[0]).powi(2) + (f[1] - prev_f[1]).powi(2) + (f[2] - prev_f[2]).powi(2))
                .sqrt();
        // A skipped tick (lost SYNC) lets the time step by more than one period.
        assert!(
            d <= slew * 4.0 * 1.001 + 1e-5 || v[c_mode] == "Safe",
            "tick {k}: step {d} N"
        );
        prev_f = [f[0], f[1], f[2]];
        if v[c_mode] != "Running" || flags & REMOTE_STALE != 0 {
            continue;
        }
        let x: Vec<u32> = (0..7)
            .map(|i| v[c_x + i].parse::<f32>().unwrap().to_bits())
            .collect();
        let key: [u32; 7] = x.try_into().unwrap();
        let j = *poses
            .get(&key)
            .unwrap_or_else(|| panic!("tick {k}: pose of no state sent"));
        // The state's tick modulo 500, placed near k: at most 3 ticks old, or one tick
        // ahead (its SYNC was lost or overtaken, the node allows that).
        let age = ((k + 500 + 1 - j) % 500) as i64 - 1;
        assert!(
            (-1..=3).contains(&age),
            "tick {k}: used a state {age} ticks old"
        );
        let used = (i64::from(k) - age) as u32;
        if let Some(l) = last_used {
            assert!(used > l, "tick {k}: state {used} after state {l}");
        }
        last_used = Some(used);
        fresh += 1;
    }
    let c = &rep.node.counters;
    println!(
        "process soak {n_ticks} ticks: firmware ticks {}, fresh {fresh}, commands {commands} (missing {missing}); injected {inj:?}; stale states {}, wire errors {}, uploads {} acked (slowest {:.2} s)",
        rep.ticks,
        c.states_stale,
        rep.frame_errors,
        upload_times.len(),
        upload_times.iter().cloned().fold(0.0, f64::max)
    );
    let _ = std::fs::remove_dir_all(&dir);
    // Every upload acked within 5 s (`upload` fails the test otherwise).
    assert_eq!(upload_times.len() as u32, n_ticks / 10_000 + 1);
    // The faults happened and show in the report.
    assert!(inj.dropped > 0 && inj.corrupted > 0 && inj.duplicated > 0);
    assert!(inj.reordered > 0 && inj.delayed > 0);
    assert_eq!(
        u64::from(rep.frames_rx),
        inj.passed,
        "every delivered frame received"
    );
    assert!(c.states_stale > 0);
    // Each corrupted frame gives at most one integrity error (two when it was also
    // duplicated); most are caught, not all: a flip in a postcard frame without CRC (frame
    // ends, upload chunks, caught at the commit's CRC-32C instead) or in a fragment header
    // (a fragment error) is not an integrity error.
    let w = &rep.wire;
    let integrity =
        u64::from(w.bad_crc + w.decode + w.trailing_bytes + w.invalid_field + w.bad_length);
    println!("wire: {w:?}");
    assert!(
        integrity <= inj.corrupted + inj.duplicated,
        "{integrity} of {}",
        inj.corrupted
    );
    assert!(
        integrity * 2 >= inj.corrupted,
        "{integrity} of {}",
        inj.corrupted
    );
    assert!(fresh > n_ticks / 2, "fresh ticks {fresh}");
}
