//! `host-sim demos | train | table | plot`: the command line of the CubeSat trajectory
//! fixture (seed 000 §V-A). `train --space euclidean` fits the same EM to any numeric CSV
//! (the scikit-learn cross-check).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};

use super::demos::{DemoConfig, write_dir};
use super::{plot, train_poses};
use crate::learning::data::{csv_files, read_demo_dir, read_numeric, read_numeric_path};
use crate::learning::dtw::{DtwOptions, align_poses};
use crate::learning::em::{DEFAULT_REG_EUCLIDEAN, DEFAULT_REG_POSE, EmOptions, Init, fit};
use crate::learning::error::LearnError;
use crate::learning::gmr;
use crate::learning::manifold::{Euclidean, Layout, Manifold, TimePose};
use crate::learning::model::{AnyGmm, ModelFile, Training, write_atomic};

/// The space the EM runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Space {
    /// Pose demonstrations `t,x,y,z,qw,qx,qy,qz`: DTW, then the GMM on R¹×R³×S³.
    Pose,
    /// Plain numeric CSV files of any width: the GMM on R^n (no DTW).
    Euclidean,
}

/// Initialisation of the EM.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum InitKind {
    /// k-means++ and Lloyd iterations (default for `--space euclidean`).
    Kmeans,
    /// Equal-width bins of the first column, the time (default for `--space pose`).
    Time,
}

/// Arguments of `host-sim train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Folder of demonstration CSV files (all `*.csv`, in name order); for `--space
    /// euclidean` also a single file.
    #[arg(long)]
    pub demos: PathBuf,
    /// Number of Gaussian components K.
    #[arg(long)]
    pub components: usize,
    /// Output model (JSON).
    #[arg(long)]
    pub out: PathBuf,
    /// Space of the data.
    #[arg(long, value_enum, default_value_t = Space::Pose)]
    pub space: Space,
    /// Initial means: a CSV with a header and K rows (pose space: `t,x,y,z,qw,qx,qy,qz`).
    /// Priors and covariances then come from the nearest-mean assignment.
    #[arg(long)]
    pub means_init: Option<PathBuf>,
    /// Initialisation when no `--means-init` is given.
    #[arg(long, value_enum)]
    pub init: Option<InitKind>,
    /// Maximum EM iterations (M-steps).
    #[arg(long, default_value_t = 100)]
    pub max_iter: usize,
    /// Stop when the mean log-likelihood changes by less than this, relatively (seed 001
    /// eq. 29); 0 runs exactly `--max-iter` iterations.
    #[arg(long, default_value_t = 1e-6)]
    pub tol: f64,
    /// Covariance regularisation added to every diagonal (default 1e-6 euclidean, as
    /// scikit-learn; 1e-8 pose).
    #[arg(long)]
    pub reg: Option<f64>,
    /// Seed of the k-means++ draws.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// DTW orientation weight ρ, metres per radian.
    #[arg(long, default_value_t = 0.1)]
    pub dtw_rho: f64,
    /// DTW Sakoe–Chiba band half-width on normalised indices (default: none).
    #[arg(long)]
    pub dtw_band: Option<f64>,
    /// Also write the Fig. 4 plot (SVG) with a table of this many samples (pose space).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Table samples drawn in `--plot`.
    #[arg(long, default_value_t = 32)]
    pub plot_samples: usize,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

