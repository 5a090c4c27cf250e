use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::*;
use crate::learning::manifold::Euclidean;

fn blobs(n: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let centres = [[0.0, 0.0], [5.0, 1.0], [1.0, 6.0]];
    let mut out = Vec::new();
    for i in 0..n {
        let c = centres[i % 3];
        for v in c {
            let z: f64 = StandardNormal.sample(&mut rng);
            out.push(v + z * 0.7);
        }
    }
    out
}

#[test]
fn likelihood_increases_monotonically() {
    let pts = blobs(900, 1);
    let opts = EmOptions {
        tol: 0.0,
        max_iter: 30,
        ..EmOptions::new(3, 1e-6)
    };
    let (_, r) = fit(&Euclidean { dim: 2 }, &pts, &opts, |_, _| {}).unwrap();
    assert_eq!(r.iterations, 30);
    assert_eq!(r.log_likelihood.len(), 31);
    for w in r.log_likelihood.windows(2) {
        assert!(w[1] >= w[0] - 1e-12, "{w:?}");
    }
}

#[test]
fn pruning_matches_exact_responsibilities() {
    let pts = blobs(300, 2);
    let opts = EmOptions::new(3, 1e-6);
    let (g, _) = fit(&Euclidean { dim: 2 }, &pts, &opts, |_, _| {}).unwrap();
    let r = g.responsibilities(&pts).unwrap();
    let mut ll = 0.0;
    for x in pts.chunks_exact(2) {
        ll += g.log_density(x).unwrap();
    }
    let e = g.e_step(&pts).unwrap();
    assert!((e.log_likelihood - ll / 300.0).abs() < 1e-12);
    let w: Vec<f64> = (0..3).map(|k| r.iter().skip(k).step_by(3).sum()).collect();
    for k in 0..3 {
        assert!((w[k] - e.stats[k].weight).abs() < 1e-9);
    }
}
