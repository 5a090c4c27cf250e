//! End to end: `host-sim run` starts the real `vf-firmware` as its own process, the two meet on
//! a fresh userspace bus, and a short seeded CubeSat trial runs in lockstep. The report is
//! checked against the physics of the trial.

use std::path::Path;

use serde_json::Value;

mod common;

fn run(args: &[&str], out: &Path) -> (Value, String) {
    common::run_host_sim("hostsim", args, out)
}

#[test]
fn short_seeded_trial_end_to_end() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (r, stdout) = run(
        &["--seed", "1", "--fixtures", "none", "--max-time", "40"],
        dir.path(),
    );
    assert!(stdout.contains("scenario cubesat"), "{stdout}");
    for key in [
        "scenario",
        "seed",
        "bus",
        "mode",
        "fixtures",
        "target_connector",
        "inserted",
        "inserted_connector",
        "position_error_mm",
        "angle_error_deg",
        "manipulation_time_s",
        "max_vf_force_n",
        "trajectory_force_near_target_n",
        "ticks",
        "deadline_misses",
        "frames_tx",
        "frames_rx",
        "frame_errors",
        "tick_compute_us",
    ] {
        assert!(r.get(key).is_some(), "report lacks {key}");
    }
    assert_eq!(r["mode"], "lockstep");
    assert!(
        r["bus"]
            .as_str()
            .is_some_and(|b| b.starts_with("userspace:"))
    );
    assert!(r["aborted"].is_null(), "{}", r["aborted"]);
    let ticks = r["ticks"].as_u64().expect("ticks");
    assert!(ticks > 100);
    // The firmware answered every tick with two torque commands (plus status/telemetry).
    assert!(r["frames_rx"].as_u64().expect("rx") >= 2 * ticks);
    assert!(r["frames_tx"].as_u64().expect("tx") >= 3 * ticks);
    assert_eq!(
        r["frame_errors"], 0,
        "no faults injected; firmware-side {} bus dropped {}",
        r["firmware_frame_errors"], r["bus_dropped"]
    );
    // No fixture: the controller reports no fixture force.
    assert!(r["max_vf_force_n"].as_f64().expect("f") < 1e-6);
    // The firmware's own timing report was read.
    assert!(r["tick_compute_us"]["p50"].as_f64().is_some());
    // Physics consistency: an insertion is at full depth in an undamaged connector and within
    // the tolerance of seed 000 when it counts as a success.
    if r["inserted"] == true {
        assert_ne!(
            r["inserted_connector"], "E",
            "the damaged connector never mates"
        );
        assert!(r["manipulation_time_s"].as_f64().expect("t") > 0.0);
        if r["success"] == true {
            assert!(r["position_error_mm"].as_f64().expect("e") <= 0.7);
            assert!(r["yaw_error_deg"].as_f64().expect("e") <= 4.0);
            assert!(r["tilt_error_deg"].as_f64().expect("e") <= 2.0);
        }
    }
    // The firmware was stopped by the simulator (or left by itself), not left running.
    let exit = r["firmware_exit"].as_str().expect("exit");
    assert!(
        exit.contains("SIGTERM") || exit.contains("exited"),
        "{exit}"
    );
    // Artifacts.
    for f in [
        "bus.log",
        "path.svg",
        "force.svg",
        "gating.png",
        "samples.csv",
        "timing.json",
    ] {
        assert!(dir.path().join(f).exists(), "{f} missing");
    }
    let log = std::fs::read_to_string(dir.path().join("bus.log")).expect("bus.log");
    let first = log.lines().next().expect("a logged frame");
    assert!(
        first.starts_with('(') && first.contains(" vcan0 "),
        "candump -L line: {first}"
    );
}

/// The vision path over CAN: a replayed detections file (hand-made **test data** at connector
/// F's contact pose, not perception output) reaches the firmware as `VisionExpert` frames, the
/// visual-servoing fixture engages (non-zero `|w_VF|` in telemetry) and the trial inserts.
#[test]
fn replayed_detections_engage_the_vision_fixture() {
    let dir = tempfile::tempdir().expect("temp dir");
    let det = dir.path().join("test_detections.json");
    std::fs::write(
        &det,
        r#"{"frames": [{"t_s": 0.0, "experts": [{"id": 6,
            "mean": [0.52, -0.015, 0.206, 0.0, 1.0, 0.0, 0.0],
            "cov_diag": [1e-7, 1e-7, 1e-6, 1e-4, 1e-4, 1e-4]}]}]}"#,
    )
    .expect("write detections");
    let out = dir.path().join("out");
    let (r, _) = run(
        &[
            "--seed",
            "1",
            "--fixtures",
            "vision",
            "--max-time",
            "25",
            "--detections",
            det.to_str().expect("utf-8"),
        ],
        &out,
    );
    assert!(r["aborted"].is_null(), "{}", r["aborted"]);
    assert_eq!(r["fixtures_enabled"]["vision"], true);
    assert!(
        r["vision_source"]
            .as_str()
            .is_some_and(|s| s.starts_with("file:"))
    );
    assert!(
        r["max_vf_force_n"].as_f64().expect("f") > 1.0,
        "fixture engaged"
    );
    assert_eq!(
        r["frame_errors"], 0,
        "firmware-side {} bus dropped {}",
        r["firmware_frame_errors"], r["bus_dropped"]
    );
    assert_eq!(r["success"], true, "{}", r["failure"]);
    assert_eq!(r["inserted_connector"], "F");
}
