//! `drive_feeder IFACE SECONDS`: plays both arms' drives against a real-time `vf-firmware` on a
//! SocketCAN interface, for the bus-fault test inside the vcan VM (`scripts/busoff-inside.sh`).
//!
//! As a drive does in real-time operation, it answers every torque command with its arm's
//! joint state for that command's tick (valid, a fixed pose inside the limits) — one per arm
//! and millisecond at 1 kHz. It follows its own socket's health to tell the phases of the
//! run apart: *before* the link first goes down, *down*, and *after* (its first send that
//! goes out again). It prints every change of the controller's `Status` (state, flags, safe
//! reasons, boot) and of its own health on stderr, and on stdout one JSON summary:
//! statuses and statuses with `BUS_FAULT` per phase, whether a `Status` with `SHUTDOWN` came,
//! and the bit values it tested (so the checker, `scripts/check-busoff.py`, repeats no
//! constant of the contract).
//!
//! Exit status: 0 after `SECONDS`, 2 for bad arguments or a bus that cannot be opened.

use std::time::{Duration, Instant};

use serde_json::json;
use shared::bus::{BusHealth, CanBus};
use shared::wire::NodeRole;
use shared::wire::messages::{JointState, Message, joint_flags, safe_reasons, unwrap_tick16};
use shared_host::harness::Peer;
use shared_host::socketcan::SocketCanBus;

/// The pose both drives report (rad): the lockstep test's, inside the LWR 4's limits.
const POSE: [f32; 7] = [0.1, 0.6, -0.1, -1.2, 0.05, 1.0, 0.2];

/// Where the run is, as this feeder's own socket sees the link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Before,
    Down,
    After,
}

impl Phase {
    fn index(self) -> usize {
        self as usize
    }
}

#[derive(Default)]
struct Counts {
    statuses: [u64; 3],
    bus_fault: [u64; 3],
    shutdown_seen: bool,
    torques: u64,
    states_sent: u64,
    send_errors: u64,
}

fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (iface, seconds) = match args.as_slice() {
        [i, s] => match s.parse::<f64>() {
            Ok(s) if s.is_finite() && s > 0.0 => (i.clone(), s),
            _ => return usage(&format!("SECONDS must be a positive number, got {s:?}")),
        },
        _ => return usage("two arguments"),
    };
    let bus = match SocketCanBus::open(&iface) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("drive_feeder: {e}");
            return std::process::ExitCode::from(2);
        }
    };
    let summary = feed(Peer::new(bus), Duration::from_secs_f64(seconds));
    println!("{summary}");
    std::process::ExitCode::SUCCESS
}

fn usage(why: &str) -> std::process::ExitCode {
    eprintln!("drive_feeder: {why}\nusage: drive_feeder IFACE SECONDS");
    std::process::ExitCode::from(2)
}

fn feed(mut peer: Peer<SocketCanBus>, run_for: Duration) -> serde_json::Value {
    let t0 = Instant::now();
    let ms = || t0.elapsed().as_millis();
    let mut c = Counts::default();
    let mut phase = Phase::Before;
    let mut health = BusHealth::Active;
    // Each drive's 32-bit view of the controller's tick (it sees only the low 16 bits).
    let mut ticks = [0u32; 2];
    let mut last_status: Option<(u8, u16, u16, u32)> = None;
    while t0.elapsed() < run_for {
        match peer.recv(Duration::from_millis(5)) {
            Ok(Some(Message::TorqueCommand(t))) => {
                c.torques += 1;
                let i = usize::from(t.arm.index());
                ticks[i] = unwrap_tick16(ticks[i], t.tick);
                let state = Message::JointState(JointState {
                    arm: t.arm,
                    tick: ticks[i],
                    q: POSE,
                    dq: [0.0; 7],
                    flags: joint_flags::VALID | joint_flags::ENABLED,
                });
                match peer.send(&state) {
                    Ok(_) => c.states_sent += 1,
                    Err(_) => c.send_errors += 1,
                }
            }
            Ok(Some(Message::Status(s))) if s.node == NodeRole::Controller => {
                c.statuses[phase.index()] += 1;
                if s.safe_reasons & safe_reasons::BUS_FAULT != 0 {
                    c.bus_fault[phase.index()] += 1;
                }
                c.shutdown_seen |= s.safe_reasons & safe_reasons::SHUTDOWN != 0;
                let now = (s.state as u8, s.flags, s.safe_reasons, s.boot);
                if last_status != Some(now) {
                    eprintln!(
                        "drive_feeder: {:>5} ms [{phase:?}] status tick {} state {:?} flags \
                         {:#06x} safe_reasons {:#06x} boot {}",
                        ms(),
                        s.tick,
                        s.state,
                        s.flags,
                        s.safe_reasons,
                        s.boot
                    );
                    last_status = Some(now);
                }
            }
            Ok(_) => {}
            Err(e) => {
                eprintln!("drive_feeder: {:>5} ms bus: {e}", ms());
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        let h = peer.bus_mut().health();
        if h != health {
            let next = match (phase, h) {
                (_, BusHealth::Down) => Phase::Down,
                (Phase::Down, _) => Phase::After,
                (p, _) => p,
            };
            eprintln!(
                "drive_feeder: {:>5} ms bus health {health:?} -> {h:?} ({next:?})",
                ms()
            );
            health = h;
            phase = next;
        }
    }
    json!({
        "seconds": run_for.as_secs_f64(),
        "phase_at_end": format!("{phase:?}"),
        "statuses": { "before": c.statuses[0], "down": c.statuses[1], "after": c.statuses[2] },
        "bus_fault": { "before": c.bus_fault[0], "down": c.bus_fault[1], "after": c.bus_fault[2] },
        "shutdown_seen": c.shutdown_seen,
        "torque_commands": c.torques,
        "joint_states_sent": c.states_sent,
        "send_errors": c.send_errors,
        "bits": { "BUS_FAULT": safe_reasons::BUS_FAULT, "SHUTDOWN": safe_reasons::SHUTDOWN },
    })
}
