//! The node acts only on authenticated commands (`docs/security.md`): forged frames of every
//! authenticated kind, replays from the same boot and from before a restart, a sender that
//! restarted, a node without a key, and the epoch the node starts after a bus fault.

mod common;

use common::{Rig, test_key, vision_cfg, x0};
use firmware::node::Node;
use firmware::{Config, Controller};
use shared::bus::BusHealth;
use shared::frame::Frame;
use shared::kinematics::ArmModel;
use shared::wire::codec::encode_frames_signed;
use shared::wire::messages::{
    FreshnessSync, Message, Sync, TableCommit, TableKind, VisionClear, VisionRemove, status_flags,
};
use shared::wire::secoc::{self, AUTHENTICATED_IDS, Freshness, Key, Signer};
use shared::wire::table;

/// One message of every authenticated kind (a camera frame's expert and end, an upload's
/// begin/chunk/commit, SYNC, vision remove/clear, a freshness sync).
fn one_of_each(r: &Rig) -> Vec<Message> {
    let mut v = vec![
        Message::Sync(Sync {
            tick: r.k,
            time_us: r.now(),
        }),
        Message::VisionRemove(VisionRemove {
            id: 3,
            stamp_us: r.now(),
        }),
        Message::VisionClear(VisionClear { stamp_us: r.now() }),
        Message::FreshnessSync(FreshnessSync {
            boot: r.node.freshness().boot,
            epoch: r.node.freshness().epoch,
        }),
    ];
    v.extend(table::upload(TableKind::Config, 9, &common::config_bytes(&vision_cfg())).unwrap());
    v.push(Message::TableCommit(TableCommit { version: 9 }));
    let mut e = x0().to_array();
    e[0] += 0.01;
    v.push(Message::VisionExpert(
        shared::wire::messages::VisionExpert {
            id: 1,
            seq: 0,
            stamp_us: r.now(),
            mean: e,
            cov_upper: [1e-4; 21],
        },
    ));
    v.push(Message::VisionFrameEnd(
        shared::wire::messages::VisionFrameEnd {
            count: 1,
            stamp_us: r.now(),
        },
    ));
    v
}

/// Frames of `msg` as a keyless attacker makes them: signed with its own key for the node's
/// announced freshness (the best a keyless sender can do).
fn forged(msg: &Message, fresh: Freshness, key_byte: u8) -> Vec<Frame> {
    // Never the rig's key ([0x42; 16]) nor all 0xFF (not a key).
    let mut k = [0xA5; 16];
    k[0] = key_byte;
    let mut s = Signer::new(&Key::new(k).unwrap());
    s.observe(fresh);
    encode_frames_signed(msg, 0, &mut s).unwrap().to_vec()
}

/// The controller `Status` among the node's frames `out`.
fn status_in(out: &[Frame]) -> Option<shared::wire::messages::Status> {
    out.iter()
        .find_map(|f| match shared::wire::codec::decode_single(f) {
            Ok(Some(Message::Status(s))) => Some(s),
            _ => None,
        })
}

#[test]
fn forged_frames_of_every_authenticated_kind_are_rejected_and_counted() {
    let mut r = Rig::new();
    r.step();
    let msgs = one_of_each(&r);
    let mut frames = 0u32;
    for (i, m) in msgs.iter().enumerate() {
        for kb in 0..20u8 {
            let f = forged(
                m,
                r.node.freshness(),
                kb.wrapping_add((i as u8).wrapping_mul(20)),
            );
            frames += f.len() as u32;
            r.receive_frames(&f);
        }
    }
    let a = *r.node.auth_counters();
    assert_eq!(a.accepted, 1, "only the rig's own SYNC of the first step");
    // Every forged message is rejected once (at its last fragment for a vision expert).
    assert_eq!(a.mac_failed, 20 * msgs.len() as u32);
    assert!(frames >= a.mac_failed);
    for (i, id) in AUTHENTICATED_IDS.iter().enumerate() {
        assert!(
            a.rejected_by_id[i] > 0,
            "no forged frame of {id:#x} counted"
        );
    }
    assert_eq!(r.node.wire_counters().unauthentic, a.mac_failed);
    // None of them had an effect: no new epoch, no configuration, no upload in progress.
    assert_eq!(r.node.freshness().epoch, 0);
    assert!(!r.node.is_configured());
    assert_eq!(r.node.counters().uploads_ok, 0);
    assert_eq!(r.node.controller().experts().len(), 0);
}

#[test]
fn replays_from_the_same_boot_and_from_before_a_restart_are_rejected() {
    let mut r = Rig::new();
    r.configure(&vision_cfg(), 1);
    let captured: Vec<Vec<Frame>> = one_of_each(&r)
        .iter()
        .filter(|m| !matches!(m, Message::FreshnessSync(_)))
        .map(|m| r.frames_of(m))
        .collect();
    // The originals are delivered (accepted), then each is replayed 5 times.
    for f in &captured {
        r.receive_frames(f);
    }
    let before = *r.node.auth_counters();
    for _ in 0..5 {
        for f in &captured {
            r.receive_frames(f);
        }
    }
    let after = *r.node.auth_counters();
    assert_eq!(after.accepted, before.accepted, "a replay was accepted");
    // A replayed vision expert repeats the fragments of a message the reassembler has just
    // completed: `Duplicate` before it gets to the MAC; every other replay fails the MAC.
    let dup = r.node.wire_counters().duplicate;
    assert_eq!(
        after.mac_failed - before.mac_failed + dup / 2,
        5 * captured.len() as u32
    );

    // After a restart (a new boot counter) nothing captured before verifies.
    let mut restarted = Rig::with_boot(4);
    for f in &captured {
        restarted.receive_frames(f);
    }
    let a = *restarted.node.auth_counters();
    assert_eq!(a.accepted, 0);
    assert_eq!(a.mac_failed, captured.len() as u32);
    assert!(!restarted.node.is_configured());
}

