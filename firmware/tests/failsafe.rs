//! The fail-safe node (docs/safety.md): every fault and its reaction, through real encoded
//! frames. Each test drives the node into the fault from normal operation and checks the
//! reaction on the wire (torque flags, Status) and in the counters.

mod common;

use common::{Q0, Rig, config_bytes, force, moment, trajectory_bytes, vision_cfg, x0};
use firmware::Mode;
use firmware::node::{DRIVE_FAULT_HOLD_TICKS, FAULT_HOLD_TICKS, UPLOAD_TIMEOUT_US};
use shared::bus::BusHealth;
use shared::wire::messages::{
    Message, NackReason, NodeState, Status, TableBegin, TableKind, VisionClear, joint_flags,
    safe_reasons, status_flags, torque_flags,
};
use shared::wire::{Arm, NodeRole};

const OK: u8 = joint_flags::VALID | joint_flags::ENABLED;

fn running(cfg: &firmware::Config) -> Rig {
    let mut r = Rig::new();
    r.configure(cfg, 1);
    for _ in 0..5 {
        r.step();
    }
    assert_eq!(r.node.last_outputs().status.mode, Mode::Running);
    r
}

fn nack(m: Option<Message>) -> Option<NackReason> {
    match m {
        Some(Message::TableNack(n)) => Some(n.reason),
        _ => None,
    }
}

/// A connector expert 2 cm beside the end effector (outside its 5 mm dead zone).
fn beside() -> [f32; 7] {
    let mut p = x0();
    p.position.x += 0.02;
    p.to_array()
}

#[test]
fn an_unconfigured_node_holds_the_safe_state_and_says_why() {
    let mut r = Rig::new();
    for _ in 0..50 {
        let o = r.step();
        assert_eq!(o.status.mode, Mode::Safe);
        assert!(
            r.torque_flags()
                .iter()
                .all(|f| f & torque_flags::SAFE_STOP != 0)
        );
        assert_eq!(o.telemetry.w_vf, [0.0; 6]);
        let s = r.status().expect("status every tick");
        assert_eq!(s.state, NodeState::SafeState);
        assert_ne!(s.flags & status_flags::NOT_CONFIGURED, 0);
        assert_ne!(s.safe_reasons & safe_reasons::NOT_CONFIGURED, 0);
        assert_eq!((s.boot, s.config_version), (3, 0));
    }
    r.configure(&vision_cfg(), 1);
    let o = r.step();
    assert_eq!(o.status.mode, Mode::Running);
    assert!(
        r.torque_flags()
            .iter()
            .all(|f| f & torque_flags::ENABLE != 0)
    );
    let s = r.status().unwrap();
    assert_eq!(
        (s.flags & status_flags::NOT_CONFIGURED, s.safe_reasons),
        (0, 0)
    );
    assert_eq!(s.config_version, 1);
}

#[test]
fn a_configuration_with_the_trajectory_fixture_also_needs_its_table() {
    let mut r = Rig::new();
    r.configure(&firmware::Config::default(), 1);
    for _ in 0..10 {
        assert_eq!(r.step().status.mode, Mode::Safe);
    }
    assert_ne!(r.status().unwrap().flags & status_flags::NOT_CONFIGURED, 0);
    let a = r.upload(TableKind::Trajectory, 1, &trajectory_bytes());
    assert!(matches!(a, Some(Message::TableAck(_))), "{a:?}");
    assert_eq!(r.step().status.mode, Mode::Running);
    assert!(r.node.is_configured());
}

#[test]
fn a_configuration_outside_the_envelope_is_nacked_and_the_old_one_stays() {
    let mut r = running(&vision_cfg());
    for bad in [
        firmware::Config {
            k_vs: [1e6; 6],
            ..vision_cfg()
        },
        firmware::Config {
            max_vf_force: 1e3,
            ..vision_cfg()
        },
        firmware::Config {
            joint_timeout_ticks: 1000,
            ..vision_cfg()
        },
        firmware::Config {
            max_torque: [500.0; 7],
            ..vision_cfg()
        },
    ] {
        let before = r.node.counters().configs_rejected;
        let a = r.upload(TableKind::Config, 2, &config_bytes(&bad));
        assert_eq!(nack(a), Some(NackReason::OutsideEnvelope));
        assert_eq!(r.node.counters().configs_rejected, before + 1);
        assert_eq!(r.node.config_version(), 1);
        assert_eq!(*r.node.controller().config(), vision_cfg());
        r.step();
        assert_ne!(r.status().unwrap().flags & status_flags::CONFIG_REJECTED, 0);
        assert_eq!(r.node.last_outputs().status.mode, Mode::Running);
    }
}

