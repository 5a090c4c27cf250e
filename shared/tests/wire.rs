//! Integration tests of the wire protocol: round trips of every message, one rejection test
//! per error kind, tables and uploads, property tests, and the DBC fixture for
//! `tests/reference/check_dbc.py`.

use proptest::prelude::*;
use shared::config::{Config, FixtureEnable, GuideWeighting};
use shared::frame::Frame;
use shared::wire::codec::{self, DEFAULT_TIMEOUT_US, Framing, Reassembler, encode_frames, framing};
use shared::wire::ids::{self, Arm, MessageKind, NodeRole};
use shared::wire::messages::*;
use shared::wire::table::{
    self, ControllerTableReceiver, GuideSample, TableReceiver, TrajectorySample,
};
use shared::wire::{Encoder, WireError, layout};

fn joint_state(arm: Arm) -> JointState {
    JointState {
        arm,
        tick: 123_456,
        q: [0.1, -0.2, 0.3, -1.5, 0.05, 1.8, 0.7],
        dq: [0.01, -0.02, 0.0, 0.5, -0.25, 1.0e-3, -3.0],
        flags: joint_flags::VALID | joint_flags::ENABLED,
    }
}

fn torque(arm: Arm) -> TorqueCommand {
    TorqueCommand {
        arm,
        tick: tick16(123_457),
        // Multiples of 0.01 N·m: the wire resolution, so they round-trip exactly.
        tau: [1.5, -2.25, 0.0, 10.0, -0.13, 3.0, -87.0],
        flags: torque_flags::ENABLE,
    }
}

/// Recomputes the end-to-end CRC-16 of a fixed-layout frame after a test changed its fields
/// (so the decoder gets past the CRC to the check under test).
fn reseal(f: &mut Frame) {
    let kind = MessageKind::from_id(f.id() as u16).unwrap();
    let at = layout::crc_at(kind).unwrap();
    let crc = shared::wire::e2e_crc16(kind.id(), &f.data()[..at]);
    f.data_mut()[at..at + 2].copy_from_slice(&crc.to_le_bytes());
}

fn status(node: NodeRole) -> Status {
    Status {
        node,
        tick: 99_000,
        state: NodeState::Ok,
        flags: status_flags::TRAJECTORY_LOADED,
        frames_rx: 1_000_000,
        frames_tx: 2_000_000,
        errors: 3,
        config_version: 7,
        boot: 12,
        safe_reasons: 0x0021,
        heartbeat_lost: 0x05,
    }
}

fn expert(id: u16, seq: u8) -> VisionExpert {
    let mut cov = [0.0f32; COV_UPPER_LEN];
    for (i, c) in cov.iter_mut().enumerate() {
        *c = 1.0e-4 * (i as f32 + 1.0);
    }
    VisionExpert {
        id,
        seq,
        stamp_us: 3_600_000_000, // one hour of camera time
        mean: [0.4, -0.1, 0.25, 1.0, 0.0, 0.0, 0.0],
        cov_upper: cov,
    }
}

/// An expert whose varints are as long as they get: three fragments.
fn expert3() -> VisionExpert {
    let mut e = expert(u16::MAX, u8::MAX);
    e.stamp_us = u64::MAX;
    e
}

/// A configuration that differs from the default in every group of fields.
fn config() -> Config {
    Config {
        l_xyz: 0.05,
        l_w: 0.25,
        kappa: 2.5e3,
        x_targ: [0.45, 0.05, 0.2, 0.0, 1.0, 0.0, 0.0],
        k_vs: [1200.0, 1200.0, 900.0, 30.0, 30.0, 30.0],
        free_insertion_axis: false,
        reflect_vf: true,
        enable: FixtureEnable::VISION,
        max_torque: [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0],
        joint_timeout_ticks: 3,
        ..Config::default()
    }
}

fn chunk() -> TableChunk {
    let mut bytes = heapless::Vec::new();
    bytes.extend_from_slice(&[0xAB; TABLE_CHUNK_LEN]).unwrap();
    TableChunk {
        version: 9,
        seq: 300,
        bytes,
    }
}

/// One example of every message type (and of every identifier).
fn samples() -> Vec<Message> {
    let mut v = vec![
        Message::Sync(Sync {
            tick: 42,
            time_us: 42_000_123,
        }),
        Message::Telemetry(Telemetry {
            tick: 2_000_000,
            wrench: [1.0, -2.0, 3.0, 0.1, -0.2, 0.3],
            n_experts: 16,
            top_expert: 1234,
            top_weight: 0.9,
            init_weight: 0.01,
            assistance: 0.75,
            active: fixture_flags::VISION,
            overruns: 2,
            tank: 7.5,
        }),
        Message::GuideTelemetry(GuideTelemetry {
            tick: u32::MAX,
            present: 0b1000_0101,
            weights: [65535, 0, 1234, 0, 0, 0, 0, 7],
            phases: [0, 0, 65535, 0, 0, 0, 0, 40000],
        }),
        Message::VisionExpert(expert(17, 3)),
        Message::VisionFrameEnd(VisionFrameEnd {
            count: 16,
            stamp_us: 3_600_000_000,
        }),
        Message::VisionRemove(VisionRemove {
            id: 17,
            stamp_us: 3_600_033_333,
        }),
        Message::VisionClear(VisionClear {
            stamp_us: 3_600_066_666,
        }),
        Message::TableBegin(TableBegin {
            kind: TableKind::Guide(7),
            version: 9,
            total_len: 3329,
            crc32: 0xDEAD_BEEF,
        }),
        Message::TableChunk(chunk()),
        Message::TableCommit(TableCommit { version: 9 }),
        Message::TableAck(TableAck {
            kind: TableKind::Config,
            version: 9,
        }),
        Message::TableNack(TableNack {
            version: 9,
            reason: NackReason::CrcMismatch,
        }),
    ];
    for arm in Arm::ALL {
        v.push(Message::JointState(joint_state(arm)));
        v.push(Message::TorqueCommand(torque(arm)));
    }
    for node in NodeRole::ALL {
        v.push(Message::Status(status(node)));
    }
    v
}

fn decode_all(frames: &[Frame]) -> Result<Option<Message>, WireError> {
    let mut r = Reassembler::<4>::default();
    let mut out = Ok(None);
    for (i, f) in frames.iter().enumerate() {
        out = Ok(r.push(f, i as u64 * 10)?);
    }
    out
}

#[test]
fn every_message_round_trips_and_every_id_is_covered() {
    let msgs = samples();
    let mut seen: Vec<MessageKind> = msgs.iter().map(Message::kind).collect();
    seen.sort_by_key(|k| k.id());
    seen.dedup();
    assert_eq!(seen.len(), MessageKind::ALL.len(), "a kind has no sample");
    for m in &msgs {
        let frames = encode_frames(m, 5).unwrap();
        for f in &frames {
            assert_eq!(f.id(), u32::from(m.id()));
            assert!(!f.is_extended());
        }
        assert_eq!(decode_all(&frames), Ok(Some(m.clone())), "{m:?}");
    }
}

#[test]
fn guide_telemetry_fits_one_frame_and_rejects_data_for_empty_slots() {
    // Worst case: every u16 needs a 3-byte varint, the tick a 5-byte one.
    let worst = GuideTelemetry {
        tick: u32::MAX,
        present: 0xFF,
        weights: [u16::MAX; 8],
        phases: [u16::MAX; 8],
    };
    let frames = encode_frames(&Message::GuideTelemetry(worst), 0).unwrap();
    assert_eq!(frames.len(), 1);
    assert_eq!(frames[0].data().len(), 64); // 54 B padded to the FD length 64
    assert_eq!(frames[0].id(), 0x221);
    // A weight for a slot not present: the encoder refuses, the decoder rejects.
    let bad = GuideTelemetry {
        present: 0b0000_0001,
        weights: [10, 20, 0, 0, 0, 0, 0, 0],
        ..worst
    };
    assert_eq!(
        encode_frames(&Message::GuideTelemetry(bad), 0).err(),
        Some(WireError::InvalidField)
    );
    let bytes = postcard::to_slice(&bad, &mut [0u8; 64]).unwrap().to_vec();
    let f = Frame::fd(0x221, &{
        let mut b = bytes.clone();
        b.resize(frame_len(b.len()), 0);
        b
    })
    .unwrap();
    assert_eq!(
        Reassembler::<4>::default().push(&f, 0),
        Err(WireError::InvalidField)
    );
    // Unit fractions: rounding to nearest, clamped, NaN → 0.
    assert_eq!(unit_to_u16(1.0), 65535);
    assert_eq!(unit_to_u16(0.5), 32768);
    assert_eq!(unit_to_u16(-0.1), 0);
    assert_eq!(unit_to_u16(7.0), 65535);
    assert_eq!(unit_to_u16(f32::NAN), 0);
    assert_eq!(u16_to_unit(65535), 1.0);
}

