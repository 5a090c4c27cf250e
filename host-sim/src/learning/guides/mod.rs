//! The library of virtual guides of seed 001 (Raiola et al. 2017), host side: guides learned
//! from demonstrations `[x, y, z, s]` as GMMs (§4, eq. 8–11), their GMR tables for the
//! firmware's virtual mechanisms (eq. 12–17), incremental EM (§6.1, eq. 30–35), incremental
//! clustering by relative likelihood (§6.2, eq. 36–40), the crash-safe folder store with
//! version history, and the pick-and-place demonstrations of §7.
//!
//! - [`gmr4`]: one guide — fit, `f(s)`, `df/ds`, eq. 17 covariance, `GuideSample` table,
//!   demonstration CSV reader and DTW alignment;
//! - [`incremental`]: eq. 30–35 with the stop criterion eq. 29;
//! - [`phase`]: a new demonstration at an existing guide's phase (DTW against its mean path);
//! - [`cluster`]: eq. 36–40, refine-or-create;
//! - [`library`]: the folder store and the incremental workflow;
//! - [`demos`]: the pick-and-place layout and its simulated demonstrator;
//! - [`cli`]: `host-sim guides …`.

pub mod cli;
pub mod cluster;
pub mod demos;
pub mod gmr4;
pub mod incremental;
pub mod library;
pub mod phase;

use crate::scenario::pick_place::PickPlaceLayout;
use demos::{PathDemoConfig, demonstration};
use gmr4::GuideOptions;
use library::Library;

use super::error::Result;

/// Builds the default library of §7 (the expert's guides, Fig. 10) in `lib`: for each box,
/// demonstration 0 creates a guide named after the box (batch EM), and demonstrations
/// `1..per_box` refine it with the incremental EM, as seed 001 §7 built its guides ("we used
/// the incremental training presented in Section 6"). The refinements are forced onto the
/// box's guide (the expert knows which guide a demonstration is for, like `guides refine`).
/// Returns the demonstrations used, per box.
///
/// # Errors
/// Those of the generator, [`gmr4::fit_guide`], [`incremental::refine`] and the library
/// (e.g. [`super::LearnError::InvalidGuideName`] when a box's guide already exists).
pub fn init_default(
    lib: &mut Library,
    layout: &PickPlaceLayout,
    per_box: usize,
    cfg: &PathDemoConfig,
    opts: &GuideOptions,
) -> Result<Vec<Vec<gmr4::PathDemo>>> {
    let mut all = Vec::with_capacity(layout.boxes.len());
    for (bi, b) in layout.boxes.iter().enumerate() {
        let mut used = Vec::with_capacity(per_box);
        for i in 0..per_box.max(1) {
            let d = demonstration(layout, bi, cfg, i)?;
            let pts = d.points();
            if i == 0 {
                let (g, _) = gmr4::fit_guide(&pts, opts)?;
                lib.create(
                    b.name,
                    &g,
                    (pts.len() / gmr4::WIDTH) as u64,
                    format!("created from {}", d.name),
                )?;
            } else {
                let (g, m, _) = lib.refine_guide_points(b.name, &pts, opts)?;
                lib.update(b.name, &g, m, format!("refined with {}", d.name))?;
            }
            used.push(d);
        }
        all.push(used);
    }
    Ok(all)
}
