//! The library of guides (seed 001, issue 9, host half): GMR and incremental EM against an
//! independent numpy/`gmr` reference (`tests/reference/gen_guide_refs.py`), incremental vs
//! batch EM, the refine-or-create decision of eq. 36–40, revert, crash safety, CLI, bad
//! input.

mod support;

use std::path::Path;
use std::process::Command;

use host_sim::learning::LearnError;
use host_sim::learning::em::Gmm;
use host_sim::learning::guides::cluster::{Choice, Plausibility, decide};
use host_sim::learning::guides::demos::{PathDemoConfig, TimeLawConfig, demonstration};
use host_sim::learning::guides::gmr4::{
    self, GuideOptions, PathDemo, R4, decode_table, fit_guide, read_path_demo,
};
use host_sim::learning::guides::incremental::refine;
use host_sim::learning::guides::init_default;
use host_sim::learning::guides::library::Library;
use host_sim::learning::manifold::Euclidean;
use host_sim::scenario::pick_place::{PickPlaceLayout, PlaceBox};
use nalgebra::Vector3;
use serde_json::Value;
use support::{dmat, mat, vecf};

fn refs() -> Value {
    serde_json::from_str(include_str!("data/guide_refs.json")).expect("reference JSON")
}

/// The rows of a JSON matrix, concatenated (a demonstration's points).
fn flat(v: &Value) -> Vec<f64> {
    mat(v).concat()
}

fn gmm_of(priors: &Value, means: &Value, covs: &Value) -> Gmm<Euclidean> {
    Gmm::new(
        R4,
        vecf(priors),
        mat(means),
        covs.as_array().unwrap().iter().map(dmat).collect(),
    )
    .unwrap()
}

#[test]
fn gmr_mean_derivative_and_eq17_match_the_gmr_package() {
    let r = refs();
    let g = gmm_of(&r["priors"], &r["means"], &r["covariances"]);
    for case in r["gmr"].as_array().unwrap() {
        let s = case["s"].as_f64().unwrap();
        let m = gmr4::mean(&g, s).unwrap();
        let want = vecf(&case["mean"]);
        for i in 0..3 {
            assert!(
                (m[i] - want[i]).abs() < 1e-10,
                "s {s}: mean {m} vs {want:?}"
            );
        }
        let c = gmr4::covariance(&g, s).unwrap();
        let wc = dmat(&case["cov_eq17"]);
        for i in 0..3 {
            for j in 0..3 {
                assert!((c[(i, j)] - wc[(i, j)]).abs() < 1e-12 + 1e-9 * wc[(i, j)].abs());
            }
        }
        // The analytic derivative against central differences of gmr's predict.
        let d = gmr4::derivative(&g, s).unwrap();
        let fd = Vector3::from_vec(vecf(&case["dmean_fd"]));
        assert!(
            (d - fd).norm() < 1e-6 * (1.0 + fd.norm()),
            "s {s}: {d} vs {fd}"
        );
    }
    // Eq. 11 of the new demonstration, the building block of the relative likelihood.
    let new: Vec<f64> = flat(&r["new_demo"]);
    let ll = g.log_likelihood(&new).unwrap();
    let want = r["new_demo_score"].as_f64().unwrap();
    assert!((ll - want).abs() < 1e-10 * want.abs(), "{ll} vs {want}");
}

#[test]
fn incremental_em_matches_the_numpy_reference() {
    let r = refs();
    let g = gmm_of(&r["priors"], &r["means"], &r["covariances"]);
    let inc = &r["incremental"];
    let new: Vec<f64> = flat(&r["new_demo"]);
    let opts = GuideOptions {
        components: 5,
        reg_covar: inc["reg_covar"].as_f64().unwrap(),
        stop: 0.0,
        max_iter: inc["iterations"].as_u64().unwrap() as usize,
    };
    let m_old = inc["old_samples"].as_u64().unwrap();
    let (got, m, rep) = refine(&g, m_old, &new, &opts).unwrap();
    assert_eq!(m, m_old + 200);
    assert_eq!(rep.iterations, 3);
    let want = gmm_of(&inc["priors"], &inc["means"], &inc["covariances"]);
    for k in 0..5 {
        assert!((got.priors()[k] - want.priors()[k]).abs() < 1e-10);
        for i in 0..4 {
            assert!((got.means()[k][i] - want.means()[k][i]).abs() < 1e-10);
        }
        let dc = &got.covariances()[k] - &want.covariances()[k];
        assert!(dc.abs().max() < 1e-12, "component {k}: {dc}");
    }
}