#[test]
fn versions_must_increase_and_a_resent_table_is_acked_once() {
    let mut r = running(&vision_cfg());
    let v2 = firmware::Config {
        k_vs: [1000.0, 1000.0, 1000.0, 30.0, 30.0, 30.0],
        ..vision_cfg()
    };
    let ok = r.node.counters().uploads_ok;
    assert!(matches!(
        r.upload(TableKind::Config, 2, &config_bytes(&v2)),
        Some(Message::TableAck(_))
    ));
    // The same version and bytes again (its ack was lost): acked, not applied twice.
    assert!(matches!(
        r.upload(TableKind::Config, 2, &config_bytes(&v2)),
        Some(Message::TableAck(_))
    ));
    assert_eq!(r.node.counters().uploads_ok, ok + 1);
    // An older version, or the same version with other bytes: stale.
    for (v, c) in [(1, vision_cfg()), (2, vision_cfg())] {
        assert_eq!(
            nack(r.upload(TableKind::Config, v, &config_bytes(&c))),
            Some(NackReason::StaleVersion)
        );
    }
    assert_eq!(*r.node.controller().config(), v2);
}

#[test]
fn a_second_upload_is_busy_and_an_idle_one_times_out() {
    let mut r = running(&vision_cfg());
    let bytes = trajectory_bytes();
    let msgs: Vec<Message> = shared::wire::table::upload(TableKind::Trajectory, 5, &bytes)
        .unwrap()
        .collect();
    // Begin and two chunks, then silence.
    for m in &msgs[..3] {
        r.deliver(m);
    }
    let cfg = config_bytes(&vision_cfg());
    let begin = Message::TableBegin(TableBegin {
        kind: TableKind::Config,
        version: 9,
        total_len: cfg.len() as u32,
        crc32: shared::wire::crc32c(&cfg),
    });
    r.got.clear();
    r.deliver(&begin);
    assert!(matches!(&r.got[..], [Message::TableNack(n)] if n.reason == NackReason::Busy));
    assert_eq!(r.node.counters().uploads_busy, 1);
    // Idle past the timeout: abandoned at the next tick, counted; the other upload goes on.
    let ticks = UPLOAD_TIMEOUT_US / common::PERIOD_US + 2;
    for _ in 0..ticks {
        r.step();
    }
    assert_eq!(r.node.counters().uploads_timed_out, 1);
    assert!(matches!(
        r.upload(TableKind::Config, 9, &cfg),
        Some(Message::TableAck(_))
    ));
    // The half-sent table never touched the controller.
    assert!(r.node.controller().table().is_none());
}

#[test]
fn duplicate_reordered_old_and_future_states_are_dropped_and_counted() {
    // Two identical nodes; one also gets a duplicate, a reordered, an old and a future
    // state after the good one. Their outputs must stay identical.
    let (mut a, mut b) = (running(&vision_cfg()), running(&vision_cfg()));
    let mut dq = [0.0; 7];
    dq[0] = 0.01;
    for r in [&mut a, &mut b] {
        let k = r.k;
        r.deliver(&Message::Sync(shared::wire::messages::Sync {
            tick: k,
            time_us: r.now(),
        }));
        r.deliver(&Rig::state(Arm::Remote, k, Q0, dq, OK));
    }
    let k = b.k;
    for t in [k, k - 1, k - 5, k + 10] {
        b.deliver(&Rig::state(Arm::Remote, t, Q0, [0.5; 7], OK));
    }
    assert_eq!(b.node.counters().states_stale, 4);
    assert_eq!(a.node.counters().states_stale, 0);
    let mut outs = Vec::new();
    for r in [&mut a, &mut b] {
        r.deliver(&Rig::state(Arm::Input, k, Q0, [0.0; 7], OK));
        outs.push(r.tick_only());
    }
    assert_eq!(outs[0].status.mode, Mode::Running);
    assert_eq!(outs[0].tau_remote, outs[1].tau_remote);
    assert_eq!(outs[0].telemetry.w_remote, outs[1].telemetry.w_remote);
    // The moving remote arm shows in the coupling's damping: the good state was used.
    assert!(force(&outs[0].telemetry.w_remote) > 0.0);
}

