//! `host-sim run --scenario pick-place` (seed 001 §7) end to end against the real
//! `vf-firmware` over a fresh userspace bus, and the collision detector on known paths.

use std::path::Path;

use host_sim::scenario::pick_place::PickPlaceLayout;
use host_sim::sim::pick_place::{DISC_RADIUS, path_collisions};
use serde_json::Value;

mod common;

fn run(args: &[&str], out: &Path) -> (Value, String) {
    let all: Vec<&str> = ["--scenario", "pick-place"]
        .into_iter()
        .chain(args.iter().copied())
        .collect();
    common::run_host_sim("pick", &all, out)
}

#[test]
fn short_seeded_trial_with_default_guides_end_to_end() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (r, stdout) = run(
        &["--seed", "3", "--guides", "default", "--max-time", "12"],
        dir.path(),
    );
    assert!(stdout.contains("scenario pick-place"), "{stdout}");
    for key in [
        "scenario",
        "seed",
        "bus",
        "mode",
        "guides",
        "guide_weighting",
        "guide_names",
        "completed",
        "total_time_s",
        "disc_times_s",
        "collisions",
        "collisions_per_box",
        "mean_guide_weight",
        "ticks",
        "frames_tx",
        "frames_rx",
        "frame_errors",
        "firmware_exit",
        "trials",
        "per_trial",
    ] {
        assert!(r.get(key).is_some(), "report lacks {key}");
    }
    assert_eq!(r["scenario"], "pick-place");
    assert_eq!(r["seed"], 3);
    assert_eq!(r["guides"], "default");
    assert_eq!(r["guide_weighting"], "soft");
    assert_eq!(r["mode"], "lockstep");
    assert!(r["aborted"].is_null(), "{}", r["aborted"]);
    assert_eq!(r["fixtures_enabled"]["guides"], true);
    let names: Vec<&str> = r["guide_names"]
        .as_array()
        .expect("names")
        .iter()
        .filter_map(Value::as_str)
        .collect();
    assert_eq!(names, ["blue", "brown", "black"]);
    // 12 s at 1 kHz, lockstep: every tick answered.
    assert_eq!(r["ticks"], 12_000);
    assert_eq!(r["frame_errors"], 0);
    // One arm: one command per tick taken, and the node's commands for the arm the scenario
    // does not have are not "passed over" ones.
    assert_eq!(
        (
            r["torque_commands"].as_u64(),
            r["commands_other_tick"].as_u64()
        ),
        (Some(12_000), Some(0))
    );
    assert!(r["frames_rx"].as_u64().unwrap() >= 2 * 12_000);
    // The guide weights arrived (GuideTelemetry) and the guides acted at some point: the
    // first disc is lifted to the start, where every rail begins.
    assert!(r["guide_telemetry_messages"].as_u64().unwrap() > 100);
    let w: Vec<f64> = r["mean_guide_weight"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_f64)
        .collect();
    assert_eq!(w.len(), 3);
    assert!(w.iter().all(|x| (0.0..=1.0).contains(x)), "{w:?}");
    assert!(w.iter().sum::<f64>() > 0.01, "{w:?}");
    assert!(r["max_guide_force_n"].as_f64().unwrap() > 0.5);
    // The operator did something: the first disc was at least gripped.
    let events = r["events"].as_array().unwrap();
    assert!(events.iter().any(|e| e["step"] == "Grip"), "{events:?}");
    // The weight record of the first trial, and the libraries on disk.
    let csv = std::fs::read_to_string(dir.path().join("guide_weights.csv")).unwrap();
    assert!(csv.starts_with("t_s,disc,step,x_m,y_m,z_m,f_vf_n,w_blue,w_brown,w_black,s_blue"));
    assert!(csv.lines().count() > 500);
    assert!(dir.path().join("guide_weights.svg").exists());
    for g in ["blue", "brown", "black"] {
        let f = dir.path().join(format!("default-guides/{g}.guide.json"));
        assert!(f.exists(), "{}", f.display());
    }
}

#[test]
fn without_guides_nothing_is_uploaded_and_no_weight_arrives() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (r, _) = run(
        &["--seed", "4", "--guides", "none", "--max-time", "3"],
        dir.path(),
    );
    assert_eq!(r["guides"], "none");
    assert_eq!(r["fixtures_enabled"]["guides"], false);
    assert_eq!(r["guide_names"].as_array().unwrap().len(), 0);
    assert_eq!(r["guide_telemetry_messages"], 0);
    assert_eq!(r["max_guide_force_n"], 0.0);
    assert_eq!(r["ticks"], 3_000);
    assert_eq!(r["completed"], false);
    assert!(r["total_time_s"].is_null());
}

#[test]
fn collision_detector_catches_a_path_through_a_wall_and_passes_one_over_it() {
    let layout = PickPlaceLayout::default();
    let blue = &layout.boxes[0];
    let [cx, cy, _] = blue.centre;
    let line = |a: [f64; 3], b: [f64; 3]| -> Vec<[f64; 3]> {
        (0..=200)
            .map(|i| {
                let s = f64::from(i) / 200.0;
                [
                    a[0] + (b[0] - a[0]) * s,
                    a[1] + (b[1] - a[1]) * s,
                    a[2] + (b[2] - a[2]) * s,
                ]
            })
            .collect()
    };
    // Horizontally through the -y wall at mid height, into the box: one collision.
    let through = line([cx, cy - 0.2, 0.05], [cx, cy, 0.05]);
    assert_eq!(path_collisions(&layout, &through, 0.0), 1);
    // And out through the +y wall again: a second one.
    let across = line([cx, cy - 0.2, 0.05], [cx, cy + 0.2, 0.05]);
    assert_eq!(path_collisions(&layout, &across, 0.0), 2);
    // Over the wall (above its 10 cm top) and down through the opening: none.
    let mut over = line([cx, cy - 0.2, 0.2], [cx, cy, 0.2]);
    over.extend(line([cx, cy, 0.2], [cx, cy, 0.05]));
    assert_eq!(path_collisions(&layout, &over, 0.0), 0);
    assert_eq!(path_collisions(&layout, &over, DISC_RADIUS), 0);
    // Down through the opening 5 cm off centre: the TCP clears the 1 cm wall (inner face at
    // 7 cm) but a carried disc's rim (3 cm) does not.
    let near = line([cx, cy + 0.05, 0.2], [cx, cy + 0.05, 0.05]);
    assert_eq!(path_collisions(&layout, &near, 0.0), 0);
    assert_eq!(path_collisions(&layout, &near, DISC_RADIUS), 1);
}
