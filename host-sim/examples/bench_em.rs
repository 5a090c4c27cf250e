//! EM benchmarks of `docs/learning.md` (not tests; run in release):
//!
//! ```sh
//! # Euclidean EM, 200,000 × 4-D, K = 10, on the data of tests/reference/bench_sklearn.py:
//! python3 tests/reference/bench_sklearn.py --out /tmp/em_bench
//! cargo run --release -p host-sim --example bench_em -- euclidean /tmp/em_bench
//! # Riemannian EM on R1×R3×S3: 100 demonstrations × 2,000 samples, K = 10, 100 iterations:
//! cargo run --release -p host-sim --example bench_em -- riemannian
//! # The simulator's fast path, cubesat::trajectory_table(0, 64):
//! cargo run --release -p host-sim --example bench_em -- table
//! # Where the E-step time goes (log calls, components near each sample):
//! cargo run --release -p host-sim --example bench_em -- micro
//! ```
//!
//! Both wall time and process CPU time (all threads, from `/proc/self/stat`) are printed:
//! on a shared machine the wall time depends on the other load, the CPU time much less.
//!
//! Per-iteration time is `(T(1 + n) − T(1)) / n` of whole `fit` calls with `tol = 0`, the
//! same measure the scikit-learn script uses, so initialisation and the final evaluation
//! cancel out.

use std::path::Path;
use std::time::Instant;

use host_sim::learning::cubesat::demos::{DemoConfig, generate};
use host_sim::learning::cubesat::pose_em_options;
use host_sim::learning::data::read_numeric;
use host_sim::learning::dtw::{DtwOptions, align_poses};
use host_sim::learning::em::{DEFAULT_REG_EUCLIDEAN, EmOptions, Init, fit};
use host_sim::learning::manifold::{Euclidean, TimePose};

/// Process CPU time (user + system, all threads), seconds, from `/proc/self/stat`.
fn cpu() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = s.rsplit_once(')').map_or("", |r| r.1);
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}

fn euclidean(dir: &Path) -> anyhow::Result<()> {
    let data = read_numeric(&dir.join("data.csv"))?;
    let means = read_numeric(&dir.join("means.csv"))?;
    let d = data.columns.len();
    let init: Vec<Vec<f64>> = means.values.chunks(d).map(<[f64]>::to_vec).collect();
    let m = Euclidean { dim: d };
    let run = |iters: usize| -> anyhow::Result<(f64, f64, f64)> {
        let opts = EmOptions {
            max_iter: iters,
            tol: 0.0,
            init: Init::Means(init.clone()),
            ..EmOptions::new(init.len(), DEFAULT_REG_EUCLIDEAN)
        };
        let (t, c) = (Instant::now(), cpu());
        let (_, r) = fit(&m, &data.values, &opts, |_, _| {})?;
        let ll = *r.log_likelihood.last().unwrap_or(&f64::NAN);
        Ok((t.elapsed().as_secs_f64(), cpu() - c, ll))
    };
    let n = 20;
    let (mut best, mut best_cpu) = (f64::INFINITY, f64::INFINITY);
    let mut ll = 0.0;
    for _ in 0..3 {
        let (t1, c1, _) = run(1)?;
        let (tn, cn, l) = run(1 + n)?;
        best = best.min((tn - t1) / n as f64);
        best_cpu = best_cpu.min((cn - c1) / n as f64);
        ll = l;
    }
    println!(
        "euclidean EM: {} points x {d}-D, K = {}, threads = {}: {:.2} ms/iteration wall, \
         {:.2} ms/iteration CPU (best of 3); final mean log-likelihood {ll:.12}",
        data.rows(),
        init.len(),
        rayon::current_num_threads(),
        best * 1e3,
        best_cpu * 1e3
    );
    Ok(())
}

fn riemannian() -> anyhow::Result<()> {
    let t = Instant::now();
    let demos = generate(&DemoConfig {
        count: 100,
        samples: Some(2000),
        ..DemoConfig::default()
    })?;
    let t_gen = t.elapsed().as_secs_f64();
    let (t, c) = (Instant::now(), cpu());
    let aligned = align_poses(&demos, &DtwOptions::default())?;
    let (t_dtw, c_dtw) = (t.elapsed().as_secs_f64(), cpu() - c);
    let points = aligned.points();
    let run = |iters: usize| -> anyhow::Result<(f64, f64, f64, usize)> {
        let opts = EmOptions {
            max_iter: iters,
            tol: 0.0,
            ..pose_em_options(10, 0)
        };
        let (t, c) = (Instant::now(), cpu());
        let (_, r) = fit(&TimePose, &points, &opts, |_, _| {})?;
        let ll = *r.log_likelihood.last().unwrap_or(&f64::NAN);
        Ok((t.elapsed().as_secs_f64(), cpu() - c, ll, r.iterations))
    };
    let (t100, c100, ll, it) = run(100)?;
    let (t1, c1, _, _) = run(1)?;
    println!(
        "riemannian EM on R1xR3xS3: {} demos x 2000 samples = {} points, K = 10, threads = {}: \
         {it} iterations in {t100:.3} s wall / {c100:.2} s CPU (initialisation and final \
         evaluation included); per iteration {:.2} ms wall, {:.2} ms CPU; final mean \
         log-likelihood {ll:.6}; generator {t_gen:.3} s, DTW {t_dtw:.3} s wall / {c_dtw:.2} s CPU",
        demos.len(),
        points.len() / 8,
        rayon::current_num_threads(),
        (t100 - t1) / 99.0 * 1e3,
        (c100 - c1) / 99.0 * 1e3
    );
    Ok(())
}