#[test]
fn a_drive_fault_or_a_state_without_valid_enters_the_safe_state_at_once() {
    for flags in [OK | joint_flags::FAULT, joint_flags::ENABLED] {
        let mut r = running(&vision_cfg());
        let o = r.step_with(Q0, [0.0; 7], flags);
        assert_eq!(o.status.mode, Mode::Safe, "flags {flags:#x}");
        assert!(
            r.torque_flags()
                .iter()
                .all(|f| f & torque_flags::SAFE_STOP != 0)
        );
        assert_ne!(
            r.status().unwrap().safe_reasons & safe_reasons::DRIVE_FAULT,
            0
        );
        assert_eq!(r.node.counters().states_faulty, 2);
        // Held while faults keep coming, then DRIVE_FAULT_HOLD_TICKS good ticks to recover.
        for _ in 0..DRIVE_FAULT_HOLD_TICKS - 1 {
            assert_eq!(r.step().status.mode, Mode::Safe);
        }
        let mut back = None;
        for i in 0..5 {
            if r.step().status.mode == Mode::Running {
                back = Some(i);
                break;
            }
        }
        assert!(back.is_some(), "recovers after the hold");
    }
}

#[test]
fn implausible_states_enter_the_safe_state_at_once() {
    let mut beyond = Q0;
    beyond[1] = 2.3; // the LWR4's joint 2 stops at 120° = 2.09 rad
    for (q, dq) in [
        (beyond, [0.0; 7]),
        (Q0, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1e30]),
        (Q0, [0.0, 0.0, 5.0, 0.0, 0.0, 0.0, 0.0]),
    ] {
        let mut r = running(&vision_cfg());
        let o = r.step_with(q, dq, OK);
        assert_eq!(o.status.mode, Mode::Safe, "q {q:?} dq {dq:?}");
        assert_ne!(o.status.safe_reasons & safe_reasons::IMPLAUSIBLE_STATE, 0);
        assert!(r.node.controller().counters().joints_implausible >= 1);
        assert!(
            o.tau_remote
                .iter()
                .all(|t| t.abs() <= 1e-6 || t.is_finite())
        );
    }
}

#[test]
fn a_late_tick_is_a_stall() {
    let mut r = running(&vision_cfg());
    // The next tick comes 10 ms after the previous one (bound: 5 ms).
    r.k += 9;
    let o = r.step();
    assert_eq!(o.status.mode, Mode::Safe);
    assert_ne!(r.status().unwrap().safe_reasons & safe_reasons::STALL, 0);
    assert_eq!(r.node.counters().stalls, 1);
    for _ in 0..FAULT_HOLD_TICKS - 1 {
        assert_eq!(r.step().status.mode, Mode::Safe);
    }
    assert_eq!(r.step().status.mode, Mode::Running);
}

#[test]
fn bus_off_and_transmit_errors_are_bus_faults() {
    let mut r = running(&vision_cfg());
    r.node.set_bus_health(BusHealth::BusOff);
    let o = r.step();
    assert_eq!(o.status.mode, Mode::Safe);
    assert_ne!(
        r.status().unwrap().safe_reasons & safe_reasons::BUS_FAULT,
        0
    );
    r.node.set_bus_health(BusHealth::Active);
    for _ in 0..FAULT_HOLD_TICKS {
        assert_eq!(r.step().status.mode, Mode::Safe);
    }
    assert_eq!(r.step().status.mode, Mode::Running);
    // Sixteen failed frames in a row are a failed transmit path.
    for _ in 0..16 {
        r.node.note_tx_error();
    }
    assert_eq!(r.step().status.mode, Mode::Safe);
    assert_eq!(r.node.counters().bus_faults, 2);
    // An error-passive controller is a fault too; a warning is not.
    let mut w = running(&vision_cfg());
    w.node.set_bus_health(BusHealth::Warning);
    assert_eq!(w.step().status.mode, Mode::Running);
    w.node.set_bus_health(BusHealth::Passive);
    assert_eq!(w.step().status.mode, Mode::Safe);
}

