//! The library of guides on disk (seed 001 §6.2: "only the GMM parameters are stored";
//! "the user can, at any time, revert a guide to its original shape").
//!
//! ## Layout of a library folder
//! - `NAME.guide.json`, one per guide: its whole version history. Version 0 is the guide as
//!   created; every refinement appends a version; a revert appends a copy of the version
//!   reverted to (so a revert is itself in the history and can be undone). Each version
//!   holds `{π_k, μ_k, Σ_k, M}` (eq. 8 and footnote 3), nothing else — no demonstration.
//! - `index.json`: the guides' order, which is the firmware's guide index `i` of
//!   `TableKind::Guide(i)` at export.
//!
//! ## Crash safety
//! Every file is written to `.FILE.tmp` in the same folder, `fsync`ed, renamed over the old
//! file (atomic on POSIX file systems) and the folder `fsync`ed: a reader sees the old or the
//! new file, never half of one. A new guide's file is written *before* the index; when the
//! index write is interrupted, [`Library::open`] finds the guide file that the index does not
//! list and appends it to the order, so no guide is lost. Leftover `.tmp` files (an
//! interrupted write) are ignored and replaced by the next write of that file.
//!
//! ## Errors
//! A guide file or index that exists but cannot be parsed or holds inconsistent parameters
//! is [`LearnError::CorruptLibrary`] naming the file; opening fails and nothing is written,
//! so the user can repair or remove the file.

use std::collections::BTreeSet;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use shared::wire::messages::MAX_GUIDES;

use super::cluster::{Candidate, Choice, decide};
use super::gmr4::{GuideOptions, R4, WIDTH, check_guide};
use super::incremental::{IncrementalReport, refine};
use super::phase::{DEFAULT_BAND, align_to_guide, positions};
use crate::learning::em::Gmm;
use crate::learning::error::{LearnError, Result};
use crate::learning::manifold::Euclidean;

/// Format number written into every file (bumped on incompatible changes).
pub(crate) const FORMAT: u32 = 1;
/// File name of the index.
pub(crate) const INDEX: &str = "index.json";
/// Suffix of a guide file.
pub const GUIDE_SUFFIX: &str = ".guide.json";

/// One stored version of a guide: `θ = {π_k, μ_k, Σ_k, M}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GuideVersion {
    /// 0 for the original, then 1, 2, … in the order they were made.
    pub version: u32,
    /// What made it ("created from blue-1", "refined with …", "revert to version 0").
    pub note: String,
    /// `M`, the number of samples the parameters summarise.
    pub samples: u64,
    /// `π_k`.
    pub priors: Vec<f64>,
    /// `μ_k = [x, y, z, s]`.
    pub means: Vec<[f64; WIDTH]>,
    /// `Σ_k`, row-major 4×4.
    pub covariances: Vec<[f64; WIDTH * WIDTH]>,
}

impl GuideVersion {
    fn from_gmm(version: u32, note: String, gmm: &Gmm<Euclidean>, samples: u64) -> Self {
        Self {
            version,
            note,
            samples,
            priors: gmm.priors().to_vec(),
            means: gmm
                .means()
                .iter()
                .map(|m| std::array::from_fn(|i| m[i]))
                .collect(),
            covariances: gmm
                .covariances()
                .iter()
                .map(|c| std::array::from_fn(|i| c[(i / WIDTH, i % WIDTH)]))
                .collect(),
        }
    }

    /// The mixture of this version.
    ///
    /// # Errors
    /// Those of [`Gmm::new`] (inconsistent parameters).
    pub fn gmm(&self) -> Result<Gmm<Euclidean>> {
        Gmm::new(
            R4,
            self.priors.clone(),
            self.means.iter().map(|m| m.to_vec()).collect(),
            self.covariances
                .iter()
                .map(|c| DMatrix::from_row_slice(WIDTH, WIDTH, c))
                .collect(),
        )
    }
}

/// One guide file: the name and the history; the last version is the current guide.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GuideFile {
    /// [`FORMAT`].
    pub format: u32,
    /// The guide's name (also its file name).
    pub name: String,
    /// Versions `0..=n`, in order.
    pub versions: Vec<GuideVersion>,
}

