//! Feeds text to the simulator's JSON loaders, through the parsers their file readers call
//! (`host_sim::fuzzing`, `shared_host::timing`).
//!
//! Input: a selector byte (mod 7) and the file's bytes (UTF-8 where the reader reads text;
//! other bytes are refused before parsing, as `read_to_string` would):
//!
//! | sel | file | parser |
//! |---|---|---|
//! | 0 | `model.json` | `ModelFile::parse`, then `to_gmm` |
//! | 1 | `guide-1.guide.json` (library of guides) | `parse_guide_file` |
//! | 2 | `index.json` (library of guides) | `parse_index` |
//! | 3 | detections (`run --detections`) | `parse_detections` |
//! | 4 | trajectory table `*.json` (`run --table`) | `parse_table_file` |
//! | 5 | trajectory table `*.bin` | `parse_table_file` |
//! | 6 | `timing.json` of `vf-firmware` (read by the trial engine) | `TimingReport::parse` |
//!
//! Oracles: nothing panics, a rejection is a typed error; where the simulator writes the
//! file, the written text parses to the same value (model, guide file, index — serde_json
//! with `float_roundtrip`, so exactly; the timing report); a model that parses either
//! validates (`to_gmm`) or says why; a guide file's every version is a valid mixture and its
//! name is the file's; an index holds unique valid names; detections are unit-quaternion
//! means with finite covariances, served in time order; a table either encodes for upload and
//! decodes to the same samples bit for bit, or the encoder names why (`NonFinite`,
//! `InvalidField`, too many samples).
#![no_main]

use std::path::Path;

use host_sim::fuzzing::{
    ModelFile, guide_file_json, index_json, parse_detections, parse_guide_file, parse_index,
    parse_table_file,
};
use libfuzzer_sys::fuzz_target;
use shared::wire::table::{TRAJECTORY_TABLE_MAX_LEN, TrajectoryTable, decode_table, encode_table};
use shared_host::timing::TimingReport;

fn table_oracle(v: &[shared::wire::table::TrajectorySample]) {
    // What the trial engine does with the samples (`sim::cubesat`).
    let mut buf = vec![0u8; TRAJECTORY_TABLE_MAX_LEN + 16];
    let Ok(n) = encode_table(v, &mut buf) else {
        return;
    };
    let mut t = TrajectoryTable::new();
    match decode_table(&buf[..n], &mut t) {
        Ok(()) => {
            assert_eq!(t.len(), v.len());
            for (a, b) in t.iter().zip(v) {
                assert_eq!(a.t.to_bits(), b.t.to_bits());
                assert!(
                    a.mean
                        .iter()
                        .zip(&b.mean)
                        .all(|(x, y)| x.to_bits() == y.to_bits())
                );
                assert!(
                    a.cov_upper
                        .iter()
                        .zip(&b.cov_upper)
                        .all(|(x, y)| x.to_bits() == y.to_bits())
                );
            }
        }
        // More samples than the firmware's capacity encode but do not decode.
        Err(e) => assert!(v.len() > t.capacity(), "{e:?} for {} samples", v.len()),
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&sel, bytes)) = data.split_first() else {
        return;
    };
    let sel = sel % 7;
    if sel == 5 {
        if let Ok(v) = parse_table_file(bytes, Path::new("table.bin")) {
            table_oracle(&v);
        }
        return;
    }
    let Ok(text) = std::str::from_utf8(bytes) else {
        return;
    };
    match sel {
        0 => {
            let path = Path::new("model.json");
            let Ok(m) = ModelFile::parse(text, path) else {
                return;
            };
            let json = m.to_json().expect("a parsed model serialises");
            assert_eq!(
                ModelFile::parse(&json, path).expect("written model parses"),
                m
            );
            let _ = m.to_gmm();
        }
        1 => {
            let path = Path::new("lib/guide-1.guide.json");
            let Ok(g) = parse_guide_file(text, path) else {
                return;
            };
            assert_eq!(g.name, "guide-1");
            assert!(!g.versions.is_empty());
            for (i, v) in g.versions.iter().enumerate() {
                assert_eq!(v.version as usize, i);
                v.gmm()
                    .expect("every version of an accepted file is a mixture");
            }
            let json = guide_file_json(&g).expect("serialises");
            assert_eq!(
                parse_guide_file(&json, path).expect("written file parses"),
                g
            );
        }
        2 => {
            let path = Path::new("lib/index.json");
            let Ok(names) = parse_index(text, path) else {
                return;
            };
            let unique: std::collections::BTreeSet<&String> = names.iter().collect();
            assert_eq!(unique.len(), names.len());
            let json = index_json(names.clone()).expect("serialises");
            assert_eq!(
                parse_index(&json, path).expect("written index parses"),
                names
            );
        }
        3 => {
            let Ok(frames) = parse_detections(text, Path::new("detections.json")) else {
                return;
            };
            assert!(
                frames
                    .windows(2)
                    .all(|w| w[0].0 <= w[1].0 || w[1].0.is_nan())
            );
            for (_, experts) in &frames {
                for e in experts {
                    assert!(e.mean.position.iter().all(|x| x.is_finite()));
                    assert!((e.mean.orientation.norm() - 1.0).abs() < 1e-9);
                    assert!(e.cov.iter().all(|x| x.is_finite()));
                }
            }
        }
        4 => {
            if let Ok(v) = parse_table_file(bytes, Path::new("table.json")) {
                table_oracle(&v);
            }
        }
        _ => {
            let Ok(r) = TimingReport::parse(text) else {
                return;
            };
            let json = serde_json::to_string(&r).expect("a parsed report serialises");
            assert_eq!(
                TimingReport::parse(&json).expect("written report parses"),
                r
            );
        }
    }
});