fn cfg(samples: usize, seed: u64) -> PathDemoConfig {
    PathDemoConfig {
        samples,
        seed,
        ..PathDemoConfig::default()
    }
}

/// Incremental EM on demonstrations of one distribution stays close to batch EM on all of
/// them. Metric: the largest distance between the two guides' mean paths `f(s)` over 101
/// phases, and the difference of their mean log-likelihoods (eq. 11) on all the data.
/// Measured (5 demonstrations × 500 samples per box, K = 10, C = 0.01): at most 4.8 mm and
/// 0.011 nats. Bounds: 1 cm (the covariance floor; the demonstrator's via-point scatter is
/// 6 mm per axis) and 0.1 nats per sample (the relative likelihood of eq. 36 between the two
/// stays above e^-0.1 = 0.90, "very plausible"). The demonstrator keeps one time law here:
/// both EMs get the same points at their own time, and what is compared is the EM; time laws
/// that vary are the DTW phase's business (`tests/guide_recognition.rs`).
#[test]
fn incremental_em_stays_close_to_batch_em() {
    let layout = PickPlaceLayout::default();
    let opts = GuideOptions::default();
    let steady = PathDemoConfig {
        timing: TimeLawConfig::steady(),
        ..cfg(500, 11)
    };
    for bi in 0..3 {
        let demos: Vec<Vec<f64>> = (0..5)
            .map(|i| demonstration(&layout, bi, &steady, i).unwrap().points())
            .collect();
        let all: Vec<f64> = demos.concat();
        let (batch, _) = fit_guide(&all, &opts).unwrap();
        let (mut inc, _) = fit_guide(&demos[0], &opts).unwrap();
        let mut m = 500;
        for d in &demos[1..] {
            let (g, m2, _) = refine(&inc, m, d, &opts).unwrap();
            inc = g;
            m = m2;
        }
        assert_eq!(m, 2500);
        let worst = (0..=100)
            .map(|i| {
                let s = i as f64 / 100.0;
                (gmr4::mean(&inc, s).unwrap() - gmr4::mean(&batch, s).unwrap()).norm()
            })
            .fold(0.0, f64::max);
        let dll = batch.log_likelihood(&all).unwrap() - inc.log_likelihood(&all).unwrap();
        eprintln!("box {bi}: max |f_inc - f_batch| = {worst:.4} m, L_batch - L_inc = {dll:.4}");
        assert!(worst < 0.01, "box {bi}: {worst}");
        assert!(dll.abs() < 0.1, "box {bi}: {dll}");
    }
}

fn small_library(dir: &Path) -> Library {
    let mut lib = Library::open(dir).unwrap();
    init_default(
        &mut lib,
        &PickPlaceLayout::default(),
        3,
        &cfg(500, 0),
        &GuideOptions::default(),
    )
    .unwrap();
    lib
}

