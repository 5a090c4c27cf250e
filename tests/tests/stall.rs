//! A stalled control loop is a fault: `vf-firmware` in real time is stopped (SIGSTOP) for
//! 100 ms and resumed; its first tick after that comes far later than the 5 ms stall bound,
//! so the node enters its safe state with reason STALL, says so in its Status, counts it in
//! `timing.json`, and comes back to running once the hold has passed.

use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use shared::config::{Config, FixtureEnable};
use shared::wire::Arm;
use shared::wire::messages::{
    JointState, Message, NodeState, TableKind, joint_flags, safe_reasons,
};
use shared::wire::table;
use shared_host::harness::{
    FirmwareArgs, FirmwareProcess, LoopMode, Output, Peer, Polling, UploadPolicy, upload,
};
use tests::{firmware_binary, test_bus};

const Q0: [f32; 7] = [0.0, 0.5, 0.0, -1.0, 0.0, 1.0, 0.0];

fn signal(pid: u32, sig: &str) {
    let st = std::process::Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .unwrap();
    assert!(st.success(), "kill {sig} {pid}");
}

#[test]
fn a_stalled_loop_enters_the_safe_state_and_recovers() {
    let spec = test_bus("stall");
    let mut bus = spec.open().unwrap();
    let dir = std::env::temp_dir().join(format!("vf-stall-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (key, key_arg) = tests::test_key(&dir);
    let mut args = FirmwareArgs::new(spec.clone(), LoopMode::Realtime, key_arg);
    args.duration_s = Some(4.0);
    args.idle_timeout_s = Some(2.0);
    args.timing_out = Some(dir.join("timing.json"));
    let mut fw = FirmwareProcess::spawn(&firmware_binary(), &args, &Output::Inherit).unwrap();
    assert!(bus.wait_for_peer(Duration::from_secs(10)).unwrap());
    if matches!(spec, shared_host::any::BusSpec::SocketCan(_)) {
        std::thread::sleep(Duration::from_millis(500));
    }
    let mut peer = Peer::with_key(Polling(bus), &key);
    peer.await_controller(Duration::from_secs(10))
        .expect("the firmware announces itself");
    let cfg = Config {
        enable: FixtureEnable::VISION,
        ..Config::default()
    };
    let mut buf = vec![0u8; table::CONFIG_MAX_LEN];
    let n = table::encode_config(&cfg, &mut buf).unwrap();
    upload(
        &mut peer,
        TableKind::Config,
        1,
        &buf[..n],
        &UploadPolicy::default(),
        &AtomicBool::new(false),
    )
    .unwrap();

    // The drives answer every torque command; the controller's statuses are recorded.
    let t0 = Instant::now();
    let mut statuses: Vec<(Duration, NodeState, u16)> = Vec::new();
    let mut stopped_at = None;
    while t0.elapsed() < Duration::from_secs(3) {
        if stopped_at.is_none() && t0.elapsed() > Duration::from_millis(1000) {
            signal(fw.id().unwrap(), "-STOP");
            std::thread::sleep(Duration::from_millis(100));
            signal(fw.id().unwrap(), "-CONT");
            stopped_at = Some(t0.elapsed());
        }
        let mut cmd = None;
        peer.recv_until(Duration::from_millis(5), |m| match m {
            Message::TorqueCommand(c) => {
                cmd = Some(c.tick);
                true
            }
            Message::Status(s) if s.node == shared::wire::NodeRole::Controller => {
                statuses.push((t0.elapsed(), s.state, s.safe_reasons));
                false
            }
            _ => false,
        })
        .unwrap();
        if let Some(tick) = cmd {
            for arm in Arm::ALL {
                peer.send(&Message::JointState(JointState {
                    arm,
                    tick: u32::from(tick),
                    q: Q0,
                    dq: [0.0; 7],
                    flags: joint_flags::VALID | joint_flags::ENABLED,
                }))
                .unwrap();
            }
        }
    }
    let stop = fw.stop(Duration::from_secs(5));
    let rep = fw.timing().expect("timing report").unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let stopped_at = stopped_at.unwrap();
    let ok_before = statuses
        .iter()
        .any(|s| s.0 < stopped_at && s.1 == NodeState::Ok);
    let stall = statuses
        .iter()
        .find(|s| s.0 >= stopped_at && s.2 & safe_reasons::STALL != 0);
    let ok_after =
        stall.and_then(|st| statuses.iter().find(|s| s.0 > st.0 && s.1 == NodeState::Ok));
    println!(
        "stopped at {stopped_at:?}; STALL status at {:?}; running again at {:?}; stalls {}; exit {stop}",
        stall.map(|s| s.0),
        ok_after.map(|s| s.0),
        rep.node.counters.stalls
    );
    assert!(ok_before, "the node never ran before the stall");
    assert!(stall.is_some(), "no Status with STALL after the stall");
    assert!(ok_after.is_some(), "the node did not recover");
    assert!(rep.node.counters.stalls >= 1);
}