fn progress(max: usize, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(max as u64);
    pb.set_style(
        ProgressStyle::with_template(
            "EM {bar:30.cyan/blue} {pos}/{len} iterations  L = {msg}  [{elapsed_precise}]",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    pb
}

fn read_means(path: &Path, width: usize, k: usize) -> anyhow::Result<Vec<Vec<f64>>> {
    let n = read_numeric(path)?;
    if n.columns.len() != width {
        return Err(LearnError::WidthMismatch {
            path: path.into(),
            expected: width,
            found: n.columns.len(),
        }
        .into());
    }
    let means: Vec<Vec<f64>> = n.values.chunks(width).map(<[f64]>::to_vec).collect();
    if means.len() != k {
        bail!(
            "{}: {} initial means for --components {k}",
            path.display(),
            means.len()
        );
    }
    Ok(means)
}

/// With `--means-init`, the initial means of width `width` and the initialisation's name.
fn means_init(
    a: &TrainArgs,
    width: usize,
    opts: &mut EmOptions,
    init_name: &mut String,
) -> anyhow::Result<()> {
    if let Some(f) = &a.means_init {
        opts.init = Init::Means(read_means(f, width, a.components)?);
        *init_name = format!("means:{}", f.display());
    }
    Ok(())
}

/// The model file's record of a training run with `opts` on `demos` files.
fn training_record(
    opts: &EmOptions,
    init: String,
    demos: usize,
    dtw: Option<String>,
    seconds: f64,
) -> Training {
    Training {
        reg_covar: opts.reg_covar,
        tol: opts.tol,
        max_iter: opts.max_iter,
        init,
        seed: opts.seed,
        demos,
        dtw,
        seconds,
    }
}

/// Runs `host-sim train`.
///
/// # Errors
/// Bad input files (typed [`LearnError`]s naming file and line), EM failures, I/O.
pub fn train(a: TrainArgs) -> anyhow::Result<()> {
    let (reg, init_default) = match a.space {
        Space::Pose => (DEFAULT_REG_POSE, InitKind::Time),
        Space::Euclidean => (DEFAULT_REG_EUCLIDEAN, InitKind::Kmeans),
    };
    let width = match a.space {
        Space::Pose => TimePose.ambient_dim(),
        Space::Euclidean => 0,
    };
    let mut opts = EmOptions {
        max_iter: a.max_iter,
        tol: a.tol,
        seed: a.seed,
        ..EmOptions::new(a.components, a.reg.unwrap_or(reg))
    };
    let init_kind = a.init.unwrap_or(init_default);
    opts.init = match init_kind {
        InitKind::Kmeans => Init::KMeans,
        InitKind::Time => Init::TimeBins { coordinate: 0 },
    };
    let mut init_name = format!("{init_kind:?}").to_lowercase();
    let pb = progress(a.max_iter, a.quiet);
    let on_iter = |i: usize, ll: f64| {
        pb.set_position(i as u64);
        pb.set_message(format!("{ll:.6}"));
    };
    let started;
    let (model, summary) = match a.space {
        Space::Pose => {
            means_init(&a, width, &mut opts, &mut init_name)?;
            let demos = read_demo_dir(&a.demos)?;
            let dtw = DtwOptions {
                orientation_weight: a.dtw_rho,
                band: a.dtw_band,
            };
            started = Instant::now();
            let (gmm, report, aligned) = train_poses(&demos, &opts, &dtw, on_iter)?;
            let seconds = started.elapsed().as_secs_f64();
            pb.finish_and_clear();
            let n = aligned.points().len() / 8;
            if let Some(p) = &a.plot {
                let table = gmr::trajectory_table(&gmm, a.plot_samples)?;
                plot::fig4(p, &demos, &aligned, &gmm, &table)
                    .with_context(|| format!("writing {}", p.display()))?;
            }
            let dtw_note = format!(
                "reference = demonstration {} ({} samples), rho = {} m/rad, band = {:?}",
                aligned.reference,
                demos[aligned.reference].len(),
                dtw.orientation_weight,
                dtw.band
            );
            let training = training_record(&opts, init_name, demos.len(), Some(dtw_note), seconds);
            (
                ModelFile::new(&gmm, TimePose.layout(), &report, n, training),
                (report, n, demos.len()),
            )
        }
        Space::Euclidean => {
            let data = read_numeric_path(&a.demos)?;
            let m = Euclidean {
                dim: data.columns.len(),
            };
            means_init(&a, m.dim, &mut opts, &mut init_name)?;
            started = Instant::now();
            let (gmm, report) = fit(&m, &data.values, &opts, on_iter)?;
            let seconds = started.elapsed().as_secs_f64();
            pb.finish_and_clear();
            let files = if a.demos.is_dir() {
                csv_files(&a.demos)?.len()
            } else {
                1
            };
            let training = training_record(&opts, init_name, files, None, seconds);
            let n = data.rows();
            let layout = Layout::Euclidean {
                columns: data.columns,
            };
            (
                ModelFile::new(&gmm, layout, &report, n, training),
                (report, n, files),
            )
        }
    };
    model.write(&a.out)?;
    let (report, n, files) = summary;
    crate::outln!(
        "trained {} components on {n} samples from {files} file(s): L = {:.9} after {} \
         iterations ({}), {:.3} s ({:.2} ms/iteration) -> {}",
        a.components,
        report.log_likelihood.last().copied().unwrap_or(f64::NAN),
        report.iterations,
        if report.converged {
            "converged"
        } else {
            "iteration cap"
        },
        model.training.seconds,
        1e3 * model.training.seconds / (report.iterations + 1) as f64,
        a.out.display()
    )?;
    Ok(())
}

/// Arguments of `host-sim table`.
#[derive(Debug, Args)]
pub struct TableArgs {
    /// Model trained on pose demonstrations (`host-sim train`).
    #[arg(long)]
    pub model: PathBuf,
    /// Number of GMR samples D (2..=64, the firmware's capacity).
    #[arg(long, default_value_t = 64)]
    pub samples: usize,
    /// Output: the table's postcard bytes (`shared::wire::table::encode_table`).
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `host-sim table`.
///
/// # Errors
/// A model that is not R¹×R³×S³, a table larger than the firmware's capacity, I/O.
pub fn table(a: TableArgs) -> anyhow::Result<()> {
    gmr::check_table_size(a.samples)?;
    let AnyGmm::TimePose(gmm) = ModelFile::read(&a.model)?.to_gmm()? else {
        return Err(LearnError::InvalidModel(format!(
            "{}: a trajectory table needs an R1xR3xS3 model",
            a.model.display()
        ))
        .into());
    };
    let samples = gmr::trajectory_table(&gmm, a.samples)?;
    let bytes = gmr::encode(&samples)?;
    write_atomic(&a.out, &bytes)?;
    crate::outln!(
        "{} samples, {} bytes -> {}",
        samples.len(),
        bytes.len(),
        a.out.display()
    )?;
    Ok(())
}

/// Arguments of `host-sim demos`.
#[derive(Debug, Args)]
pub struct DemosArgs {
    /// Output folder (created), one `demo_NNN.csv` per demonstration.
    #[arg(long)]
    pub out: PathBuf,
    /// Number of demonstrations.
    #[arg(long, default_value_t = 100)]
    pub count: usize,
    /// Sampling rate, Hz.
    #[arg(long, default_value_t = 100.0)]
    pub rate: f64,
    /// Fixed number of samples per demonstration (overrides `--rate`).
    #[arg(long)]
    pub samples: Option<usize>,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// Runs `host-sim demos`.
///
/// # Errors
/// Invalid parameters, I/O.
pub fn demos(a: DemosArgs) -> anyhow::Result<()> {
    let cfg = DemoConfig {
        count: a.count,
        rate_hz: a.rate,
        samples: a.samples,
        seed: a.seed,
    };
    let d = write_dir(&cfg, &a.out)?;
    let n: usize = d.iter().map(|d| d.len()).sum();
    crate::outln!(
        "{} demonstrations, {n} samples -> {}",
        d.len(),
        a.out.display()
    )?;
    Ok(())
}

/// Arguments of `host-sim plot`.
#[derive(Debug, Args)]
pub struct PlotArgs {
    /// Pose model (`host-sim train`).
    #[arg(long)]
    pub model: PathBuf,
    /// The demonstrations it was trained on.
    #[arg(long)]
    pub demos: PathBuf,
    /// Output SVG.
    #[arg(long)]
    pub out: PathBuf,
    /// GMR table samples to draw.
    #[arg(long, default_value_t = 32)]
    pub samples: usize,
    /// DTW orientation weight ρ (as in training).
    #[arg(long, default_value_t = 0.1)]
    pub dtw_rho: f64,
}

/// Runs `host-sim plot` (seed 000 Fig. 4).
///
/// # Errors
/// Bad model or demonstrations, drawing, I/O.
pub fn plot(a: PlotArgs) -> anyhow::Result<()> {
    let AnyGmm::TimePose(gmm) = ModelFile::read(&a.model)?.to_gmm()? else {
        bail!("{}: plot needs an R1xR3xS3 model", a.model.display());
    };
    let demos = read_demo_dir(&a.demos)?;
    let aligned = align_poses(
        &demos,
        &DtwOptions {
            orientation_weight: a.dtw_rho,
            band: None,
        },
    )?;
    let table = gmr::trajectory_table(&gmm, a.samples)?;
    plot::fig4(&a.out, &demos, &aligned, &gmm, &table)?;
    crate::outln!("-> {}", a.out.display())?;
    Ok(())
}
