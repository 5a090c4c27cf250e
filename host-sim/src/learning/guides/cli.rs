//! `host-sim guides …`: the command line of the library of guides (seed 001).

use std::path::PathBuf;
use std::time::Instant;

use clap::{Args, ValueEnum};

use crate::learning::error::LearnError;
use crate::learning::guides;
use crate::learning::model::write_atomic;

/// Arguments of `host-sim guides` (seed 001's library of virtual guides).
#[derive(Debug, Args)]
pub struct GuidesArgs {
    /// Library folder (created when missing): one `NAME.guide.json` per guide and
    /// `index.json` (docs/guides.md).
    #[arg(long, global = true, default_value = "guides")]
    pub library: PathBuf,
    /// Gaussians per guide (seed 001 §7: 10).
    #[arg(long, global = true, default_value_t = guides::gmr4::DEFAULT_COMPONENTS)]
    pub components: usize,
    /// Stop threshold C of eq. 29 (batch and incremental EM).
    #[arg(long, global = true, default_value_t = guides::gmr4::DEFAULT_STOP)]
    pub stop: f64,
    /// Covariance floor added to every diagonal (m² and phase²).
    #[arg(long, global = true, default_value_t = guides::gmr4::DEFAULT_REG)]
    pub reg: f64,
    /// What to do.
    #[command(subcommand)]
    pub command: GuidesCommand,
}

/// Export format of `guides export`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ExportFormat {
    /// `guide-I.bin`: the postcard bytes uploaded as `TableKind::Guide(I)`.
    Bin,
    /// One `guides.json` holding every table's samples.
    Json,
}

/// `host-sim guides …`.
#[derive(Debug, clap::Subcommand)]
pub enum GuidesCommand {
    /// List the guides: name, version, samples, history.
    List,
    /// Add a demonstration: refine the most plausible guide (relative likelihood > c, eq.
    /// 36–38, each guide scored at its DTW phase) with the incremental EM, or create a new
    /// guide.
    Add {
        /// Demonstration CSV with columns x,y,z (and optionally t).
        demo: PathBuf,
        /// Name of the guide if one is created (default guide-N).
        #[arg(long)]
        name: Option<String>,
        /// Threshold c of eq. 37.
        #[arg(long, default_value_t = guides::cluster::DEFAULT_THRESHOLD)]
        threshold: f64,
    },
    /// Refine guide NAME with a demonstration (incremental EM, eq. 30–35) at the guide's DTW
    /// phase, whatever its likelihood.
    Refine {
        /// The guide.
        name: String,
        /// Demonstration CSV.
        demo: PathBuf,
    },
    /// Revert guide NAME to version VERSION (default 0, its original shape), as a new version.
    Revert {
        /// The guide.
        name: String,
        /// The version to restore.
        #[arg(long)]
        to: Option<u32>,
    },
    /// Write every guide's GuideSample table for the firmware upload, in library order.
    Export {
        /// Output folder (created).
        #[arg(long)]
        out: PathBuf,
        /// Samples per table (evenly spaced s, at most 64).
        #[arg(long, default_value_t = shared::wire::table::GUIDE_CAPACITY)]
        samples: usize,
        /// Output format.
        #[arg(long, value_enum, default_value_t = ExportFormat::Bin)]
        format: ExportFormat,
    },
    /// Write simulated pick-and-place demonstrations (seed 001 §7) as CSV files.
    Demos {
        /// Output folder (created), `BOX-I.csv`.
        #[arg(long)]
        out: PathBuf,
        /// The demonstrations.
        #[command(flatten)]
        demonstrator: DemonstratorArgs,
    },
    /// Build the default library (one guide per box: created from one simulated
    /// demonstration, refined incrementally with the others).
    InitDefault(DemonstratorArgs),
}

