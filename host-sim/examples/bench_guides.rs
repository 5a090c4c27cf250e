//! Batch EM vs incremental update of a 10-Gaussian guide (seed 001 §6.1), on the simulated
//! pick-and-place demonstrations (M = 2000 samples each, seed 001 §7).
//!
//! Batch: EM (eq. 24–29, C = 0.01) on all N demonstrations; incremental: eq. 30–35 with the
//! stored parameters of the first N − 1 and the N-th demonstration only. Best of 5 runs each.
//!
//!     cargo run --release -p host-sim --example bench_guides [-- N]

use std::time::{Duration, Instant};

use host_sim::learning::guides::demos::{PathDemoConfig, demonstration};
use host_sim::learning::guides::gmr4::{GuideOptions, fit_guide};
use host_sim::learning::guides::incremental::refine;
use host_sim::scenario::pick_place::PickPlaceLayout;

fn best<T>(mut f: impl FnMut() -> T) -> (Duration, T) {
    let mut out = None;
    let mut best = Duration::MAX;
    for _ in 0..5 {
        let t = Instant::now();
        let v = f();
        best = best.min(t.elapsed());
        out = Some(v);
    }
    (best, out.expect("ran 5 times"))
}

fn main() -> anyhow::Result<()> {
    let n: usize = std::env::args().nth(1).map_or(Ok(5), |a| a.parse())?;
    let layout = PickPlaceLayout::default();
    let cfg = PathDemoConfig::default();
    let opts = GuideOptions::default();
    let demos: Vec<Vec<f64>> = (0..n)
        .map(|i| demonstration(&layout, 2, &cfg, i).map(|d| d.points()))
        .collect::<Result<_, _>>()?;
    let all = demos.concat();
    let old = demos[..n - 1].concat();
    let (prev, _) = fit_guide(&old, &opts)?;
    let m_old = (old.len() / 4) as u64;
    let (tb, (_, rep_b)) = best(|| fit_guide(&all, &opts).expect("batch EM"));
    let (ti, (_, _, rep_i)) =
        best(|| refine(&prev, m_old, &demos[n - 1], &opts).expect("incremental EM"));
    println!(
        "K = 10, {n} demonstrations x 2000 samples: batch EM {:.2} ms ({} iterations), \
         incremental update {:.2} ms ({} iterations), ratio {:.1}x",
        tb.as_secs_f64() * 1e3,
        rep_b.iterations,
        ti.as_secs_f64() * 1e3,
        rep_i.iterations,
        tb.as_secs_f64() / ti.as_secs_f64()
    );
    Ok(())
}