/// Times `run` (wall and CPU) and prints the time per call of its `calls` calls, with the
/// checksum it returns (which keeps the work from being optimised away).
fn per_call(name: &str, calls: usize, run: impl FnOnce() -> f64) {
    let (t, c) = (Instant::now(), cpu());
    let acc = run();
    let per = (t.elapsed().as_secs_f64(), cpu() - c);
    println!(
        "{name}: {:.1} ns wall, {:.1} ns CPU per call ({acc:.3})",
        per.0 / calls as f64 * 1e9,
        per.1 / calls as f64 * 1e9
    );
}

/// Where the time of a Riemannian E-step goes (diagnostics for docs/learning.md).
fn micro() -> anyhow::Result<()> {
    use host_sim::learning::manifold::Manifold;
    let demos = generate(&DemoConfig {
        count: 100,
        samples: Some(2000),
        ..DemoConfig::default()
    })?;
    // Linear time normalisation instead of DTW: the same kind of data, without DTW's cost
    // in the profile.
    let mut points = Vec::new();
    for d in &demos {
        for (i, p) in d.poses.iter().enumerate() {
            points.push(i as f64 / (d.len() - 1) as f64);
            points.extend_from_slice(&p.to_array());
        }
    }
    let opts = EmOptions {
        max_iter: 30,
        ..pose_em_options(10, 0)
    };
    let (g, _) = fit(&TimePose, &points, &opts, |_, _| {})?;
    let n = points.len() / 8;
    let calls = n * g.len();
    let mut acc = 0.0;
    per_call("TimePose::log", calls, || {
        let mut u = [0.0; 7];
        for x in points.chunks_exact(8) {
            for m in g.means() {
                TimePose.log(m, x, &mut u);
                acc += u[5];
            }
        }
        acc
    });
    per_call("TimePose::log_tail", calls, || {
        let mut tail = [0.0; 3];
        for x in points.chunks_exact(8) {
            for m in g.means() {
                TimePose.log_tail(m, x, &mut tail);
                acc += tail[1];
            }
        }
        acc
    });
    // How many components are within 50 / 40 / 30 nats of each sample's best.
    let r = g.responsibilities(&points)?;
    for nats in [50.0f64, 40.0, 30.0] {
        let cut = (-nats).exp();
        let mut count = 0usize;
        for row in r.chunks_exact(g.len()) {
            let top = row.iter().copied().fold(0.0, f64::max);
            count += row.iter().filter(|&&v| v >= top * cut).count();
        }
        println!(
            "components within {nats} nats of the best: {:.2} per sample",
            count as f64 / n as f64
        );
    }
    let (t, c) = (Instant::now(), cpu());
    let e = g.e_step(&points)?;
    let reps: usize = std::env::var("REPS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5);
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()?;
        let (t, c) = (Instant::now(), cpu());
        for _ in 0..reps {
            pool.install(|| g.e_step(&points))?;
        }
        println!(
            "E-step with {threads} thread(s): {:.1} ms wall, {:.1} ms CPU",
            t.elapsed().as_secs_f64() * 1e3 / reps as f64,
            (cpu() - c) * 1e3 / reps as f64
        );
        let (t, c) = (Instant::now(), cpu());
        for _ in 0..reps {
            pool.install(|| g.log_likelihood(&points))?;
        }
        println!(
            "likelihood only with {threads} thread(s): {:.1} ms wall, {:.1} ms CPU",
            t.elapsed().as_secs_f64() * 1e3 / reps as f64,
            (cpu() - c) * 1e3 / reps as f64
        );
    }
    println!(
        "one E-step: {:.1} ms wall, {:.1} ms CPU (L = {:.6})",
        t.elapsed().as_secs_f64() * 1e3,
        (cpu() - c) * 1e3,
        e.log_likelihood
    );
    Ok(())
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("euclidean") => euclidean(Path::new(args.get(1).map_or("/tmp/em_bench", |s| s))),
        Some("riemannian") => riemannian(),
        Some("micro") => micro(),
        Some("table") => {
            let (t, c) = (Instant::now(), cpu());
            let table = host_sim::learning::cubesat::trajectory_table(0, 64)?;
            println!(
                "cubesat::trajectory_table(0, 64): {} samples in {:.3} s wall, {:.2} s CPU",
                table.len(),
                t.elapsed().as_secs_f64(),
                cpu() - c
            );
            Ok(())
        }
        _ => anyhow::bail!("usage: bench_em euclidean DIR | riemannian | table | micro"),
    }
}