/// The simulated demonstrator of `guides demos` and `guides init-default`.
#[derive(Debug, Clone, Copy, Args)]
pub struct DemonstratorArgs {
    /// Demonstrations per box.
    #[arg(long, default_value_t = 5)]
    pub per_box: usize,
    /// Samples per demonstration.
    #[arg(long, default_value_t = 2000)]
    pub samples: usize,
    /// Seed of the simulated demonstrator.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

impl DemonstratorArgs {
    fn config(&self) -> guides::demos::PathDemoConfig {
        guides::demos::PathDemoConfig {
            samples: self.samples,
            seed: self.seed,
            ..guides::demos::PathDemoConfig::default()
        }
    }
}

/// Runs `host-sim guides`.
///
/// # Errors
/// Typed [`LearnError`]s for bad CSVs, names, versions and corrupt library files; I/O.
pub fn guides(a: GuidesArgs) -> anyhow::Result<()> {
    use guides::library::Library;
    let opts = guides::gmr4::GuideOptions {
        components: a.components,
        reg_covar: a.reg,
        stop: a.stop,
        ..guides::gmr4::GuideOptions::default()
    };
    // `demos` writes files only; everything else works on the library.
    if let GuidesCommand::Demos { out, demonstrator } = &a.command {
        std::fs::create_dir_all(out).map_err(|e| LearnError::io(out, e))?;
        let layout = crate::scenario::pick_place::PickPlaceLayout::default();
        let cfg = demonstrator.config();
        let mut n = 0;
        for bi in 0..layout.boxes.len() {
            for i in 0..demonstrator.per_box {
                let d = guides::demos::demonstration(&layout, bi, &cfg, i)?;
                guides::demos::write_path_demo(&out.join(format!("{}.csv", d.name)), &d)?;
                n += 1;
            }
        }
        crate::outln!("{n} demonstrations -> {}", out.display())?;
        return Ok(());
    }
    let mut lib = Library::open(&a.library)?;
    for r in lib.recovered() {
        eprintln!("note: recovered guide `{r}` missing from the index (interrupted write)");
    }
    match a.command {
        GuidesCommand::Demos { .. } => unreachable!("handled above"),
        GuidesCommand::List => {
            if lib.entries().is_empty() {
                crate::outln!("(no guides in {})", lib.dir().display())?;
            }
            for (i, e) in lib.entries().iter().enumerate() {
                let v = e.file.current();
                crate::outln!(
                    "{i}  {}  version {} of {}  M = {}  K = {}  ({})",
                    e.file.name,
                    v.version,
                    e.file.versions.len(),
                    v.samples,
                    v.priors.len(),
                    v.note
                )?;
            }
        }
        GuidesCommand::Add {
            demo,
            name,
            threshold,
        } => {
            let d = guides::gmr4::read_path_demo(&demo)?;
            let t = Instant::now();
            let out =
                lib.add_demonstration(&d.points(), &d.name, name.as_deref(), &opts, threshold)?;
            crate::outln!(
                "L(theta_ML | demo) = {:.4} (mean log-likelihood, eq. 11)",
                out.ml_log_likelihood
            )?;
            for (n, c) in &out.candidates {
                crate::outln!(
                    "  {n}: relative likelihood {:.4e} (log {:.3}) {:?}, at its DTW phase {:.1} mm RMS from it",
                    c.relative,
                    c.log_likelihood - out.ml_log_likelihood,
                    c.plausibility,
                    1e3 * c.rms_distance
                )?;
            }
            if let Some(m) = out.margin.filter(|m| m.is_finite()) {
                crate::outln!("  margin best / second-best relative likelihood: {m:.3e}")?;
            }
            if out.created {
                crate::outln!(
                    "created guide {} (no relative likelihood > {threshold:.4}) in {:.2?}",
                    out.name,
                    t.elapsed()
                )?;
            } else {
                let it = out.refinement.as_ref().map_or(0, |r| r.iterations);
                crate::outln!(
                    "refined guide {} -> version {} ({it} incremental EM iterations) in {:.2?}",
                    out.name,
                    out.version,
                    t.elapsed()
                )?;
            }
        }
        GuidesCommand::Refine { name, demo } => {
            let d = guides::gmr4::read_path_demo(&demo)?;
            let (g, m, rep) = lib.refine_guide_points(&name, &d.points(), &opts)?;
            let v = lib.update(&name, &g, m, format!("refined with {}", d.name))?;
            crate::outln!(
                "refined guide {name} -> version {v}: M = {m}, {} iterations, L = {:.4}",
                rep.iterations,
                rep.log_likelihood.last().copied().unwrap_or(f64::NAN)
            )?;
        }
        GuidesCommand::Revert { name, to } => {
            let v = lib.revert(&name, to)?;
            crate::outln!("guide {name}: version {v} = version {}", to.unwrap_or(0))?;
        }
        GuidesCommand::Export {
            out,
            samples,
            format,
        } => {
            std::fs::create_dir_all(&out).map_err(|e| LearnError::io(&out, e))?;
            let mut manifest = Vec::new();
            for (i, e) in lib.entries().iter().enumerate() {
                let table = guides::gmr4::guide_table(&e.gmm, samples)?;
                let bytes = guides::gmr4::encode_table(&table)?;
                let mut item = serde_json::json!({
                    "index": i,
                    "name": e.file.name,
                    "version": e.file.current().version,
                    "samples": table.len(),
                    "bytes": bytes.len(),
                });
                match format {
                    ExportFormat::Bin => {
                        let file = format!("guide-{i}.bin");
                        write_atomic(&out.join(&file), &bytes)?;
                        item["file"] = file.into();
                    }
                    ExportFormat::Json => item["table"] = serde_json::to_value(&table)?,
                }
                manifest.push(item);
            }
            let doc = serde_json::json!({ "guides": manifest });
            write_atomic(
                &out.join("guides.json"),
                serde_json::to_string_pretty(&doc)?.as_bytes(),
            )?;
            crate::outln!("{} guide tables -> {}", lib.entries().len(), out.display())?;
        }
        GuidesCommand::InitDefault(demonstrator) => {
            let layout = crate::scenario::pick_place::PickPlaceLayout::default();
            let t = Instant::now();
            let per_box = demonstrator.per_box;
            guides::init_default(&mut lib, &layout, per_box, &demonstrator.config(), &opts)?;
            crate::outln!(
                "default library ({} guides, {per_box} demonstrations each) -> {} in {:.2?}",
                layout.boxes.len(),
                lib.dir().display(),
                t.elapsed()
            )?;
        }
    }
    Ok(())
}
