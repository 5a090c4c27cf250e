//! Feeds bytes to the simulator's CSV loaders: pose demonstrations (`host-sim train`),
//! plain numeric files (`--space euclidean`, `--means-init`) and guide demonstrations
//! (`host-sim guides add`), through the parsers their file readers call
//! (`host_sim::fuzzing`).
//!
//! Input: a selector byte (mod 3: 0 pose demonstration, 1 numeric, 2 guide demonstration)
//! and the file's bytes.
//!
//! Oracles:
//! - nothing panics; a rejection is a typed `LearnError`;
//! - pose demonstration Ok ⇒ at least one sample, times finite and strictly increasing,
//!   positions finite, orientations unit quaternions; written back by the writer of
//!   `host-sim demos` it parses to the same demonstration (times and positions exactly, the
//!   renormalised quaternions to 1e-12);
//! - numeric Ok ⇒ at least one column and one row, every value finite, as many values as
//!   rows × columns; written back (`write_numeric`, which writes the header unquoted: names
//!   without `,`, `"` or line breaks, as the simulator's own files have) it parses to the
//!   same columns and values, exactly;
//! - guide demonstration Ok ⇒ at least 2 finite positions, times (when given) strictly
//!   increasing, and the rows `[x, y, z, s]` the learner takes from it finite with `s` in
//!   [0, 1] and non-decreasing; written back as `t,x,y,z` it parses to the same positions and
//!   times (the sample index when the file had no `t`).
#![no_main]

use std::path::Path;

use host_sim::fuzzing::{
    parse_demo, parse_numeric, parse_path_demo, write_demo, write_numeric, write_path_demo,
};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&sel, bytes)) = data.split_first() else {
        return;
    };
    match sel % 3 {
        0 => {
            let path = Path::new("demo.csv");
            let Ok(d) = parse_demo(bytes, path) else {
                return;
            };
            assert!(!d.is_empty() && d.t.len() == d.poses.len());
            assert!(d.t.iter().all(|t| t.is_finite()));
            assert!(d.t.windows(2).all(|w| w[0] < w[1]), "times not increasing");
            for p in &d.poses {
                assert!(p.position.iter().all(|x| x.is_finite()));
                assert!((p.orientation.norm() - 1.0).abs() < 1e-12, "{p:?}");
            }
            let again = parse_demo(&write_demo(&d), path).expect("a written demonstration parses");
            assert_eq!(again.t, d.t);
            for (a, b) in again.poses.iter().zip(&d.poses) {
                assert_eq!(a.position, b.position);
                let (qa, qb) = (a.orientation.coords, b.orientation.coords);
                assert!((qa - qb).norm() < 1e-12, "{qa:?} vs {qb:?}");
            }
        }
        1 => {
            let path = Path::new("data.csv");
            let Ok(n) = parse_numeric(bytes, path) else {
                return;
            };
            assert!(!n.columns.is_empty() && n.rows() >= 1);
            assert_eq!(n.values.len(), n.rows() * n.columns.len());
            assert!(n.values.iter().all(|v| v.is_finite()));
            let plain = n
                .columns
                .iter()
                .all(|c| !c.contains([',', '"', '\n', '\r']) && c.trim() == c);
            if plain {
                let again = parse_numeric(&write_numeric(&n.columns, &n.values), path)
                    .expect("a written numeric file parses");
                assert_eq!(again, n);
            }
        }
        _ => {
            let path = Path::new("path.csv");
            let Ok(d) = parse_path_demo(bytes, path) else {
                return;
            };
            assert!(d.positions.len() >= 2);
            assert!(d.positions.iter().flatten().all(|x| x.is_finite()));
            if let Some(t) = &d.times {
                assert_eq!(t.len(), d.positions.len());
                assert!(t.windows(2).all(|w| w[0] < w[1]));
            }
            let pts = d.points();
            assert_eq!(pts.len(), 4 * d.positions.len());
            let s: Vec<f64> = pts.chunks(4).map(|r| r[3]).collect();
            assert!(pts.iter().all(|x| x.is_finite()), "non-finite rows {pts:?}");
            assert!(s.iter().all(|s| (0.0..=1.0).contains(s)));
            assert!(s.windows(2).all(|w| w[0] <= w[1]), "phase decreases: {s:?}");
            let again = parse_path_demo(&write_path_demo(&d), path).expect("a written path parses");
            assert_eq!(again.positions, d.positions);
            let idx: Vec<f64> = (0..d.positions.len()).map(|i| i as f64).collect();
            assert_eq!(again.times.as_ref(), Some(d.times.as_ref().unwrap_or(&idx)));
        }
    }
});