#[test]
fn a_restarted_sender_resynchronises_once_and_its_request_cannot_be_replayed() {
    let mut r = Rig::new();
    r.configure(&vision_cfg(), 1);
    for _ in 0..3 {
        r.step();
    }
    // A sender that restarted: its counters start again at 1, below the node's.
    let mut s = Signer::new(&test_key());
    s.observe(r.node.freshness());
    let sync = |s: &mut Signer, k: u32| {
        encode_frames_signed(
            &Message::Sync(Sync {
                tick: k,
                time_us: u64::from(k) * 1000,
            }),
            0,
            s,
        )
        .unwrap()
        .to_vec()
    };
    let before = r.node.auth_counters().accepted;
    let k = r.k;
    r.receive_frames(&sync(&mut s, k));
    assert_eq!(
        r.node.auth_counters().accepted,
        before,
        "an old counter verified"
    );
    // It asks for a new epoch; the node announces it at once.
    let f = r.node.freshness();
    let req = encode_frames_signed(
        &Message::FreshnessSync(FreshnessSync {
            boot: f.boot,
            epoch: f.epoch,
        }),
        0,
        &mut s,
    )
    .unwrap()
    .to_vec();
    r.got.clear();
    r.receive_frames(&req);
    let st = r.status().expect("the node announces the new epoch");
    assert_eq!(st.epoch, f.epoch + 1);
    assert_eq!(st.key_check, test_key().check());
    assert_eq!(r.node.auth_counters().resyncs, 1);
    // The request replayed: stale in the new epoch.
    r.receive_frames(&req);
    assert_eq!(r.node.freshness().epoch, f.epoch + 1);
    // The sender follows the announced epoch and is accepted again.
    s.observe(Freshness {
        boot: st.boot,
        epoch: st.epoch,
    });
    let accepted = r.node.auth_counters().accepted;
    r.receive_frames(&sync(&mut s, k));
    assert_eq!(r.node.auth_counters().accepted, accepted + 1);
    // The configuration survived the resynchronisation.
    assert!(r.node.is_configured());
}

#[test]
fn a_node_without_a_key_rejects_every_command_and_says_so() {
    let m = ArmModel::lwr4();
    let mut node = Node::with_boot(
        Controller::new(Config::default(), m, m).unwrap(),
        1,
        7,
        None,
    );
    let mut s = Signer::new(&test_key());
    s.observe(node.freshness());
    let mut out = Vec::new();
    for msg in table::upload(TableKind::Config, 1, &common::config_bytes(&vision_cfg())).unwrap() {
        for f in encode_frames_signed(&msg, 0, &mut s).unwrap() {
            node.receive(&f, 0, &mut |f: &Frame| out.push(*f));
        }
    }
    assert!(!node.is_configured());
    assert!(node.auth_counters().unkeyed > 0);
    assert_eq!(node.auth_counters().accepted, 0);
    out.clear();
    node.announce(&mut |f: &Frame| out.push(*f));
    let st = status_in(&out).expect("a Status");
    assert_ne!(st.flags & status_flags::NO_KEY, 0);
    assert_ne!(st.flags & status_flags::NOT_CONFIGURED, 0);
    assert_eq!(st.key_check, 0);
}

#[test]
fn after_a_bus_fault_the_node_starts_a_new_epoch_and_announces_it() {
    let mut r = Rig::new();
    r.configure(&vision_cfg(), 1);
    r.step();
    let f0 = r.node.freshness();
    let old = r.frames_of(&Message::VisionClear(VisionClear { stamp_us: r.now() }));
    r.node.set_bus_health(BusHealth::BusOff);
    r.node.set_bus_health(BusHealth::Active);
    assert_eq!(r.node.freshness().epoch, f0.epoch + 1);
    assert_eq!(r.node.auth_counters().epochs_started, 1);
    let mut out = Vec::new();
    r.node.idle(&mut |f: &Frame| out.push(*f));
    let announced = status_in(&out).expect("idle announces the new epoch");
    assert_eq!(announced.epoch, f0.epoch + 1);
    // A frame signed in the old epoch (in flight during the fault) is rejected.
    let accepted = r.node.auth_counters().accepted;
    r.receive_frames(&old);
    assert_eq!(r.node.auth_counters().accepted, accepted);
    // The rig's sender follows the announcement and is accepted.
    r.step();
    assert_eq!(r.node.auth_counters().accepted, accepted + 1, "the SYNC");
}

#[test]
fn the_public_insecure_key_is_only_a_key_like_another() {
    // `--insecure-no-auth` is the all-zero key: a node with it accepts what anyone signs with
    // zeros, and a node with a real key rejects those frames.
    let mut r = Rig::new();
    let f = forged(
        &Message::VisionClear(VisionClear { stamp_us: r.now() }),
        r.node.freshness(),
        0x00,
    );
    r.receive_frames(&f);
    assert_eq!(r.node.auth_counters().mac_failed, 1);
    assert!(Key::INSECURE_PUBLIC.is_insecure());
    assert_eq!(secoc::TRAILER_LEN, 5);
}
