//! The guide libraries a pick-and-place run uploads: the expert's default library and each
//! simulated user's personal one, built with the incremental workflow.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

use super::{PickPlaceOptions, TABLE_SAMPLES};
use crate::learning::guides::demos::{PathDemoConfig, demonstration};
use crate::learning::guides::gmr4::{self, GuideOptions};
use crate::learning::guides::library::Library;
use crate::learning::guides::{cluster, init_default};
use crate::scenario::pick_place::PickPlaceLayout;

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

/// The personal library of the user with `seed` (seed 001 §7.1 `tr`, `pp3`) in `dir`
/// (recreated): their demonstrations, box by box, each handed to
/// `Library::add_demonstration` (incremental clustering, eq. (36)–(40), threshold `c = 1/3`);
/// a new guide is named after its box when that name is free.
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
    let cfg = PathDemoConfig {
        samples: opts.demo_samples,
        via_sd: opts.personal_via_sd,
        seed: seed ^ 0x5EED_0001,
        ..PathDemoConfig::default()
    };
    let mut decisions = Vec::new();
    for (bi, b) in layout.boxes.iter().enumerate() {
        for i in 0..opts.personal_demos_per_box.max(1) {
            let d = demonstration(&layout, bi, &cfg, i)?;
            let name = lib.get(b.name).is_err().then_some(b.name);
            let o = lib.add_demonstration(
                &d.points(),
                &d.name,
                name,
                &GuideOptions::default(),
                cluster::DEFAULT_THRESHOLD,
            )?;
            decisions.push(format!(
                "{}: {} {} (v{})",
                d.name,
                if o.created { "created" } else { "refined" },
                o.name,
                o.version
            ));
        }
    }
    tables_of(&lib, dir, decisions)
}