/// The smallest CAN FD payload length holding `n` bytes.
fn frame_len(n: usize) -> usize {
    [8, 12, 16, 20, 24, 32, 48, 64]
        .into_iter()
        .find(|&l| l >= n)
        .unwrap_or(64)
}

#[test]
fn sizes_and_frames_per_message() {
    // Printed with `--nocapture`; the table in docs/protocol.md lists the same numbers.
    for m in samples() {
        let frames = encode_frames(&m, 0).unwrap();
        let lens: Vec<usize> = frames.iter().map(|f| f.data().len()).collect();
        let max = codec::max_postcard_len(m.kind());
        println!(
            "{:>5x} {:?}: framing {:?}, max postcard {max}, frames {} {lens:?} {}",
            m.id(),
            m.kind(),
            framing(m.kind()),
            frames.len(),
            if frames.iter().all(Frame::is_fd) {
                "FD"
            } else {
                "classic"
            },
        );
    }
    // The pinned ones of the bus budget.
    let n = |m: &Message| encode_frames(m, 0).unwrap();
    assert_eq!(
        n(&Message::JointState(joint_state(Arm::Remote)))[0]
            .data()
            .len(),
        64
    );
    assert_eq!(
        n(&Message::TorqueCommand(torque(Arm::Remote)))[0]
            .data()
            .len(),
        20
    );
    assert_eq!(
        n(&Message::Status(status(NodeRole::Host)))[0].data().len(),
        32
    );
    let sync = n(&Message::Sync(Sync {
        tick: 1,
        time_us: 1,
    }));
    assert_eq!((sync[0].data().len(), sync[0].is_fd()), (16, true));
    let e = n(&Message::VisionExpert(expert(17, 3)));
    assert_eq!(
        e.iter().map(|f| f.data().len()).collect::<Vec<_>>(),
        [64, 64]
    );
    let end = n(&Message::VisionFrameEnd(VisionFrameEnd {
        count: 16,
        stamp_us: 3_600_000_000,
    }));
    assert_eq!((end[0].data().len(), end[0].is_fd()), (6, false));
    assert_eq!(framing(MessageKind::VisionExpert), Framing::Fragmented(3));
}

#[test]
fn sixteen_bit_ticks_compare_modulo_2_16() {
    assert_eq!(tick16(0x0001_2345), 0x2345);
    assert_eq!(tick16_delta(5, 3), 2);
    assert_eq!(tick16_delta(3, 5), -2);
    // Across the wrap: 0x0002 is three ticks after 0xFFFF.
    assert_eq!(tick16_delta(0x0002, 0xFFFF), 3);
    assert_eq!(tick16_delta(0xFFFF, 0x0002), -3);
    assert_eq!(tick16_delta(0x8000, 0), i16::MIN, "2^15 apart is ambiguous");
    // A drive that sees only the command's 16 bits keeps a 32-bit count.
    assert_eq!(unwrap_tick16(0x0001_FFFE, 0x0001), 0x0002_0001);
    assert_eq!(unwrap_tick16(0x0002_0001, 0xFFFE), 0x0001_FFFE);
    assert_eq!(
        unwrap_tick16(0xFFFF_FFFF, 0x0000),
        0,
        "wraps with the u32 tick"
    );
    let mut t = 0xFFFF_FF00u32;
    let mut own = t;
    for _ in 0..70_000 {
        t = t.wrapping_add(1);
        own = unwrap_tick16(own, tick16(t));
        assert_eq!(own, t);
    }
}

#[test]
fn vision_expert_worst_case_is_three_frames() {
    let e = expert3();
    let frames = encode_frames(&Message::VisionExpert(e), 1).unwrap();
    assert_eq!(frames.len(), 3);
    assert_eq!(decode_all(&frames), Ok(Some(Message::VisionExpert(e))));
}

fn fd(id: u16, data: &[u8]) -> Frame {
    Frame::fd(u32::from(id), data).unwrap()
}

fn one(frame: &Frame) -> Result<Option<Message>, WireError> {
    Reassembler::<4>::default().push(frame, 0)
}

#[test]
fn unknown_and_extended_ids_are_rejected() {
    assert_eq!(one(&fd(0x7FF, &[0; 8])), Err(WireError::UnknownId));
    assert_eq!(one(&fd(0x000, &[])), Err(WireError::UnknownId));
    let ext = Frame::new(u32::from(ids::SYNC), true, true, true, &[0; 12]).unwrap();
    assert_eq!(one(&ext), Err(WireError::UnknownId));
}

#[test]
fn truncated_and_oversized_frames_are_bad_length() {
    let js = encode_frames(&Message::JointState(joint_state(Arm::Remote)), 0).unwrap()[0];
    assert_eq!(
        one(&fd(js.id() as u16, &js.data()[..48])),
        Err(WireError::BadLength)
    );
    let sync = encode_frames(
        &Message::Sync(Sync {
            tick: 1,
            time_us: 2,
        }),
        0,
    )
    .unwrap()[0];
    let mut long = [0u8; 20];
    long[..16].copy_from_slice(sync.data());
    assert_eq!(one(&fd(ids::SYNC, &long)), Err(WireError::BadLength));
    assert_eq!(
        one(&fd(ids::SYNC, &sync.data()[..8])),
        Err(WireError::BadLength)
    );
    // A postcard message cut short.
    let tel = encode_frames(&samples()[1], 0).unwrap()[0];
    assert_eq!(
        one(&fd(ids::TELEMETRY, &tel.data()[..24])),
        Err(WireError::BadLength)
    );
    // Zero padding beyond the smallest FD length.
    let commit = pc(&TableCommit { version: 9 }).unwrap();
    let mut padded = [0u8; 12];
    padded[..commit.len()].copy_from_slice(&commit);
    assert_eq!(
        one(&fd(ids::TABLE_COMMIT, &padded)),
        Err(WireError::BadLength)
    );
    // An empty fragment, and a non-last fragment shorter than 64 bytes.
    assert_eq!(one(&fd(ids::VISION_EXPERT, &[])), Err(WireError::BadLength));
    let e = encode_frames(&Message::VisionExpert(expert(1, 0)), 0).unwrap();
    assert_eq!(
        one(&fd(ids::VISION_EXPERT, &e[0].data()[..48])),
        Err(WireError::BadLength)
    );
}

#[test]
fn trailing_garbage_is_rejected() {
    let commit = pc(&TableCommit { version: 9 }).unwrap();
    let mut data = commit.clone();
    data.push(0x55);
    let f = Frame::classic(u32::from(ids::TABLE_COMMIT), &data).unwrap();
    assert_eq!(one(&f), Err(WireError::TrailingBytes));
}

#[test]
fn bad_crc_is_rejected_anywhere_in_the_message() {
    let frames = encode_frames(&Message::VisionExpert(expert3()), 0).unwrap();
    assert_eq!(frames.len(), 3);
    for (fi, bi) in [(0, 10), (1, 1), (1, 63), (2, 1)] {
        let mut fs = frames.clone();
        fs[fi].data_mut()[bi] ^= 0x40;
        assert_eq!(
            decode_all(&fs),
            Err(WireError::BadCrc),
            "frame {fi} byte {bi}"
        );
    }
    // The CRC field itself.
    let mut fs = frames.clone();
    let last = fs.len() - 1;
    let n = fs[last].data().len();
    fs[last].data_mut()[n - 1] ^= 1;
    assert_eq!(decode_all(&fs), Err(WireError::BadCrc));
}

/// One sample of each fixed-layout kind and identifier (both arms, every node).
fn fixed_samples() -> Vec<Message> {
    samples()
        .into_iter()
        .filter(|m| matches!(framing(m.kind()), Framing::Fixed(_)))
        .collect()
}

/// What a fixed-layout frame with the given bits flipped (bit `i` = bit `i % 8` of byte
/// `i / 8`) must be rejected as: `BadCrc`, unless every flip is in the zero padding after
/// the CRC (only `Sync` has some), which is `TrailingBytes`.
fn expected_rejection(kind: MessageKind, bits: &[usize]) -> WireError {
    let end = layout::crc_at(kind).unwrap() + layout::E2E_CRC_LEN;
    if bits.iter().all(|&b| b / 8 >= end) {
        WireError::TrailingBytes
    } else {
        WireError::BadCrc
    }
}