#[test]
fn shutdown_commands_safe_stop_and_says_so() {
    let mut r = running(&vision_cfg());
    r.got.clear();
    let mut out = Vec::new();
    r.node
        .shutdown(r.now(), &mut |f: &shared::frame::Frame| out.push(*f));
    let mut rx = shared::wire::codec::Reassembler::<4>::default();
    let msgs: Vec<Message> = out
        .iter()
        .filter_map(|f| rx.push(f, 0).ok().flatten())
        .collect();
    let stops: Vec<_> = msgs
        .iter()
        .filter_map(|m| match m {
            Message::TorqueCommand(c) => Some(*c),
            _ => None,
        })
        .collect();
    assert_eq!(stops.len(), 2);
    assert!(
        stops
            .iter()
            .all(|c| c.flags == torque_flags::SAFE_STOP && c.tau == [0.0; 7])
    );
    let st: Vec<Status> = msgs
        .iter()
        .filter_map(|m| match m {
            Message::Status(s) => Some(*s),
            _ => None,
        })
        .collect();
    assert!(
        matches!(&st[..], [s] if s.safe_reasons & safe_reasons::SHUTDOWN != 0 && s.state == NodeState::SafeState)
    );
    assert_eq!(r.step().status.mode, Mode::Safe);
}

#[test]
fn replayed_and_old_camera_frames_are_not_fresh() {
    let mut r = running(&vision_cfg());
    for _ in 0..600 {
        r.step();
    }
    let stamp = r.now();
    r.camera_frame_at(1, beside(), stamp);
    assert_eq!(r.node.counters().vision_frames, 1);
    r.step();
    // The same frame again, and one 0.5 s old: dropped.
    r.camera_frame_at(1, beside(), stamp);
    let old = r.now() - 500_000;
    r.camera_frame_at(1, beside(), old);
    assert_eq!(r.node.counters().vision_frames_stale, 2);
    assert_eq!(r.node.counters().vision_frames, 1);
    // No fresh frame for longer than expert_max_age (0.2 s): VISION_STALE.
    assert_eq!(r.status().unwrap().flags & status_flags::VISION_STALE, 0);
    for _ in 0..250 {
        r.step();
    }
    assert_ne!(r.status().unwrap().flags & status_flags::VISION_STALE, 0);
    // A VisionClear older than the last frame applied is stale too.
    r.deliver(&Message::VisionClear(VisionClear {
        stamp_us: stamp - 1,
    }));
    assert_eq!(r.node.counters().vision_frames_stale, 3);
}

#[test]
fn heartbeats_of_other_nodes_are_consumed() {
    let mut r = running(&vision_cfg());
    let hb = |node| common::heartbeat(node, 0);
    r.deliver(&hb(NodeRole::Perception));
    for _ in 0..299 {
        r.step();
    }
    assert_eq!(r.status().unwrap().heartbeat_lost, 0);
    for _ in 0..3 {
        r.step();
    }
    let bit = 1 << NodeRole::Perception.index();
    assert_eq!(r.status().unwrap().heartbeat_lost, bit);
    assert_eq!(r.node.counters().heartbeats_lost, 1);
    r.deliver(&hb(NodeRole::Perception));
    r.step();
    assert_eq!(r.status().unwrap().heartbeat_lost, 0);
    // Reported, not a reason for the safe state.
    assert_eq!(r.node.last_outputs().status.mode, Mode::Running);
}

