//! Integration tests of the wire protocol: round trips of every message, one rejection test
//! per error kind, authenticated frames (`shared::wire::secoc`), tables and uploads, property
//! tests, and the DBC fixture for `tests/reference/check_dbc.py`.
//!
//! Authenticated kinds (`secoc::AUTHENTICATED_IDS`) are encoded by a keyed [`Signer`] that has
//! observed the controller's freshness ([`signer`], [`signed`]) and decoded by the controller's
//! reassembler, whose [`Verifier`] checks them ([`verified`], [`decode_all`],
//! [`one_verified`]). Tests about framing only (lengths, fragment headers, slots, timeouts)
//! decode with the unverified `Reassembler::default()` of a bus monitor ([`one`],
//! [`decode_monitor`]) and say so.

use proptest::prelude::*;
use shared::config::{Config, FixtureEnable, GuideWeighting};
use shared::frame::{FD_LENGTHS, Frame, MAX_CLASSIC_LEN};
use shared::wire::codec::{
    self, DEFAULT_TIMEOUT_US, FRAGMENT_PAYLOAD, Framing, MAX_FRAGMENTS, Reassembler, decode_single,
    decode_single_verified, encode_frames, encode_frames_signed, framing,
};
use shared::wire::ids::{self, Arm, MessageKind, NodeRole};
use shared::wire::messages::*;
use shared::wire::secoc::{
    self, AUTHENTICATED_IDS, Freshness, Key, Sign, Signer, TRAILER_LEN, Verifier, Verify,
};
use shared::wire::table::{
    self, ControllerTableReceiver, GuideSample, TableReceiver, TrajectorySample,
};
use shared::wire::{Encoder, WireError, layout};

/// The frames of one message.
type Frames = heapless::Vec<Frame, MAX_FRAGMENTS>;

/// The key of these tests (RFC 4493's example key).
const KEY: [u8; 16] = [
    0x2b, 0x7e, 0x15, 0x16, 0x28, 0xae, 0xd2, 0xa6, 0xab, 0xf7, 0x15, 0x88, 0x09, 0xcf, 0x4f, 0x3c,
];
/// The controller's boot counter in these tests (the `boot` [`status`] announces).
const BOOT: u32 = 12;

fn key() -> Key {
    Key::new(KEY).unwrap()
}

/// The controller's verifier: keyed, boot [`BOOT`], epoch 0, nothing accepted yet.
fn verifier() -> Verifier {
    Verifier::new(Some(&key()), BOOT)
}

/// A sender (host, perception) with the key that has heard the controller's `Status` (boot
/// [`BOOT`], epoch 0): its first frame of every authenticated identifier has counter 1.
fn signer() -> Signer {
    let mut s = Signer::new(&key());
    assert!(s.observe(verifier().freshness()));
    s
}

/// The controller's reassembler: authenticated kinds checked by a fresh [`verifier`].
fn verified<const N: usize>() -> Reassembler<N, Verifier> {
    Reassembler::with_verifier(DEFAULT_TIMEOUT_US, verifier())
}

/// The frames of `m`; an authenticated kind signed by a fresh [`signer`] (counter 1).
fn signed(m: &Message, counter: u8) -> Frames {
    encode_frames_signed(m, counter, &mut signer()).unwrap()
}

/// Pushes `frames` into `r`, 10 µs apart from `t0`: the first error, else the last result.
fn push_all<const N: usize, V: Verify>(
    r: &mut Reassembler<N, V>,
    frames: &[Frame],
    t0: u64,
) -> Result<Option<Message>, WireError> {
    let mut out = Ok(None);
    for (i, f) in frames.iter().enumerate() {
        out = Ok(r.push(f, t0 + i as u64 * 10)?);
    }
    out
}

/// `frames` through the controller's reassembler ([`verified`]).
fn decode_all(frames: &[Frame]) -> Result<Option<Message>, WireError> {
    push_all(&mut verified::<4>(), frames, 0)
}

/// `frames` through a bus monitor's reassembler (unverified: the trailer is not checked).
fn decode_monitor(frames: &[Frame]) -> Result<Option<Message>, WireError> {
    push_all(&mut Reassembler::<4>::default(), frames, 0)
}

/// One frame through a bus monitor's reassembler (for tests about framing only).
fn one(frame: &Frame) -> Result<Option<Message>, WireError> {
    Reassembler::<4>::default().push(frame, 0)
}

/// One frame through the controller's reassembler ([`verified`]).
fn one_verified(frame: &Frame) -> Result<Option<Message>, WireError> {
    verified::<4>().push(frame, 0)
}

fn fd(id: u16, data: &[u8]) -> Frame {
    Frame::fd(u32::from(id), data).unwrap()
}

/// A frame as the encoder sends a single frame: classic up to 8 bytes, FD above.
fn frame_of(id: u16, data: &[u8]) -> Frame {
    if data.len() <= MAX_CLASSIC_LEN {
        Frame::classic(u32::from(id), data).unwrap()
    } else {
        fd(id, data)
    }
}

/// `body ‖ trailer`, the trailer `signer` computes for `id` over `body`: an authenticated
/// frame built by hand by the key holder, to reach the checks behind the MAC.
fn sealed(signer: &mut Signer, id: u16, body: &[u8]) -> Vec<u8> {
    let mut v = body.to_vec();
    v.extend_from_slice(&signer.sign(id, body).unwrap());
    v
}

/// The bytes a frame's MAC covers (all before the trailer) and its trailer.
fn split_trailer(data: &[u8]) -> (&[u8], [u8; TRAILER_LEN]) {
    let (body, t) = data.split_at(data.len() - TRAILER_LEN);
    (body, t.try_into().unwrap())
}

/// The stream of a fragmented message (every fragment's bytes after its header: postcard
/// bytes and zero padding, which the MAC covers) and its trailer.
fn stream_of(frames: &[Frame]) -> (Vec<u8>, [u8; TRAILER_LEN]) {
    let mut all = Vec::new();
    for f in frames {
        all.extend_from_slice(&f.data()[1..]);
    }
    let (stream, trailer) = split_trailer(&all);
    (stream.to_vec(), trailer)
}