impl GuideFile {
    /// The current (last) version.
    pub fn current(&self) -> &GuideVersion {
        // `open` refuses files without versions and every operation appends.
        &self.versions[self.versions.len() - 1]
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct IndexFile {
    format: u32,
    guides: Vec<String>,
}

/// A guide in memory: its file and its current mixture.
#[derive(Debug, Clone)]
pub struct Entry {
    /// The stored file.
    pub file: GuideFile,
    /// The current version's mixture.
    pub gmm: Gmm<Euclidean>,
}

/// An open library folder (module doc).
#[derive(Debug)]
pub struct Library {
    dir: PathBuf,
    entries: Vec<Entry>,
    /// Index entries that were missing and recovered from guide files on open.
    recovered: Vec<String>,
    /// Fault injection: the write of this file name fails half-way (tests of the crash
    /// guarantees).
    fail_write: Option<String>,
}

/// True for names made of ASCII letters, digits, `-` and `_`, 1–64 characters.
pub(crate) fn valid_name(name: &str) -> bool {
    (1..=64).contains(&name.len())
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
}

fn corrupt(path: &Path, reason: impl std::fmt::Display) -> LearnError {
    LearnError::CorruptLibrary {
        path: path.into(),
        reason: reason.to_string(),
    }
}

fn read_guide_file(path: &Path) -> Result<Entry> {
    let text = std::fs::read_to_string(path).map_err(|e| LearnError::io(path, e))?;
    parse_guide_file(&text, path)
}

/// Parses and checks the text of the guide file at `path` (its name must match the guide's).
///
/// # Errors
/// [`LearnError::CorruptLibrary`] naming `path`.
pub(crate) fn parse_guide_file(text: &str, path: &Path) -> Result<Entry> {
    let file: GuideFile = serde_json::from_str(text).map_err(|e| corrupt(path, e))?;
    if file.format != FORMAT {
        return Err(corrupt(
            path,
            format!("format {} (expected {FORMAT})", file.format),
        ));
    }
    let stem = path
        .file_name()
        .and_then(|n| n.to_str())
        .and_then(|n| n.strip_suffix(GUIDE_SUFFIX));
    if stem != Some(file.name.as_str()) || !valid_name(&file.name) {
        return Err(corrupt(path, format!("holds guide `{}`", file.name)));
    }
    if file.versions.is_empty() {
        return Err(corrupt(path, "no versions"));
    }
    for (i, v) in file.versions.iter().enumerate() {
        if v.version as usize != i {
            return Err(corrupt(
                path,
                format!("version {} at position {i}", v.version),
            ));
        }
        v.gmm()
            .map_err(|e| corrupt(path, format!("version {i}: {e}")))?;
    }
    let gmm = file.current().gmm().map_err(|e| corrupt(path, e))?;
    Ok(Entry { file, gmm })
}

/// Parses and checks the text of the index at `path`: the guide names in order.
///
/// # Errors
/// [`LearnError::CorruptLibrary`] naming `path` (bad JSON, another format, duplicate or
/// invalid names).
pub(crate) fn parse_index(text: &str, path: &Path) -> Result<Vec<String>> {
    let idx: IndexFile = serde_json::from_str(text).map_err(|e| corrupt(path, e))?;
    if idx.format != FORMAT {
        return Err(corrupt(path, format!("format {}", idx.format)));
    }
    let unique: BTreeSet<&String> = idx.guides.iter().collect();
    if unique.len() != idx.guides.len() || !idx.guides.iter().all(|n| valid_name(n)) {
        return Err(corrupt(path, "duplicate or invalid guide names"));
    }
    Ok(idx.guides)
}

/// The text of a guide file (pretty JSON), as [`Library`] writes it.
///
/// # Errors
/// [`LearnError::InvalidModel`] when serde_json refuses a value.
pub(crate) fn guide_file_json(file: &GuideFile) -> Result<String> {
    serde_json::to_string_pretty(file).map_err(|e| LearnError::InvalidModel(e.to_string()))
}

/// The text of the index listing `guides` in order, as [`Library`] writes it.
///
/// # Errors
/// [`LearnError::InvalidModel`] when serde_json refuses a value.
pub(crate) fn index_json(guides: Vec<String>) -> Result<String> {
    let idx = IndexFile {
        format: FORMAT,
        guides,
    };
    serde_json::to_string_pretty(&idx).map_err(|e| LearnError::InvalidModel(e.to_string()))
}

/// Writes `bytes` to `path` crash-safely (module doc). With `fail`, writes half of the bytes
/// to the temporary file and returns an error, as an interrupted write would leave things.
fn write_atomic_synced(path: &Path, bytes: &[u8], fail: bool) -> Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp"));
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |e| LearnError::io(p, e)
    };
    let mut f = File::create(&tmp).map_err(io(&tmp))?;
    if fail {
        f.write_all(&bytes[..bytes.len() / 2]).map_err(io(&tmp))?;
        return Err(LearnError::io(
            &tmp,
            std::io::Error::other("injected write failure"),
        ));
    }
    f.write_all(bytes).map_err(io(&tmp))?;
    f.sync_all().map_err(io(&tmp))?;
    drop(f);
    std::fs::rename(&tmp, path).map_err(io(path))?;
    // The rename is durable once the folder is.
    File::open(dir).and_then(|d| d.sync_all()).map_err(io(dir))
}

