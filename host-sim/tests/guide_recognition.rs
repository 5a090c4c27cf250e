//! Guide recognition under human time laws (issue 18): demonstrations of one path with
//! different speeds, pauses and durations refine one guide; truly different paths (another
//! route around an obstacle, another end point, a path that stops half-way) create their own.
//! The phase of a new demonstration is its DTW alignment to each guide (`guides::phase`).

use std::path::Path;
use std::process::Command;

use host_sim::learning::guides::demos::{PathDemoConfig, TimeLawConfig, demonstrate};
use host_sim::learning::guides::gmr4::{GuideOptions, PathDemo, align, fit_guide};
use host_sim::learning::guides::library::Library;
use host_sim::learning::guides::phase::mean_path;
use nalgebra::Vector3;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

/// The path families: name and route (start, via points, end), metres.
fn families() -> Vec<(&'static str, Vec<[f64; 3]>)> {
    let arc: Vec<[f64; 3]> = (0..6)
        .map(|i| {
            let a = (-20.0 + 14.0 * f64::from(i)).to_radians();
            [0.35 * a.cos(), 0.35 * a.sin(), 0.25]
        })
        .collect();
    vec![
        // A straight reach, and the same line stopping half-way (another end point).
        (
            "reach",
            vec![
                [0.30, -0.30, 0.20],
                [0.45, -0.30, 0.20],
                [0.60, -0.30, 0.20],
            ],
        ),
        (
            "half-reach",
            vec![
                [0.30, -0.30, 0.20],
                [0.375, -0.30, 0.20],
                [0.45, -0.30, 0.20],
            ],
        ),
        ("arc", arc),
        // Around an obstacle at (0.55, 0.30): on its left and on its right.
        (
            "around-left",
            vec![
                [0.35, 0.30, 0.12],
                [0.47, 0.39, 0.12],
                [0.55, 0.42, 0.12],
                [0.63, 0.39, 0.12],
                [0.75, 0.30, 0.12],
            ],
        ),
        (
            "around-right",
            vec![
                [0.35, 0.30, 0.12],
                [0.47, 0.21, 0.12],
                [0.55, 0.18, 0.12],
                [0.63, 0.21, 0.12],
                [0.75, 0.30, 0.12],
            ],
        ),
        // A shared start, then up or down.
        (
            "split-up",
            vec![
                [0.40, -0.05, 0.35],
                [0.48, -0.05, 0.35],
                [0.55, -0.05, 0.37],
                [0.62, -0.05, 0.45],
            ],
        ),
        (
            "split-down",
            vec![
                [0.40, -0.05, 0.35],
                [0.48, -0.05, 0.35],
                [0.55, -0.05, 0.33],
                [0.62, -0.05, 0.25],
            ],
        ),
    ]
}

/// Warp exponents each family's demonstrations get (shuffled per family): the extremes
/// `s^0.7` and `s^1.4` always among them.
const GAMMAS: [f64; 4] = [0.7, 0.93, 1.17, 1.4];

fn human(gamma: f64, samples: usize) -> PathDemoConfig {
    PathDemoConfig {
        samples,
        via_sd: 0.003,
        timing: TimeLawConfig {
            warp: (gamma, gamma),
            ..TimeLawConfig::default()
        },
        ..PathDemoConfig::default()
    }
}

/// Symmetric Hausdorff distance between two sampled paths, m.
fn hausdorff(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    let one = |a: &[[f64; 3]], b: &[[f64; 3]]| {
        a.iter()
            .map(|p| {
                b.iter()
                    .map(|q| (Vector3::from(*p) - Vector3::from(*q)).norm())
                    .fold(f64::INFINITY, f64::min)
            })
            .fold(0.0, f64::max)
    };
    one(a, b).max(one(b, a))
}

/// Three seeds: time laws, scatter and the order of the 28 demonstrations all differ.
#[test]
fn one_guide_per_family_whatever_the_time_law() {
    for seed in [18, 19, 20] {
        eprintln!("== seed {seed}");
        recognise(seed);
    }
}

