//! End to end: `host-sim campaign` runs paired trials against the real `vf-firmware`, resumes
//! a stopped campaign, and two shards merged give the records of one whole run.

use std::path::Path;
use std::process::Command;

use serde_json::Value;

fn campaign(args: &[&str]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_host-sim"))
        .arg("campaign")
        .args(args)
        .output()
        .expect("running host-sim");
    let text = format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    (o.status.success(), text)
}

/// `(condition, seed) → torque hash` of a folder's records.
fn hashes(dir: &Path) -> Vec<(String, u64, String)> {
    let text = std::fs::read_to_string(dir.join("records.jsonl")).expect("records");
    let mut v: Vec<(String, u64, String)> = text
        .lines()
        .map(|l| {
            let r: Value = serde_json::from_str(l).expect("record");
            (
                r["condition"].as_str().expect("condition").to_string(),
                r["seed"].as_u64().expect("seed"),
                r["torque_hash"].as_str().expect("hash").to_string(),
            )
        })
        .collect();
    v.sort();
    v
}

#[test]
fn shards_merge_into_the_whole_run_and_a_rerun_resumes() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let d = |n: &str| tmp.path().join(n);
    let base = [
        "--seeds",
        "3..4",
        "--conditions",
        "none,vision",
        "--max-time",
        "2",
        "--report-limits",
        "1",
        "--quiet",
    ];
    let with = |extra: &[&str], out: &Path| {
        let mut a: Vec<&str> = base.to_vec();
        a.extend_from_slice(extra);
        a.extend_from_slice(&["--out", out.to_str().expect("utf-8")]);
        campaign(&a)
    };
    let (ok, text) = with(&["--jobs", "2"], &d("whole"));
    assert!(ok, "{text}");
    assert!(
        text.contains("4 of this shard's 4 trials ran now"),
        "{text}"
    );
    let whole = hashes(&d("whole"));
    assert_eq!(whole.len(), 4);
    // Rerun: nothing left to do, the same records.
    let (ok, text) = with(&["--jobs", "2"], &d("whole"));
    assert!(ok, "{text}");
    assert!(
        text.contains("0 of this shard's 4 trials ran now, 4 were recorded before"),
        "{text}"
    );
    assert_eq!(hashes(&d("whole")), whole);
    // Another campaign in the same folder is refused.
    let whole_dir = d("whole");
    let mut other: Vec<&str> = base.to_vec();
    other[1] = "3..5";
    other.extend_from_slice(&["--out", whole_dir.to_str().expect("utf-8")]);
    let (ok, text) = campaign(&other);
    assert!(!ok && text.contains("holds another campaign"), "{text}");
    // Two shards, one after the other, merged.
    for (i, n) in [("0/2", "s0"), ("1/2", "s1")] {
        let (ok, text) = with(&["--shard", i], &d(n));
        assert!(ok, "{text}");
        assert!(
            text.contains("2 of this shard's 2 trials ran now"),
            "{text}"
        );
    }
    let (ok, text) = campaign(&[
        "merge",
        "--out",
        d("merged").to_str().expect("utf-8"),
        d("s0").to_str().expect("utf-8"),
        d("s1").to_str().expect("utf-8"),
    ]);
    assert!(ok, "{text}");
    assert_eq!(hashes(&d("merged")), whole, "sharding changed a trial");
    let summary: Value = serde_json::from_str(
        &std::fs::read_to_string(d("merged").join("campaign.json")).expect("campaign.json"),
    )
    .expect("json");
    assert_eq!(summary["trials_recorded"], 4);
    assert_eq!(summary["runs"].as_array().map(Vec::len), Some(2));
    for f in ["trials.csv", "summary.md"] {
        assert!(d("merged").join(f).is_file(), "{f}");
    }
    // The paired comparison is over both seeds, at both limits.
    let res = summary["results"].as_array().expect("results");
    assert_eq!(res.len(), 2);
    assert_eq!(res[0]["paired"][0]["pairs"], 2);
}

#[test]
fn bad_options_are_refused_with_the_reason() {
    for (args, want) in [
        (vec!["--seeds", "9..1", "--out", "/tmp/x"], "empty"),
        (
            vec!["--seeds", "1", "--conditions", "guided", "--out", "/tmp/x"],
            "multimodal",
        ),
        (
            vec!["--seeds", "1", "--shard", "2/2", "--out", "/tmp/x"],
            "0 ≤ i < n",
        ),
        (
            vec!["--seeds", "1", "--report-limits", "100", "--out", "/tmp/x"],
            "100",
        ),
        (vec!["--out", "/tmp/x"], "--seeds"),
        (
            vec!["--seeds", "1", "--variants", "sleepy", "--out", "/tmp/x"],
            "no-trust",
        ),
    ] {
        let (ok, text) = campaign(&args);
        assert!(!ok && text.contains(want), "{args:?}: {text}");
    }
}
