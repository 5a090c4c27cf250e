//! The golden scenario on the host: the committed blob replays to the committed hash.
//! The Cortex-M image checks the same hash under QEMU (`.ci/run`), so together they prove
//! host and target outputs bit-identical.

use firmware::golden;

const INPUTS: &[u8] = include_bytes!("../golden/inputs.bin");
const EXPECTED: &str = include_str!("../golden/expected.txt");

#[test]
fn golden_scenario_matches_the_committed_hash() {
    let (ticks, hash) = golden::parse_expected(EXPECTED).expect("expected.txt parses");
    let s = golden::replay(INPUTS).expect("the blob replays");
    println!("golden: ticks={} hash={:#018x}", s.ticks, s.hash);
    assert_eq!(s.ticks, ticks);
    assert_eq!(
        s.hash, hash,
        "outputs changed: if intended, regenerate with `cargo run -p firmware --example golden -- gen`"
    );
}

#[test]
fn golden_scenario_exercises_every_path() {
    use firmware::controller::flags::*;
    let s = golden::replay(INPUTS).expect("the blob replays");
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
        assert_ne!(s.flags_seen & f, 0, "the golden scenario never hit: {name}");
    }
    // A non-finite joint state holds the safe state for IMPLAUSIBLE_HOLD_TICKS (100): the
    // scenario still runs most of its 400 ticks.
    assert!(s.running_ticks > 250 && s.running_ticks < s.ticks);
}

#[test]
fn a_flipped_bit_changes_the_hash() {
    let mut h1 = golden::Fnv1a::default();
    let mut h2 = golden::Fnv1a::default();
    h1.f32s(&[1.0, 2.0]);
    h2.f32s(&[1.0, f32::from_bits(2.0f32.to_bits() ^ 1)]);
    assert_ne!(h1.finish(), h2.finish());
}