fn recognise(seed: u64) {
    let fams = families();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut demos: Vec<(usize, PathDemo)> = Vec::new();
    for (f, (name, route)) in fams.iter().enumerate() {
        let mut gammas = GAMMAS;
        gammas.shuffle(&mut rng);
        for (k, g) in gammas.iter().enumerate() {
            let stream = 1_000_000 * seed + 1000 * f as u64 + k as u64;
            let d = demonstrate(route, &human(*g, 600), stream, format!("{name}-{k}")).unwrap();
            demos.push((f, d));
        }
    }
    demos.shuffle(&mut rng);

    let tmp = tempfile::tempdir().unwrap();
    let mut lib = Library::open(tmp.path()).unwrap();
    let opts = GuideOptions::default();
    let c = 1.0 / 3.0;
    // Per guide (library order): the family of the demonstration that created it, and the
    // demonstrations it was given.
    let mut guide_family: Vec<usize> = Vec::new();
    let mut guide_demos: Vec<Vec<PathDemo>> = Vec::new();
    let mut confusion = vec![vec![0usize; fams.len()]; fams.len()];
    let (mut min_refine_best, mut max_refine_second, mut max_create_best) =
        (1e9f64, 0.0f64, 0.0f64);
    let mut min_margin = f64::INFINITY;
    let mut own_time_failures = 0;
    let mut refinements = 0;
    for (f, d) in &demos {
        let pts = d.points();
        // The same decision at the demonstration's own time (no DTW), for comparison.
        let own_best = if lib.entries().is_empty() {
            None
        } else {
            let (ml, _) = fit_guide(&pts, &opts).unwrap();
            let ml_ll = ml.log_likelihood(&pts).unwrap();
            lib.entries()
                .iter()
                .map(|e| (e.gmm.log_likelihood(&pts).unwrap() - ml_ll).exp())
                .reduce(f64::max)
        };
        let out = lib
            .add_demonstration(&pts, &d.name, None, &opts, c)
            .unwrap();
        let mut rel: Vec<f64> = out.candidates.iter().map(|(_, c)| c.relative).collect();
        rel.sort_by(|a, b| b.total_cmp(a));
        let best = rel.first().copied().unwrap_or(0.0);
        let second = rel.get(1).copied().unwrap_or(0.0);
        let g = lib
            .entries()
            .iter()
            .position(|e| e.file.name == out.name)
            .unwrap();
        if out.created {
            guide_family.push(*f);
            guide_demos.push(Vec::new());
            max_create_best = max_create_best.max(best);
        } else {
            refinements += 1;
            min_refine_best = min_refine_best.min(best);
            max_refine_second = max_refine_second.max(second);
            if let Some(m) = out.margin {
                assert!((m - best / second).abs() <= 1e-9 * m || second == 0.0);
                min_margin = min_margin.min(m);
            }
            if own_best.is_some_and(|r| r <= c) {
                own_time_failures += 1;
            }
        }
        guide_demos[g].push(d.clone());
        confusion[*f][guide_family[g]] += 1;
        let cats: Vec<String> = out
            .candidates
            .iter()
            .map(|(n, c)| format!("{n} {:.2e} {:?}", c.relative, c.plausibility))
            .collect();
        eprintln!(
            "{:<16} {} {:<8} best {best:.3e} second {second:.3e} own-time best {} | {}",
            d.name,
            if out.created { "created" } else { "refined" },
            out.name,
            own_best.map_or_else(|| "-".into(), |r| format!("{r:.2e}")),
            cats.join(", ")
        );
    }
    eprintln!("confusion (rows: family, columns: family of the guide chosen):");
    for (f, row) in confusion.iter().enumerate() {
        eprintln!("  {:<14} {row:?}", fams[f].0);
    }
    let correct: usize = (0..fams.len()).map(|f| confusion[f][f]).sum();
    let share = correct as f64 / demos.len() as f64;
    eprintln!(
        "{correct}/{} correct ({:.1} %); refinements: lowest best L^ {min_refine_best:.3}, \
         highest second-best L^ {max_refine_second:.2e}, smallest margin best/second \
         {min_margin:.2e}; creations: highest best L^ {max_create_best:.2e}; own-time phase \
         would have created instead of refining {own_time_failures}/{refinements}",
        demos.len(),
        100.0 * share
    );
    // One guide per family, ≥ 95 % of the demonstrations on their family's guide.
    let mut created = guide_family.clone();
    created.sort_unstable();
    assert_eq!(
        created,
        (0..fams.len()).collect::<Vec<_>>(),
        "{guide_family:?}"
    );
    assert!(share >= 0.95, "{share}");
    assert!(min_refine_best > c && max_create_best <= c);
    // The time laws are hard enough that the demonstration's own time would fail.
    assert!(own_time_failures > 0);

    // A refined guide's GMR path is within 5 mm (Hausdorff) of the batch fit on the same
    // demonstrations (DTW-aligned onto the median one, seed 001 §4.1.1).
    for (g, e) in lib.entries().iter().enumerate() {
        let ds = &guide_demos[g];
        if ds.len() < 2 {
            continue;
        }
        let (batch, _) = fit_guide(&align(ds).unwrap(), &opts).unwrap();
        let h = hausdorff(
            &mean_path(&e.gmm, 1000).unwrap(),
            &mean_path(&batch, 1000).unwrap(),
        );
        eprintln!(
            "{} ({} demonstrations): Hausdorff(incremental, batch) = {:.2} mm",
            e.file.name,
            ds.len(),
            1e3 * h
        );
        assert!(h < 0.005, "{}: {h}", e.file.name);
    }
}