#[test]
fn a_single_bit_flip_anywhere_in_a_fixed_frame_is_detected() {
    let mut checked = 0;
    for m in fixed_samples() {
        let f = encode_frames(&m, 0).unwrap()[0];
        let mut r = Reassembler::<1>::default();
        for bit in 0..f.data().len() * 8 {
            let mut g = f;
            g.data_mut()[bit / 8] ^= 1 << (bit % 8);
            let want = expected_rejection(m.kind(), &[bit]);
            assert_eq!(r.push(&g, 0), Err(want), "{:?} bit {bit}", m.kind());
            checked += 1;
        }
        let c = r.counters();
        assert_eq!(c.frames_ok, 0);
        assert_eq!(
            c.errors() as usize,
            f.data().len() * 8,
            "every flip counted"
        );
        // Sync: 12 B of fields and 2 B of CRC caught by the CRC, 2 B of padding by the
        // zero-padding rule; Status: 1 B of padding; the other layouts are fields and CRC.
        let padding = f.data().len() - layout::crc_at(m.kind()).unwrap() - 2;
        assert_eq!(c.trailing_bytes as usize, padding * 8);
        assert_eq!(c.bad_crc as usize, (f.data().len() - padding) * 8);
    }
    // 2 joint states, 2 torque commands, 5 statuses, 1 sync.
    assert_eq!(checked, 8 * (2 * 64 + 2 * 20 + 5 * 32 + 16));
}

#[test]
fn fixed_frames_under_another_identifier_fail_the_crc() {
    // Same length, different identifier: the E2E CRC covers the identifier.
    let js = encode_frames(&Message::JointState(joint_state(Arm::Remote)), 0).unwrap()[0];
    let moved = fd(ids::JOINT_STATE_BASE + 1, js.data());
    assert_eq!(one(&moved), Err(WireError::BadCrc));
    let st = encode_frames(&Message::Status(status(NodeRole::Host)), 0).unwrap()[0];
    for node in [NodeRole::Controller, NodeRole::Perception] {
        let moved = fd(ids::STATUS_BASE + u16::from(node.index()), st.data());
        assert_eq!(one(&moved), Err(WireError::BadCrc), "{node:?}");
    }
}

#[test]
fn every_fault_injector_corruption_of_a_fixed_frame_or_fragment_is_counted() {
    use shared::bus::CanBus;
    use shared::bus::fault::{FaultConfig, FaultInjector, Probability};
    use shared::bus::loopback::Hub;
    // The lockstep test's protected traffic (SYNC, both joint states, torque commands,
    // statuses, vision expert fragments), every frame corrupted with 1..=3 flipped bits.
    let hub: Hub<2, 64> = Hub::new();
    let mut tx = hub.attach().unwrap();
    let mut cfg = FaultConfig::none(11);
    cfg.rx.corrupt = Probability::ALWAYS;
    cfg.rx.max_flipped_bits = 3;
    let mut rx = FaultInjector::<_>::new(hub.attach().unwrap(), cfg).unwrap();
    let mut r = Reassembler::<4>::default();
    let mut enc = Encoder::new();
    let (mut sent, mut fixed, mut experts) = (0u64, 0u64, 0u64);
    for k in 0..400u32 {
        let mut msgs = fixed_samples();
        msgs.push(Message::Sync(Sync {
            tick: k,
            time_us: u64::from(k) * 1000,
        }));
        msgs.push(Message::VisionExpert(expert(k as u16, 0)));
        for m in &msgs {
            match framing(m.kind()) {
                Framing::Fixed(_) => fixed += 1,
                _ => experts += 1,
            }
            enc.encode(m, &mut |f| {
                tx.send(&f).unwrap();
                sent += 1;
            })
            .unwrap();
            while let Some(f) = rx.recv().unwrap() {
                if let Ok(Some(m)) = r.push(&f, u64::from(k) * 1000) {
                    panic!("corrupted frame accepted as {m:?}");
                }
            }
        }
    }
    let st = rx.stats().rx;
    assert_eq!(st.corrupted, sent, "every frame was corrupted");
    let c = r.counters();
    assert_eq!(c.messages_ok, 0);
    // Each corrupted fixed frame is one error (BadCrc, or TrailingBytes for a flip in SYNC's
    // padding only). The CRC-32C is per message: a vision expert with both fragments
    // corrupted is one rejected message, counted at least once (BadCrc, or a fragment error
    // when a header bit flipped).
    assert!(u64::from(c.errors()) >= fixed + experts, "{c:?}");
    println!("{sent} corrupted frames ({fixed} fixed, {experts} experts × 2 fragments): {c:?}");
}

/// A known limit, pinned so that it is not forgotten: the postcard single-frame messages
/// carry no end-to-end check (only the fixed layouts and fragmented messages do), so a bit
/// flip that keeps the postcard encoding valid decodes as another valid message. On CAN the
/// controller's CRC catches it on the wire; on other transports only the application's own
/// consistency checks do (the node drops a camera frame whose `VisionFrameEnd` count or stamp
/// disagrees with its experts).
#[test]
fn postcard_single_frames_are_not_end_to_end_protected() {
    let end = Message::VisionFrameEnd(VisionFrameEnd {
        count: 4,
        stamp_us: 33_000,
    });
    let mut f = encode_frames(&end, 0).unwrap()[0];
    f.data_mut()[0] ^= 1; // count 4 -> 5
    assert_eq!(
        one(&f),
        Ok(Some(Message::VisionFrameEnd(VisionFrameEnd {
            count: 5,
            stamp_us: 33_000,
        })))
    );
}

#[test]
fn the_crc_covers_the_identifier() {
    // VisionExpert is the only fragmented kind today, so no other identifier can carry the
    // stream; check the definition instead: CRC-32C over id LE ‖ postcard bytes ‖ padding.
    let frames = encode_frames(&Message::VisionExpert(expert3()), 0).unwrap();
    let mut stream = Vec::new();
    for f in &frames[..frames.len() - 1] {
        stream.extend_from_slice(&f.data()[1..]);
    }
    let last = frames.last().unwrap().data();
    stream.extend_from_slice(&last[1..last.len() - 4]);
    let crc = u32::from_le_bytes(last[last.len() - 4..].try_into().unwrap());
    let with_id = |id: u16| {
        let mut b = id.to_le_bytes().to_vec();
        b.extend_from_slice(&stream);
        shared::wire::crc32c(&b)
    };
    assert_eq!(crc, with_id(ids::VISION_EXPERT));
    assert_ne!(crc, with_id(ids::VISION_EXPERT + 1));
}

#[test]
fn fragments_out_of_order_missing_and_duplicated() {
    let fs = encode_frames(&Message::VisionExpert(expert3()), 2).unwrap();
    assert_eq!(fs.len(), 3);
    let want = Message::VisionExpert(expert3());
    // Gap: 0, 2.
    assert_eq!(decode_all(&[fs[0], fs[2]]), Err(WireError::MissingFragment));
    // Continuation without a start.
    assert_eq!(decode_all(&[fs[1]]), Err(WireError::MissingFragment));
    // Back to an earlier fragment: 0, 1, 0.
    let mut r = Reassembler::<4>::default();
    for f in &fs[..2] {
        assert_eq!(r.push(f, 0), Ok(None));
    }
    assert_eq!(r.push(&fs[0], 0), Err(WireError::OutOfOrder));
    assert_eq!(
        r.in_flight(),
        0,
        "an out-of-order fragment aborts the message"
    );
    // Duplicates are reported and ignored: 0, 0, 1, 1, 2, 2.
    let mut r = Reassembler::<4>::default();
    let seq = [0, 0, 1, 1, 2, 2];
    let got: Vec<_> = seq.iter().map(|&i| r.push(&fs[i], 0)).collect();
    assert_eq!(got[1], Err(WireError::Duplicate));
    assert_eq!(got[3], Err(WireError::Duplicate));
    assert_eq!(got[4], Ok(Some(want)));
    assert_eq!(got[5], Err(WireError::Duplicate), "repeat after completion");
    let c = r.counters();
    assert_eq!((c.duplicate, c.messages_ok, c.frames_ok), (3, 1, 3));
}