/// What [`Library::add_demonstration`] did.
#[derive(Debug, Clone)]
pub struct AddOutcome {
    /// The guide refined or created.
    pub name: String,
    /// True when a new guide was created.
    pub created: bool,
    /// Its new version.
    pub version: u32,
    /// Every guide that existed before, with its relative likelihood (eq. 36–40), in
    /// library order: `(name, candidate)`.
    pub candidates: Vec<(String, Candidate)>,
    /// `𝓛(θ_ML | ζ̃)`.
    pub ml_log_likelihood: f64,
    /// The incremental EM's history, when a guide was refined.
    pub refinement: Option<IncrementalReport>,
    /// Best over second-best relative likelihood ([`super::cluster::Decision::margin`]).
    pub margin: Option<f64>,
}

impl Library {
    /// Opens (creating the folder if needed) a library: reads the index and every guide file,
    /// recovering guide files the index does not list (module doc).
    ///
    /// # Errors
    /// [`LearnError::Io`], [`LearnError::CorruptLibrary`] (naming the file) for an unreadable
    /// index or guide file, or an index that names a guide whose file is gone.
    pub fn open(dir: &Path) -> Result<Self> {
        std::fs::create_dir_all(dir).map_err(|e| LearnError::io(dir, e))?;
        let index_path = dir.join(INDEX);
        let mut order: Vec<String> = match std::fs::read_to_string(&index_path) {
            Ok(text) => parse_index(&text, &index_path)?,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(e) => return Err(LearnError::io(&index_path, e)),
        };
        let mut on_disk = BTreeSet::new();
        for de in std::fs::read_dir(dir).map_err(|e| LearnError::io(dir, e))? {
            let de = de.map_err(|e| LearnError::io(dir, e))?;
            let name = de.file_name().to_string_lossy().into_owned();
            if name.starts_with('.') {
                continue; // temporary files of interrupted writes
            }
            if let Some(stem) = name.strip_suffix(GUIDE_SUFFIX) {
                on_disk.insert(stem.to_string());
            }
        }
        let mut recovered = Vec::new();
        for n in &on_disk {
            if !order.contains(n) {
                recovered.push(n.clone());
            }
        }
        order.extend(recovered.iter().cloned());
        let mut entries = Vec::with_capacity(order.len());
        for n in &order {
            let path = dir.join(format!("{n}{GUIDE_SUFFIX}"));
            if !on_disk.contains(n) {
                return Err(corrupt(
                    &index_path,
                    format!("lists guide `{n}` but {} is missing", path.display()),
                ));
            }
            entries.push(read_guide_file(&path)?);
        }
        let mut lib = Self {
            dir: dir.to_path_buf(),
            entries,
            recovered,
            fail_write: None,
        };
        if !lib.recovered.is_empty() {
            // Repair the index so the recovered guides keep their place from now on.
            lib.write_index()?;
        }
        Ok(lib)
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }
    /// The guides in index order.
    pub fn entries(&self) -> &[Entry] {
        &self.entries
    }
    /// Guides [`Library::open`] found without an index entry (an interrupted `add`).
    pub fn recovered(&self) -> &[String] {
        &self.recovered
    }
    /// The guide called `name`.
    ///
    /// # Errors
    /// [`LearnError::UnknownGuide`].
    pub fn get(&self, name: &str) -> Result<&Entry> {
        self.entries
            .iter()
            .find(|e| e.file.name == name)
            .ok_or_else(|| LearnError::UnknownGuide(name.into()))
    }
    /// Makes the next write of file `file_name` (e.g. `index.json`) fail half-way, to test
    /// the crash guarantees.
    pub fn inject_write_failure(&mut self, file_name: &str) {
        self.fail_write = Some(file_name.into());
    }

