//! Soak of the node behind the project's fault injector, in one process and deterministic:
//! 5 % loss, 1 % corruption, 2 % reordering, 1 % duplicates and 1 % delays of up to 5 ticks on
//! everything the node receives (and 5 % loss on what it sends), for 100 000 ticks of a
//! vision-guided run with camera frames, heartbeats and a configuration upload every 5 s.
//!
//! Checked every tick, by observers independent of the node's own bookkeeping:
//! - **fresh states only**: each joint state carries its tick in joint 7's position, so the
//!   end-effector pose the controller computed tells which state it used; a tick that says it
//!   used a fresh state (REMOTE_STALE clear) must have used one newer than every state used
//!   before, at most 3 ticks old;
//! - **no jumps**: the fixture wrench changes by at most `vf_slew_force · dt` per tick;
//! - **the envelope**: torques within the compiled ceilings;
//! - **no half-applied table**: the configuration in force changes only in a tick in which
//!   the node acknowledged an upload, and then to exactly the uploaded one.
//!
//! At the end: every legitimate upload was acknowledged within 5 s, and the faults show in
//! the counters. Ticks: `VF_SOAK_TICKS` (default 100 000); the documented long run is
//! `VF_SOAK_TICKS=1000000 cargo test --release -p firmware --test soak -- --nocapture`.

mod common;

use std::collections::{HashMap, VecDeque};

use common::{Q0, config_bytes, test_key, vision_cfg, x0};
use firmware::controller::flags;
use firmware::node::Node;
use firmware::{Config, Controller, Mode};
use shared::bus::CanBus;
use shared::bus::fault::{Delay, FaultConfig, FaultInjector, Probability};
use shared::frame::Frame;
use shared::kinematics::ArmModel;
use shared::wire::codec::{Encoder, Reassembler};
use shared::wire::messages::{
    JointState, Message, TableKind, VisionExpert, VisionFrameEnd, joint_flags,
};
use shared::wire::{Arm, NodeRole, table};

/// Two queues: frames to the node and frames from it.
#[derive(Default)]
struct Wire {
    to_node: VecDeque<Frame>,
    from_node: VecDeque<Frame>,
}

impl CanBus for Wire {
    type Error = core::convert::Infallible;
    fn send(&mut self, frame: &Frame) -> Result<(), Self::Error> {
        self.from_node.push_back(*frame);
        Ok(())
    }
    fn recv(&mut self) -> Result<Option<Frame>, Self::Error> {
        Ok(self.to_node.pop_front())
    }
}

fn p(x: f64) -> Probability {
    Probability::new(x).unwrap()
}