fn write_csv(path: &Path, d: &PathDemo) {
    let mut s = String::from("t,x,y,z\n");
    let t = d.times.as_ref().unwrap();
    for (t, p) in t.iter().zip(&d.positions) {
        s.push_str(&format!("{t},{},{},{}\n", p[0], p[1], p[2]));
    }
    std::fs::write(path, s).unwrap();
}

fn cli(lib: &Path, args: &[&str]) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_host-sim"))
        .arg("guides")
        .arg("--library")
        .arg(lib)
        .args(args)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).unwrap()
}

/// `guides add` and `guides refine`: the same path at another speed refines, another path
/// creates, in both orders.
#[test]
fn cli_add_refines_same_path_at_another_speed_and_creates_for_another_path() {
    let tmp = tempfile::tempdir().unwrap();
    let lib = tmp.path().join("lib");
    let fams = families();
    let (left, right) = (&fams[3].1, &fams[4].1);
    let write = |route: &[[f64; 3]], gamma: f64, stream: u64, name: &str| {
        let d = demonstrate(route, &human(gamma, 800), stream, name.into()).unwrap();
        let p = tmp.path().join(format!("{name}.csv"));
        write_csv(&p, &d);
        p.to_str().unwrap().to_string()
    };
    let l_slow = write(left, 1.4, 1, "left-slow");
    let l_fast = write(left, 0.7, 2, "left-fast");
    let r_slow = write(right, 1.4, 3, "right-slow");
    let r_fast = write(right, 0.7, 4, "right-fast");
    let l_mid = write(left, 1.0, 5, "left-mid");
    let out = cli(&lib, &["add", &l_slow]);
    assert!(out.contains("created guide guide-1"), "{out}");
    let out = cli(&lib, &["add", &l_fast]);
    assert!(out.contains("refined guide guide-1 -> version 1"), "{out}");
    // The other route, though its start, end and speeds are those of the first.
    let out = cli(&lib, &["add", &r_fast]);
    assert!(out.contains("created guide guide-2"), "{out}");
    assert!(out.contains("guide-1: relative likelihood") && out.contains("NotPlausible"));
    let out = cli(&lib, &["add", &r_slow]);
    assert!(out.contains("refined guide guide-2 -> version 1"), "{out}");
    let out = cli(&lib, &["add", &l_mid]);
    assert!(out.contains("refined guide guide-1 -> version 2"), "{out}");
    let out = cli(&lib, &["refine", "guide-2", &r_fast]);
    assert!(out.contains("refined guide guide-2 -> version 2"), "{out}");
    let out = cli(&lib, &["list"]);
    assert!(out.contains("guide-1  version 2 of 3  M = 2400"), "{out}");
    assert!(!out.contains("guide-3"), "{out}");
}