#[test]
fn fragment_count_mismatch_is_out_of_order() {
    let fs = encode_frames(&Message::VisionExpert(expert3()), 2).unwrap();
    let mut r = Reassembler::<4>::default();
    assert_eq!(r.push(&fs[0], 0), Ok(None));
    let mut f1 = fs[1];
    f1.data_mut()[0] = (f1.data()[0] & !3) | 1; // count 2 instead of 3
    assert_eq!(r.push(&f1, 0), Err(WireError::OutOfOrder));
}

#[test]
fn too_many_fragments_is_rejected() {
    // VisionExpert needs at most 3 fragments: a header announcing 4 is malformed.
    let mut data = [0u8; 64];
    data[0] = 0b0000_0011;
    assert_eq!(
        one(&fd(ids::VISION_EXPERT, &data)),
        Err(WireError::TooManyFragments)
    );
    // Index beyond its own count: index 2 of 2.
    data[0] = 0b0000_1001;
    assert_eq!(
        one(&fd(ids::VISION_EXPERT, &data)),
        Err(WireError::TooManyFragments)
    );
    // A message using more fragments than its bytes need is not minimal.
    let fs = encode_frames(&Message::VisionExpert(expert(1, 0)), 0).unwrap();
    assert_eq!(fs.len(), 2);
}

#[test]
fn interleaved_messages_on_one_id_and_buffer_full() {
    let a = encode_frames(&Message::VisionExpert(expert(1, 0)), 1).unwrap();
    let b = encode_frames(&Message::VisionExpert(expert(2, 1)), 2).unwrap();
    let mut r = Reassembler::<2>::default();
    assert_eq!(r.push(&a[0], 0), Ok(None));
    assert_eq!(r.push(&b[0], 0), Ok(None));
    assert_eq!(r.in_flight(), 2);
    assert_eq!(
        r.push(&b[1], 0),
        Ok(Some(Message::VisionExpert(expert(2, 1))))
    );
    assert_eq!(
        r.push(&a[1], 0),
        Ok(Some(Message::VisionExpert(expert(1, 0))))
    );

    let mut r = Reassembler::<1>::default();
    assert_eq!(r.push(&a[0], 0), Ok(None));
    assert_eq!(r.push(&b[0], 0), Err(WireError::BufferFull));
    assert_eq!(r.counters().buffer_full, 1);
}

#[test]
fn incomplete_messages_time_out() {
    let a = encode_frames(&Message::VisionExpert(expert(1, 0)), 1).unwrap();
    let mut r = Reassembler::<1>::new(DEFAULT_TIMEOUT_US);
    assert_eq!(r.push(&a[0], 1_000), Ok(None));
    assert_eq!(r.expire(1_000 + DEFAULT_TIMEOUT_US), 0);
    assert_eq!(r.expire(1_001 + DEFAULT_TIMEOUT_US), 1);
    assert_eq!(r.counters().timeout, 1);
    assert_eq!(
        r.push(&a[1], 2_000 + DEFAULT_TIMEOUT_US),
        Err(WireError::MissingFragment)
    );
    // push() expires on its own.
    assert_eq!(r.push(&a[0], 0), Ok(None));
    assert_eq!(r.push(&a[0], 10 * DEFAULT_TIMEOUT_US), Ok(None));
    assert_eq!(r.counters().timeout, 2);
}

#[test]
fn invalid_fields_are_rejected() {
    // A joint state claiming the input arm under the remote arm's identifier.
    let mut f = encode_frames(&Message::JointState(joint_state(Arm::Remote)), 0).unwrap()[0];
    f.data_mut()[4] = 1;
    assert_eq!(one(&f), Err(WireError::BadCrc), "caught by the CRC first");
    reseal(&mut f);
    assert_eq!(one(&f), Err(WireError::InvalidField));
    f.data_mut()[4] = 7;
    reseal(&mut f);
    assert_eq!(one(&f), Err(WireError::InvalidField));
    // An undefined node state.
    let mut s = encode_frames(&Message::Status(status(NodeRole::Host)), 0).unwrap()[0];
    s.data_mut()[5] = 9;
    reseal(&mut s);
    assert_eq!(one(&s), Err(WireError::InvalidField));
    // The reserved raw torque -32768.
    let mut t = encode_frames(&Message::TorqueCommand(torque(Arm::Input)), 0).unwrap()[0];
    t.data_mut()[layout::TAU_AT + 12..layout::TAU_AT + 14]
        .copy_from_slice(&layout::TAU_INVALID_RAW.to_le_bytes());
    reseal(&mut t);
    assert_eq!(one(&t), Err(WireError::InvalidField));
    // Guide index 9 of 8.
    let b = TableBegin {
        kind: TableKind::Guide(9),
        version: 1,
        total_len: 10,
        crc32: 0,
    };
    let bytes = pc(&b).unwrap();
    let f = if bytes.len() <= 8 {
        Frame::classic(u32::from(ids::TABLE_BEGIN), &bytes).unwrap()
    } else {
        let mut p = vec![0u8; shared::frame::fd_padded_len(bytes.len()).unwrap()];
        p[..bytes.len()].copy_from_slice(&bytes);
        fd(ids::TABLE_BEGIN, &p)
    };
    assert_eq!(one(&f), Err(WireError::InvalidField));
    assert_eq!(
        encode_frames(&Message::TableBegin(b), 0).unwrap_err(),
        WireError::InvalidField
    );
}

#[test]
fn non_finite_floats_are_rejected_both_ways() {
    let mut js = joint_state(Arm::Input);
    js.dq[6] = f32::NAN;
    assert_eq!(
        encode_frames(&Message::JointState(js), 0).unwrap_err(),
        WireError::NonFinite
    );
    let mut f = encode_frames(&Message::JointState(joint_state(Arm::Input)), 0).unwrap()[0];
    f.data_mut()[6..10].copy_from_slice(&f32::INFINITY.to_le_bytes());
    reseal(&mut f);
    assert_eq!(one(&f), Err(WireError::NonFinite));
    let mut t = torque(Arm::Remote);
    t.tau[3] = f32::INFINITY;
    assert_eq!(
        encode_frames(&Message::TorqueCommand(t), 0).unwrap_err(),
        WireError::NonFinite
    );
    // In a postcard message, behind a valid CRC.
    let mut e = expert(3, 0);
    e.cov_upper[20] = f32::NAN;
    let bytes = pc(&e).unwrap();
    assert!(bytes.len() > 64);
    assert_eq!(
        encode_frames(&Message::VisionExpert(e), 0).unwrap_err(),
        WireError::NonFinite
    );
}

#[test]
fn postcard_garbage_is_a_decode_error() {
    // TableNack with reason tag 99.
    let f = Frame::classic(u32::from(ids::TABLE_NACK), &[9, 99]).unwrap();
    assert_eq!(one(&f), Err(WireError::Decode));
}

#[test]
fn counters_track_every_outcome() {
    let mut r = Reassembler::<4>::default();
    let s = encode_frames(
        &Message::Sync(Sync {
            tick: 1,
            time_us: 1,
        }),
        0,
    )
    .unwrap();
    assert!(r.push(&s[0], 0).unwrap().is_some());
    assert!(r.push(&fd(0x7FE, &[]), 0).is_err());
    assert!(r.push(&fd(ids::SYNC, &[0; 8]), 0).is_err());
    let c = r.counters();
    assert_eq!(
        (c.frames_ok, c.messages_ok, c.unknown_id, c.bad_length),
        (1, 1, 1, 1)
    );
    assert_eq!(c.errors(), 2);
}

#[test]
fn encoder_advances_the_counter_of_fragmented_messages() {
    let mut enc = Encoder::new();
    let mut frames = Vec::new();
    for i in 0..20u16 {
        enc.encode(&Message::VisionExpert(expert(i, 0)), &mut |f| {
            frames.push(f)
        })
        .unwrap();
    }
    let counters: Vec<u8> = frames.iter().step_by(2).map(|f| f.data()[0] >> 4).collect();
    assert_eq!(&counters[..3], &[0, 1, 2]);
    assert_eq!(counters[16], 0, "wraps at 16");
    let mut r = Reassembler::<4>::default();
    let n = frames
        .iter()
        .filter(|f| matches!(r.push(f, 0), Ok(Some(_))))
        .count();
    assert_eq!(n, 20);
}

// ---- tables ----

fn traj(n: usize) -> Vec<TrajectorySample> {
    (0..n)
        .map(|i| TrajectorySample {
            t: i as f32 * 0.1,
            mean: [i as f32, 0.0, 0.1, 1.0, 0.0, 0.0, 0.0],
            cov_upper: [1e-3; COV_UPPER_LEN],
        })
        .collect()
}

