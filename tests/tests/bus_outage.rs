//! `vf-firmware` in real-time mode loses its bus and must ride it out: on the userspace bus
//! the firmware's socket file is removed under it (nobody can reach it any more: the bus
//! reports `Down`). The process must see the health go down, keep ticking — its idle timeout
//! does not run while the bus is down — and end at its `--duration`, writing its report.
//! (The same on real SocketCAN, with the link set down and up, is `scripts/busoff-inside.sh`
//! inside the vcan VM.)

use std::time::{Duration, Instant};

use shared::wire::Arm;
use shared::wire::messages::{JointState, Message, joint_flags};
use shared_host::any::BusSpec;
use shared_host::harness::{FirmwareArgs, FirmwareProcess, LoopMode, Output, Peer};
use shared_host::userspace::UserspaceBus;
use tests::firmware_binary;

#[test]
fn firmware_rides_out_a_bus_that_goes_down() {
    let name = format!("it-outage-{}", std::process::id());
    let dir = std::env::temp_dir().join(format!("vf-outage-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("firmware.log");
    let (key, key_arg) = tests::test_key(&dir);
    let mut args = FirmwareArgs::new(
        BusSpec::Userspace(name.clone()),
        LoopMode::Realtime,
        key_arg,
    );
    args.duration_s = Some(2.0);
    // Far shorter than the outage: only the bus being down may keep the process alive.
    args.idle_timeout_s = Some(0.3);
    args.timing_out = Some(dir.join("timing.json"));
    let mut fw =
        FirmwareProcess::spawn(&firmware_binary(), &args, &Output::File(log.clone())).unwrap();
    let mut peer = Peer::with_key(UserspaceBus::join(&name).unwrap(), &key);
    assert!(
        peer.bus_mut()
            .wait_for_peers(1, Duration::from_secs(10))
            .unwrap(),
        "firmware did not join the bus"
    );
    let fw_socket = std::fs::read_dir(peer.bus().dir())
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p != peer.bus().socket_path())
        .expect("the firmware's socket file");

    // Joint states every millisecond (the firmware is not idle), then its socket file goes.
    let t0 = Instant::now();
    let mut removed_at = None;
    let mut k = 0u32;
    let mut status = None;
    while t0.elapsed() < Duration::from_secs(10) {
        status = fw.exited();
        if status.is_some() {
            break;
        }
        if removed_at.is_none() && t0.elapsed() > Duration::from_millis(400) {
            std::fs::remove_file(&fw_socket).unwrap();
            removed_at = Some(t0.elapsed());
        }
        k += 1;
        for arm in [Arm::Remote, Arm::Input] {
            let s = JointState {
                arm,
                tick: k,
                q: [0.1, 0.6, -0.1, -1.2, 0.05, 1.0, 0.2],
                dq: [0.0; 7],
                flags: joint_flags::VALID,
            };
            peer.send(&Message::JointState(s)).unwrap();
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let text = std::fs::read_to_string(&log).unwrap();
    println!("firmware log:\n{text}");
    assert!(
        status.is_some_and(|s| s.success()),
        "the firmware did not end by itself, cleanly, within 10 s: {status:?}"
    );
    let report = fw.timing().expect("timing report asked for").unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    println!(
        "socket removed at {:?}; report: exit {:?}, {} ticks, rx {}, boot {}, safe_reasons {:#06x}",
        removed_at,
        report.exit_reason,
        report.ticks,
        report.frames_rx,
        report.node.boot,
        report.node.safe_reasons
    );
    assert!(
        text.contains("bus health Active -> Down"),
        "the firmware did not see its bus go down"
    );
    assert_eq!(report.exit_reason, "duration", "{report:?}");
    assert!(report.frames_rx > 0, "the firmware never heard the peer");
    // The outage was a bus fault, the node held its safe state for it, and said at exit that
    // it was shutting down.
    use shared::wire::messages::safe_reasons::{BUS_FAULT, SHUTDOWN};
    assert!(report.node.counters.bus_faults >= 1, "{report:?}");
    assert_eq!(
        report.node.safe_reasons & (BUS_FAULT | SHUTDOWN),
        BUS_FAULT | SHUTDOWN,
        "safe reasons at exit {:#06x}",
        report.node.safe_reasons
    );
}