#[test]
fn existing_path_refines_and_new_path_creates() {
    let tmp = tempfile::tempdir().unwrap();
    let mut lib = small_library(tmp.path());
    let layout = PickPlaceLayout::default();
    let opts = GuideOptions::default();
    // A new demonstration of the brown path (another seed): brown is very plausible (eq. 38)
    // and refined; the other two are not plausible (eq. 40).
    let d = demonstration(&layout, 1, &cfg(500, 99), 0).unwrap();
    let out = lib
        .add_demonstration(&d.points(), &d.name, None, &opts, 1.0 / 3.0)
        .unwrap();
    assert!(!out.created);
    assert_eq!(out.name, "brown");
    assert_eq!(out.version, 3);
    for (n, c) in &out.candidates {
        let want = if n == "brown" {
            Plausibility::VeryPlausible
        } else {
            Plausibility::NotPlausible
        };
        assert_eq!(c.plausibility, want, "{n}: {}", c.relative);
    }
    // A path to a fourth place (a shelf on the other side): no guide is plausible, θ_ML
    // becomes a new guide.
    let mut other = layout.clone();
    other.boxes[0] = PlaceBox {
        name: "shelf",
        centre: [0.60, -0.70, 0.0],
        half: [0.08, 0.08, 0.10],
        drop: [0.60, -0.70, 0.15],
        via: vec![[0.55, -0.45, 0.25], [0.60, -0.62, 0.25]],
    };
    let d = demonstration(&other, 0, &cfg(500, 5), 0).unwrap();
    let out = lib
        .add_demonstration(&d.points(), &d.name, Some("shelf"), &opts, 1.0 / 3.0)
        .unwrap();
    assert!(out.created);
    assert_eq!(out.name, "shelf");
    assert!(out.candidates.iter().all(|(_, c)| c.relative <= 0.1));
    assert_eq!(lib.entries().len(), 4);
    // The new guide is θ_ML itself and reproduces the demonstration's path.
    let g = &lib.get("shelf").unwrap().gmm;
    let end = gmr4::mean(g, 1.0).unwrap();
    assert!((end - Vector3::from(other.boxes[0].drop)).norm() < 0.01);
    // The threshold decides: with c just above brown's relative likelihood, the same brown
    // demonstration creates a guide instead.
    let d = demonstration(&layout, 1, &cfg(500, 98), 0).unwrap();
    let guides: Vec<&Gmm<Euclidean>> = lib.entries().iter().map(|e| &e.gmm).collect();
    let dec = decide(&guides, &d.points(), &opts, 1.0 / 3.0).unwrap();
    assert_eq!(dec.choice, Choice::Refine { index: 1 });
    let r = dec.candidates[1].relative;
    let dec = decide(&guides, &d.points(), &opts, r.min(0.999) * 1.0001).unwrap();
    if r < 0.999 {
        assert_eq!(dec.choice, Choice::Create);
    }
}

#[test]
fn revert_restores_the_exact_original_parameters() {
    let tmp = tempfile::tempdir().unwrap();
    let lib = small_library(tmp.path());
    let v0 = lib.get("blue").unwrap().file.versions[0].clone();
    let v1 = lib.get("blue").unwrap().file.versions[1].clone();
    drop(lib);
    // From disk, in a new process' worth of state.
    let mut lib = Library::open(tmp.path()).unwrap();
    assert_ne!(lib.get("blue").unwrap().gmm, v0.gmm().unwrap());
    assert_eq!(lib.revert("blue", None).unwrap(), 3);
    let bits = |v: &host_sim::learning::guides::library::GuideVersion| {
        let mut b: Vec<u64> = v.priors.iter().map(|x| x.to_bits()).collect();
        b.extend(v.means.iter().flatten().map(|x| x.to_bits()));
        b.extend(v.covariances.iter().flatten().map(|x| x.to_bits()));
        b.push(v.samples);
        b
    };
    let lib = Library::open(tmp.path()).unwrap();
    let e = lib.get("blue").unwrap();
    assert_eq!(bits(e.file.current()), bits(&v0));
    assert_eq!(e.gmm, v0.gmm().unwrap());
    assert_eq!(e.file.versions.len(), 4);
    let mut lib = lib;
    assert_eq!(lib.revert("blue", Some(1)).unwrap(), 4);
    assert_eq!(bits(lib.get("blue").unwrap().file.current()), bits(&v1));
    assert!(matches!(
        lib.revert("blue", Some(9)),
        Err(LearnError::UnknownVersion {
            version: 9,
            last: 4,
            ..
        })
    ));
    assert!(matches!(
        lib.revert("nope", None),
        Err(LearnError::UnknownGuide(_))
    ));
}

