//! Common random numbers: one independent random stream per subsystem of a trial.
//!
//! A campaign compares conditions (no fixture, vision, multimodal; no guides, default,
//! personal) on the same seeds. The comparison is paired only if seed `s` is the same
//! operator, the same scene and the same sensor noise in every condition (common random
//! numbers, Law & Kelton, *Simulation Modeling and Analysis*, §11.2). With one generator per
//! trial a condition that draws one extra number (the multimodal lead, a camera frame) shifts
//! every later draw and turns seed `s` into another operator. Here each subsystem draws from
//! its own ChaCha8 stream: the key comes from the trial seed, the stream id from the
//! subsystem, so the streams never overlap and a draw in one leaves the others untouched.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A subsystem that draws random numbers (its ChaCha stream id).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u64)]
pub enum Stream {
    /// The start of the scene: the grip's yaw, the arms' start.
    Scene = 1,
    /// Who the operator is (bias, speed, switching height, tremor) and everything they do.
    Operator = 2,
    /// The camera: lighting flicker and sensor noise of every rendered frame.
    Perception = 3,
    /// The operator's own demonstrations (a personal guide library).
    Demonstrations = 4,
}

/// The generator of `stream` for the trial with `seed`.
#[must_use]
pub fn rng(seed: u64, stream: Stream) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream as u64);
    r
}

/// A seed for a subsystem that takes a `u64` seed instead of a generator (the demonstration
/// generator of `learning::guides::demos`): the first word of its stream.
#[must_use]
pub fn seed_of(seed: u64, stream: Stream) -> u64 {
    use rand::RngCore;
    rng(seed, stream).next_u64()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngCore;

    #[test]
    fn streams_of_one_seed_differ_and_repeat() {
        let all = [
            Stream::Scene,
            Stream::Operator,
            Stream::Perception,
            Stream::Demonstrations,
        ];
        let first: Vec<u64> = all.iter().map(|s| rng(7, *s).next_u64()).collect();
        for (i, a) in first.iter().enumerate() {
            for b in &first[i + 1..] {
                assert_ne!(a, b);
            }
        }
        assert_eq!(rng(7, Stream::Operator).next_u64(), first[1]);
        assert_ne!(rng(8, Stream::Operator).next_u64(), first[1]);
    }
}