    fn write(&mut self, file_name: &str, bytes: &[u8]) -> Result<()> {
        let fail = self.fail_write.as_deref() == Some(file_name);
        if fail {
            self.fail_write = None;
        }
        write_atomic_synced(&self.dir.join(file_name), bytes, fail)
    }

    fn write_guide(&mut self, file: &GuideFile) -> Result<()> {
        let text = guide_file_json(file)?;
        self.write(&format!("{}{GUIDE_SUFFIX}", file.name), text.as_bytes())
    }

    fn write_index(&mut self) -> Result<()> {
        let text = index_json(self.entries.iter().map(|e| e.file.name.clone()).collect())?;
        self.write(INDEX, text.as_bytes())
    }

    /// A name not yet used: `guide-N` with the smallest free `N ≥ 1`.
    pub fn fresh_name(&self) -> String {
        (1..)
            .map(|i| format!("guide-{i}"))
            .find(|n| self.get(n).is_err())
            .unwrap_or_default()
    }

    /// Adds a guide (version 0) fitted on `samples` points. The guide file is written
    /// before the index (module doc): when the guide file cannot be written nothing changes;
    /// when only the index write fails, the guide is on disk (and [`Library::open`] recovers
    /// it) and stays in this library, and the error is returned.
    ///
    /// # Errors
    /// [`LearnError::InvalidGuideName`] (bad or taken), [`LearnError::LibraryFull`] at
    /// [`MAX_GUIDES`] guides, a non-guide mixture, [`LearnError::Io`].
    pub fn create(
        &mut self,
        name: &str,
        gmm: &Gmm<Euclidean>,
        samples: u64,
        note: String,
    ) -> Result<()> {
        check_guide(gmm)?;
        if !valid_name(name) || self.get(name).is_ok() {
            return Err(LearnError::InvalidGuideName(name.into()));
        }
        if self.entries.len() >= MAX_GUIDES as usize {
            return Err(LearnError::LibraryFull(self.entries.len()));
        }
        let file = GuideFile {
            format: FORMAT,
            name: name.into(),
            versions: vec![GuideVersion::from_gmm(0, note, gmm, samples)],
        };
        self.write_guide(&file)?;
        self.entries.push(Entry {
            file,
            gmm: gmm.clone(),
        });
        self.write_index()
    }

    fn append(
        &mut self,
        name: &str,
        gmm: Gmm<Euclidean>,
        samples: u64,
        note: String,
    ) -> Result<u32> {
        check_guide(&gmm)?;
        let i = self
            .entries
            .iter()
            .position(|e| e.file.name == name)
            .ok_or_else(|| LearnError::UnknownGuide(name.into()))?;
        let mut file = self.entries[i].file.clone();
        let version = file.versions.len() as u32;
        file.versions
            .push(GuideVersion::from_gmm(version, note, &gmm, samples));
        // Memory changes only once the file is safely on disk.
        self.write_guide(&file)?;
        self.entries[i] = Entry { file, gmm };
        Ok(version)
    }

    /// Stores a refined guide as a new version of `name`; returns the version.
    ///
    /// # Errors
    /// [`LearnError::UnknownGuide`], [`LearnError::Io`].
    pub fn update(
        &mut self,
        name: &str,
        gmm: &Gmm<Euclidean>,
        samples: u64,
        note: String,
    ) -> Result<u32> {
        self.append(name, gmm.clone(), samples, note)
    }