#[test]
fn tables_encode_like_postcard_and_decode_back() {
    let t = traj(table::TRAJECTORY_CAPACITY);
    let mut buf = vec![0u8; table::TRAJECTORY_TABLE_MAX_LEN];
    let n = table::encode_table(&t, &mut buf).unwrap();
    assert_eq!(n, table::TRAJECTORY_TABLE_MAX_LEN);
    let hv: table::TrajectoryTable = t.iter().copied().collect();
    assert_eq!(pc(&hv).unwrap(), &buf[..n]);
    let mut out = table::TrajectoryTable::new();
    table::decode_table(&buf[..n], &mut out).unwrap();
    assert_eq!(&out[..], &t[..]);

    let g: Vec<GuideSample> = (0..5)
        .map(|i| GuideSample {
            s: i as f32,
            mean: [0.1, 0.2, 0.3],
            dmean: [1.0, 0.0, 0.0],
            cov_upper: [1e-4, 0.0, 0.0, 1e-4, 0.0, 1e-4],
        })
        .collect();
    let n = table::encode_table(&g, &mut buf).unwrap();
    let mut gout = table::GuideTable::new();
    table::decode_table(&buf[..n], &mut gout).unwrap();
    assert_eq!(&gout[..], &g[..]);
}

#[test]
fn bad_tables_are_rejected() {
    let t = traj(4);
    let mut buf = vec![0u8; 1024];
    let n = table::encode_table(&t, &mut buf).unwrap();
    let mut small = heapless::Vec::<TrajectorySample, 3>::new();
    assert_eq!(
        table::decode_table(&buf[..n], &mut small),
        Err(WireError::BadLength)
    );
    let mut out = table::TrajectoryTable::new();
    assert_eq!(
        table::decode_table(&buf[..n - 1], &mut out),
        Err(WireError::BadLength)
    );
    assert!(out.is_empty());
    assert_eq!(
        table::decode_table(&buf[..n + 1], &mut out),
        Err(WireError::TrailingBytes)
    );
    let mut back = t.clone();
    back[2].t = -1.0;
    assert_eq!(
        table::encode_table(&back, &mut buf),
        Err(WireError::InvalidField)
    );
    assert_eq!(
        table::encode_table(&t, &mut buf[..100]),
        Err(WireError::Encode)
    );
}

#[test]
fn a_table_upload_crosses_the_bus() {
    let t = traj(table::TRAJECTORY_CAPACITY);
    let mut bytes = vec![0u8; table::TRAJECTORY_TABLE_MAX_LEN];
    let n = table::encode_table(&t, &mut bytes).unwrap();
    let bytes = &bytes[..n];
    let mut enc = Encoder::new();
    let mut frames = Vec::new();
    for m in table::upload(TableKind::Trajectory, 11, bytes).unwrap() {
        enc.encode(&m, &mut |f| frames.push(f)).unwrap();
    }
    assert_eq!(frames.len(), 2 + n.div_ceil(TABLE_CHUNK_LEN));
    let mut r = Reassembler::<4>::default();
    let mut rx = Box::new(TableReceiver::<{ table::TRAJECTORY_TABLE_MAX_LEN }>::new());
    let mut acked = None;
    for f in &frames {
        match r.push(f, 0).unwrap().unwrap() {
            Message::TableBegin(b) => rx.begin(&b).unwrap(),
            Message::TableChunk(c) => rx.chunk(&c).unwrap(),
            Message::TableCommit(c) => {
                let (ack, data) = rx.commit(&c).unwrap();
                let mut out = table::TrajectoryTable::new();
                table::decode_table(data, &mut out).unwrap();
                assert_eq!(&out[..], &t[..]);
                acked = Some(ack);
            }
            other => panic!("{other:?}"),
        }
    }
    assert_eq!(
        acked,
        Some(TableAck {
            kind: TableKind::Trajectory,
            version: 11
        })
    );
}

#[test]
fn table_receiver_nacks() {
    let data = [7u8; 200];
    let msgs: Vec<Message> = table::upload(TableKind::Guide(2), 5, &data)
        .unwrap()
        .collect();
    let Message::TableBegin(b) = msgs[0] else {
        panic!()
    };
    let chunks: Vec<TableChunk> = msgs
        .iter()
        .filter_map(|m| match m {
            Message::TableChunk(c) => Some(c.clone()),
            _ => None,
        })
        .collect();
    let mut rx = TableReceiver::<256>::new();
    let nack = |v, reason| TableNack { version: v, reason };
    // Too long for the buffer.
    let mut big = b;
    big.total_len = 257;
    assert_eq!(rx.begin(&big), Err(nack(5, NackReason::TooLong)));
    // Invalid kind.
    let mut bad = b;
    bad.kind = TableKind::Guide(8);
    assert_eq!(rx.begin(&bad), Err(nack(5, NackReason::InvalidKind)));
    // Chunk without begin.
    assert_eq!(
        rx.chunk(&chunks[0]),
        Err(nack(5, NackReason::UnknownVersion))
    );
    // Skipped chunk.
    rx.begin(&b).unwrap();
    assert_eq!(rx.chunk(&chunks[1]), Err(nack(5, NackReason::OutOfOrder)));
    // The last chunk again as it was (a retransmission) is ignored; with other bytes it is not.
    rx.begin(&b).unwrap();
    rx.chunk(&chunks[0]).unwrap();
    assert_eq!(rx.chunk(&chunks[0]), Ok(()));
    let mut other = chunks[0].clone();
    other.bytes[0] ^= 1;
    assert_eq!(rx.chunk(&other), Err(nack(5, NackReason::OutOfOrder)));
    // Commit early: length mismatch.
    rx.begin(&b).unwrap();
    rx.chunk(&chunks[0]).unwrap();
    assert_eq!(
        rx.commit(&TableCommit { version: 5 }),
        Err(nack(5, NackReason::LengthMismatch))
    );
    // Wrong CRC.
    let mut wrong = b;
    wrong.crc32 ^= 1;
    rx.begin(&wrong).unwrap();
    for c in &chunks {
        rx.chunk(c).unwrap();
    }
    assert_eq!(
        rx.commit(&TableCommit { version: 5 }),
        Err(nack(5, NackReason::CrcMismatch))
    );
    // And the right one.
    rx.begin(&b).unwrap();
    for c in &chunks {
        rx.chunk(c).unwrap();
    }
    let (ack, got) = rx.commit(&TableCommit { version: 5 }).unwrap();
    assert_eq!((ack.kind, got), (TableKind::Guide(2), &data[..]));
}

/// Regression (fuzz target `table_receiver`): the receiver took a chunk at the previous
/// sequence number as a retransmission whenever its bytes matched the *tail* of what had
/// arrived — an empty chunk always did, also before any chunk (seq `u16::MAX`) — instead of
/// only the whole last chunk as documented; the others are `OutOfOrder`.
#[test]
fn only_the_whole_last_chunk_is_a_retransmission() {
    let data: Vec<u8> = (0..100u8).collect();
    let msgs: Vec<Message> = table::upload(TableKind::Trajectory, 3, &data)
        .unwrap()
        .collect();
    let Message::TableBegin(b) = msgs[0] else {
        panic!()
    };
    let Message::TableChunk(first) = msgs[1].clone() else {
        panic!()
    };
    let nack = Err(TableNack {
        version: 3,
        reason: NackReason::OutOfOrder,
    });
    let chunk = |seq: u16, bytes: &[u8]| TableChunk {
        version: 3,
        seq,
        bytes: heapless::Vec::from_slice(bytes).unwrap(),
    };
    let mut rx = TableReceiver::<256>::new();
    // Before any chunk, nothing can be repeated.
    rx.begin(&b).unwrap();
    assert_eq!(rx.chunk(&chunk(u16::MAX, &[])), nack);
    // After chunk 0: the whole chunk again is ignored, an empty or shorter tail is not.
    for bad in [&[][..], &first.bytes[50..], &first.bytes[1..]] {
        rx.begin(&b).unwrap();
        rx.chunk(&first).unwrap();
        assert_eq!(rx.chunk(&first), Ok(()));
        assert_eq!(rx.chunk(&chunk(0, bad)), nack, "{} bytes", bad.len());
        assert_eq!(rx.pending(), None);
    }
}

// ---- configuration upload ----

fn config_bytes(c: &Config) -> Vec<u8> {
    let mut buf = vec![0u8; table::CONFIG_MAX_LEN];
    let n = table::encode_config(c, &mut buf).unwrap();
    buf.truncate(n);
    buf
}