#[test]
fn interrupted_writes_lose_no_guide() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let mut lib = small_library(dir);
    let layout = PickPlaceLayout::default();
    let opts = GuideOptions::default();
    let d = demonstration(&layout, 0, &cfg(500, 3), 7).unwrap();
    let (g, _) = fit_guide(&d.points(), &opts).unwrap();
    // 1. The index write of a new guide fails half-way: the guide file is there, the index
    //    is the old one plus a half-written temporary; reopening recovers the guide.
    lib.inject_write_failure("index.json");
    assert!(matches!(
        lib.create("extra", &g, 500, "x".into()),
        Err(LearnError::Io { .. })
    ));
    assert!(dir.join(".index.json.tmp").exists());
    let idx = std::fs::read_to_string(dir.join("index.json")).unwrap();
    assert!(!idx.contains("extra"));
    let mut lib = Library::open(dir).unwrap();
    assert_eq!(lib.recovered(), ["extra".to_string()]);
    let names: Vec<&str> = lib.entries().iter().map(|e| e.file.name.as_str()).collect();
    assert_eq!(names, ["blue", "brown", "black", "extra"]);
    assert_eq!(lib.get("extra").unwrap().gmm, g);
    // 2. A refinement's guide-file write fails: the old file (all versions) is intact and
    //    the library in memory did not change.
    let before = std::fs::read(dir.join("blue.guide.json")).unwrap();
    let (r, m, _) = lib.refine_guide_points("blue", &d.points(), &opts).unwrap();
    lib.inject_write_failure("blue.guide.json");
    assert!(lib.update("blue", &r, m, "y".into()).is_err());
    assert_eq!(std::fs::read(dir.join("blue.guide.json")).unwrap(), before);
    assert_eq!(lib.get("blue").unwrap().file.versions.len(), 3);
    // The next write succeeds over the leftover temporary file.
    assert_eq!(lib.update("blue", &r, m, "y".into()).unwrap(), 3);
    // 3. Garbage temporary files are ignored.
    std::fs::write(dir.join(".black.guide.json.tmp"), b"{ half").unwrap();
    let lib = Library::open(dir).unwrap();
    assert_eq!(lib.entries().len(), 4);
    assert!(lib.recovered().is_empty());
    // 4. A corrupt guide file is a typed error naming it, and is left as it was.
    std::fs::write(
        dir.join("brown.guide.json"),
        b"{\"format\": 1, \"name\": \"br",
    )
    .unwrap();
    match Library::open(dir) {
        Err(LearnError::CorruptLibrary { path, .. }) => {
            assert!(path.ends_with("brown.guide.json"))
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(
        std::fs::read(dir.join("brown.guide.json")).unwrap(),
        b"{\"format\": 1, \"name\": \"br"
    );
    std::fs::write(dir.join("index.json"), b"not json").unwrap();
    assert!(matches!(
        Library::open(dir),
        Err(LearnError::CorruptLibrary { path, .. }) if path.ends_with("index.json")
    ));
}

#[test]
fn bad_demonstration_files_are_typed_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let w = |name: &str, text: &str| {
        let p = tmp.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let p = w("nocol.csv", "x,y\n1,2\n3,4\n");
    assert!(matches!(
        read_path_demo(&p),
        Err(LearnError::BadHeader { .. })
    ));
    let p = w("nan.csv", "x,y,z\n1,2,3\n1,2,abc\n");
    assert!(matches!(
        read_path_demo(&p),
        Err(LearnError::Csv { line: 3, .. })
    ));
    let p = w("time.csv", "t,x,y,z\n0,1,2,3\n1,1,2,3\n1,1,2,3\n");
    assert!(matches!(
        read_path_demo(&p),
        Err(LearnError::TimeNotIncreasing { line: 4, .. })
    ));
    let p = w("short.csv", "x,y,z\n1,2,3\n");
    assert!(matches!(
        read_path_demo(&p),
        Err(LearnError::TooFewSamples { .. })
    ));
    let p = w("ok.csv", "z,y,x\n3,2,1\n6,5,4\n9,8,7\n");
    let d: PathDemo = read_path_demo(&p).unwrap();
    assert_eq!(d.positions[1], [4.0, 5.0, 6.0]);
    assert_eq!(d.points()[4 * 2 + 3], 1.0);
    // Too few samples for K = 10 Gaussians.
    assert!(matches!(
        fit_guide(&d.points(), &GuideOptions::default()),
        Err(LearnError::TooFewSamples { .. })
    ));
}

fn cli(lib: &Path, args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_host-sim"))
        .arg("guides")
        .arg("--library")
        .arg(lib)
        .args(args)
        .output()
        .unwrap()
}

fn ok(o: &std::process::Output) -> String {
    assert!(
        o.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout.clone()).unwrap()
}

#[test]
fn cli_end_to_end() {
    let tmp = tempfile::tempdir().unwrap();
    let lib = tmp.path().join("lib");
    let demos = tmp.path().join("demos");
    let d = demos.to_str().unwrap();
    ok(&cli(
        &lib,
        &["demos", "--out", d, "--per-box", "2", "--samples", "400"],
    ));
    let add = |f: &str| cli(&lib, &["add", demos.join(f).to_str().unwrap()]);
    let out = ok(&add("blue-0.csv"));
    assert!(out.contains("created guide guide-1"), "{out}");
    let out = ok(&add("black-0.csv"));
    assert!(out.contains("created guide guide-2"), "{out}");
    let out = ok(&add("blue-1.csv"));
    assert!(out.contains("refined guide guide-1 -> version 1"), "{out}");
    assert!(out.contains("guide-1: relative likelihood"), "{out}");
    assert!(
        out.contains("VeryPlausible") && out.contains("NotPlausible"),
        "{out}"
    );
    let out = ok(&cli(
        &lib,
        &[
            "refine",
            "guide-2",
            demos.join("black-1.csv").to_str().unwrap(),
        ],
    ));
    assert!(out.contains("refined guide guide-2 -> version 1"), "{out}");
    let out = ok(&cli(&lib, &["list"]));
    assert!(out.contains("guide-1  version 1 of 2  M = 800"), "{out}");
    let out = ok(&cli(&lib, &["revert", "guide-1"]));
    assert!(out.contains("version 2 = version 0"), "{out}");
    let x = tmp.path().join("export");
    ok(&cli(&lib, &["export", "--out", x.to_str().unwrap()]));
    let table = decode_table(&std::fs::read(x.join("guide-0.bin")).unwrap()).unwrap();
    assert_eq!(table.len(), 64);
    // Reverted to version 0: the exported table is θ_ML of blue-0.csv's GMR.
    let blue0 = read_path_demo(&demos.join("blue-0.csv")).unwrap();
    let end = blue0.positions[blue0.positions.len() - 1];
    for (m, e) in table[63].mean.iter().zip(end) {
        assert!((f64::from(*m) - e).abs() < 0.01);
    }
    let manifest: Value =
        serde_json::from_str(&std::fs::read_to_string(x.join("guides.json")).unwrap()).unwrap();
    assert_eq!(manifest["guides"][1]["name"], "guide-2");
    assert_eq!(manifest["guides"][1]["bytes"], 1 + 52 * 64);
    ok(&cli(
        &lib,
        &["export", "--out", x.to_str().unwrap(), "--format", "json"],
    ));
    // Typed errors surface with the file and line.
    let bad = tmp.path().join("bad.csv");
    std::fs::write(&bad, "x,y,z\n1,2,3\n1,2\n").unwrap();
    let o = add(bad.to_str().unwrap());
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bad.csv:3"), "{err}");
    let o = cli(&lib, &["revert", "guide-9"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("no guide named `guide-9`"));
    let o = cli(
        &lib,
        &["export", "--out", x.to_str().unwrap(), "--samples", "65"],
    );
    assert!(!o.status.success());
}

#[test]
fn init_default_builds_three_guides_by_incremental_training() {
    let tmp = tempfile::tempdir().unwrap();
    let lib = small_library(tmp.path());
    let layout = PickPlaceLayout::default();
    for (e, b) in lib.entries().iter().zip(&layout.boxes) {
        assert_eq!(e.file.name, b.name);
        assert_eq!(e.file.versions.len(), 3);
        assert_eq!(e.file.current().samples, 1500);
        // The guide ends at the drop point and its table fits the firmware.
        let end = gmr4::mean(&e.gmm, 1.0).unwrap();
        assert!(
            (end - Vector3::from(b.drop)).norm() < 0.01,
            "{}: {end}",
            b.name
        );
        let t = gmr4::guide_table(&e.gmm, 64).unwrap();
        assert!(gmr4::encode_table(&t).is_ok());
    }
    // Each default guide is very plausible only for its own box.
    let opts = GuideOptions::default();
    let guides: Vec<&Gmm<Euclidean>> = lib.entries().iter().map(|e| &e.gmm).collect();
    for bi in 0..3 {
        let d = demonstration(&layout, bi, &cfg(500, 1234), 0).unwrap();
        let dec = decide(&guides, &d.points(), &opts, 1.0 / 3.0).unwrap();
        assert_eq!(dec.choice, Choice::Refine { index: bi });
    }
}