/// `count` fragments with message counter `counter` carrying `stream` and `trailer`: 63
/// stream bytes in each but the last, the rest and the trailer in the last one.
fn fragments(id: u16, counter: u8, count: usize, stream: &[u8], trailer: &[u8]) -> Vec<Frame> {
    assert!(stream.len() >= FRAGMENT_PAYLOAD * (count - 1));
    (0..count)
        .map(|i| {
            let header = (counter << 4) | ((i as u8) << 2) | (count as u8 - 1);
            let mut data = vec![header];
            if i + 1 < count {
                data.extend_from_slice(&stream[i * FRAGMENT_PAYLOAD..(i + 1) * FRAGMENT_PAYLOAD]);
            } else {
                data.extend_from_slice(&stream[i * FRAGMENT_PAYLOAD..]);
                data.extend_from_slice(trailer);
            }
            fd(id, &data)
        })
        .collect()
}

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
        boot: BOOT,
        safe_reasons: 0x0021,
        heartbeat_lost: 0x05,
        epoch: 3,
        key_check: 0xBEEF,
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
        Message::LoopTiming(LoopTiming {
            tick: 1_000_000,
            unit: CostUnit::Instructions,
            budget: 25_000_000,
            last: 60_040,
            max: u32::MAX,
            max_tick: 999_937,
            window_max: 61_200,
            hist: [90, 5, 3, 1, 0, 0, 0, 1],
        }),
        // For the controller's freshness in these tests (boot BOOT, epoch 0).
        Message::FreshnessSync(FreshnessSync {
            boot: BOOT,
            epoch: 0,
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

/// The samples of the authenticated kinds, one per authenticated identifier.
fn auth_samples() -> Vec<Message> {
    samples()
        .into_iter()
        .filter(|m| codec::is_authenticated(m.kind()))
        .collect()
}

/// The authenticated samples sent in one frame (the fixed layout and the single frames).
fn auth_single_samples() -> Vec<Message> {
    auth_samples()
        .into_iter()
        .filter(|m| !matches!(framing(m.kind()), Framing::Fragmented(_)))
        .collect()
}

#[test]
fn every_message_round_trips_and_every_id_is_covered() {
    let msgs = samples();
    let mut seen: Vec<MessageKind> = msgs.iter().map(Message::kind).collect();
    seen.sort_by_key(|k| k.id());
    seen.dedup();
    assert_eq!(seen.len(), MessageKind::ALL.len(), "a kind has no sample");
    for m in &msgs {
        // Authenticated kinds signed by a sender and verified by the controller; the other
        // kinds take the same path (the signer and verifier are not asked).
        let frames = signed(m, 5);
        for f in &frames {
            assert_eq!(f.id(), u32::from(m.id()));
            assert!(!f.is_extended());
        }
        assert_eq!(decode_all(&frames), Ok(Some(m.clone())), "{m:?}");
        // A bus monitor decodes the same frames.
        assert_eq!(decode_monitor(&frames), Ok(Some(m.clone())), "{m:?}");
        // Without a signer: the same frames for an unauthenticated kind, none for the others.
        if codec::is_authenticated(m.kind()) {
            assert_eq!(encode_frames(m, 5), Err(WireError::Encode), "{m:?}");
        } else {
            assert_eq!(encode_frames(m, 5), Ok(frames), "{m:?}");
        }
    }
}

#[test]
fn the_authenticated_kinds_are_the_documented_ones() {
    let auth: Vec<u16> = MessageKind::ALL
        .iter()
        .filter(|k| codec::is_authenticated(**k))
        .map(|k| k.id())
        .collect();
    let mut want = AUTHENTICATED_IDS.to_vec();
    want.sort_unstable();
    assert_eq!(auth, want);
    assert_eq!(
        want,
        [
            ids::SYNC,
            ids::VISION_EXPERT,
            ids::VISION_FRAME_END,
            ids::VISION_REMOVE,
            ids::VISION_CLEAR,
            ids::TABLE_BEGIN,
            ids::TABLE_CHUNK,
            ids::TABLE_COMMIT,
            ids::FRESHNESS_SYNC,
        ]
    );
    // Everything the perception PC and the host send is authenticated, and SYNC; the
    // drives' joint states, every node's status and the controller's reports are not.
    for k in MessageKind::ALL {
        let sent_to_controller = k.sender() != NodeRole::Controller
            && !matches!(k, MessageKind::JointState(_) | MessageKind::Status(_));
        assert_eq!(
            codec::is_authenticated(k),
            sent_to_controller || k == MessageKind::Sync,
            "{k:?}"
        );
    }
    assert_eq!(auth_samples().len(), AUTHENTICATED_IDS.len());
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
    assert_eq!(one_verified(&f), Err(WireError::InvalidField));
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

/// The length of a single frame carrying `n` bytes: classic up to 8, else the next FD length.
fn single_len(n: usize) -> usize {
    if n <= MAX_CLASSIC_LEN {
        n
    } else {
        frame_len(n)
    }
}

#[test]
fn sizes_and_frames_per_message() {
    // Printed with `--nocapture`; docs/protocol.md lists the same numbers.
    let mut got = Vec::new();
    for m in samples() {
        let frames = signed(&m, 0);
        let lens: Vec<usize> = frames.iter().map(|f| f.data().len()).collect();
        let max = codec::max_postcard_len(m.kind());
        let fd = frames.iter().all(Frame::is_fd);
        assert!(fd || frames.iter().all(|f| !f.is_fd()));
        println!(
            "{:>5x} {:?}: framing {:?}, max postcard {max}, frames {} {lens:?} {}{}",
            m.id(),
            m.kind(),
            framing(m.kind()),
            frames.len(),
            if fd { "FD" } else { "classic" },
            if codec::is_authenticated(m.kind()) {
                ", authenticated"
            } else {
                ""
            },
        );
        got.push((m.id(), lens, fd));
    }
    // Every sample, pinned: the fixed layouts (SYNC with its 5-byte trailer), and the single
    // frames `[postcard][zero padding][trailer]` of the smallest valid length.
    let want: Vec<(u16, Vec<usize>, bool)> = vec![
        (ids::SYNC, vec![20], true),              // 15-byte layout + trailer
        (ids::TELEMETRY, vec![48], true),         // 48 postcard bytes, unauthenticated
        (ids::GUIDE_TELEMETRY, vec![32], true),   // 29 + 3 padding
        (ids::VISION_EXPERT, vec![64, 64], true), // 119 postcard + 2 padding + trailer
        (ids::VISION_FRAME_END, vec![12], true),  // 6 + 1 padding + trailer (was classic 6)
        (ids::VISION_REMOVE, vec![12], true),     // 6 + 1 + 5
        (ids::VISION_CLEAR, vec![12], true),      // 5 + 2 + 5
        (ids::TABLE_BEGIN, vec![16], true),       // 10 + 1 + 5
        (ids::TABLE_CHUNK, vec![64], true),       // 56 + 3 + 5
        (ids::TABLE_COMMIT, vec![6], false),      // 1 + 5, classic
        (ids::TABLE_ACK, vec![2], false),
        (ids::TABLE_NACK, vec![2], false),
        (ids::LOOP_TIMING, vec![32], true),
        (ids::FRESHNESS_SYNC, vec![7], false), // 2 + 5, classic
        (ids::joint_state(Arm::Remote), vec![64], true),
        (ids::torque(Arm::Remote), vec![20], true),
        (ids::joint_state(Arm::Input), vec![64], true),
        (ids::torque(Arm::Input), vec![20], true),
    ]
    .into_iter()
    .chain(NodeRole::ALL.map(|n| (ids::status(n), vec![48], true)))
    .collect();
    assert_eq!(got, want);
    // The worst case of every single-frame kind (its largest postcard encoding and the
    // trailer) still fits one frame; the lengths of the bus budget.
    let worst = |k: MessageKind| {
        let t = if codec::is_authenticated(k) {
            TRAILER_LEN
        } else {
            0
        };
        single_len(codec::max_postcard_len(k) + t)
    };
    let singles: Vec<(MessageKind, usize)> = MessageKind::ALL
        .into_iter()
        .filter(|k| framing(*k) == Framing::Single)
        .map(|k| (k, worst(k)))
        .collect();
    println!("worst-case single frames: {singles:?}");
    assert_eq!(
        singles,
        [
            (MessageKind::VisionFrameEnd, 16), // 11 + 5
            (MessageKind::VisionRemove, 20),   // 13 + 5
            (MessageKind::VisionClear, 16),    // 10 + 5
            (MessageKind::Telemetry, 64),      // 53
            (MessageKind::GuideTelemetry, 64), // 54
            (MessageKind::LoopTiming, 48),     // 39
            (MessageKind::TableBegin, 20),     // 15 + 5
            (MessageKind::TableChunk, 64),     // 59 + 5: TABLE_CHUNK_LEN 52 fills the frame
            (MessageKind::TableCommit, 8),     // 3 + 5, classic
            (MessageKind::FreshnessSync, 16),  // 10 + 5
            (MessageKind::TableAck, 5),
            (MessageKind::TableNack, 4),
        ]
    );
    assert_eq!(
        codec::max_postcard_len(MessageKind::TableChunk) + TRAILER_LEN,
        64,
        "a full chunk and its trailer fill one frame exactly"
    );
    assert_eq!(framing(MessageKind::VisionExpert), Framing::Fragmented(3));
    assert_eq!(framing(MessageKind::Sync), Framing::Fixed(layout::SYNC_LEN));
    assert_eq!(layout::SYNC_LEN + TRAILER_LEN, 20);
    assert_eq!(
        framing(MessageKind::Status(NodeRole::Host)),
        Framing::Fixed(48)
    );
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
    // 126 postcard bytes (3-byte id, 10-byte stamp) and the 5-byte trailer: 131 bytes over
    // 63-byte fragment payloads, the last fragment the header and the trailer alone.
    let e = expert3();
    assert_eq!(pc(&e).unwrap().len(), 126);
    let frames = signed(&Message::VisionExpert(e), 1);
    let lens: Vec<usize> = frames.iter().map(|f| f.data().len()).collect();
    assert_eq!(lens, [64, 64, 6]);
    assert_eq!(decode_all(&frames), Ok(Some(Message::VisionExpert(e))));
}

/// The bus budget counts two fragments per expert. With the 5-byte trailer in place of the
/// 4-byte CRC-32C, two fragments hold at most 121 postcard bytes (126 − 5): the id's and the
/// stamp's varints together at most 8 bytes (112 bytes of floats and the `seq` byte take
/// the rest), one byte less than before authentication.
#[test]
fn vision_expert_typical_case_is_two_frames() {
    let frames_for = |id: u16, stamp_us: u64| {
        let e = VisionExpert {
            stamp_us,
            ..expert(id, 0)
        };
        let frames = signed(&Message::VisionExpert(e), 0);
        assert_eq!(decode_all(&frames), Ok(Some(Message::VisionExpert(e))));
        (pc(&e).unwrap().len(), frames.len())
    };
    // The test samples: one hour of camera time.
    assert_eq!(frames_for(17, 3_600_000_000), (119, 2));
    assert_eq!(frames_for(400, 3_600_000_000), (120, 2));
    // At the boundary: 1-byte id (< 128) with a 7-byte stamp (< 2^49 µs, 17.8 years), or a
    // 2-byte id (< 16384) with a 6-byte stamp (< 2^42 µs, 50.9 days).
    assert_eq!(frames_for(127, (1 << 49) - 1), (121, 2));
    assert_eq!(frames_for(16_383, (1 << 42) - 1), (121, 2));
    // One byte more is a third fragment (with the CRC-32C these were still two).
    assert_eq!(frames_for(128, 1 << 42), (122, 3));
    assert_eq!(frames_for(16_383, (1 << 49) - 1), (122, 3));
    assert_eq!(frames_for(0, 1 << 49), (122, 3));
    assert_eq!(
        codec::fragments_for(MessageKind::VisionExpert, 121),
        2,
        "121 + 5 = 126 = 2 × 63"
    );
    assert_eq!(codec::fragments_for(MessageKind::VisionExpert, 122), 3);
}

#[test]
fn unknown_and_extended_ids_are_rejected() {
    assert_eq!(one(&fd(0x7FF, &[0; 8])), Err(WireError::UnknownId));
    assert_eq!(one(&fd(0x000, &[])), Err(WireError::UnknownId));
    let ext = Frame::new(u32::from(ids::SYNC), true, true, true, &[0; 20]).unwrap();
    assert_eq!(one(&ext), Err(WireError::UnknownId));
    assert_eq!(one_verified(&ext), Err(WireError::UnknownId));
}

#[test]
fn truncated_and_oversized_frames_are_bad_length() {
    // Framing only: a bus monitor, except where noted (the lengths are checked before the MAC).
    let js = encode_frames(&Message::JointState(joint_state(Arm::Remote)), 0).unwrap()[0];
    assert_eq!(
        one(&fd(js.id() as u16, &js.data()[..48])),
        Err(WireError::BadLength)
    );
    let sync = signed(
        &Message::Sync(Sync {
            tick: 1,
            time_us: 2,
        }),
        0,
    )[0];
    assert_eq!(sync.data().len(), 20);
    // The next FD length up, the pre-authentication 16-byte frame, a classic 8 bytes: all
    // rejected by length before the verifier is asked.
    let mut long = [0u8; 24];
    long[..20].copy_from_slice(sync.data());
    let mut r = verified::<1>();
    for data in [&long[..], &sync.data()[..16], &sync.data()[..8]] {
        assert_eq!(one(&fd(ids::SYNC, data)), Err(WireError::BadLength));
        assert_eq!(r.push(&fd(ids::SYNC, data), 0), Err(WireError::BadLength));
    }
    assert_eq!(
        r.verifier().counters().rejected(),
        0,
        "never reached the MAC"
    );
    assert_eq!(r.push(&sync, 0).map(|m| m.is_some()), Ok(true));
    // A postcard message cut short.
    let tel = encode_frames(&samples()[1], 0).unwrap()[0];
    assert_eq!(
        one(&fd(ids::TELEMETRY, &tel.data()[..24])),
        Err(WireError::BadLength)
    );
    // Zero padding beyond the smallest length (`[postcard][zeros][trailer]`, valid MAC, 12
    // bytes where 6 do): the controller rejects it after the MAC.
    let commit = pc(&TableCommit { version: 9 }).unwrap();
    let mut body = commit.clone();
    body.resize(12 - TRAILER_LEN, 0);
    let padded = fd(
        ids::TABLE_COMMIT,
        &sealed(&mut signer(), ids::TABLE_COMMIT, &body),
    );
    assert_eq!(one_verified(&padded), Err(WireError::BadLength));
    assert_eq!(one(&padded), Err(WireError::BadLength));
    // An authenticated single frame shorter than its trailer.
    assert_eq!(
        one_verified(&Frame::classic(u32::from(ids::TABLE_COMMIT), &commit).unwrap()),
        Err(WireError::BadLength)
    );
    // An empty fragment, and a non-last fragment shorter than 64 bytes.
    assert_eq!(one(&fd(ids::VISION_EXPERT, &[])), Err(WireError::BadLength));
    let e = signed(&Message::VisionExpert(expert(1, 0)), 0);
    assert_eq!(
        one(&fd(ids::VISION_EXPERT, &e[0].data()[..48])),
        Err(WireError::BadLength)
    );
    // A last fragment too short to hold the trailer (header + 4 bytes).
    let mut last = [0u8; 5];
    last[0] = e[1].data()[0];
    let mut r = verified::<1>();
    assert_eq!(r.push(&e[0], 0), Ok(None));
    assert_eq!(
        r.push(&fd(ids::VISION_EXPERT, &last), 0),
        Err(WireError::BadLength)
    );
}

#[test]
fn trailing_garbage_is_rejected() {
    // An unauthenticated single frame: postcard bytes and one more.
    let nack = pc(&TableNack {
        version: 9,
        reason: NackReason::Busy,
    })
    .unwrap();
    let mut data = nack.clone();
    data.push(0x55);
    let f = Frame::classic(u32::from(ids::TABLE_NACK), &data).unwrap();
    assert_eq!(one_verified(&f), Err(WireError::TrailingBytes));
    // An authenticated one: `[postcard][0x55][trailer]`, behind a valid MAC.
    let commit = pc(&TableCommit { version: 9 }).unwrap();
    let mut body = commit.clone();
    body.push(0x55);
    let f = frame_of(
        ids::TABLE_COMMIT,
        &sealed(&mut signer(), ids::TABLE_COMMIT, &body),
    );
    assert_eq!(one_verified(&f), Err(WireError::TrailingBytes));
}

/// The zero-padding and minimal-length rules of the single frames hold around the trailer:
/// `[postcard][zero padding][trailer]`, the smallest valid length for postcard + 5 bytes.
#[test]
fn padding_and_length_rules_hold_around_the_trailer() {
    let mut padded_kinds = 0;
    for m in auth_single_samples() {
        if framing(m.kind()) != Framing::Single {
            continue;
        }
        let id = m.id();
        let f = signed(&m, 0)[0];
        let (body, _) = split_trailer(f.data());
        let postcard = to_postcard(&m);
        let n = postcard.len();
        assert_eq!(f.data().len(), single_len(n + TRAILER_LEN), "{m:?}");
        assert_eq!(&body[..n], &postcard[..]);
        assert!(body[n..].iter().all(|&b| b == 0), "zero padding {m:?}");
        // Non-zero padding between the postcard bytes and the trailer: behind a valid MAC
        // `TrailingBytes` (without one the bit-flip tests show `Unauthentic`).
        for i in n..body.len() {
            let mut b = body.to_vec();
            b[i] = 1;
            let g = frame_of(id, &sealed(&mut signer(), id, &b));
            assert_eq!(one_verified(&g), Err(WireError::TrailingBytes), "{m:?} {i}");
            padded_kinds += usize::from(i == n);
        }
        // Longer than needed, at every longer valid length (zero padding, valid MAC).
        for &len in FD_LENGTHS.iter().filter(|&&l| l > f.data().len()) {
            let mut b = postcard.clone();
            b.resize(len - TRAILER_LEN, 0);
            let g = frame_of(id, &sealed(&mut signer(), id, &b));
            assert_eq!(one_verified(&g), Err(WireError::BadLength), "{m:?} {len}");
            assert_eq!(one(&g), Err(WireError::BadLength), "{m:?} {len}");
        }
        // The frame as it was before authentication (no trailer): not accepted.
        let mut old = postcard.clone();
        old.resize(single_len(n), 0);
        let want = if old.len() < TRAILER_LEN {
            WireError::BadLength
        } else {
            WireError::Unauthentic
        };
        assert_eq!(one_verified(&frame_of(id, &old)), Err(want), "{m:?}");
    }
    // VisionFrameEnd, VisionRemove, VisionClear, TableBegin, TableChunk have padding;
    // TableCommit and FreshnessSync fill their classic frame.
    assert_eq!(padded_kinds, 5);

    // A fragmented message: the last fragment longer than needed, non-zero padding in the
    // stream, and more fragments than the bytes need, each behind a valid MAC.
    let e = Message::VisionExpert(expert3());
    let (stream, _) = stream_of(&signed(&e, 0));
    assert_eq!(stream.len(), 126);
    let resigned = |stream: &[u8], count: usize| {
        let t = signer().sign(ids::VISION_EXPERT, stream).unwrap();
        decode_all(&fragments(ids::VISION_EXPERT, 0, count, stream, &t))
    };
    assert_eq!(resigned(&stream, 3), Ok(Some(e.clone())), "the helper");
    let mut longer = stream.clone();
    longer.extend_from_slice(&[0, 0]); // last fragment 8 bytes where 6 do
    assert_eq!(resigned(&longer, 3), Err(WireError::BadLength));
    let small = Message::VisionExpert(expert(1, 0));
    let (stream, _) = stream_of(&signed(&small, 0));
    assert_eq!(stream.len(), 121, "119 postcard bytes, 2 of padding");
    let mut dirty = stream.clone();
    dirty[120] = 0x80;
    assert_eq!(resigned(&dirty, 2), Err(WireError::TrailingBytes));
    let mut three = stream.clone();
    three.resize(126, 0); // 3 fragments where 2 do
    assert_eq!(resigned(&three, 3), Err(WireError::BadLength));
    assert_eq!(resigned(&stream, 2), Ok(Some(small)));
}

/// The postcard bytes of a single-frame message.
fn to_postcard(m: &Message) -> Vec<u8> {
    match m {
        Message::VisionFrameEnd(x) => pc(x),
        Message::VisionRemove(x) => pc(x),
        Message::VisionClear(x) => pc(x),
        Message::TableBegin(x) => pc(x),
        Message::TableChunk(x) => pc(x),
        Message::TableCommit(x) => pc(x),
        Message::FreshnessSync(x) => pc(x),
        Message::Telemetry(x) => pc(x),
        Message::GuideTelemetry(x) => pc(x),
        Message::LoopTiming(x) => pc(x),
        Message::TableAck(x) => pc(x),
        Message::TableNack(x) => pc(x),
        Message::VisionExpert(x) => pc(x),
        other => panic!("not postcard: {other:?}"),
    }
    .unwrap()
}

#[test]
fn a_flip_anywhere_in_a_fragmented_message_is_unauthentic() {
    let frames = signed(&Message::VisionExpert(expert3()), 0);
    assert_eq!(frames.len(), 3);
    for (fi, bi) in [(0, 10), (1, 1), (1, 63), (2, 1)] {
        let mut fs = frames.clone();
        fs[fi].data_mut()[bi] ^= 0x40;
        assert_eq!(
            decode_all(&fs),
            Err(WireError::Unauthentic),
            "frame {fi} byte {bi}"
        );
    }
    // The MAC field (where the CRC-32C was) and the freshness byte.
    for from_end in [1, TRAILER_LEN] {
        let mut fs = frames.clone();
        let n = fs[2].data().len();
        fs[2].data_mut()[n - from_end] ^= 1;
        assert_eq!(decode_all(&fs), Err(WireError::Unauthentic));
    }
    // Every single-bit flip of every fragment of a 2- and a 3-fragment expert: after the
    // header byte `Unauthentic` (the MAC covers the whole stream and is the trailer), counted
    // as a MAC failure of VISION_EXPERT; in a header byte (not covered) a fragment error or
    // a MAC failure, never a message.
    let slot = secoc::slot(ids::VISION_EXPERT).unwrap();
    for e in [expert(17, 3), expert3()] {
        let frames = signed(&Message::VisionExpert(e), 0);
        for fi in 0..frames.len() {
            for bit in 0..frames[fi].data().len() * 8 {
                let mut fs = frames.clone();
                fs[fi].data_mut()[bit / 8] ^= 1 << (bit % 8);
                let mut r = verified::<4>();
                let got = push_all(&mut r, &fs, 0);
                let v = *r.verifier().counters();
                if bit >= 8 {
                    assert_eq!(got, Err(WireError::Unauthentic), "{fi} {bit}");
                    assert_eq!((v.mac_failed, v.rejected_by_id[slot]), (1, 1));
                    assert_eq!(r.counters().unauthentic, 1);
                } else {
                    assert!(got.is_err(), "header flip {fi} {bit}: {got:?}");
                }
                assert_eq!(v.accepted, 0);
            }
        }
    }
}

/// One sample of each fixed-layout kind and identifier (both arms, every node).
fn fixed_samples() -> Vec<Message> {
    samples()
        .into_iter()
        .filter(|m| matches!(framing(m.kind()), Framing::Fixed(_)))
        .collect()
}

/// What the controller's reassembler rejects a fixed-layout frame with the given bits
/// flipped (bit `i` = bit `i % 8` of byte `i / 8`) as: `Unauthentic` for SYNC (its MAC
/// covers every byte before the trailer, the trailer is the MAC), otherwise `BadCrc`,
/// unless every flip is in the zero padding after the CRC (Status has 11 bytes of it),
/// which is `TrailingBytes`.
fn expected_rejection(kind: MessageKind, bits: &[usize]) -> WireError {
    if codec::is_authenticated(kind) {
        return WireError::Unauthentic;
    }
    let end = layout::crc_at(kind).unwrap() + layout::E2E_CRC_LEN;
    if bits.iter().all(|&b| b / 8 >= end) {
        WireError::TrailingBytes
    } else {
        WireError::BadCrc
    }
}

/// The same for a bus monitor, which does not check the trailer: the CRC-16 and the zero
/// padding still catch flips in SYNC's first 15 bytes; `None` (accepted) when every flip is
/// in its trailer.
fn monitor_rejection(kind: MessageKind, bits: &[usize]) -> Option<WireError> {
    let end = layout::crc_at(kind).unwrap() + layout::E2E_CRC_LEN;
    let layout_len = layout::fixed_len(kind).unwrap();
    if bits.iter().any(|&b| b / 8 < end) {
        Some(WireError::BadCrc)
    } else if bits.iter().any(|&b| b / 8 < layout_len) {
        Some(WireError::TrailingBytes)
    } else {
        None
    }
}

#[test]
fn a_single_bit_flip_anywhere_in_a_fixed_frame_is_detected() {
    let mut checked = 0;
    let mut monitor_accepted = 0;
    for m in fixed_samples() {
        let f = signed(&m, 0)[0];
        let bits = f.data().len() * 8;
        let mut r = verified::<1>();
        let mut mon = Reassembler::<1>::default();
        for bit in 0..bits {
            let mut g = f;
            g.data_mut()[bit / 8] ^= 1 << (bit % 8);
            let want = expected_rejection(m.kind(), &[bit]);
            assert_eq!(r.push(&g, 0), Err(want), "{:?} bit {bit}", m.kind());
            match monitor_rejection(m.kind(), &[bit]) {
                Some(e) => assert_eq!(mon.push(&g, 0), Err(e), "{:?} bit {bit}", m.kind()),
                None => {
                    assert_eq!(mon.push(&g, 0), Ok(Some(m.clone())));
                    monitor_accepted += 1;
                }
            }
            checked += 1;
        }
        let c = *r.counters();
        assert_eq!(c.frames_ok, 0);
        assert_eq!(c.errors() as usize, bits, "every flip counted");
        if codec::is_authenticated(m.kind()) {
            // SYNC: all 20 bytes caught by the MAC, counted by reason and by identifier.
            assert_eq!(c.unauthentic as usize, bits);
            let v = r.verifier().counters();
            assert_eq!(v.mac_failed as usize, bits);
            assert_eq!(
                v.rejected_by_id[secoc::slot(m.id()).unwrap()] as usize,
                bits
            );
            // Rejections do not advance the freshness: the frame itself still verifies.
            assert_eq!(r.push(&f, 0), Ok(Some(m.clone())));
        } else {
            // Status: 37 B of fields and CRC caught by the CRC, 11 B of padding by the
            // zero-padding rule; the other layouts are fields and CRC.
            let padding = f.data().len() - layout::crc_at(m.kind()).unwrap() - 2;
            assert_eq!(c.trailing_bytes as usize, padding * 8);
            assert_eq!(c.bad_crc as usize, (f.data().len() - padding) * 8);
        }
    }
    // 2 joint states, 2 torque commands, 5 statuses, 1 sync.
    assert_eq!(checked, 8 * (2 * 64 + 2 * 20 + 5 * 48 + 20));
    // A monitor does not check SYNC's trailer: flips in it alone go unnoticed there.
    assert_eq!(monitor_accepted, 8 * TRAILER_LEN);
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
    // SYNC (20 bytes with its trailer) under a torque command's identifier (a 20-byte
    // unauthenticated layout), and back.
    let sync = signed(&samples()[0], 0)[0];
    assert_eq!(
        one_verified(&fd(ids::torque(Arm::Remote), sync.data())),
        Err(WireError::BadCrc)
    );
    let tq = encode_frames(&Message::TorqueCommand(torque(Arm::Remote)), 0).unwrap()[0];
    assert_eq!(
        one_verified(&fd(ids::SYNC, tq.data())),
        Err(WireError::Unauthentic)
    );
}

#[test]
fn every_fault_injector_corruption_of_a_fixed_frame_or_fragment_is_counted() {
    use shared::bus::CanBus;
    use shared::bus::fault::{FaultConfig, FaultInjector, Probability};
    use shared::bus::loopback::Hub;
    // The lockstep test's protected traffic (SYNC, both joint states, torque commands,
    // statuses, vision expert fragments), every frame corrupted with 1..=3 flipped bits, into
    // the controller's reassembler.
    let hub: Hub<2, 64> = Hub::new();
    let mut tx = hub.attach().unwrap();
    let mut cfg = FaultConfig::none(11);
    cfg.rx.corrupt = Probability::ALWAYS;
    cfg.rx.max_flipped_bits = 3;
    let mut rx = FaultInjector::<_>::new(hub.attach().unwrap(), cfg).unwrap();
    let mut r = verified::<4>();
    let mut enc = Encoder::with_signer(signer());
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
    // Each corrupted unauthenticated fixed frame is one error (BadCrc, or TrailingBytes for
    // flips in a status's padding only); each SYNC one Unauthentic. The MAC is per message:
    // a vision expert with both fragments corrupted is one rejected message, counted at
    // least once (Unauthentic, or a fragment error when a header bit flipped).
    assert!(u64::from(c.errors()) >= fixed + experts, "{c:?}");
    let v = r.verifier().counters();
    assert_eq!(v.accepted, 0);
    assert_eq!(
        v.mac_failed, c.unauthentic,
        "every Unauthentic is a MAC failure"
    );
    assert!(
        u64::from(v.rejected_by_id[secoc::slot(ids::SYNC).unwrap()]) == 2 * 400,
        "two SYNCs per round: {v:?}"
    );
    println!("{sent} corrupted frames ({fixed} fixed, {experts} experts × 2 fragments): {c:?}");
}

/// The authenticated single frames are end-to-end protected by their MAC: it covers the
/// identifier and every byte before the trailer, so every single-bit flip anywhere in the
/// frame (postcard bytes, zero padding, freshness byte, MAC) is `Unauthentic` at the
/// controller, counted by reason and identifier; the frame itself still verifies afterwards.
#[test]
fn authenticated_single_frames_are_end_to_end_protected() {
    let singles: Vec<Message> = auth_single_samples()
        .into_iter()
        .filter(|m| framing(m.kind()) == Framing::Single)
        .collect();
    let kinds: Vec<MessageKind> = singles.iter().map(Message::kind).collect();
    assert_eq!(
        kinds,
        [
            MessageKind::VisionFrameEnd,
            MessageKind::VisionRemove,
            MessageKind::VisionClear,
            MessageKind::TableBegin,
            MessageKind::TableChunk,
            MessageKind::TableCommit,
            MessageKind::FreshnessSync,
        ]
    );
    for m in singles {
        let f = signed(&m, 0)[0];
        let bits = f.data().len() * 8;
        let mut r = verified::<1>();
        for bit in 0..bits {
            let mut g = f;
            g.data_mut()[bit / 8] ^= 1 << (bit % 8);
            assert_eq!(r.push(&g, 0), Err(WireError::Unauthentic), "{m:?} {bit}");
        }
        let v = *r.verifier().counters();
        assert_eq!(r.counters().unauthentic as usize, bits);
        assert_eq!(
            (v.mac_failed as usize, v.exhausted, v.unkeyed),
            (bits, 0, 0)
        );
        assert_eq!(
            v.rejected_by_id[secoc::slot(m.id()).unwrap()] as usize,
            bits
        );
        assert_eq!(r.push(&f, 0), Ok(Some(m.clone())));
    }
}

/// A known limit, pinned so that it is not forgotten: the unauthenticated postcard single
/// frames (controller → host: Telemetry, GuideTelemetry, TableAck, TableNack) carry no
/// end-to-end check, so a bit flip that keeps the postcard encoding valid decodes as another
/// valid message. On CAN the controller's CRC catches it on the wire; on other transports
/// only the application's own consistency checks do. A bus monitor, which does not verify,
/// has the same limit for the authenticated single frames.
#[test]
fn unauthenticated_single_frames_are_not_end_to_end_protected() {
    let plain: Vec<Message> = samples()
        .into_iter()
        .filter(|m| framing(m.kind()) == Framing::Single && !codec::is_authenticated(m.kind()))
        .collect();
    let kinds: Vec<MessageKind> = plain.iter().map(Message::kind).collect();
    assert_eq!(
        kinds,
        [
            MessageKind::Telemetry,
            MessageKind::GuideTelemetry,
            MessageKind::TableAck,
            MessageKind::TableNack,
            MessageKind::LoopTiming,
        ]
    );
    for m in &plain {
        let f = encode_frames(m, 0).unwrap()[0];
        let mut other_messages = 0;
        for bit in 0..f.data().len() * 8 {
            let mut g = f;
            g.data_mut()[bit / 8] ^= 1 << (bit % 8);
            if let Ok(Some(got)) = one_verified(&g) {
                assert_ne!(&got, m);
                other_messages += 1;
            }
        }
        assert!(other_messages > 0, "{m:?}");
    }
    // The acknowledgement of version 9 becomes one of version 8.
    let ack = Message::TableAck(TableAck {
        kind: TableKind::Config,
        version: 9,
    });
    let mut f = encode_frames(&ack, 0).unwrap()[0];
    f.data_mut()[1] ^= 1;
    assert_eq!(
        one_verified(&f),
        Ok(Some(Message::TableAck(TableAck {
            kind: TableKind::Config,
            version: 8,
        })))
    );
    // What the monitor sees of an authenticated frame end with a flipped bit: count 4 → 5,
    // as before authentication. The controller rejects it.
    let end = Message::VisionFrameEnd(VisionFrameEnd {
        count: 4,
        stamp_us: 33_000,
    });
    let mut f = signed(&end, 0)[0];
    f.data_mut()[0] ^= 1;
    assert_eq!(
        one(&f),
        Ok(Some(Message::VisionFrameEnd(VisionFrameEnd {
            count: 5,
            stamp_us: 33_000,
        })))
    );
    assert_eq!(one_verified(&f), Err(WireError::Unauthentic));
}

/// The MAC is the documented one: AES-128-CMAC over the identifier (2 bytes LE), every byte
/// before the trailer (for a fragmented message the whole stream after the headers) and the
/// 12-byte freshness value boot ‖ epoch ‖ counter (u32 LE each), truncated to its 4 leftmost
/// bytes; the trailer's first byte is the counter's low byte. Computed here with the `cmac`
/// crate directly.
#[test]
fn the_mac_covers_the_identifier_the_bytes_and_the_full_freshness() {
    use aes::Aes128;
    use cmac::{Cmac, KeyInit, Mac};
    let mac = |id: u16, bytes: &[u8], f: Freshness, counter: u32| -> [u8; 4] {
        let mut m = <Cmac<Aes128> as KeyInit>::new(&KEY.into());
        m.update(&id.to_le_bytes());
        m.update(bytes);
        m.update(&f.boot.to_le_bytes());
        m.update(&f.epoch.to_le_bytes());
        m.update(&counter.to_le_bytes());
        m.finalize().into_bytes()[..4].try_into().unwrap()
    };
    let fresh = Freshness {
        boot: 0x0A0B_0C0D,
        epoch: 3,
    };
    let mut s = Signer::new(&key());
    s.observe(fresh);
    // Frames first, so the counter has high bits (only its low 8 bits are sent).
    for _ in 0..300 {
        s.sign(ids::VISION_EXPERT, b"").unwrap();
    }
    let frames = encode_frames_signed(&Message::VisionExpert(expert3()), 0, &mut s).unwrap();
    assert_eq!(s.counter(ids::VISION_EXPERT), Some(301));
    let (stream, trailer) = stream_of(&frames);
    assert_eq!(trailer[0], 301u32 as u8);
    assert_eq!(trailer[1..], mac(ids::VISION_EXPERT, &stream, fresh, 301));
    // Not the MAC under another identifier, counter, boot or epoch.
    assert_ne!(
        trailer[1..],
        mac(ids::VISION_EXPERT + 1, &stream, fresh, 301)
    );
    assert_ne!(
        trailer[1..],
        mac(ids::VISION_EXPERT, &stream, fresh, 301 & 0xFF)
    );
    let other_boot = Freshness { boot: 1, ..fresh };
    assert_ne!(
        trailer[1..],
        mac(ids::VISION_EXPERT, &stream, other_boot, 301)
    );
    let other_epoch = Freshness { epoch: 4, ..fresh };
    assert_ne!(
        trailer[1..],
        mac(ids::VISION_EXPERT, &stream, other_epoch, 301)
    );
    // The same definition for every one-frame kind (SYNC: over its 15-byte layout).
    let fresh0 = verifier().freshness();
    for m in auth_single_samples() {
        let f = signed(&m, 0)[0];
        let (body, t) = split_trailer(f.data());
        let counter = if m.kind() == MessageKind::FreshnessSync {
            0
        } else {
            1
        };
        assert_eq!(t[0], counter as u8, "{m:?}");
        assert_eq!(t[1..], mac(m.id(), body, fresh0, counter), "{m:?}");
    }
}

#[test]
fn fragments_out_of_order_missing_and_duplicated() {
    // The controller's reassembler: the fragment checks come before the MAC, so none of
    // these frames reaches the verifier but the one completing the message.
    let fs = signed(&Message::VisionExpert(expert3()), 2);
    assert_eq!(fs.len(), 3);
    let want = Message::VisionExpert(expert3());
    // Gap: 0, 2.
    assert_eq!(decode_all(&[fs[0], fs[2]]), Err(WireError::MissingFragment));
    // Continuation without a start.
    assert_eq!(decode_all(&[fs[1]]), Err(WireError::MissingFragment));
    // Back to an earlier fragment: 0, 1, 0.
    let mut r = verified::<4>();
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
    let mut r = verified::<4>();
    let seq = [0, 0, 1, 1, 2, 2];
    let got: Vec<_> = seq.iter().map(|&i| r.push(&fs[i], 0)).collect();
    assert_eq!(got[1], Err(WireError::Duplicate));
    assert_eq!(got[3], Err(WireError::Duplicate));
    assert_eq!(got[4], Ok(Some(want)));
    assert_eq!(got[5], Err(WireError::Duplicate), "repeat after completion");
    let c = r.counters();
    assert_eq!((c.duplicate, c.messages_ok, c.frames_ok), (3, 1, 3));
    // A repeated last fragment is a duplicate, not a replay: the verifier saw one frame.
    let v = r.verifier().counters();
    assert_eq!((v.accepted, v.rejected()), (1, 0));
}

#[test]
fn fragment_count_mismatch_is_out_of_order() {
    // Framing only: a bus monitor.
    let fs = signed(&Message::VisionExpert(expert3()), 2);
    let mut r = Reassembler::<4>::default();
    assert_eq!(r.push(&fs[0], 0), Ok(None));
    let mut f1 = fs[1];
    f1.data_mut()[0] = (f1.data()[0] & !3) | 1; // count 2 instead of 3
    assert_eq!(r.push(&f1, 0), Err(WireError::OutOfOrder));
}

#[test]
fn too_many_fragments_is_rejected() {
    // Framing only: a bus monitor. VisionExpert needs at most 3 fragments: a header
    // announcing 4 is malformed.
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
    // A message using more fragments than its bytes need is not minimal (see
    // `padding_and_length_rules_hold_around_the_trailer`); the encoder uses 2 here.
    let fs = signed(&Message::VisionExpert(expert(1, 0)), 0);
    assert_eq!(fs.len(), 2);
}

#[test]
fn interleaved_messages_on_one_id_and_buffer_full() {
    // Framing only (slots): a bus monitor; what the verifier adds is in
    // `fragmented_messages_on_one_id_must_complete_in_signing_order`.
    let a = signed(&Message::VisionExpert(expert(1, 0)), 1);
    let b = signed(&Message::VisionExpert(expert(2, 1)), 2);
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

/// The reassembler keeps several messages of one identifier in flight, but SecOC's freshness
/// is per identifier and only moves forward: a message that completes after one signed
/// later than it is behind the accepted counter, exactly like a replay. Pinned: one
/// sender's fragmented messages must complete in the order they were signed (CAN keeps the
/// order of one sender's frames on one identifier when it queues them in order).
#[test]
fn fragmented_messages_on_one_id_must_complete_in_signing_order() {
    let mut enc = Encoder::with_signer(signer());
    let (ea, eb) = (
        Message::VisionExpert(expert(1, 0)),
        Message::VisionExpert(expert(2, 1)),
    );
    let (mut a, mut b) = (Vec::new(), Vec::new());
    enc.encode(&ea, &mut |f| a.push(f)).unwrap();
    enc.encode(&eb, &mut |f| b.push(f)).unwrap();
    // Interleaved, completing in signing order: both verify.
    let mut r = verified::<2>();
    assert_eq!(r.push(&a[0], 0), Ok(None));
    assert_eq!(r.push(&b[0], 0), Ok(None));
    assert_eq!(r.push(&a[1], 0), Ok(Some(ea.clone())));
    assert_eq!(r.push(&b[1], 0), Ok(Some(eb.clone())));
    // The later one completing first: the earlier one is then rejected.
    let mut r = verified::<2>();
    assert_eq!(r.push(&a[0], 0), Ok(None));
    assert_eq!(r.push(&b[0], 0), Ok(None));
    assert_eq!(r.push(&b[1], 0), Ok(Some(eb.clone())));
    assert_eq!(r.push(&a[1], 0), Err(WireError::Unauthentic));
    assert_eq!(r.verifier().counters().mac_failed, 1);
    // A monitor takes both in either order.
    let mut m = Reassembler::<2>::default();
    for f in [a[0], b[0], b[1]] {
        m.push(&f, 0).unwrap();
    }
    assert_eq!(m.push(&a[1], 0), Ok(Some(ea)));
}

#[test]
fn incomplete_messages_time_out() {
    // Framing only: a bus monitor.
    let a = signed(&Message::VisionExpert(expert(1, 0)), 1);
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
    // Guide index 9 of 8, behind a valid MAC.
    let b = TableBegin {
        kind: TableKind::Guide(9),
        version: 1,
        total_len: 10,
        crc32: 0,
    };
    let mut bytes = pc(&b).unwrap();
    bytes.resize(single_len(bytes.len() + TRAILER_LEN) - TRAILER_LEN, 0);
    let f = frame_of(
        ids::TABLE_BEGIN,
        &sealed(&mut signer(), ids::TABLE_BEGIN, &bytes),
    );
    assert_eq!(one_verified(&f), Err(WireError::InvalidField));
    assert_eq!(one(&f), Err(WireError::InvalidField));
    assert_eq!(
        encode_frames_signed(&Message::TableBegin(b), 0, &mut signer()).unwrap_err(),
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
    // In a postcard message: the encoder refuses it, and the decoder rejects it behind a
    // valid MAC.
    let mut e = expert(3, 0);
    e.cov_upper[20] = f32::NAN;
    let bytes = pc(&e).unwrap();
    assert!(bytes.len() > 64);
    assert_eq!(
        encode_frames_signed(&Message::VisionExpert(e), 0, &mut signer()).unwrap_err(),
        WireError::NonFinite
    );
    let (mut stream, _) = stream_of(&signed(&Message::VisionExpert(expert(3, 0)), 0));
    stream[..bytes.len()].copy_from_slice(&bytes);
    let t = signer().sign(ids::VISION_EXPERT, &stream).unwrap();
    let frames = fragments(ids::VISION_EXPERT, 0, 2, &stream, &t);
    assert_eq!(decode_all(&frames), Err(WireError::NonFinite));
}

#[test]
fn postcard_garbage_is_a_decode_error() {
    // TableNack with reason tag 99.
    let f = Frame::classic(u32::from(ids::TABLE_NACK), &[9, 99]).unwrap();
    assert_eq!(one(&f), Err(WireError::Decode));
    // TableBegin with table kind tag 9, behind a valid MAC.
    let body = [9, 0, 1, 10, 0, 0, 0];
    let f = frame_of(
        ids::TABLE_BEGIN,
        &sealed(&mut signer(), ids::TABLE_BEGIN, &body),
    );
    assert_eq!(one_verified(&f), Err(WireError::Decode));
}

#[test]
fn counters_track_every_outcome() {
    let mut r = verified::<4>();
    let s = signed(
        &Message::Sync(Sync {
            tick: 1,
            time_us: 1,
        }),
        0,
    );
    assert!(r.push(&s[0], 0).unwrap().is_some());
    assert!(r.push(&fd(0x7FE, &[]), 0).is_err());
    assert!(r.push(&fd(ids::SYNC, &[0; 8]), 0).is_err());
    // The same SYNC again: a replay.
    assert_eq!(r.push(&s[0], 0), Err(WireError::Unauthentic));
    let c = r.counters();
    assert_eq!(
        (
            c.frames_ok,
            c.messages_ok,
            c.unknown_id,
            c.bad_length,
            c.unauthentic
        ),
        (1, 1, 1, 1, 1)
    );
    assert_eq!(c.errors(), 3);
    assert_eq!(r.verifier().counters().accepted, 1);
}

#[test]
fn encoder_advances_the_counter_of_fragmented_messages() {
    let mut enc = Encoder::with_signer(signer());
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
    // And the freshness counter per signed message: the freshness byte of the last fragments.
    let fv: Vec<u8> = frames
        .iter()
        .skip(1)
        .step_by(2)
        .map(|f| f.data()[f.data().len() - TRAILER_LEN])
        .collect();
    assert_eq!(fv, (1..=20).collect::<Vec<u8>>());
    assert_eq!(enc.signer().counter(ids::VISION_EXPERT), Some(20));
    let mut r = verified::<4>();
    let n = frames
        .iter()
        .filter(|f| matches!(r.push(f, 0), Ok(Some(_))))
        .count();
    assert_eq!(n, 20);
}

// ---- authentication (shared::wire::secoc through the codec) ----

#[test]
fn every_authenticated_kind_round_trips_signed_and_verified() {
    // One sender and the controller over 300 rounds (past the 8-bit freshness byte's wrap),
    // every authenticated kind each round; the FreshnessSync last, which starts a new epoch
    // that the sender then follows (as it would from the controller's next Status).
    let mut enc = Encoder::with_signer(signer());
    let mut r = verified::<4>();
    let mut t = 0;
    let mut messages = 0;
    for round in 0..300u32 {
        for mut m in auth_samples() {
            if let Message::FreshnessSync(req) = &mut m {
                if round % 50 != 49 {
                    continue;
                }
                let f = r.verifier().freshness();
                (req.boot, req.epoch) = (f.boot, f.epoch);
            }
            let mut frames = Vec::new();
            enc.encode(&m, &mut |f| frames.push(f)).unwrap();
            let last = frames.last().unwrap().data();
            let counter = enc.signer().counter(m.id()).unwrap();
            assert_eq!(last[last.len() - TRAILER_LEN], counter as u8, "{m:?}");
            assert_eq!(push_all(&mut r, &frames, t), Ok(Some(m.clone())), "{m:?}");
            t += 1_000;
            messages += 1;
            if let Message::FreshnessSync(req) = m {
                let now = r.verifier().freshness();
                assert_eq!((now.boot, now.epoch), (req.boot, req.epoch + 1));
                assert!(enc.signer_mut().observe(now));
            }
        }
    }
    let v = *r.verifier().counters();
    assert_eq!((v.accepted, v.rejected(), v.resyncs), (messages, 0, 6));
    assert_eq!(r.verifier().freshness().epoch, 6);
    assert_eq!(r.counters().messages_ok, messages);
    assert_eq!(r.counters().errors(), 0);
}

#[test]
fn forged_stale_and_replayed_frames_are_unauthentic_and_counted() {
    for m in auth_samples() {
        if m.kind() == MessageKind::FreshnessSync {
            continue; // a_freshness_sync_starts_a_new_epoch_once
        }
        let id = m.id();
        let mut r = verified::<4>();
        let mut t = 0;
        let mut send = |r: &mut Reassembler<4, Verifier>, frames: &[Frame]| {
            t += 3 * DEFAULT_TIMEOUT_US; // past the memory of completed messages
            push_all(r, frames, t)
        };
        let here = r.verifier().freshness();
        // Another key, the all-zero public key among them.
        for k in [Key::new([0x55; 16]).unwrap(), Key::INSECURE_PUBLIC] {
            let mut forger = Signer::new(&k);
            forger.observe(here);
            let frames = encode_frames_signed(&m, 1, &mut forger).unwrap();
            assert_eq!(send(&mut r, &frames), Err(WireError::Unauthentic), "{m:?}");
        }
        // Another boot (captured before the controller restarted) and another epoch
        // (captured before a resynchronisation), with the right key.
        for f in [
            Freshness {
                boot: BOOT - 1,
                ..here
            },
            Freshness {
                boot: BOOT + 1,
                ..here
            },
            Freshness {
                epoch: here.epoch + 1,
                ..here
            },
        ] {
            let mut stale = Signer::new(&key());
            stale.observe(f);
            let frames = encode_frames_signed(&m, 2, &mut stale).unwrap();
            assert_eq!(send(&mut r, &frames), Err(WireError::Unauthentic), "{m:?}");
        }
        // The genuine sender: verifies once; the same frames again are a replay.
        let mut s = signer();
        let first = encode_frames_signed(&m, 3, &mut s).unwrap();
        assert_eq!(send(&mut r, &first), Ok(Some(m.clone())));
        assert_eq!(send(&mut r, &first), Err(WireError::Unauthentic), "{m:?}");
        // An older frame after newer ones (one lost in between is fine).
        let second = encode_frames_signed(&m, 4, &mut s).unwrap();
        let third = encode_frames_signed(&m, 5, &mut s).unwrap();
        assert_eq!(send(&mut r, &third), Ok(Some(m.clone())));
        assert_eq!(send(&mut r, &second), Err(WireError::Unauthentic), "{m:?}");
        assert_eq!(send(&mut r, &first), Err(WireError::Unauthentic), "{m:?}");
        // Counted: 2 forged, 3 stale, 3 replayed; by reason and by identifier.
        let v = *r.verifier().counters();
        let slot = secoc::slot(id).unwrap();
        assert_eq!(
            (v.accepted, v.mac_failed, v.unkeyed, v.exhausted),
            (2, 8, 0, 0)
        );
        for (i, &n) in v.rejected_by_id.iter().enumerate() {
            assert_eq!(n, if i == slot { 8 } else { 0 }, "{m:?} slot {i}");
        }
        assert_eq!(r.counters().unauthentic, 8);
        assert_eq!(r.counters().messages_ok, 2);
    }
}

#[test]
fn an_authenticated_frame_under_another_identifier_is_unauthentic() {
    // The MAC covers the identifier: the bytes and trailer of every authenticated message
    // fail under every other authenticated identifier, whatever the framing.
    for m in auth_samples() {
        let frames = signed(&m, 0);
        let (body, trailer) = match framing(m.kind()) {
            Framing::Fragmented(_) => stream_of(&frames),
            _ => {
                let (b, t) = split_trailer(frames[0].data());
                (b.to_vec(), t)
            }
        };
        for other in AUTHENTICATED_IDS {
            let mut v = verifier();
            let got = v.verify(other, &body, &trailer);
            if other == m.id() {
                assert_eq!(got, Ok(()));
            } else {
                assert_eq!(got, Err(WireError::Unauthentic), "{m:?} as {other:#x}");
                assert_eq!(v.counters().rejected_by_id[secoc::slot(other).unwrap()], 1);
            }
        }
    }
    // Through the codec: a single frame under another single-frame identifier is rejected
    // by the MAC before its bytes are parsed; so is the last fragment of an expert.
    let singles: Vec<Frame> = auth_single_samples()
        .iter()
        .filter(|m| framing(m.kind()) == Framing::Single)
        .map(|m| signed(m, 0)[0])
        .collect();
    let expert_last = *signed(&Message::VisionExpert(expert3()), 0).last().unwrap();
    for f in singles.iter().chain([&expert_last]) {
        for g in &singles {
            if g.id() != f.id() {
                let moved = Frame::new(g.id(), false, f.is_fd(), f.is_fd(), f.data()).unwrap();
                let mut r = verified::<1>();
                assert_eq!(r.push(&moved, 0), Err(WireError::Unauthentic));
                assert_eq!(r.verifier().counters().mac_failed, 1);
            }
        }
    }
}

#[test]
fn a_monitor_decodes_signed_traffic_without_the_key() {
    // A bus monitor (`Reassembler::default()`, `decode_single`) strips the trailer unchecked:
    // it decodes every authenticated kind whatever key, boot and epoch it was signed for.
    let mut stranger = Signer::new(&Key::new([0x99; 16]).unwrap());
    stranger.observe(Freshness { boot: 7, epoch: 9 });
    let mut mon = Reassembler::<4>::default();
    let mut n = 0;
    for m in auth_samples() {
        let frames = encode_frames_signed(&m, 0, &mut stranger).unwrap();
        assert_eq!(push_all(&mut mon, &frames, 0), Ok(Some(m.clone())), "{m:?}");
        n += 1;
        match framing(m.kind()) {
            Framing::Fragmented(_) => assert_eq!(decode_single(&frames[0]), Ok(None)),
            _ => {
                assert_eq!(decode_single(&frames[0]), Ok(Some(m.clone())));
                // `decode_single_verified` with the controller's verifier: not this sender's.
                let mut v = verifier();
                assert_eq!(
                    decode_single_verified(&frames[0], &mut v),
                    Err(WireError::Unauthentic)
                );
                let genuine = signed(&m, 0)[0];
                assert_eq!(decode_single_verified(&genuine, &mut v), Ok(Some(m)));
            }
        }
    }
    assert_eq!(mon.counters().messages_ok, n);
    assert_eq!(mon.counters().errors(), 0);
    // The price: the trailer took the place of the expert's CRC-32C, so a monitor has no
    // integrity check on a fragmented message any more; a corrupted one decodes.
    let e = Message::VisionExpert(expert3());
    let mut fs = signed(&e, 0);
    fs[1].data_mut()[10] ^= 0x01;
    match decode_monitor(&fs) {
        Ok(Some(other)) => assert_ne!(other, e),
        got => panic!("{got:?}"),
    }
    assert_eq!(decode_all(&fs), Err(WireError::Unauthentic));
}

#[test]
fn encode_without_a_signer_refuses_authenticated_kinds() {
    for m in samples() {
        let mut emitted = 0;
        let plain = shared::wire::encode(&m, 0, &mut |_| emitted += 1);
        let mut enc = Encoder::new();
        let by_encoder = enc.encode(&m, &mut |_| emitted += 1);
        if codec::is_authenticated(m.kind()) {
            assert_eq!(plain, Err(WireError::Encode), "{m:?}");
            assert_eq!(by_encoder, Err(WireError::Encode), "{m:?}");
            assert_eq!(encode_frames(&m, 0), Err(WireError::Encode), "{m:?}");
            assert_eq!(emitted, 0, "nothing emitted for {m:?}");
        } else {
            assert_eq!(plain, Ok(emitted / 2));
            assert_eq!(by_encoder, Ok(emitted / 2));
        }
    }
    // A controller without a key rejects every authenticated frame (counted as unkeyed).
    let mut r =
        Reassembler::<4, Verifier>::with_verifier(DEFAULT_TIMEOUT_US, Verifier::new(None, BOOT));
    assert!(!r.verifier().is_keyed());
    for m in auth_samples() {
        assert_eq!(
            push_all(&mut r, &signed(&m, 0), 0),
            Err(WireError::Unauthentic)
        );
    }
    let v = r.verifier().counters();
    assert_eq!((v.unkeyed, v.mac_failed, v.accepted), (9, 0, 0));
    assert!(v.rejected_by_id.iter().all(|&n| n == 1));
    assert_eq!(r.counters().unauthentic, 9);
}

#[test]
fn a_sender_signs_only_once_it_has_heard_the_controllers_status() {
    // The controller, in epoch 1 after a bus fault of its own.
    let mut ctl = verified::<4>();
    ctl.verifier_mut().new_epoch();
    let here = ctl.verifier().freshness();
    assert_eq!(
        here,
        Freshness {
            boot: BOOT,
            epoch: 1
        }
    );
    assert_eq!(ctl.verifier().counters().epochs_started, 1);
    let clear = Message::VisionClear(VisionClear { stamp_us: 5 });
    let expert = Message::VisionExpert(expert(3, 0));
    // A sender that has not heard a Status: NoFreshness, nothing emitted, counters untouched.
    let mut host = Encoder::with_signer(Signer::new(&key()));
    let mut out = Vec::new();
    for m in [&clear, &expert] {
        assert_eq!(
            host.encode(m, &mut |f| out.push(f)),
            Err(WireError::NoFreshness)
        );
    }
    assert!(out.is_empty());
    assert_eq!(host.signer().counter(ids::VISION_CLEAR), Some(0));
    assert_eq!(
        encode_frames_signed(&clear, 0, &mut Signer::new(&key())),
        Err(WireError::NoFreshness)
    );
    // The controller's Status (unauthenticated, sent without a signer) announces its boot,
    // epoch and key check; the sender checks the key and takes the freshness.
    let st = Status {
        boot: here.boot,
        epoch: here.epoch,
        key_check: ctl.verifier().key_check(),
        ..status(NodeRole::Controller)
    };
    let st_frame = encode_frames(&Message::Status(st), 0).unwrap()[0];
    let Ok(Some(Message::Status(heard))) = one(&st_frame) else {
        panic!("status")
    };
    assert_eq!(heard.key_check, host.signer().key_check(), "same key");
    assert_ne!(
        heard.key_check,
        Signer::new(&Key::new([1; 16]).unwrap()).key_check(),
        "another key shows at the first Status"
    );
    assert!(host.signer_mut().observe(Freshness {
        boot: heard.boot,
        epoch: heard.epoch,
    }));
    assert!(!host.signer_mut().observe(here), "the same freshness again");
    for m in [&clear, &expert] {
        out.clear();
        host.encode(m, &mut |f| out.push(f)).unwrap();
        assert_eq!(push_all(&mut ctl, &out, 0), Ok(Some(m.clone())));
    }
    // The expert was the encoder's first fragmented message: the refused ones did not count.
    assert_eq!(out[0].data()[0] >> 4, 0);
    // `forget()` (the controller restarted or is being resynchronised): nothing is signed
    // until the next Status.
    host.signer_mut().forget();
    assert_eq!(host.signer().freshness(), None);
    assert_eq!(
        host.encode(&clear, &mut |_| panic!("emitted")),
        Err(WireError::NoFreshness)
    );
}

/// `Signer::forget` is for a controller that restarted or is being resynchronised: the next
/// `observe` restarts the counters even when it names the same boot and epoch. Pinned: a
/// sender that forgets although the controller did not restart (say, it missed Status
/// frames), then observes the same freshness, signs counters again that the controller has
/// already accepted; the controller rejects its frames (for as many as it had accepted) until
/// a FreshnessSync starts a new epoch.
#[test]
fn a_sender_that_forgets_must_resynchronise() {
    let mut ctl = verified::<1>();
    let mut host = signer();
    let clear = Message::VisionClear(VisionClear { stamp_us: 5 });
    for _ in 0..300 {
        let f = encode_frames_signed(&clear, 0, &mut host).unwrap()[0];
        assert_eq!(ctl.push(&f, 0), Ok(Some(clear.clone())));
    }
    host.forget();
    assert!(host.observe(ctl.verifier().freshness()), "counters restart");
    assert_eq!(host.counter(ids::VISION_CLEAR), Some(0));
    for _ in 0..3 {
        let f = encode_frames_signed(&clear, 0, &mut host).unwrap()[0];
        assert_eq!(ctl.push(&f, 0), Err(WireError::Unauthentic));
    }
    let f = ctl.verifier().freshness();
    let req = Message::FreshnessSync(FreshnessSync {
        boot: f.boot,
        epoch: f.epoch,
    });
    let g = encode_frames_signed(&req, 0, &mut host).unwrap()[0];
    assert_eq!(ctl.push(&g, 0), Ok(Some(req)));
    assert!(host.observe(ctl.verifier().freshness()));
    let f = encode_frames_signed(&clear, 0, &mut host).unwrap()[0];
    assert_eq!(ctl.push(&f, 0), Ok(Some(clear)));
}

#[test]
fn a_freshness_sync_starts_a_new_epoch_once() {
    let mut ctl = verified::<1>();
    let mut host = signer();
    let clear = Message::VisionClear(VisionClear { stamp_us: 5 });
    let send = |ctl: &mut Reassembler<1, Verifier>, host: &mut Signer, m: &Message| {
        let f = encode_frames_signed(m, 0, host).unwrap()[0];
        (f, ctl.push(&f, 0))
    };
    for _ in 0..3 {
        assert_eq!(send(&mut ctl, &mut host, &clear).1, Ok(Some(clear.clone())));
    }
    let req = Message::FreshnessSync(FreshnessSync {
        boot: BOOT,
        epoch: 0,
    });
    let (f, got) = send(&mut ctl, &mut host, &req);
    assert_eq!(got, Ok(Some(req.clone())));
    assert_eq!(
        f.data()[f.data().len() - TRAILER_LEN],
        0,
        "always counter 0"
    );
    assert_eq!(
        ctl.verifier().freshness(),
        Freshness {
            boot: BOOT,
            epoch: 1
        }
    );
    // Replayed: stale in the epoch it started.
    assert_eq!(ctl.push(&f, 0), Err(WireError::Unauthentic));
    // The sender's frames of epoch 0 no longer verify; once it follows epoch 1 (from the
    // next Status) they do, its counters restarted.
    assert_eq!(
        send(&mut ctl, &mut host, &clear).1,
        Err(WireError::Unauthentic)
    );
    assert!(host.observe(ctl.verifier().freshness()));
    assert_eq!(host.counter(ids::VISION_CLEAR), Some(0));
    assert_eq!(send(&mut ctl, &mut host, &clear).1, Ok(Some(clear.clone())));
    // A request whose freshness byte is not 0 is not authentic (a MAC failure).
    let req1 = Message::FreshnessSync(FreshnessSync {
        boot: BOOT,
        epoch: 1,
    });
    let mut g = encode_frames_signed(&req1, 0, &mut host).unwrap()[0];
    let at = g.data().len() - TRAILER_LEN;
    g.data_mut()[at] = 1;
    assert_eq!(ctl.push(&g, 0), Err(WireError::Unauthentic));
    // A request for the previous epoch, from a sender that did not follow.
    let mut behind = signer();
    let (_, got) = send(&mut ctl, &mut behind, &req);
    assert_eq!(got, Err(WireError::Unauthentic));
    let v = *ctl.verifier().counters();
    assert_eq!((v.resyncs, v.epochs_started), (1, 0));
    assert_eq!((v.mac_failed, v.exhausted), (4, 0));
    let slot = secoc::slot(ids::FRESHNESS_SYNC).unwrap();
    assert_eq!(v.rejected_by_id[slot], 3);
    assert_eq!(ctl.verifier().freshness().epoch, 1);
}

/// Per identifier the controller reconstructs the counter from its 8 low bits: up to 255
/// lost frames in a row are bridged, 256 or more lose the freshness (every later frame of
/// that identifier fails) until a FreshnessSync.
#[test]
fn the_freshness_window_bridges_255_lost_messages_per_id() {
    for m in auth_samples() {
        if m.kind() == MessageKind::FreshnessSync {
            continue;
        }
        let mut enc = Encoder::with_signer(signer());
        let mut r = verified::<4>();
        let mut t = 0;
        let mut send = |enc: &mut Encoder<Signer>, r: &mut Reassembler<4, Verifier>, deliver| {
            let mut frames = Vec::new();
            enc.encode(&m, &mut |f| frames.push(f)).unwrap();
            t += 2 * DEFAULT_TIMEOUT_US;
            if deliver {
                push_all(r, &frames, t)
            } else {
                Ok(None)
            }
        };
        assert_eq!(send(&mut enc, &mut r, true), Ok(Some(m.clone())));
        for _ in 0..255 {
            send(&mut enc, &mut r, false).unwrap();
        }
        assert_eq!(send(&mut enc, &mut r, true), Ok(Some(m.clone())), "{m:?}");
        for _ in 0..256 {
            send(&mut enc, &mut r, false).unwrap();
        }
        for _ in 0..3 {
            assert_eq!(send(&mut enc, &mut r, true), Err(WireError::Unauthentic));
        }
        // Resynchronised: a FreshnessSync, and the sender follows the new epoch.
        let f = r.verifier().freshness();
        let req = Message::FreshnessSync(FreshnessSync {
            boot: f.boot,
            epoch: f.epoch,
        });
        let mut frames = Vec::new();
        enc.encode(&req, &mut |f| frames.push(f)).unwrap();
        assert_eq!(
            push_all(&mut r, &frames, 0),
            Ok(Some(req)),
            "a single frame"
        );
        assert!(enc.signer_mut().observe(r.verifier().freshness()));
        assert_eq!(send(&mut enc, &mut r, true), Ok(Some(m.clone())));
        assert_eq!(r.verifier().counters().mac_failed, 3);
    }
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
    // The host signs the upload, the controller verifies it.
    let mut enc = Encoder::with_signer(signer());
    let mut frames = Vec::new();
    for m in table::upload(TableKind::Trajectory, 11, bytes).unwrap() {
        enc.encode(&m, &mut |f| frames.push(f)).unwrap();
    }
    assert_eq!(frames.len(), 2 + n.div_ceil(TABLE_CHUNK_LEN));
    assert_eq!(frames.len(), 2 + 143, "7425 bytes in chunks of 52");
    // Every chunk but the last fills its frame: 7 bytes of header, 52 of data, the trailer.
    assert!(
        frames[1..frames.len() - 2]
            .iter()
            .all(|f| f.data().len() == 64)
    );
    assert_eq!(
        enc.signer().counter(ids::TABLE_CHUNK),
        Some(143),
        "one freshness value per chunk"
    );
    let mut r = verified::<4>();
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
    assert_eq!(r.verifier().counters().accepted, 145);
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
    // Upload: begin + chunks of 52 bytes + commit: 7 chunks for the default configuration
    // (364 = 7 × 52), 8 for the largest (368).
    for (c, chunks) in [(Config::default(), 7), (worst, 8)] {
        let bytes = config_bytes(&c);
        let msgs: Vec<Message> = table::upload(TableKind::Config, 1, &bytes)
            .unwrap()
            .collect();
        assert_eq!(msgs.len(), 2 + chunks);
        assert_eq!(chunks, bytes.len().div_ceil(TABLE_CHUNK_LEN));
    }
}

#[test]
fn a_config_upload_crosses_the_bus_and_applies() {
    let want = config();
    let bytes = config_bytes(&want);
    // The host signs the upload, the controller verifies it.
    let mut enc = Encoder::with_signer(signer());
    let mut frames = Vec::new();
    for m in table::upload(TableKind::Config, 4, &bytes).unwrap() {
        enc.encode(&m, &mut |f| frames.push(f)).unwrap();
    }
    let lens: Vec<(usize, bool)> = frames.iter().map(|f| (f.data().len(), f.is_fd())).collect();
    println!("config upload ({} B): frames {lens:?}", bytes.len());
    assert_eq!(frames.len(), 2 + bytes.len().div_ceil(TABLE_CHUNK_LEN));
    assert_eq!(frames.len(), 9);
    let mut r = verified::<4>();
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

/// The freshness the DBC fixture's SYNC frames are signed for.
const DBC_FRESHNESS: Freshness = Freshness {
    boot: 0x0A0B_0C0D,
    epoch: 3,
};

/// Writes `shared/tests/data/dbc_frames.json`: frames encoded by this codec with the signal
/// values `tests/reference/check_dbc.py` must decode from them with `cantools` and docs/vf.dbc.
/// The SYNC frames are signed with [`KEY`] for [`DBC_FRESHNESS`] at counters above 256 (only
/// the low byte is sent); their entries carry key, boot, epoch and the full counter, so the
/// script can recompute the MAC independently.
#[test]
fn write_dbc_fixture() {
    use serde_json::{Map, Value, json};
    let mut cases = Vec::new();
    let hex = |f: &Frame| hex_bytes(f.data());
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
    // The sender, and the controller in that boot and epoch: 300 SYNCs first.
    let mut signer = Signer::new(&key());
    signer.observe(DBC_FRESHNESS);
    let mut v = Verifier::new(Some(&key()), DBC_FRESHNESS.boot);
    for _ in 0..DBC_FRESHNESS.epoch {
        v.new_epoch();
    }
    let mut ctl = Reassembler::<1, Verifier>::with_verifier(DEFAULT_TIMEOUT_US, v);
    for tick in 0..300 {
        let m = Message::Sync(Sync { tick, time_us: 0 });
        let f = encode_frames_signed(&m, 0, &mut signer).unwrap()[0];
        assert_eq!(ctl.push(&f, 0), Ok(Some(m)));
    }
    for m in msgs {
        let f = encode_frames_signed(&m, 0, &mut signer).unwrap()[0];
        // The fixture decodes (and its SYNC verifies); torques arrive quantised.
        assert!(matches!(ctl.push(&f, 0), Ok(Some(_))), "{m:?}");
        let mut sig = Map::new();
        let mut auth = None;
        match &m {
            Message::Sync(s) => {
                sig.insert("tick".into(), json!(s.tick));
                sig.insert("time_us".into(), json!(s.time_us));
                // The trailer: the counter's low byte, the MAC's 4 bytes as a big-endian u32.
                let d = f.data();
                let counter = signer.counter(ids::SYNC).unwrap();
                assert!(counter > 300);
                assert_eq!(d[layout::SYNC_LEN], counter as u8);
                sig.insert("fv".into(), json!(d[layout::SYNC_LEN]));
                let mac = u32::from_be_bytes(d[layout::SYNC_LEN + 1..].try_into().unwrap());
                sig.insert("mac".into(), json!(mac));
                auth = Some(json!({
                    "key": hex_bytes(&KEY),
                    "boot": DBC_FRESHNESS.boot,
                    "epoch": DBC_FRESHNESS.epoch,
                    "counter": counter,
                }));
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
                sig.insert("epoch".into(), json!(s.epoch));
                sig.insert("key_check".into(), json!(s.key_check));
            }
            _ => unreachable!(),
        }
        let at = layout::crc_at(m.kind()).unwrap();
        let crc = u16::from_le_bytes([f.data()[at], f.data()[at + 1]]);
        sig.insert("crc".into(), json!(crc));
        let mut case = json!({ "id": f.id(), "fd": f.is_fd(), "data": hex(&f), "signals": sig });
        if let Some(a) = auth {
            case["secoc"] = a;
        }
        cases.push(case);
    }
    let text = serde_json::to_string_pretty(&json!({ "frames": cases })).unwrap() + "\n";
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/dbc_frames.json");
    std::fs::create_dir_all(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data")).unwrap();
    if std::fs::read_to_string(path).ok().as_deref() != Some(text.as_str()) {
        std::fs::write(path, text).unwrap();
    }
}

fn hex_bytes(b: &[u8]) -> String {
    b.iter().map(|b| format!("{b:02x}")).collect()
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
            any::<(u16, u32, u16, u8)>(),
            any::<(u32, u16)>()
        )
            .prop_map(
                |(
                    n,
                    tick,
                    st,
                    flags,
                    c,
                    (config_version, boot, safe_reasons, heartbeat_lost),
                    (epoch, key_check),
                )| {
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
                        epoch,
                        key_check,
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
        (any::<u32>(), any::<u32>())
            .prop_map(|(boot, epoch)| Message::FreshnessSync(FreshnessSync { boot, epoch })),
    ]
}

/// Any message of an authenticated kind.
fn auth_message() -> impl Strategy<Value = Message> {
    message().prop_filter("authenticated", |m| codec::is_authenticated(m.kind()))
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
        // Signed and verified (a FreshnessSync verifies once whatever boot and epoch its
        // payload names: the MAC is over the controller's own); a monitor decodes it too.
        let frames = signed(&m, counter);
        prop_assert!(frames.len() <= codec::MAX_FRAGMENTS);
        prop_assert_eq!(decode_all(&frames), Ok(Some(m.clone())));
        prop_assert_eq!(decode_monitor(&frames), Ok(Some(m.clone())));
        if codec::is_authenticated(m.kind()) {
            prop_assert_eq!(encode_frames(&m, counter), Err(WireError::Encode));
        } else {
            prop_assert_eq!(encode_frames(&m, counter), Ok(frames));
        }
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
        let original = signed(&m, 3);
        let mut frames = original.clone();
        for (fi, bi, x) in flips {
            let n = frames.len();
            let f = &mut frames[fi % n];
            let len = f.data().len();
            if len > 0 {
                f.data_mut()[bi % len] ^= x;
            }
        }
        let _ = decode_monitor(&frames);
        // The controller takes no other message of an authenticated kind than the one signed
        // (a 2^-32 forgery aside); the fragment headers are not authenticated, so a mutation
        // of them alone may still deliver that one.
        let got = decode_all(&frames);
        if codec::is_authenticated(m.kind())
            && frames != original
            && let Ok(Some(other)) = &got
        {
            prop_assert_eq!(other, &m);
        }
    }

    #[test]
    fn one_to_three_bit_flips_in_a_fixed_frame_are_always_detected(
        m in fixed_message(),
        picks in prop::collection::vec(any::<prop::sample::Index>(), 1..=3),
    ) {
        let f = signed(&m, 0)[0];
        let bits_len = f.data().len() * 8;
        let mut bits: Vec<usize> = picks.iter().map(|i| i.index(bits_len)).collect();
        bits.sort_unstable();
        bits.dedup();
        let mut g = f;
        for &b in &bits {
            g.data_mut()[b / 8] ^= 1 << (b % 8);
        }
        prop_assert_eq!(one_verified(&g), Err(expected_rejection(m.kind(), &bits)), "bits {:?}", bits);
        match monitor_rejection(m.kind(), &bits) {
            Some(e) => prop_assert_eq!(one(&g), Err(e), "bits {:?}", &bits),
            None => prop_assert_eq!(one(&g), Ok(Some(m.clone())), "bits {:?}", &bits),
        }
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
        let got = match decode_all(&signed(&Message::TorqueCommand(m), 0)) {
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

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// Random messages of every authenticated kind, each after `lost` messages of its
    /// identifier that never arrived (fewer than 256 in a row, so the 8-bit freshness byte
    /// bridges the gap), all their frames lost or (fragmented) only the first `partial`
    /// delivered and timed out: every delivered one verifies. A delivered FreshnessSync names
    /// the controller's freshness and the sender then follows the new epoch.
    #[test]
    fn signed_messages_verify_after_fewer_than_256_lost_per_id(
        steps in prop::collection::vec(
            (
                auth_message(),
                prop_oneof![4 => 0usize..3, 1 => 0usize..=255, 1 => 250usize..=255],
                0usize..3,
            ),
            1..16,
        ),
    ) {
        let mut enc = Encoder::with_signer(signer());
        let mut r = verified::<4>();
        let mut t = 0u64;
        let mut delivered = 0u32;
        for (mut m, lost, partial) in steps {
            for _ in 0..lost {
                let mut frames = Vec::new();
                enc.encode(&m, &mut |f| frames.push(f)).unwrap();
                t += DEFAULT_TIMEOUT_US + 1;
                let some = partial.min(frames.len() - 1);
                for f in &frames[..some] {
                    prop_assert_eq!(r.push(f, t), Ok(None));
                }
            }
            if let Message::FreshnessSync(req) = &mut m {
                let f = r.verifier().freshness();
                (req.boot, req.epoch) = (f.boot, f.epoch);
            }
            let mut frames = Vec::new();
            enc.encode(&m, &mut |f| frames.push(f)).unwrap();
            t += DEFAULT_TIMEOUT_US + 1;
            prop_assert_eq!(push_all(&mut r, &frames, t), Ok(Some(m.clone())), "after {} lost", lost);
            delivered += 1;
            if m.kind() == MessageKind::FreshnessSync {
                enc.signer_mut().observe(r.verifier().freshness());
            }
        }
        let v = *r.verifier().counters();
        prop_assert_eq!((v.accepted, v.rejected()), (delivered, 0));
        prop_assert_eq!(r.counters().unauthentic, 0);
    }

    /// 256 or more lost messages in a row on one identifier: the freshness is lost, that
    /// message and every later one of the identifier are `Unauthentic`, until a FreshnessSync
    /// starts a new epoch that the sender follows.
    #[test]
    fn a_gap_of_256_or_more_lost_needs_a_resync(
        m in auth_message().prop_filter("not a resync", |m| m.kind() != MessageKind::FreshnessSync),
        before in 0usize..300,
        lost in prop_oneof![256usize..=260, 256usize..2000],
        after in 1usize..4,
    ) {
        let mut enc = Encoder::with_signer(signer());
        let mut r = verified::<4>();
        let mut t = 0u64;
        let mut send = |enc: &mut Encoder<Signer>, r: &mut Reassembler<4, Verifier>, deliver: bool| {
            let mut frames = Vec::new();
            enc.encode(&m, &mut |f| frames.push(f)).unwrap();
            t += DEFAULT_TIMEOUT_US + 1;
            if deliver { push_all(r, &frames, t) } else { Ok(None) }
        };
        for _ in 0..before {
            prop_assert_eq!(send(&mut enc, &mut r, true), Ok(Some(m.clone())));
        }
        for _ in 0..lost {
            send(&mut enc, &mut r, false).unwrap();
        }
        for _ in 0..after {
            prop_assert_eq!(send(&mut enc, &mut r, true), Err(WireError::Unauthentic));
        }
        let f = r.verifier().freshness();
        let req = Message::FreshnessSync(FreshnessSync { boot: f.boot, epoch: f.epoch });
        let g = encode_frames_signed(&req, 0, enc.signer_mut()).unwrap();
        prop_assert_eq!(r.push(&g[0], 0), Ok(Some(req)));
        prop_assert!(enc.signer_mut().observe(r.verifier().freshness()));
        prop_assert_eq!(send(&mut enc, &mut r, true), Ok(Some(m.clone())));
        let v = *r.verifier().counters();
        prop_assert_eq!((v.mac_failed, v.resyncs), (after as u32, 1));
        prop_assert_eq!(v.accepted, before as u32 + 2);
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
    // The fuzz target decodes like a bus monitor: any key does; these tests' one.
    let mut all = Vec::new();
    for (i, m) in samples().iter().enumerate() {
        let mut one = Vec::new();
        for f in signed(m, i as u8) {
            record(&f, 1, &mut one);
        }
        std::fs::write(format!("{dir}/seed-{i:02}-{:03x}", m.id()), &one).unwrap();
        all.extend_from_slice(&one);
    }
    // Everything in one stream, and an interleaved/duplicated fragment stream.
    std::fs::write(format!("{dir}/seed-all"), &all).unwrap();
    let a = signed(&Message::VisionExpert(expert3()), 1);
    let b = signed(&Message::VisionExpert(expert(4, 0)), 2);
    let mut mixed = Vec::new();
    for f in [a[0], b[0], a[1], a[1], b[1], a[2], a[2]] {
        record(&f, 0, &mut mixed);
    }
    std::fs::write(format!("{dir}/seed-mixed"), &mixed).unwrap();
    // A whole configuration upload.
    let mut up = Vec::new();
    let mut enc = Encoder::with_signer(signer());
    for m in table::upload(TableKind::Config, 2, &config_bytes(&config())).unwrap() {
        enc.encode(&m, &mut |f| record(&f, 0, &mut up)).unwrap();
    }
    std::fs::write(format!("{dir}/seed-config-upload"), &up).unwrap();
}