    /// Reverts `name` to version `to` (default 0, the original shape) by appending a copy of
    /// it; the parameters are bit-equal to the stored version's. Returns the new version.
    ///
    /// # Errors
    /// [`LearnError::UnknownGuide`], [`LearnError::UnknownVersion`], [`LearnError::Io`].
    pub fn revert(&mut self, name: &str, to: Option<u32>) -> Result<u32> {
        let e = self.get(name)?;
        let to = to.unwrap_or(0);
        let last = e.file.versions.len() as u32 - 1;
        let v = e
            .file
            .versions
            .get(to as usize)
            .ok_or_else(|| LearnError::UnknownVersion {
                name: name.into(),
                version: to,
                last,
            })?
            .clone();
        let gmm = v.gmm()?;
        self.append(name, gmm, v.samples, format!("revert to version {to}"))
    }

    /// The incremental workflow of seed 001 §6 (Fig. 9 right) for one new demonstration
    /// `points` (rows `[x, y, z, s]`, `s` its own normalised time): the clustering decision of
    /// eq. 36–40 with threshold `c` (each guide scored at its DTW phase, [`decide`]), then
    /// either the incremental EM (eq. 30–35) on the most plausible guide with the
    /// demonstration at that guide's phase, or `θ_ML` stored as a new guide named `new_name`
    /// (default [`Library::fresh_name`]).
    ///
    /// # Errors
    /// Those of [`decide`], [`refine`], [`Library::create`] and [`Library::update`].
    pub fn add_demonstration(
        &mut self,
        points: &[f64],
        note: &str,
        new_name: Option<&str>,
        opts: &GuideOptions,
        c: f64,
    ) -> Result<AddOutcome> {
        let guides: Vec<&Gmm<Euclidean>> = self.entries.iter().map(|e| &e.gmm).collect();
        let d = decide(&guides, points, opts, c)?;
        let candidates: Vec<(String, Candidate)> = d
            .candidates
            .iter()
            .map(|c2| (self.entries[c2.index].file.name.clone(), c2.clone()))
            .collect();
        let m_new = (points.len() / WIDTH) as u64;
        let margin = d.margin();
        match d.choice {
            Choice::Refine { index } => {
                let name = self.entries[index].file.name.clone();
                // `decide` resamples the demonstration at the chosen guide's phase.
                let aligned = d.refine_points.as_deref().ok_or_else(|| {
                    LearnError::InvalidParameter("refine decision without aligned data".into())
                })?;
                let e = &self.entries[index];
                let (gmm, samples, rep) = refine(&e.gmm, e.file.current().samples, aligned, opts)?;
                let version = self.update(&name, &gmm, samples, format!("refined with {note}"))?;
                Ok(AddOutcome {
                    name,
                    created: false,
                    version,
                    candidates,
                    ml_log_likelihood: d.ml_log_likelihood,
                    refinement: Some(rep),
                    margin,
                })
            }
            Choice::Create => {
                let name = new_name.map_or_else(|| self.fresh_name(), str::to_string);
                self.create(&name, &d.ml, m_new, format!("created from {note}"))?;
                Ok(AddOutcome {
                    name,
                    created: true,
                    version: 0,
                    candidates,
                    ml_log_likelihood: d.ml_log_likelihood,
                    refinement: None,
                    margin,
                })
            }
        }
    }

    /// The incremental EM of `name` with the demonstration `points` (rows `[x, y, z, s]`;
    /// only the positions are used) at the guide's phase: the positions DTW-aligned to the
    /// guide's mean path and resampled on its phase grid ([`align_to_guide`]), as
    /// [`Library::add_demonstration`] refines. Nothing is stored.
    ///
    /// # Errors
    /// [`LearnError::UnknownGuide`], those of [`align_to_guide`] and of [`refine`].
    pub fn refine_guide_points(
        &self,
        name: &str,
        points: &[f64],
        opts: &GuideOptions,
    ) -> Result<(Gmm<Euclidean>, u64, IncrementalReport)> {
        let e = self.get(name)?;
        super::gmr4::check_points(points)?;
        let aligned = align_to_guide(&e.gmm, &positions(points), DEFAULT_BAND)?;
        refine(&e.gmm, e.file.current().samples, &aligned.resampled, opts)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names() {
        assert!(valid_name("blue-box_2"));
        assert!(!valid_name(""));
        assert!(!valid_name("../x"));
        assert!(!valid_name("a b"));
        assert!(!valid_name(&"a".repeat(65)));
    }
}