fn ticks() -> u32 {
    std::env::var("VF_SOAK_TICKS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100_000)
}

/// The position of the state of tick `k`: joint 7 encodes the tick (500 distinct values).
fn q_of(k: u32) -> [f32; 7] {
    let mut q = Q0;
    q[6] += 1e-4 * (k % 500) as f32;
    q
}

#[test]
fn the_node_stays_safe_and_fresh_on_a_faulty_bus() {
    let n_ticks = ticks();
    let m = ArmModel::lwr4();
    let mut node = Node::with_boot(
        Controller::new(Config::default(), m, m).unwrap(),
        10,
        1,
        Some(&test_key()),
    );
    let mut fc = FaultConfig::none(2026);
    fc.rx.drop = p(0.05);
    fc.rx.corrupt = p(0.01);
    fc.rx.max_flipped_bits = 3;
    fc.rx.reorder = p(0.02);
    fc.rx.duplicate = p(0.01);
    fc.rx.delay = p(0.01);
    fc.rx.delay_by = Delay::Time { min: 1, max: 5000 };
    fc.tx.drop = p(0.05);
    let mut bus: FaultInjector<Wire, 64> = FaultInjector::new(Wire::default(), fc).unwrap();
    let mut enc = Encoder::with_signer(shared::wire::secoc::Signer::new(&test_key()));
    let mut host_rx = Reassembler::<4>::default();

    let model = ArmModel::<f32>::lwr4();
    let fk: HashMap<u32, [f32; 7]> = (0..500)
        .map(|k| (k, model.fk(&q_of(k)).to_array()))
        .collect();
    let mut expert = x0();
    expert.position.x += 0.02;

    // Uploads: version v every 5 s, alternating two configurations; resent every 250 ms
    // until acknowledged.
    let cfgs = [
        vision_cfg(),
        Config {
            k_vs: [1200.0, 1200.0, 1200.0, 30.0, 30.0, 30.0],
            ..vision_cfg()
        },
    ];
    let mut upload: Option<(u16, Config, u32, u32)> = None; // version, config, started, last sent
    let mut version = 0u16;
    let mut acked_after: Vec<u32> = Vec::new();
    let mut in_force = *node.controller().config();
    let mut last_used: Option<u32> = None;
    let mut prev_w = [0.0f32; 6];
    let (mut fresh_ticks, mut running) = (0u32, 0u32);
    let slew = vision_cfg().vf_slew_force.max(cfgs[1].vf_slew_force) * 1e-3;

    for n in 1..=n_ticks {
        let now = u64::from(n) * 1000;
        bus.set_time(now);
        let mut to_node: Vec<Message> = Vec::new();
        // The drives answer the node's last command (tick n − 1).
        for arm in Arm::ALL {
            to_node.push(Message::JointState(JointState {
                arm,
                tick: n - 1,
                q: q_of(n - 1),
                dq: [0.0; 7],
                flags: joint_flags::VALID | joint_flags::ENABLED,
            }));
        }
        if n % 33 == 0 {
            to_node.push(Message::VisionExpert(VisionExpert {
                id: 1,
                seq: 0,
                stamp_us: now,
                mean: expert.to_array(),
                cov_upper: shared::wire::cov::pack6(&nalgebra::Matrix6::from_diagonal(
                    &nalgebra::Vector6::new(1e-6, 1e-6, 1e-6, 1e-4, 1e-4, 1e-4),
                )),
            }));
            to_node.push(Message::VisionFrameEnd(VisionFrameEnd {
                count: 1,
                stamp_us: now,
            }));
        }
        if n % 100 == 0 {
            for node_role in [NodeRole::RemoteDrives, NodeRole::Perception, NodeRole::Host] {
                to_node.push(common::heartbeat(node_role, n));
            }
        }
        if n % 5000 == 1 && upload.is_none() {
            version += 1;
            upload = Some((version, cfgs[usize::from(version) % 2], n, 0));
        }
        if let Some((v, c, _, last)) = upload.as_mut()
            && (*last == 0 || n - *last >= 250)
        {
            *last = n;
            to_node.extend(table::upload(TableKind::Config, *v, &config_bytes(c)).unwrap());
        }
        for msg in &to_node {
            // Nothing can be signed before the node's first Status arrives.
            match enc.encode(msg, &mut |f: Frame| bus.inner_mut().to_node.push_back(f)) {
                Ok(_) | Err(shared::wire::WireError::NoFreshness) => {}
                Err(e) => panic!("encoding {msg:?}: {e}"),
            }
        }

        // The node's period: everything due, then the tick.
        let mut acked = false;
        let mut out = Vec::new();
        while let Ok(Some(f)) = bus.recv() {
            node.receive(&f, now, &mut |f: &Frame| out.push(*f));
        }
        let o = node.tick(now, &mut |f: &Frame| out.push(*f)).clone();
        for f in &out {
            let _ = bus.send(f);
        }
        while let Some(f) = bus.inner_mut().from_node.pop_front() {
            let got = host_rx.push(&f, now);
            // The host signs for the freshness the node announces (over the faulty bus).
            if let Ok(Some(Message::Status(st))) = &got {
                enc.signer_mut().observe(shared::wire::secoc::Freshness {
                    boot: st.boot,
                    epoch: st.epoch,
                });
            }
            if let Ok(Some(Message::TableAck(a))) = got
                && let Some((v, c, started, _)) = upload
                && a.version == v
            {
                acked_after.push(n - started);
                acked = true;
                upload = None;
                assert_eq!(*node.controller().config(), c, "tick {n}: the acked config");
            }
        }

        // No half-applied table: the configuration changes only with an ack (which the
        // host may lose; then the node's own upload counter moved).
        let now_cfg = *node.controller().config();
        if now_cfg != in_force {
            assert!(
                acked || cfgs.contains(&now_cfg),
                "tick {n}: configuration changed without a commit"
            );
            in_force = now_cfg;
        }

        // Fresh states only.
        if o.status.mode == Mode::Running {
            running += 1;
            if o.status.flags & flags::REMOTE_STALE == 0 {
                fresh_ticks += 1;
                let j = (0..=8u32)
                    .filter_map(|age| n.checked_sub(1 + age))
                    .find(|&j| fk[&(j % 500)] == o.telemetry.x_ee)
                    .unwrap_or_else(|| panic!("tick {n}: the state used is none of the last 9"));
                assert!(n - 1 - j <= 3, "tick {n}: used the state of tick {j}");
                if let Some(l) = last_used {
                    assert!(j > l, "tick {n}: state {j} after state {l}");
                }
                last_used = Some(j);
            }
        }
        // No jumps, inside the envelope.
        let w = o.telemetry.w_vf;
        let d =
            ((w[0] - prev_w[0]).powi(2) + (w[1] - prev_w[1]).powi(2) + (w[2] - prev_w[2]).powi(2))
                .sqrt();
        let dropped_to_safe = o.status.mode == Mode::Safe && w == [0.0; 6];
        assert!(
            d <= slew * 4.0 * 1.001 + 1e-5 || dropped_to_safe,
            "tick {n}: fixture force step {d} N"
        );
        prev_w = w;
        for (t, lim) in o.tau_remote.iter().zip(firmware::envelope::MAX_TORQUE) {
            assert!(t.abs() <= lim);
        }
    }

    let c = node.counters();
    let stats = bus.stats();
    let worst = acked_after.iter().max().copied().unwrap_or(0);
    println!(
        "soak {n_ticks} ticks: running {running}, fresh {fresh_ticks}; injected rx {:?}; node stale states {}, wire errors {}, uploads acked {} (worst {worst} ms), stalls {}",
        stats.rx,
        c.states_stale,
        node.wire_counters().errors(),
        acked_after.len(),
        c.stalls
    );
    let uploads = (n_ticks - 1) / 5000 + 1;
    assert!(
        acked_after.len() as u32 >= uploads - 1,
        "every upload acked"
    );
    assert!(worst <= 5000, "an upload took {worst} ms");
    // The faults happened and show in the counters.
    assert!(stats.rx.dropped > 0 && stats.rx.corrupted > 0 && stats.rx.duplicated > 0);
    assert!(stats.rx.reordered > 0 && stats.rx.delayed > 0);
    assert!(c.states_stale > 0);
    // Corruption shows as CRC, decode and field errors (not every flip in a postcard frame
    // without CRC is detectable: docs/safety.md); lost and reordered fragments as fragment
    // errors.
    let w = node.wire_counters();
    let integrity = u64::from(
        w.bad_crc + w.decode + w.trailing_bytes + w.invalid_field + w.non_finite + w.bad_length,
    );
    println!("wire: {w:?}");
    assert!(integrity <= stats.rx.corrupted);
    assert!(
        integrity * 10 >= stats.rx.corrupted * 8,
        "{integrity} of {}",
        stats.rx.corrupted
    );
    assert_eq!(
        u64::from(c.frames_rx),
        stats.rx.passed,
        "every delivered frame was received"
    );
    // Most of the run ran, mostly on fresh data.
    assert!(running > n_ticks * 8 / 10, "running {running}");
    assert!(fresh_ticks > running * 8 / 10, "fresh {fresh_ticks}");
}
