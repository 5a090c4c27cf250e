//! What authentication costs on the target (`docs/deploy.md`, `docs/security.md`): the node
//! of the 16-expert sweep scenario receiving every frame of its ticks — SYNC and both joint
//! states each tick, a whole camera frame (16 experts, two fragments each, and its end)
//! every `firmware::sweep::FRAME_EVERY` ticks — signed with the provisioned key, then ticking; and the same
//! frames through a verifying and a non-verifying decoder alone, whose difference is the MAC.

use firmware::VisionInput;
use firmware::node::Node;
use firmware::sweep::{MEASURED, Scenario, WARMUP, input_joints, remote_joints};
use heapless::Vec;
use shared::frame::Frame;
use shared::wire::Arm;
use shared::wire::codec::{DEFAULT_TIMEOUT_US, Encoder, Reassembler};
use shared::wire::messages::{
    JointState, Message, Sync, VisionClear, VisionExpert, VisionFrameEnd, joint_flags,
};
use shared::wire::secoc::{Key, Signer, Unverified, Verifier};

/// Frames of one tick at most: SYNC, two states, a clear, 16 experts × 2, the frame end.
pub const MAX_FRAMES: usize = 48;

/// Maxima over the measured ticks, in SysTick counts.
#[derive(Debug, Default, Clone, Copy)]
pub struct Cost {
    /// `Node::receive` of a camera-frame tick's frames.
    pub receive_frame: u32,
    /// `Node::receive` of a tick without a camera frame (SYNC and the states).
    pub receive_noframe: u32,
    /// `Node::tick` of a camera-frame tick.
    pub tick_frame: u32,
    /// The camera-frame tick's frames through a verifying decoder alone.
    pub decode_verified: u32,
    /// The same through a decoder that does not verify.
    pub decode_unverified: u32,
    /// Frames of the camera-frame tick.
    pub frames: usize,
    /// Frames the node accepted and rejected (authentication), over the whole run.
    pub accepted: u32,
    /// See `accepted`.
    pub rejected: u32,
}

/// The tick's messages, one at a time into `emit` (no list of them on the stack): a camera
/// frame every `firmware::sweep::FRAME_EVERY` ticks (the scenario's updates), SYNC and both
/// joint states.
fn messages(s: &Scenario, k: u32, emit: &mut dyn FnMut(&Message)) {
    let now = Scenario::now_us(k);
    let mut seq = 0u8;
    for u in s.vision(k) {
        let m = match *u {
            VisionInput::Clear => Message::VisionClear(VisionClear { stamp_us: now }),
            VisionInput::Upsert {
                id,
                mean,
                cov_upper,
            } => {
                seq += 1;
                Message::VisionExpert(VisionExpert {
                    id,
                    seq: seq - 1,
                    stamp_us: now,
                    mean,
                    cov_upper,
                })
            }
            VisionInput::Remove { .. } => continue,
        };
        emit(&m);
    }
    if Scenario::has_frame(k) {
        emit(&Message::VisionFrameEnd(VisionFrameEnd {
            count: seq,
            stamp_us: now,
        }));
    }
    emit(&Message::Sync(Sync {
        tick: k,
        time_us: now,
    }));
    for (arm, st) in [
        (Arm::Remote, remote_joints(0, k)),
        (Arm::Input, input_joints(0, k)),
    ] {
        emit(&Message::JointState(JointState {
            arm,
            tick: k,
            q: st.q,
            dq: st.dq,
            flags: joint_flags::VALID | joint_flags::ENABLED,
        }));
    }
}

/// What the measurement needs besides the node: the frames of one tick and the two
/// reference decoders (≈ 7 KB, static: on the stack they would add to the node's own depth).
pub struct Bench {
    frames: Vec<Frame, MAX_FRAMES>,
    verified: Reassembler<4, Verifier>,
    unverified: Reassembler<4, Unverified>,
}

impl Bench {
    /// Builds the bench in `slot` for receivers with `key` and boot `boot`.
    #[inline(never)]
    pub fn place<'a>(
        slot: &'a mut core::mem::MaybeUninit<Bench>,
        key: &Key,
        boot: u32,
    ) -> &'a mut Bench {
        slot.write(Bench {
            frames: Vec::new(),
            verified: Reassembler::with_verifier(
                DEFAULT_TIMEOUT_US,
                Verifier::new(Some(key), boot),
            ),
            unverified: Reassembler::default(),
        })
    }
}

/// Runs the measurement on `node` (built around a controller configured by
/// `Scenario::new(…, 16, 0)`), timing with `counts`.
pub fn run(
    node: &mut Node,
    bench: &mut Bench,
    scenario: &Scenario,
    key: &Key,
    counts: &mut dyn FnMut(&mut dyn FnMut()) -> u32,
) -> Cost {
    let mut enc = Encoder::with_signer(Signer::new(key));
    enc.signer_mut().observe(node.freshness());
    let Bench {
        frames,
        verified,
        unverified,
    } = bench;
    let mut cost = Cost::default();
    for k in 1..=WARMUP + MEASURED {
        frames.clear();
        messages(scenario, k, &mut |m| {
            let _ = enc.encode(m, &mut |f: Frame| {
                let _ = frames.push(f);
            });
        });
        let now = Scenario::now_us(k);
        let mut sink = |_: &Frame| {};
        let rx = counts(&mut || {
            for f in frames.iter() {
                let _ = node.receive(f, now, &mut sink);
            }
        });
        let tick = counts(&mut || {
            let _ = node.tick(now, &mut sink);
        });
        let dv = counts(&mut || {
            for f in frames.iter() {
                let _ = verified.push(f, now);
            }
        });
        let du = counts(&mut || {
            for f in frames.iter() {
                let _ = unverified.push(f, now);
            }
        });
        if k <= WARMUP {
            continue;
        }
        if Scenario::has_frame(k) {
            cost.receive_frame = cost.receive_frame.max(rx);
            cost.tick_frame = cost.tick_frame.max(tick);
            cost.decode_verified = cost.decode_verified.max(dv);
            cost.decode_unverified = cost.decode_unverified.max(du);
            cost.frames = frames.len();
        } else {
            cost.receive_noframe = cost.receive_noframe.max(rx);
        }
    }
    cost.accepted = node.auth_counters().accepted;
    cost.rejected = node.auth_counters().rejected();
    cost
}

/// Configures `node` (the image's one node, built with a key) for the 16-expert scenario of
/// the sweep: its controller as the sweep sets it up, then marked configured.
pub fn prepare(node: &mut Node) -> Option<Scenario> {
    let s = Scenario::new(node.controller_mut(), 16, 0)?;
    let cfg = *node.controller().config();
    node.configure(cfg).ok()?;
    Some(s)
}