#[test]
fn config_sizes_are_the_documented_ones() {
    assert_eq!(table::CONFIG_MAX_LEN, 368);
    assert_eq!(config_bytes(&Config::default()).len(), 364);
    let worst = Config {
        joint_timeout_ticks: u32::MAX,
        ..Config::default()
    };
    assert_eq!(config_bytes(&worst).len(), table::CONFIG_MAX_LEN);
    // The encoding is plain postcard of the struct.
    assert_eq!(config_bytes(&config()), pc(&config()).unwrap());
    // One receiver buffer holds the largest payload of every kind.
    assert_eq!(table::TRAJECTORY_TABLE_MAX_LEN, 7425);
    assert_eq!(table::GUIDE_TABLE_MAX_LEN, 3329);
    assert_eq!(table::RECEIVER_CAPACITY, 7425);
    for kind in [
        TableKind::Trajectory,
        TableKind::Guide(0),
        TableKind::Config,
    ] {
        assert!(table::max_len(kind) <= table::RECEIVER_CAPACITY, "{kind:?}");
    }
    // Upload: begin + 7 chunks + commit, for the default and the largest configuration.
    for c in [Config::default(), worst] {
        let bytes = config_bytes(&c);
        let msgs: Vec<Message> = table::upload(TableKind::Config, 1, &bytes)
            .unwrap()
            .collect();
        assert_eq!(msgs.len(), 9);
    }
}

#[test]
fn a_config_upload_crosses_the_bus_and_applies() {
    let want = config();
    let bytes = config_bytes(&want);
    let mut enc = Encoder::new();
    let mut frames = Vec::new();
    for m in table::upload(TableKind::Config, 4, &bytes).unwrap() {
        enc.encode(&m, &mut |f| frames.push(f)).unwrap();
    }
    let lens: Vec<(usize, bool)> = frames.iter().map(|f| (f.data().len(), f.is_fd())).collect();
    println!("config upload ({} B): frames {lens:?}", bytes.len());
    assert_eq!(frames.len(), 9);
    let mut r = Reassembler::<4>::default();
    let mut rx = Box::new(ControllerTableReceiver::new());
    let mut applied = None;
    for f in &frames {
        match r.push(f, 0).unwrap().unwrap() {
            Message::TableBegin(b) => {
                rx.begin(&b).unwrap();
                assert_eq!(rx.pending(), Some(TableKind::Config));
            }
            Message::TableChunk(c) => rx.chunk(&c).unwrap(),
            Message::TableCommit(c) => applied = Some(rx.commit_config(&c).unwrap()),
            other => panic!("{other:?}"),
        }
    }
    let (ack, got) = applied.unwrap();
    assert_eq!(
        ack,
        TableAck {
            kind: TableKind::Config,
            version: 4
        }
    );
    assert_eq!(got, want);
    assert_eq!(rx.pending(), None);
}

/// The controller's side of an upload as the firmware does it: the configuration in force is
/// replaced only by a complete, CRC-checked, decoded and validated upload.
fn apply_config(
    rx: &mut ControllerTableReceiver,
    msgs: &[Message],
    active: &mut Config,
) -> Result<TableAck, TableNack> {
    for m in msgs {
        match m {
            Message::TableBegin(b) => rx.begin(b)?,
            Message::TableChunk(c) => rx.chunk(c)?,
            Message::TableCommit(c) => {
                let (ack, cfg) = rx.commit_config(c)?;
                *active = cfg;
                return Ok(ack);
            }
            other => panic!("{other:?}"),
        }
    }
    panic!("no commit")
}

fn config_upload(version: u16, bytes: &[u8]) -> Vec<Message> {
    table::upload(TableKind::Config, version, bytes)
        .unwrap()
        .collect()
}

#[test]
fn bad_config_uploads_are_nacked_and_the_old_config_stays() {
    let mut rx = Box::new(ControllerTableReceiver::new());
    let mut active = Config::default();
    let good = config_upload(6, &config_bytes(&config()));
    let nack = |reason| Err(TableNack { version: 6, reason });

    // A chunk of another version.
    let mut msgs = good.clone();
    if let Message::TableChunk(c) = &mut msgs[2] {
        c.version = 7;
    }
    let r = apply_config(&mut rx, &msgs, &mut active);
    assert_eq!(
        r,
        Err(TableNack {
            version: 7,
            reason: NackReason::UnknownVersion
        })
    );
    // A commit of another version.
    let mut msgs = good.clone();
    *msgs.last_mut().unwrap() = Message::TableCommit(TableCommit { version: 5 });
    assert_eq!(
        apply_config(&mut rx, &msgs, &mut active),
        Err(TableNack {
            version: 5,
            reason: NackReason::UnknownVersion
        })
    );
    // One flipped bit in a chunk.
    let mut msgs = good.clone();
    if let Message::TableChunk(c) = &mut msgs[3] {
        c.bytes[10] ^= 0x08;
    }
    assert_eq!(
        apply_config(&mut rx, &msgs, &mut active),
        nack(NackReason::CrcMismatch)
    );
    // The last chunk never arrives.
    let mut msgs = good.clone();
    msgs.remove(msgs.len() - 2);
    assert_eq!(
        apply_config(&mut rx, &msgs, &mut active),
        nack(NackReason::LengthMismatch)
    );
    // A truncated configuration with a consistent length and CRC.
    let bytes = config_bytes(&config());
    let msgs = config_upload(6, &bytes[..bytes.len() - 1]);
    assert_eq!(
        apply_config(&mut rx, &msgs, &mut active),
        nack(NackReason::DecodeFailed)
    );
    // A well-formed configuration with a negative length scale (the host bypassed
    // encode_config).
    let bad = Config {
        l_xyz: -0.06,
        ..config()
    };
    let msgs = config_upload(6, &pc(&bad).unwrap());
    assert_eq!(
        apply_config(&mut rx, &msgs, &mut active),
        nack(NackReason::DecodeFailed)
    );
    // Longer than any configuration.
    let msgs = config_upload(6, &[0u8; table::CONFIG_MAX_LEN + 1]);
    assert_eq!(
        apply_config(&mut rx, &msgs, &mut active),
        nack(NackReason::TooLong)
    );
    // A trajectory upload is not a configuration.
    let msgs: Vec<Message> = table::upload(TableKind::Trajectory, 6, &[0])
        .unwrap()
        .collect();
    assert_eq!(
        apply_config(&mut rx, &msgs, &mut active),
        nack(NackReason::InvalidKind)
    );

    assert_eq!(active, Config::default(), "no rejected upload was applied");
    assert_eq!(
        apply_config(&mut rx, &good, &mut active).map(|a| a.kind),
        Ok(TableKind::Config)
    );
    assert_eq!(active, config());
}

#[test]
fn decode_config_rejects_malformed_and_invalid_bytes() {
    let bytes = config_bytes(&config());
    assert_eq!(table::decode_config(&bytes), Ok(config()));
    for n in 0..bytes.len() {
        assert_eq!(
            table::decode_config(&bytes[..n]),
            Err(WireError::BadLength),
            "cut at {n}"
        );
    }
    let mut long = bytes.clone();
    long.push(0);
    assert_eq!(table::decode_config(&long), Err(WireError::TrailingBytes));
    // A bool byte that is neither 0 nor 1.
    let a = config_bytes(&Config {
        free_insertion_axis: false,
        ..config()
    });
    let b = config_bytes(&Config {
        free_insertion_axis: true,
        ..config()
    });
    let at = (0..a.len()).find(|&i| a[i] != b[i]).unwrap();
    let mut bad = a.clone();
    bad[at] = 2;
    assert_eq!(table::decode_config(&bad), Err(WireError::Decode));
    // Values Config::validate rejects, behind a valid postcard encoding.
    for bad in [
        Config {
            l_xyz: -0.06,
            ..config()
        },
        Config {
            l_w: 0.0,
            ..config()
        },
        Config {
            max_torque_rate: f32::NAN,
            ..config()
        },
        Config {
            joint_timeout_ticks: 0,
            ..config()
        },
        Config {
            x_targ: [0.0; 7],
            ..config()
        },
    ] {
        let bytes = pc(&bad).unwrap();
        assert_eq!(table::decode_config(&bytes), Err(WireError::InvalidField));
        let mut buf = [0u8; table::CONFIG_MAX_LEN];
        assert_eq!(
            table::encode_config(&bad, &mut buf),
            Err(WireError::InvalidField),
            "the encoder refuses it too"
        );
    }
    let mut small = [0u8; 100];
    assert_eq!(
        table::encode_config(&config(), &mut small),
        Err(WireError::Encode)
    );
}

