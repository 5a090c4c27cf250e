//! Batch EM vs incremental update of a 10-Gaussian guide (seed 001 §6.1), on the simulated
//! pick-and-place demonstrations (M = 2000 samples each, seed 001 §7).
//!
//! Batch: EM (eq. 24–29, C = 0.01) on all N demonstrations; incremental: eq. 30–35 with the
//! stored parameters of the first N − 1 and the N-th demonstration only. Best of 5 runs each.
//!
//! The cost of an `add` (issue 18): the DTW phase of a new demonstration against one guide
//! (`phase::align_to_guide`, M × M grid, band 0.4) and the whole decision of eq. 36–40
//! (`cluster::decide`: θ_ML, one DTW per guide, likelihoods) for the three default guides and
//! for a full library of 8.
//!
//!     cargo run --release -p host-sim --example bench_guides [-- N]

use std::time::{Duration, Instant};

use host_sim::learning::guides::cluster::decide;
use host_sim::learning::guides::demos::{PathDemoConfig, demonstration};
use host_sim::learning::guides::gmr4::{GuideOptions, fit_guide};
use host_sim::learning::guides::incremental::refine;
use host_sim::learning::guides::phase::{DEFAULT_BAND, align_to_guide};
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
    // The decision for a new black-box demonstration against one guide per box (and the
    // three repeated to a full library of 8).
    let new = demonstration(
        &layout,
        2,
        &PathDemoConfig {
            seed: 77,
            ..cfg.clone()
        },
        0,
    )?;
    let pts = new.points();
    let guides: Vec<_> = (0..3)
        .map(|b| demonstration(&layout, b, &cfg, 0).and_then(|d| fit_guide(&d.points(), &opts)))
        .collect::<Result<_, _>>()?;
    let three: Vec<_> = guides.iter().map(|g| &g.0).collect();
    let eight: Vec<_> = (0..8).map(|i| &guides[i % 3].0).collect();
    let (td, _) =
        best(|| align_to_guide(&guides[2].0, &new.positions, DEFAULT_BAND).expect("DTW phase"));
    let (tml, _) = best(|| fit_guide(&pts, &opts).expect("theta_ML"));
    let (t3, d3) = best(|| decide(&three, &pts, &opts, 1.0 / 3.0).expect("decide"));
    let (t8, _) = best(|| decide(&eight, &pts, &opts, 1.0 / 3.0).expect("decide"));
    println!(
        "add, 2000 samples: DTW phase against one guide {:.2} ms, theta_ML {:.2} ms, \
         decision with 3 guides {:.2} ms (choice {:?}), with 8 guides {:.2} ms",
        td.as_secs_f64() * 1e3,
        tml.as_secs_f64() * 1e3,
        t3.as_secs_f64() * 1e3,
        d3.choice,
        t8.as_secs_f64() * 1e3
    );
    Ok(())
}
