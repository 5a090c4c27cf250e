//! The learning CLI end to end: `demos` → `train` → `table` → `plot`, and `train --space
//! euclidean` with `--means-init`, `--max-iter`, `--tol 0`.

use std::path::Path;
use std::process::Command;

use host_sim::learning::gmr;
use host_sim::learning::model::{AnyGmm, ModelFile};

fn run(args: &[&str], paths: &[&Path]) -> String {
    let mut c = Command::new(env!("CARGO_BIN_EXE_host-sim"));
    c.args(args);
    for p in paths {
        c.arg(p);
    }
    let out = c.output().unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn pose_pipeline_end_to_end() {
    let d = tempfile::tempdir().unwrap();
    let demos = d.path().join("demos");
    let model = d.path().join("model.json");
    let table = d.path().join("table.bin");
    let svg = d.path().join("fig4.svg");
    run(
        &[
            "demos", "--count", "12", "--rate", "10", "--seed", "5", "--out",
        ],
        &[&demos],
    );
    assert_eq!(std::fs::read_dir(&demos).unwrap().count(), 12);
    let out = run(
        &[
            "train",
            "--quiet",
            "--components",
            "5",
            "--plot-samples",
            "16",
            "--demos",
        ],
        &[
            &demos,
            Path::new("--out"),
            &model,
            Path::new("--plot"),
            &svg,
        ],
    );
    assert!(out.contains("trained 5 components"), "{out}");
    let m = ModelFile::read(&model).unwrap();
    assert_eq!(m.components, 5);
    assert_eq!(m.log_likelihood.len(), m.iterations + 1);
    assert!(m.log_likelihood.windows(2).all(|w| w[1] >= w[0] - 1e-9));
    let AnyGmm::TimePose(g) = m.to_gmm().unwrap() else {
        panic!("pose model expected")
    };
    // The file round-trips exactly.
    assert_eq!(ModelFile::read(&model).unwrap(), m);
    run(
        &["table", "--samples", "40", "--model"],
        &[&model, Path::new("--out"), &table],
    );
    let bytes = std::fs::read(&table).unwrap();
    let decoded = gmr::decode(&bytes).unwrap();
    assert_eq!(decoded, gmr::trajectory_table(&g, 40).unwrap());
    let svg_text = std::fs::read_to_string(&svg).unwrap();
    assert!(svg_text.starts_with("<svg") && svg_text.contains("polygon"));
    run(
        &["plot", "--samples", "8", "--model"],
        &[
            &model,
            Path::new("--demos"),
            &demos,
            Path::new("--out"),
            &svg,
        ],
    );
}

#[test]
fn euclidean_training_with_means_init_and_exact_iterations() {
    let d = tempfile::tempdir().unwrap();
    let data = d.path().join("data.csv");
    let means = d.path().join("means.csv");
    let model = d.path().join("model.json");
    let mut body = String::from("a,b,c,s\n");
    for i in 0..300 {
        let s = i as f64 / 299.0;
        let c = if i % 2 == 0 { 0.0 } else { 3.0 };
        body += &format!(
            "{},{},{},{s}\n",
            c + (i as f64 * 0.37).sin(),
            (i as f64 * 0.91).cos(),
            c * s
        );
    }
    std::fs::write(&data, body).unwrap();
    std::fs::write(&means, "a,b,c,s\n0,0,0,0.5\n3,0,1.5,0.5\n").unwrap();
    run(
        &[
            "train",
            "--quiet",
            "--space",
            "euclidean",
            "--components",
            "2",
            "--max-iter",
            "7",
            "--tol",
            "0",
            "--demos",
        ],
        &[
            &data,
            Path::new("--means-init"),
            &means,
            Path::new("--out"),
            &model,
        ],
    );
    let m = ModelFile::read(&model).unwrap();
    assert_eq!(m.iterations, 7);
    assert_eq!(m.log_likelihood.len(), 8);
    assert!(!m.converged);
    assert!(m.training.init.starts_with("means:"));
    match m.to_gmm().unwrap() {
        AnyGmm::Euclidean(g, cols) => {
            assert_eq!(cols, ["a", "b", "c", "s"]);
            assert_eq!(g.len(), 2);
        }
        AnyGmm::TimePose(_) => panic!("euclidean model expected"),
    }
    // A Euclidean model cannot become a trajectory table.
    let out = Command::new(env!("CARGO_BIN_EXE_host-sim"))
        .args(["table", "--samples", "8", "--model"])
        .arg(&model)
        .arg("--out")
        .arg(d.path().join("t.bin"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("R1xR3xS3"));
}

/// A reader that goes away (`host-sim guides list | head -1`) ends the command quietly with
/// success: `println!` would panic on the closed pipe ("failed printing to stdout").
#[test]
fn a_closed_stdout_is_not_a_panic() {
    let d = tempfile::tempdir().unwrap();
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_host-sim"))
        .args(["guides", "--library"])
        .arg(d.path())
        .arg("list")
        .stdout(writer)
        .stderr(std::process::Stdio::piped())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "exit {:?}: {stderr}", out.status);
    assert!(!stderr.contains("panicked"), "{stderr}");
}
