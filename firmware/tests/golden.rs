//! The golden scenario on the host: the committed blob replays to the committed hash.
//! The Cortex-M image checks the same hash under QEMU (`.ci/run`), so together they prove
//! host and target outputs bit-identical. The other tests check that the scenario's segments
//! (`firmware/examples/golden.rs`) exercise what they claim.

use firmware::controller::Mode;
use firmware::controller::flags::*;
use firmware::guides::MAX_GUIDES;
use firmware::{Controller, Outputs, golden};

const INPUTS: &[u8] = include_bytes!("../golden/inputs.bin");
const EXPECTED: &str = include_str!("../golden/expected.txt");

#[test]
fn golden_scenario_matches_the_committed_hash() {
    let (ticks, hash) = golden::parse_expected(EXPECTED).expect("expected.txt parses");
    let s = golden::replay(INPUTS).expect("the blob replays");
    println!("golden: ticks={} hash={:#018x}", s.ticks, s.hash);
    assert_eq!(s.ticks, ticks);
    assert_eq!(s.segments, 3);
    assert_eq!(
        s.hash, hash,
        "outputs changed: if intended, regenerate with `cargo run -p firmware --example golden -- gen`"
    );
}

/// What one segment did, tick by tick.
#[derive(Default)]
struct Seg {
    comanipulation: bool,
    guides: bool,
    ticks: u32,
    running: u32,
    flags: u32,
    /// Per tick: the weights, phases and loaded mask of the guides.
    weights: Vec<[f32; MAX_GUIDES]>,
    phases: Vec<[f32; MAX_GUIDES]>,
    loaded: Vec<u8>,
    /// Largest input-device torque and coupling wrench seen.
    max_input: f32,
}

/// Replays the blob and splits its ticks into segments (a segment starts where the
/// controller's tick counter restarts: `configure` resets it).
fn segments() -> Vec<Seg> {
    let mut c = Controller::lwr4_default().unwrap();
    let mut segs: Vec<Seg> = Vec::new();
    golden::replay_with(INPUTS, &mut c, |c, now, i| {
        if c.counters().ticks == 0 {
            segs.push(Seg {
                comanipulation: c.config().comanipulation,
                guides: c.config().enable.guides,
                ..Seg::default()
            });
        }
        let out: Outputs = c.step(now, i);
        let s = segs.last_mut().unwrap();
        s.ticks += 1;
        s.flags |= out.status.flags;
        if out.status.mode == Mode::Running {
            s.running += 1;
        }
        s.weights.push(out.telemetry.guide_weights);
        s.phases.push(out.telemetry.guide_phase);
        s.loaded.push(out.telemetry.guides_loaded);
        let m = out
            .tau_input
            .iter()
            .chain(&out.telemetry.w_input)
            .fold(0.0f32, |m, x| m.max(x.abs()));
        s.max_input = s.max_input.max(m);
        out
    })
    .expect("the blob replays");
    segs
}

#[test]
fn the_teleoperation_segment_exercises_every_path_of_seed_000() {
    let s = &segments()[0];
    assert!(!s.guides && !s.comanipulation);
    for (f, name) in [
        (REMOTE_STALE, "remote stale"),
        (INPUT_STALE, "input stale"),
        (VISION_ACTIVE, "vision"),
        (TRAJECTORY_ACTIVE, "trajectory"),
        (EXPERT_REJECTED, "expert rejected"),
        (JOINT_REJECTED, "joint rejected"),
        (RAMPING, "ramping"),
        (EE_SATURATED, "ee saturated"),
        (RATE_LIMITED, "rate limited"),
        (SLEW_LIMITED, "fixture blending"),
    ] {
        assert_ne!(s.flags & f, 0, "the golden scenario never hit: {name}");
    }
    assert_eq!(s.flags & GUIDES_ACTIVE, 0);
    // A non-finite joint state holds the safe state for IMPLAUSIBLE_HOLD_TICKS (100): the
    // segment still runs most of its 400 ticks.
    assert_eq!(s.ticks, 400);
    assert!(s.running > 250 && s.running < s.ticks);
}

/// Ticks from `from` on during which guide `slot`'s weight is strictly between 0 and its
/// value at `from`, going down, until the slot frees.
fn fade_out_ticks(s: &Seg, slot: usize, from: usize) -> usize {
    let w0 = s.weights[from][slot];
    assert!(w0 > 0.0, "guide {slot} has no weight at tick {from}");
    let mut n = 0;
    for k in from + 1..s.ticks as usize {
        let w = s.weights[k][slot];
        if w == 0.0 {
            break;
        }
        assert!(w < w0, "guide {slot} does not fade at tick {k}");
        n += 1;
    }
    n
}

#[test]
fn the_guide_segment_runs_the_library_and_hashes_a_fade() {
    let s = &segments()[1];
    assert!(s.guides && !s.comanipulation);
    assert_eq!(s.ticks, 500);
    assert_ne!(s.flags & GUIDES_ACTIVE, 0);
    assert_ne!(s.flags & TRAJECTORY_ACTIVE, 0);
    assert_ne!(s.flags & REMOTE_STALE, 0);
    // Four guides loaded at the start (slots 0, 1, 2, 5); slot 1 removed at tick 150.
    assert_eq!(s.loaded[10], 0b10_0111);
    assert_eq!(s.loaded[150], 0b10_0101);
    let fade = fade_out_ticks(s, 1, 149);
    println!("slot 1 fades out over {fade} ticks");
    assert!(fade >= 10, "{fade}");
    assert_eq!(s.weights[230][1], 0.0);
    // The end effector moves along guide 0: its phase advances.
    assert!(s.phases[140][0] > s.phases[20][0] + 0.1);
    // Hard weighting: the weights of a running tick with full presence sum to one.
    let sum: f32 = s.weights[120].iter().sum();
    assert!((sum - 1.0).abs() < 1e-3, "{sum}");
    // The new guide in slot 1 at tick 300 fades in.
    assert_ne!(s.loaded[300] & 0b10, 0);
    assert!(s.weights[320][1] > 0.0);
}

#[test]
fn the_comanipulation_segment_has_no_input_device() {
    let s = &segments()[2];
    assert!(s.comanipulation && s.guides);
    assert_eq!(s.ticks, 400);
    assert_ne!(s.flags & GUIDES_ACTIVE, 0);
    assert_eq!(s.flags & INPUT_STALE, 0);
    assert_ne!(s.flags & REMOTE_STALE, 0);
    assert_eq!(s.max_input, 0.0);
    // Guide 0 removed at tick 200 fades out, and comes back at 320.
    assert!(fade_out_ticks(s, 0, 199) >= 10);
    assert!(s.weights[340][0] > 0.0);
    // Soft weighting: the far guide (slot 6) weighs nothing.
    assert!(s.weights[100][6] < 1e-6);
    assert!(s.running > 300);
}

#[test]
fn a_flipped_bit_changes_the_hash() {
    let mut h1 = golden::Fnv1a::default();
    let mut h2 = golden::Fnv1a::default();
    h1.f32s(&[1.0, 2.0]);
    h2.f32s(&[1.0, f32::from_bits(2.0f32.to_bits() ^ 1)]);
    assert_ne!(h1.finish(), h2.finish());
}
