//! The guide libraries a pick-and-place run uploads: the expert's default library and each
//! simulated user's personal one, built with the incremental workflow.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use nalgebra::Vector3;

use super::{PickPlaceOptions, TABLE_SAMPLES};
use crate::learning::guides::demos::{PathDemoConfig, demonstration};
use crate::learning::guides::gmr4::{self, GuideOptions};
use crate::learning::guides::library::Library;
use crate::learning::guides::{cluster, init_default};
use crate::scenario::pick_place::PickPlaceLayout;
use crate::sim::comanip_operator::ComanipOperator;
use crate::sim::streams::{self, Stream};

/// A library to upload: its guides' names and table bytes, and where it is stored.
#[derive(Debug, Clone)]
pub(crate) struct GuideUpload {
    /// Folder of the library.
    pub folder: PathBuf,
    /// Guide names, slot order.
    pub names: Vec<String>,
    /// Encoded `GuideSample` tables, slot order.
    pub tables: Vec<Vec<u8>>,
    /// What the incremental workflow did (personal libraries): one line per demonstration.
    pub decisions: Vec<String>,
}

fn fresh_folder(dir: &Path) -> anyhow::Result<Library> {
    if dir.exists() {
        std::fs::remove_dir_all(dir).with_context(|| format!("clearing {}", dir.display()))?;
    }
    Library::open(dir).with_context(|| format!("opening library {}", dir.display()))
}

fn tables_of(lib: &Library, folder: &Path, decisions: Vec<String>) -> anyhow::Result<GuideUpload> {
    let max = usize::from(shared::wire::messages::MAX_GUIDES);
    if lib.entries().len() > max {
        bail!(
            "library {} holds {} guides, the firmware takes {max}",
            folder.display(),
            lib.entries().len()
        );
    }
    let mut names = Vec::new();
    let mut tables = Vec::new();
    for e in lib.entries() {
        let t = gmr4::guide_table(&e.gmm, TABLE_SAMPLES)?;
        tables.push(gmr4::encode_table(&t)?);
        names.push(e.file.name.clone());
    }
    Ok(GuideUpload {
        folder: folder.to_path_buf(),
        names,
        tables,
        decisions,
    })
}

/// The expert's default library (seed 001 §7.1 `pp2`, Fig. 10) in `dir` (recreated).
///
/// # Errors
/// Library and learning errors.
pub(crate) fn default_library(dir: &Path, opts: &PickPlaceOptions) -> anyhow::Result<GuideUpload> {
    let mut lib = fresh_folder(dir)?;
    let layout = PickPlaceLayout::default();
    let cfg = PathDemoConfig {
        samples: opts.demo_samples,
        ..PathDemoConfig::default()
    };
    init_default(
        &mut lib,
        &layout,
        opts.default_demos_per_box,
        &cfg,
        &GuideOptions::default(),
    )?;
    tables_of(&lib, dir, Vec::new())
}

/// The personal library of the operator of trial `seed` (seed 001 §7.1 `tr`, `pp3`) in `dir`
/// (recreated): that operator's own demonstrations, box by box, over the via points shifted
/// by their bias (the same draw as the operator's in the trial, [`ComanipOperator::identity`])
/// with their scatter, each handed to `Library::add_demonstration` (incremental clustering,
/// eq. (36)–(40), threshold `c = 1/3`); a new guide is named after its box when that name is
/// free. The demonstrations' own noise and time laws come from the trial's demonstration
/// stream, so the trial's operator stream is not touched.
///
/// # Errors
/// Library and learning errors.
pub(crate) fn personal_library(
    dir: &Path,
    seed: u64,
    opts: &PickPlaceOptions,
) -> anyhow::Result<GuideUpload> {
    let mut lib = fresh_folder(dir)?;
    let layout = PickPlaceLayout::default();
    let (bias, _) =
        ComanipOperator::identity(&opts.operator, &mut streams::rng(seed, Stream::Operator));
    let cfg = PathDemoConfig {
        samples: opts.demo_samples,
        via_sd: opts.personal_via_sd,
        seed: streams::seed_of(seed, Stream::Demonstrations),
        ..PathDemoConfig::default()
    };
    let mut decisions = Vec::new();
    for (bi, b) in layout.boxes.iter().enumerate() {
        for i in 0..opts.personal_demos_per_box.max(1) {
            let d = demonstration(&biased(&layout, bias), bi, &cfg, i)?;
            let name = lib.get(b.name).is_err().then_some(b.name);
            let o = lib.add_demonstration(
                &d.points(),
                &d.name,
                name,
                &GuideOptions::default(),
                cluster::DEFAULT_THRESHOLD,
            )?;
            let best = o
                .candidates
                .iter()
                .map(|(n, c)| (c.relative, n.as_str()))
                .max_by(|a, b| a.0.total_cmp(&b.0));
            decisions.push(format!(
                "{}: {} {} (v{}){}",
                d.name,
                if o.created { "created" } else { "refined" },
                o.name,
                o.version,
                best.map_or_else(String::new, |(r, n)| format!(", best {n} L^ {r:.3}"))
            ));
        }
    }
    tables_of(&lib, dir, decisions)
}