// ---- DBC fixture ----

/// Writes `shared/tests/data/dbc_frames.json`: frames encoded by this codec with the signal
/// values `tests/reference/check_dbc.py` must decode from them with `cantools` and docs/vf.dbc.
#[test]
fn write_dbc_fixture() {
    use serde_json::{Map, Value, json};
    let mut cases = Vec::new();
    let hex = |f: &Frame| {
        f.data()
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect::<String>()
    };
    let arrays = |sig: &mut Map<String, Value>, name: &str, xs: &[f32]| {
        for (i, x) in xs.iter().enumerate() {
            sig.insert(format!("{name}{i}"), json!(f64::from(*x)));
        }
    };
    let mut msgs = vec![
        Message::Sync(Sync {
            tick: 0xDEAD_BEEF,
            time_us: 0x0123_4567_89AB_CDEF,
        }),
        // The largest 16-bit torque tick, just before the wrap; torques at both ends of the
        // range, saturated and between two LSBs.
        Message::TorqueCommand(TorqueCommand {
            tick: u16::MAX,
            flags: torque_flags::SAFE_STOP,
            tau: [327.67, -327.67, 500.0, -1.0e4, 0.004, -0.006, 12.345],
            ..torque(Arm::Input)
        }),
    ];
    for m in samples() {
        if matches!(framing(m.kind()), Framing::Fixed(_)) {
            msgs.push(m);
        }
    }
    for m in msgs {
        let f = encode_frames(&m, 0).unwrap()[0];
        let mut sig = Map::new();
        match &m {
            Message::Sync(s) => {
                sig.insert("tick".into(), json!(s.tick));
                sig.insert("time_us".into(), json!(s.time_us));
            }
            Message::JointState(s) => {
                sig.insert("tick".into(), json!(s.tick));
                sig.insert("arm".into(), json!(s.arm.index()));
                sig.insert("flags".into(), json!(s.flags));
                arrays(&mut sig, "q", &s.q);
                arrays(&mut sig, "dq", &s.dq);
            }
            Message::TorqueCommand(s) => {
                sig.insert("tick".into(), json!(s.tick));
                sig.insert("arm".into(), json!(s.arm.index()));
                sig.insert("flags".into(), json!(s.flags));
                // The DBC's physical value: raw × 0.01 (as cantools computes it, in f64).
                for (i, t) in s.tau.iter().enumerate() {
                    let raw = layout::quantise_torque(*t).unwrap();
                    sig.insert(format!("tau{i}"), json!(f64::from(raw) * 0.01));
                }
            }
            Message::Status(s) => {
                sig.insert("tick".into(), json!(s.tick));
                sig.insert("node".into(), json!(s.node.index()));
                sig.insert("state".into(), json!(s.state as u8));
                sig.insert("flags".into(), json!(s.flags));
                sig.insert("frames_rx".into(), json!(s.frames_rx));
                sig.insert("frames_tx".into(), json!(s.frames_tx));
                sig.insert("errors".into(), json!(s.errors));
                sig.insert("config_version".into(), json!(s.config_version));
                sig.insert("boot".into(), json!(s.boot));
                sig.insert("safe_reasons".into(), json!(s.safe_reasons));
                sig.insert("heartbeat_lost".into(), json!(s.heartbeat_lost));
            }
            _ => unreachable!(),
        }
        let at = layout::crc_at(m.kind()).unwrap();
        let crc = u16::from_le_bytes([f.data()[at], f.data()[at + 1]]);
        sig.insert("crc".into(), json!(crc));
        cases.push(json!({ "id": f.id(), "fd": f.is_fd(), "data": hex(&f), "signals": sig }));
    }
    let text = serde_json::to_string_pretty(&json!({ "frames": cases })).unwrap() + "\n";
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/dbc_frames.json");
    std::fs::create_dir_all(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data")).unwrap();
    if std::fs::read_to_string(path).ok().as_deref() != Some(text.as_str()) {
        std::fs::write(path, text).unwrap();
    }
}

// ---- properties ----

fn finite() -> impl Strategy<Value = f32> {
    prop::num::f32::NORMAL | prop::num::f32::SUBNORMAL | prop::num::f32::ZERO
}

fn arm() -> impl Strategy<Value = Arm> {
    prop_oneof![Just(Arm::Remote), Just(Arm::Input)]
}

fn kind() -> impl Strategy<Value = TableKind> {
    prop_oneof![
        Just(TableKind::Trajectory),
        (0..MAX_GUIDES).prop_map(TableKind::Guide),
        Just(TableKind::Config),
    ]
}

fn message() -> impl Strategy<Value = Message> {
    let a7 = || prop::array::uniform7(finite());
    let a6 = || prop::array::uniform6(finite());
    let a4 = || prop::array::uniform4(finite());
    prop_oneof![
        (any::<u32>(), any::<u64>())
            .prop_map(|(tick, time_us)| Message::Sync(Sync { tick, time_us })),
        (arm(), any::<u32>(), a7(), a7(), any::<u8>()).prop_map(|(arm, tick, q, dq, flags)| {
            Message::JointState(JointState {
                arm,
                tick,
                q,
                dq,
                flags,
            })
        }),
        // Torques the wire represents exactly (multiples of 0.01 N·m within ±327.67 N·m);
        // `torques_arrive_quantised` covers the others.
        (
            arm(),
            any::<u16>(),
            prop::array::uniform7(-32767i16..=32767),
            any::<u8>()
        )
            .prop_map(|(arm, tick, raw, flags)| {
                Message::TorqueCommand(TorqueCommand {
                    arm,
                    tick,
                    tau: raw.map(|r| layout::dequantise_torque(r).unwrap()),
                    flags,
                })
            }),
        (
            0..5u8,
            any::<u32>(),
            0..5u8,
            any::<u16>(),
            any::<[u32; 3]>(),
            any::<(u16, u32, u16, u8)>()
        )
            .prop_map(
                |(n, tick, st, flags, c, (config_version, boot, safe_reasons, heartbeat_lost))| {
                    Message::Status(Status {
                        node: NodeRole::from_index(n).unwrap(),
                        tick,
                        state: NodeState::from_u8(st).unwrap(),
                        flags,
                        frames_rx: c[0],
                        frames_tx: c[1],
                        errors: c[2],
                        config_version,
                        boot,
                        safe_reasons,
                        heartbeat_lost,
                    })
                }
            ),
        (any::<u32>(), a6(), any::<(u8, u16, u8, u16)>(), a4()).prop_map(|(tick, wrench, i, w)| {
            Message::Telemetry(Telemetry {
                tick,
                wrench,
                n_experts: i.0,
                top_expert: i.1,
                top_weight: w[0],
                init_weight: w[1],
                assistance: w[2],
                active: i.2,
                overruns: i.3,
                tank: w[3],
            })
        }),
        (
            any::<u16>(),
            any::<u8>(),
            any::<u64>(),
            a7(),
            prop::collection::vec(finite(), 21)
        )
            .prop_map(|(id, seq, stamp_us, mean, cov)| {
                Message::VisionExpert(VisionExpert {
                    id,
                    seq,
                    stamp_us,
                    mean,
                    cov_upper: cov.try_into().unwrap(),
                })
            }),
        (any::<u8>(), any::<u64>()).prop_map(|(count, stamp_us)| Message::VisionFrameEnd(
            VisionFrameEnd { count, stamp_us }
        )),
        (any::<u16>(), any::<u64>())
            .prop_map(|(id, stamp_us)| Message::VisionRemove(VisionRemove { id, stamp_us })),
        any::<u64>().prop_map(|stamp_us| Message::VisionClear(VisionClear { stamp_us })),
        (kind(), any::<u16>(), any::<u32>(), any::<u32>()).prop_map(
            |(kind, version, total_len, crc32)| {
                Message::TableBegin(TableBegin {
                    kind,
                    version,
                    total_len,
                    crc32,
                })
            }
        ),
        (
            any::<u16>(),
            any::<u16>(),
            prop::collection::vec(any::<u8>(), 0..=TABLE_CHUNK_LEN)
        )
            .prop_map(|(version, seq, b)| Message::TableChunk(TableChunk {
                version,
                seq,
                bytes: heapless::Vec::from_slice(&b).unwrap(),
            })),
        any::<u16>().prop_map(|version| Message::TableCommit(TableCommit { version })),
        (kind(), any::<u16>())
            .prop_map(|(kind, version)| Message::TableAck(TableAck { kind, version })),
        (any::<u16>(), 0..8usize).prop_map(|(version, r)| {
            let reasons = [
                NackReason::UnknownVersion,
                NackReason::OutOfOrder,
                NackReason::TooLong,
                NackReason::LengthMismatch,
                NackReason::CrcMismatch,
                NackReason::DecodeFailed,
                NackReason::InvalidKind,
                NackReason::Busy,
            ];
            Message::TableNack(TableNack {
                version,
                reason: reasons[r],
            })
        }),
    ]
}

/// Any fixed-layout message (every arm and node).
fn fixed_message() -> impl Strategy<Value = Message> {
    message().prop_filter("fixed layout", |m| {
        matches!(framing(m.kind()), Framing::Fixed(_))
    })
}

/// A received frame: any 11-bit id (biased towards assigned ones), any valid length, any bytes.
fn raw_frame() -> impl Strategy<Value = Frame> {
    let id = prop_oneof![
        3 => prop::sample::select(MessageKind::ALL.map(|k| k.id()).to_vec()),
        1 => 0u16..=0x7FF,
    ];
    (
        id,
        prop::sample::select(shared::frame::FD_LENGTHS.to_vec()),
        any::<bool>(),
        prop::collection::vec(any::<u8>(), 64),
    )
        .prop_map(|(id, len, fdf, bytes)| {
            let len = if fdf { len } else { len.min(8) };
            Frame::new(u32::from(id), false, fdf, fdf, &bytes[..len]).unwrap()
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn encode_decode_is_identity(m in message(), counter in any::<u8>()) {
        let frames = encode_frames(&m, counter).unwrap();
        prop_assert!(frames.len() <= codec::MAX_FRAGMENTS);
        prop_assert_eq!(decode_all(&frames), Ok(Some(m)));
    }

    #[test]
    fn random_frames_never_panic(frames in prop::collection::vec(raw_frame(), 1..40), dt in 0u64..20_000) {
        let mut r = Reassembler::<4>::default();
        let mut t = 0;
        for f in &frames {
            t += dt;
            let _ = r.push(f, t);
        }
        let c = r.counters();
        prop_assert_eq!(c.frames_ok as usize + (c.errors() - c.timeout) as usize, frames.len());
    }

    #[test]
    fn mutated_fragments_never_panic(m in message(), flips in prop::collection::vec((0usize..4, 0usize..64, any::<u8>()), 1..6)) {
        let mut frames = encode_frames(&m, 3).unwrap();
        for (fi, bi, x) in flips {
            let n = frames.len();
            let f = &mut frames[fi % n];
            let len = f.data().len();
            if len > 0 {
                f.data_mut()[bi % len] ^= x;
            }
        }
        let _ = decode_all(&frames);
    }

    #[test]
    fn one_to_three_bit_flips_in_a_fixed_frame_are_always_detected(
        m in fixed_message(),
        picks in prop::collection::vec(any::<prop::sample::Index>(), 1..=3),
    ) {
        let f = encode_frames(&m, 0).unwrap()[0];
        let bits_len = f.data().len() * 8;
        let mut bits: Vec<usize> = picks.iter().map(|i| i.index(bits_len)).collect();
        bits.sort_unstable();
        bits.dedup();
        let mut g = f;
        for &b in &bits {
            g.data_mut()[b / 8] ^= 1 << (b % 8);
        }
        prop_assert_eq!(one(&g), Err(expected_rejection(m.kind(), &bits)), "bits {:?}", bits);
    }

    #[test]
    fn torques_arrive_quantised(
        arm in arm(),
        tau in prop::array::uniform7(prop_oneof![
            4 => -400.0f32..400.0,
            1 => finite(),
        ]),
    ) {
        let m = TorqueCommand { arm, tick: 1, tau, flags: 0 };
        let got = match decode_all(&encode_frames(&Message::TorqueCommand(m), 0).unwrap()) {
            Ok(Some(Message::TorqueCommand(t))) => t,
            other => return Err(TestCaseError::fail(format!("{other:?}"))),
        };
        for (sent, back) in tau.iter().zip(got.tau) {
            let want = sent.clamp(-327.67, 327.67);
            // Half an LSB, plus the f32 rounding of the value (relative 2^-24).
            prop_assert!((back - want).abs() <= 0.005 + want.abs() * 1.0e-7, "{} -> {}", sent, back);
            prop_assert_eq!(layout::wire_torque(back), Ok(back), "stable on a second trip");
        }
    }

    #[test]
    fn random_table_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..600)) {
        let mut out = heapless::Vec::<TrajectorySample, 4>::new();
        let _ = table::decode_table(&bytes, &mut out);
        let mut g = heapless::Vec::<GuideSample, 8>::new();
        let _ = table::decode_table(&bytes, &mut g);
        let _ = table::decode_config(&bytes);
    }

    #[test]
    fn valid_configs_round_trip(
        pos in prop::array::uniform4(1.0e-6f32..1.0e4),
        gains in prop::array::uniform6(0.0f32..1.0e4),
        flags in any::<[bool; 6]>(),
        ticks in 1u32..,
    ) {
        let c = Config {
            l_xyz: pos[0],
            l_w: pos[1],
            max_torque_rate: pos[2],
            period: pos[3],
            stall_bound: pos[3] * 2.0,
            k_vs: gains,
            d_couple: gains,
            free_insertion_axis: flags[0],
            reflect_vf: flags[1],
            enable: FixtureEnable { vision: flags[2], trajectory: flags[3], guides: flags[4] },
            guide_weighting: if flags[5] { GuideWeighting::Hard } else { GuideWeighting::Soft },
            guide_k: gains[0],
            guide_b: pos[0],
            joint_timeout_ticks: ticks,
            ..Config::default()
        };
        let bytes = config_bytes(&c);
        prop_assert!(bytes.len() <= table::CONFIG_MAX_LEN);
        prop_assert_eq!(table::decode_config(&bytes), Ok(c));
    }
}

/// postcard bytes of `v` (the crate is built without `alloc`).
fn pc<T: serde::Serialize>(v: &T) -> Result<Vec<u8>, postcard::Error> {
    let mut buf = vec![0u8; 16 * 1024];
    let n = postcard::to_slice(v, &mut buf)?.len();
    buf.truncate(n);
    Ok(buf)
}

/// Writes the seed corpus of the `frame_decoder` fuzz target (`fuzz/corpus/frame_decoder/`):
/// `cargo test -p shared --test wire write_fuzz_corpus -- --ignored`.
#[test]
#[ignore = "writes fuzz/corpus; run on purpose"]
fn write_fuzz_corpus() {
    fn record(f: &Frame, dt_ms: u8, out: &mut Vec<u8>) {
        let flags = u8::from(f.is_fd()) | u8::from(f.is_extended()) << 1 | u8::from(f.brs()) << 2;
        let id = (f.id() as u16).to_le_bytes();
        let dlc = shared::frame::FD_LENGTHS
            .iter()
            .position(|&l| l == f.data().len())
            .unwrap() as u8;
        out.extend_from_slice(&[flags, id[0], id[1], dlc, dt_ms]);
        out.extend_from_slice(f.data());
    }
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../fuzz/corpus/frame_decoder");
    std::fs::create_dir_all(dir).unwrap();
    let mut all = Vec::new();
    for (i, m) in samples().iter().enumerate() {
        let mut one = Vec::new();
        for f in encode_frames(m, i as u8).unwrap() {
            record(&f, 1, &mut one);
        }
        std::fs::write(format!("{dir}/seed-{i:02}-{:03x}", m.id()), &one).unwrap();
        all.extend_from_slice(&one);
    }
    // Everything in one stream, and an interleaved/duplicated fragment stream.
    std::fs::write(format!("{dir}/seed-all"), &all).unwrap();
    let a = encode_frames(&Message::VisionExpert(expert3()), 1).unwrap();
    let b = encode_frames(&Message::VisionExpert(expert(4, 0)), 2).unwrap();
    let mut mixed = Vec::new();
    for f in [a[0], b[0], a[1], a[1], b[1], a[2], a[2]] {
        record(&f, 0, &mut mixed);
    }
    std::fs::write(format!("{dir}/seed-mixed"), &mixed).unwrap();
    // A whole configuration upload.
    let mut up = Vec::new();
    let mut enc = Encoder::new();
    for m in table::upload(TableKind::Config, 2, &config_bytes(&config())).unwrap() {
        enc.encode(&m, &mut |f| record(&f, 0, &mut up)).unwrap();
    }
    std::fs::write(format!("{dir}/seed-config-upload"), &up).unwrap();
}
