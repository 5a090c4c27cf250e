//! The campaign statistics against an independent reference (scipy 1.17 / statsmodels / numpy,
//! `tests/reference/gen_campaign_stats_refs.py`), the bootstrap's properties, and the plots
//! written to files.

use host_sim::campaign::plots::{
    ConditionSeries, PairedSeries, PlotError, paired_differences, success_bars, time_box_strip,
};
use host_sim::campaign::stats::{
    self, Statistic, StatsError, WilcoxonMethod, bootstrap_ci, describe, hodges_lehmann,
    mcnemar_exact, normal_cdf, normal_quantile, paired_bootstrap, sign_test, wilcoxon_signed_rank,
    wilson,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;

fn refs() -> Value {
    serde_json::from_str(include_str!("data/campaign_stats_refs.json")).expect("reference JSON")
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn fs(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(f).collect()
}

/// `|got − want| ≤ rel |want|`, or ≤ 1e-300 at 0; returns the relative error seen.
fn check(what: &str, got: f64, want: f64, rel: f64) -> f64 {
    let err = if want == 0.0 {
        got.abs()
    } else {
        ((got - want) / want).abs()
    };
    assert!(
        err <= rel || (want == 0.0 && got.abs() <= 1e-300),
        "{what}: got {got:e}, want {want:e} (rel. error {err:e} > {rel:e})"
    );
    err
}

#[test]
fn normal_quantile_and_cdf_match_scipy_special() {
    let r = refs();
    let mut worst = 0.0f64;
    let mut worst_q = 0.0f64;
    for c in r["normal_quantile"].as_array().unwrap() {
        let (p, z) = (f(&c["p"]), f(&c["z"]));
        let got = normal_quantile(p).unwrap();
        if z == 0.0 {
            assert_eq!(got, 0.0);
        } else {
            worst_q = worst_q.max(check(&format!("ndtri({p})"), got, z, 1e-14));
        }
    }
    for c in r["normal_cdf"].as_array().unwrap() {
        let (x, p) = (f(&c["x"]), f(&c["p"]));
        // Φ's relative condition number is about x² in the tail.
        let tol = 1e-15 * (8.0 + x * x);
        worst = worst.max(check(&format!("ndtr({x})"), normal_cdf(x), p, tol));
    }
    println!("normal: worst relative error quantile {worst_q:e}, cdf {worst:e}");
}

#[test]
fn wilson_matches_statsmodels() {
    let r = refs();
    let mut worst = 0.0f64;
    for c in r["wilson"].as_array().unwrap() {
        let (k, n, level) = (
            c["successes"].as_u64().unwrap(),
            c["n"].as_u64().unwrap(),
            f(&c["level"]),
        );
        let iv = wilson(k, n, level).unwrap();
        let what = format!("wilson({k}, {n}, {level})");
        assert_eq!(iv.estimate, k as f64 / n as f64);
        assert_eq!(iv.level, level);
        // statsmodels' lower bound at 0 successes is a rounding residue of ~1e-17, ours is 0.
        for (got, want, side) in [(iv.lo, f(&c["lo"]), "lo"), (iv.hi, f(&c["hi"]), "hi")] {
            if want.abs() < 1e-15 || (1.0 - want).abs() < 1e-15 {
                assert!((got - want).abs() < 1e-15, "{what} {side}: {got} vs {want}");
            } else {
                worst = worst.max(check(&format!("{what} {side}"), got, want, 1e-9));
            }
        }
    }
    println!("wilson: worst relative error {worst:e}");
}

#[test]
fn wilcoxon_matches_scipy_auto() {
    let r = refs();
    let (mut worst_exact, mut worst_normal) = (0.0f64, 0.0f64);
    for c in r["wilcoxon"].as_array().unwrap() {
        let label = c["label"].as_str().unwrap();
        let d = fs(&c["diffs"]);
        let w = wilcoxon_signed_rank(&d).unwrap();
        let method = match c["method"].as_str().unwrap() {
            "Exact" => WilcoxonMethod::Exact,
            "Permutation" => WilcoxonMethod::Permutation,
            "Normal" => WilcoxonMethod::Normal,
            m => panic!("{label}: method {m}"),
        };
        assert_eq!(w.method, method, "{label}");
        assert_eq!(w.n_used as u64, c["n_used"].as_u64().unwrap(), "{label}");
        assert_eq!(w.n_zero as u64, c["n_zero"].as_u64().unwrap(), "{label}");
        // Rank sums are half-integers: exact.
        assert_eq!(w.w_plus, f(&c["w_plus"]), "{label}");
        assert_eq!(w.w_minus, f(&c["w_minus"]), "{label}");
        assert_eq!(w.statistic, f(&c["statistic"]), "{label}");
        let p = f(&c["pvalue"]);
        match method {
            WilcoxonMethod::Normal => {
                let z = f(&c["z"]);
                worst_normal = worst_normal.max(check(label, w.z.unwrap(), z, 1e-12));
                worst_normal = worst_normal.max(check(label, w.p_two_sided, p, 1e-9));
            }
            _ => {
                assert!(w.z.is_none(), "{label}");
                worst_exact = worst_exact.max(check(label, w.p_two_sided, p, 1e-12));
            }
        }
        check(
            &format!("{label} HL"),
            hodges_lehmann(&d).unwrap(),
            f(&c["hodges_lehmann"]),
            1e-12,
        );
        check(
            &format!("{label} median"),
            stats::median(&d).unwrap(),
            f(&c["median"]),
            1e-12,
        );
    }
    println!("wilcoxon: worst relative error exact {worst_exact:e}, normal {worst_normal:e}");
}

#[test]
fn describe_matches_numpy() {
    let r = refs();
    let mut worst = 0.0f64;
    for c in r["describe"].as_array().unwrap() {
        let xs = fs(&c["xs"]);
        let s = describe(&xs).unwrap();
        assert_eq!(s.n as u64, c["n"].as_u64().unwrap());
        let what = format!("describe n={}", s.n);
        for (got, key) in [
            (s.mean, "mean"),
            (s.median, "median"),
            (s.q1, "q1"),
            (s.q3, "q3"),
            (s.min, "min"),
            (s.max, "max"),
        ] {
            worst = worst.max(check(&format!("{what} {key}"), got, f(&c[key]), 1e-9));
        }
        match (s.sd, c["sd"].as_f64()) {
            (Some(sd), Some(want)) => {
                worst = worst.max(check(&format!("{what} sd"), sd, want, 1e-9));
            }
            (None, None) => {}
            (got, want) => panic!("{what} sd: {got:?} vs {want:?}"),
        }
    }
    println!("describe: worst relative error {worst:e}");
}

#[test]
fn mcnemar_matches_scipy_binomtest() {
    let r = refs();
    let mut worst = 0.0f64;
    for c in r["mcnemar"].as_array().unwrap() {
        let (b, cc) = (c["b"].as_u64().unwrap(), c["c"].as_u64().unwrap());
        let p = mcnemar_exact(b, cc).unwrap();
        worst = worst.max(check(
            &format!("mcnemar({b}, {cc})"),
            p,
            f(&c["pvalue"]),
            1e-12,
        ));
    }
    println!("mcnemar: worst relative error {worst:e}");
    assert_eq!(mcnemar_exact(0, 0), Err(StatsError::NoDiscordant));
    // The sign test is McNemar's test on the signs.
    let s = sign_test(&[1.0, -2.0, 0.0, 3.0, 4.0, 0.5]).unwrap();
    assert_eq!((s.n_pos, s.n_neg, s.n_zero), (4, 1, 1));
    assert_eq!(s.p_two_sided, mcnemar_exact(4, 1).unwrap());
}

// ------------------------------------------------------------------------------------------
// Bootstrap: properties, not a reference
// ------------------------------------------------------------------------------------------

fn lognormal_sample(n: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            // Box–Muller: times around 20 s, right-skewed.
            let (u1, u2): (f64, f64) = (rng.r#gen::<f64>().max(1e-300), rng.r#gen());
            let z = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
            20.0 * (0.4 * z).exp()
        })
        .collect()
}

#[test]
fn bootstrap_is_seeded_contains_the_statistic_and_narrows_with_n() {
    let xs = lognormal_sample(40, 1);
    for stat in [Statistic::Mean, Statistic::Median] {
        let a = bootstrap_ci(&xs, stat, 2000, 0.95, 7).unwrap();
        let b = bootstrap_ci(&xs, stat, 2000, 0.95, 7).unwrap();
        assert_eq!(a, b, "{stat:?}: same seed, same interval");
        let c = bootstrap_ci(&xs, stat, 2000, 0.95, 8).unwrap();
        assert_ne!(a, c, "{stat:?}: another seed, another resampling");
        let want = match stat {
            Statistic::Mean => describe(&xs).unwrap().mean,
            Statistic::Median => describe(&xs).unwrap().median,
        };
        assert_eq!(a.estimate, want);
        assert!(a.lo < a.estimate && a.estimate < a.hi, "{stat:?}: {a:?}");
        // A lower level gives a nested, narrower interval (same resamples).
        let n80 = bootstrap_ci(&xs, stat, 2000, 0.8, 7).unwrap();
        assert!(
            a.lo <= n80.lo && n80.hi <= a.hi,
            "{stat:?}: {n80:?} within {a:?}"
        );
        // Four times the data: about half the width (1/√n); demand at least a third narrower.
        let big = lognormal_sample(640, 2);
        let w = bootstrap_ci(&big, stat, 2000, 0.95, 7).unwrap();
        let wide = bootstrap_ci(&lognormal_sample(40, 2), stat, 2000, 0.95, 7).unwrap();
        assert!(
            (w.hi - w.lo) < 0.67 * (wide.hi - wide.lo),
            "{stat:?}: n=640 {w:?} vs n=40 {wide:?}"
        );
    }
}

#[test]
fn bootstrap_mean_interval_covers_like_a_95_percent_interval() {
    // 200 samples of n = 30 from a normal with mean 5: the 95 % percentile interval covers 5 in
    // about 93–95 % of them (slight under-coverage at small n); allow 85–99 %.
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let mut covered = 0;
    for k in 0..200 {
        let xs: Vec<f64> = (0..30)
            .map(|_| {
                let (u1, u2): (f64, f64) = (rng.r#gen::<f64>().max(1e-300), rng.r#gen());
                5.0 + (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
            })
            .collect();
        let iv = bootstrap_ci(&xs, Statistic::Mean, 500, 0.95, k).unwrap();
        if iv.lo <= 5.0 && 5.0 <= iv.hi {
            covered += 1;
        }
    }
    assert!((170..=198).contains(&covered), "covered {covered} of 200");
}

#[test]
fn paired_bootstrap_is_the_bootstrap_of_the_mean_difference() {
    let a = lognormal_sample(30, 3);
    let d: Vec<f64> = a
        .iter()
        .enumerate()
        .map(|(i, x)| x * 0.1 - 1.0 + (i % 3) as f64)
        .collect();
    let p = paired_bootstrap(&d, 1000, 0.9, 11).unwrap();
    assert_eq!(p, bootstrap_ci(&d, Statistic::Mean, 1000, 0.9, 11).unwrap());
    assert_eq!(p.level, 0.9);
    assert!(p.lo < p.estimate && p.estimate < p.hi);
    assert_eq!(paired_bootstrap(&[], 10, 0.9, 1), Err(StatsError::Empty));
    assert!(matches!(
        paired_bootstrap(&[1.0, f64::NAN], 10, 0.9, 1),
        Err(StatsError::NonFinite { index: 1, .. })
    ));
}

// ------------------------------------------------------------------------------------------
// Plots
// ------------------------------------------------------------------------------------------

fn conditions() -> Vec<ConditionSeries> {
    let spec = [
        ("baseline", 18u64, 20u64, 1u64),
        ("guided", 20, 20, 2),
        ("no-vision", 0, 20, 3),
    ];
    spec.iter()
        .map(|&(name, k, n, seed)| {
            let mut times = lognormal_sample(k as usize, seed);
            if let Some(t) = times.first_mut() {
                *t *= 3.0; // an outlier beyond the whiskers
            }
            ConditionSeries {
                name: name.to_owned(),
                times,
                successes: k,
                n,
                ci: wilson(k, n, 0.95).unwrap(),
            }
        })
        .collect()
}

fn read(path: &std::path::Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn plots_write_svg_with_every_condition() {
    let dir = tempfile::tempdir().unwrap();
    let cs = conditions();

    let p = dir.path().join("times.svg");
    time_box_strip(&p, "Completion time per condition", &cs).unwrap();
    let svg = read(&p);
    assert!(
        svg.starts_with("<svg") && svg.len() > 1000,
        "{} bytes",
        svg.len()
    );
    for c in &cs {
        assert!(svg.contains(&c.name), "times.svg lacks {}", c.name);
    }
    assert!(svg.contains("<circle"), "points drawn");

    let p = dir.path().join("success.svg");
    success_bars(&p, "Success rate", &cs).unwrap();
    let svg = read(&p);
    for c in &cs {
        assert!(svg.contains(&c.name), "success.svg lacks {}", c.name);
    }
    assert!(svg.contains("18/20") && svg.contains("0/20"));

    let pairs = vec![
        PairedSeries {
            a: "guided".into(),
            b: "baseline".into(),
            diffs: lognormal_sample(18, 5).iter().map(|x| x - 21.0).collect(),
        },
        PairedSeries {
            a: "shared-control".into(),
            b: "teleop".into(),
            diffs: vec![],
        },
    ];
    let p = dir.path().join("paired.svg");
    paired_differences(&p, "Per-seed differences", &pairs).unwrap();
    let svg = read(&p);
    for name in ["guided", "baseline", "shared-control", "teleop"] {
        assert!(svg.contains(name), "paired.svg lacks {name}");
    }
}

#[test]
fn plots_refuse_bad_input_with_typed_errors() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("x.svg");
    assert!(matches!(
        time_box_strip(&p, "t", &[]),
        Err(PlotError::Empty)
    ));
    assert!(matches!(success_bars(&p, "t", &[]), Err(PlotError::Empty)));
    assert!(matches!(
        paired_differences(&p, "t", &[]),
        Err(PlotError::Empty)
    ));

    let mut cs = conditions();
    cs[1].times[2] = f64::NAN;
    assert!(matches!(
        time_box_strip(&p, "t", &cs),
        Err(PlotError::NonFinite { index: 2, .. })
    ));
    let mut cs = conditions();
    cs[0].n = 0;
    assert!(matches!(
        success_bars(&p, "t", &cs),
        Err(PlotError::BadCount { .. })
    ));
    let mut cs = conditions();
    cs[2].ci.hi = f64::NAN;
    assert!(matches!(
        success_bars(&p, "t", &cs),
        Err(PlotError::BadInterval { .. })
    ));
    let pairs = [PairedSeries {
        a: "a".into(),
        b: "b".into(),
        diffs: vec![1.0, f64::INFINITY],
    }];
    assert!(matches!(
        paired_differences(&p, "t", &pairs),
        Err(PlotError::NonFinite { .. })
    ));
    // A directory that does not exist: plotters' error, typed, with the path.
    let bad = dir.path().join("missing").join("x.svg");
    match time_box_strip(&bad, "t", &conditions()) {
        Err(PlotError::Draw { path, .. }) => assert_eq!(path, bad),
        other => panic!("{other:?}"),
    }
}