/// `layout` with every box's via points moved by `bias` (how one operator remembers the routes).
fn biased(layout: &PickPlaceLayout, bias: Vector3<f64>) -> PickPlaceLayout {
    let mut l = layout.clone();
    for b in &mut l.boxes {
        for v in &mut b.via {
            *v = (Vector3::from(*v) + bias).into();
        }
    }
    l
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The simulated user's demonstrations vary their time law (warps, pauses, ±30 %
    /// duration): every further demonstration of a box refines that box's guide (same path,
    /// another speed) and the first one of each box creates a guide although the other boxes'
    /// guides exist (another path). The user's via scatter is the expert's 6 mm here, so that
    /// what differs between demonstrations of a box is the time law; with the default novice
    /// scatter of 12 mm the shapes themselves differ by about 2 cm and a box's second
    /// demonstration scores L^ 0.2–0.6 against its first, around c = 1/3, with a varying time
    /// law as with a steady one (docs/guides.md).
    #[test]
    fn personal_library_refines_same_box_and_creates_per_box() {
        let tmp = tempfile::tempdir().unwrap();
        let opts = PickPlaceOptions {
            personal_demos_per_box: 3,
            personal_via_sd: 0.006,
            demo_samples: 600,
            ..PickPlaceOptions::default()
        };
        for seed in 0..4 {
            let up = personal_library(&tmp.path().join(format!("s{seed}")), seed, &opts).unwrap();
            eprintln!("seed {seed}: {:?}", up.decisions);
            assert_eq!(up.names, ["blue", "brown", "black"], "{:?}", up.decisions);
            for b in ["blue", "brown", "black"] {
                let want = [
                    format!("{b}-0: created {b} (v0)"),
                    format!("{b}-1: refined {b} (v1)"),
                    format!("{b}-2: refined {b} (v2)"),
                ];
                for w in &want {
                    assert!(
                        up.decisions.iter().any(|d| d.starts_with(w.as_str())),
                        "seed {seed}: {w} not in {:?}",
                        up.decisions
                    );
                }
            }
        }
    }

    /// "Personal" means that operator's guides: each box's guide passes closer to the via
    /// points as that operator remembers them (shifted by their bias, as in their trials)
    /// than to the nominal ones the expert's default guides follow.
    #[test]
    fn personal_guides_follow_their_operators_bias() {
        let tmp = tempfile::tempdir().unwrap();
        let opts = PickPlaceOptions {
            demo_samples: 600,
            ..PickPlaceOptions::default()
        };
        let layout = PickPlaceLayout::default();
        let (mut closer, mut total, mut own_sum, mut nominal_sum) = (0, 0, 0.0, 0.0);
        for seed in 0..8u64 {
            let up = personal_library(&tmp.path().join(format!("s{seed}")), seed, &opts).unwrap();
            let (bias, _) = ComanipOperator::identity(
                &opts.operator,
                &mut streams::rng(seed, Stream::Operator),
            );
            let lib = Library::open(&up.folder).unwrap();
            for b in &layout.boxes {
                let Ok(e) = lib.get(b.name) else { continue };
                let path: Vec<Vector3<f64>> = (0..=200)
                    .map(|i| gmr4::mean(&e.gmm, f64::from(i) / 200.0).unwrap())
                    .collect();
                let dist = |p: Vector3<f64>| {
                    path.iter()
                        .map(|q| (q - p).norm())
                        .fold(f64::INFINITY, f64::min)
                };
                let own: f64 = b.via.iter().map(|v| dist(Vector3::from(*v) + bias)).sum();
                let nominal: f64 = b.via.iter().map(|v| dist(Vector3::from(*v))).sum();
                eprintln!(
                    "seed {seed} {}: |bias| {:.1} mm, own {:.1} mm, nominal {:.1} mm",
                    b.name,
                    bias.norm() * 1e3,
                    own * 1e3,
                    nominal * 1e3
                );
                closer += usize::from(own < nominal);
                total += 1;
                own_sum += own;
                nominal_sum += nominal;
            }
        }
        // The user's own scatter (12 mm per via point and demonstration, two demonstrations
        // per box) is as large as their bias, so single boxes can go either way.
        assert!(
            total >= 20 && closer * 4 >= total * 3,
            "{closer} of {total}"
        );
        assert!(own_sum < 0.8 * nominal_sum, "{own_sum} vs {nominal_sum}");
    }
}