/// Every change of the fixture wrench blends in at the configured rate: an expert appearing,
/// VisionClear, a stiffer configuration, a new trajectory table, the ramp after the safe
/// state. The bound is checked every tick, and the wrench must actually move.
#[test]
fn every_swap_blends_at_the_slew_rate() {
    let cfg = vision_cfg();
    let mut r = running(&cfg);
    let (df, dm) = (cfg.vf_slew_force * 1e-3, cfg.vf_slew_moment * 1e-3);
    let mut prev = r.node.last_outputs().telemetry.w_vf;
    let mut peak = 0.0f32;
    let mut check = |r: &mut Rig, n: usize, camera: bool, peak: &mut f32| {
        for _ in 0..n {
            if camera {
                r.camera_frame(1, beside());
            }
            let w = r.step().telemetry.w_vf;
            let d: Vec<f32> = w.iter().zip(prev.iter()).map(|(a, b)| a - b).collect();
            let (f, m) = (
                (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt(),
                (d[3] * d[3] + d[4] * d[4] + d[5] * d[5]).sqrt(),
            );
            assert!(f <= df * 1.001 + 1e-5, "force step {f} N");
            assert!(m <= dm * 1.001 + 1e-6, "moment step {m} N·m");
            *peak = peak.max(force(&w));
            prev = w;
        }
    };
    // An expert appears.
    check(&mut r, 100, true, &mut peak);
    assert!(peak > 10.0, "the fixture engaged ({peak} N)");
    // VisionClear: the force falls, blended.
    r.deliver(&Message::VisionClear(VisionClear { stamp_us: r.now() }));
    check(&mut r, 100, false, &mut peak);
    assert!(force(&r.node.last_outputs().telemetry.w_vf) < 1e-3);
    // Back, then a stiffer configuration (the same attractor, more force).
    check(&mut r, 100, true, &mut peak);
    let stiffer = firmware::Config {
        k_vs: [3000.0, 3000.0, 3000.0, 100.0, 100.0, 100.0],
        max_vf_force: 50.0,
        ..cfg
    };
    let before = force(&r.node.last_outputs().telemetry.w_vf);
    r.configure(&stiffer, 2);
    check(&mut r, 100, true, &mut peak);
    assert!(force(&r.node.last_outputs().telemetry.w_vf) > before + 5.0);
    // The trajectory fixture switched on with its table.
    r.configure(
        &firmware::Config {
            enable: firmware::FixtureEnable::MULTIMODAL,
            ..stiffer
        },
        3,
    );
    let a = r.upload(TableKind::Trajectory, 1, &trajectory_bytes());
    assert!(matches!(a, Some(Message::TableAck(_))));
    check(&mut r, 100, true, &mut peak);
    assert!(moment(&prev).is_finite());
}

#[test]
fn a_sync_that_goes_back_starts_a_new_run() {
    // The next trial of a simulator that keeps the firmware starts again at tick 1.
    let mut r = running(&vision_cfg());
    for _ in 0..2000 {
        r.step();
    }
    r.k = 1;
    for _ in 0..5 {
        r.step();
    }
    let o = r.step();
    assert_eq!(o.status.mode, Mode::Running);
    assert_eq!(
        o.status.flags & firmware::controller::flags::REMOTE_STALE,
        0
    );
}

#[test]
fn a_late_or_repeated_sync_is_stale() {
    let mut r = running(&vision_cfg());
    for _ in 0..1000 {
        r.step();
    }
    let k = r.k;
    for t in [k - 1, k - 3, k - 900] {
        r.got.clear();
        r.deliver(&Message::Sync(shared::wire::messages::Sync {
            tick: t,
            time_us: u64::from(t) * 1000,
        }));
    }
    assert_eq!(r.node.counters().syncs_stale, 3);
    // The next tick still runs on fresh states.
    assert_eq!(r.step().status.mode, Mode::Running);
}

#[test]
fn a_fresh_node_takes_any_sync() {
    // A restarted firmware joining a run at tick 65 000 (its 16 bits look "behind" tick 0).
    let mut r = Rig::new();
    r.configure(&vision_cfg(), 1);
    r.k = 65_000;
    for _ in 0..5 {
        r.step();
    }
    assert_eq!(r.node.counters().syncs_stale, 0);
    assert_eq!(r.step().status.mode, Mode::Running);
}
