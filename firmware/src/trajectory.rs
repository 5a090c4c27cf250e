//! The position-based trajectory fixture (seed 000 §V-A).
//!
//! The host trains a GMM on R¹×R³×S³ and evaluates GMR (eq. (13)–(14)) at `D` equally spaced
//! times; the resulting table `{t_d, μ_d, Σ_d}` is uploaded over CAN. Each tick the controller
//! picks the sample whose mean is closest to the end effector and its closer neighbour in
//! time, projects the end-effector position onto the segment between the two means, and
//! interpolates on the manifold there (geodesic between the means, covariances transported to
//! the interpolated mean and blended linearly). The result is the single trajectory expert
//! `N(μ_PB, Σ_PB)` of the PoE.
//!
//! Choosing the two samples as "nearest plus its nearer time neighbour" rather than "the two
//! nearest" keeps the pair adjacent along the trajectory, so a path that passes close to
//! itself never interpolates across a loop.

use heapless::Vec;
use nalgebra::Matrix6;
use shared::{Gaussian, MathError, Pose};

/// Capacity of a trajectory table (GMR samples `D`): the wire's, so every table that decodes
/// fits.
pub const MAX_TABLE: usize = shared::wire::table::TRAJECTORY_CAPACITY;

/// One GMR sample of the table.
#[derive(Debug, Clone, Copy)]
pub struct TableSample {
    /// Normalised time `t_d ∈ [0, 1]`.
    pub t: f32,
    /// `N(μ_d, Σ_d)` of eq. (14) at `t_d`.
    pub gaussian: Gaussian<f32>,
}

/// Why a table was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum TableError {
    /// No samples.
    Empty,
    /// More than [`MAX_TABLE`] samples.
    TooLarge,
    /// Sample `index` has an invalid mean or covariance.
    BadSample {
        /// Index of the offending sample.
        index: usize,
        /// What was wrong with it.
        error: MathError,
    },
    /// Times are not finite and strictly increasing.
    TimesNotIncreasing,
}

impl core::fmt::Display for TableError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            TableError::Empty => f.write_str("trajectory table has no samples"),
            TableError::TooLarge => {
                write!(f, "trajectory table has more than {MAX_TABLE} samples")
            }
            // The cause is part of the message (not `source`): a target logs one line.
            TableError::BadSample { index, error } => {
                write!(f, "trajectory table sample {index} is invalid: {error}")
            }
            TableError::TimesNotIncreasing => {
                f.write_str("trajectory table times are not finite and strictly increasing")
            }
        }
    }
}

impl core::error::Error for TableError {}

/// A validated trajectory table.
#[derive(Debug, Clone, Default)]
pub struct TrajectoryTable {
    samples: Vec<TableSample, MAX_TABLE>,
    version: u16,
}

impl TrajectoryTable {
    /// Builds a table from `(t, mean [x y z qw qx qy qz], Σ)` triples, validating each.
    ///
    /// # Errors
    /// [`TableError`] naming the first problem; nothing is kept from a rejected table.
    pub fn from_samples<I>(version: u16, samples: I) -> Result<Self, TableError>
    where
        I: IntoIterator<Item = (f32, [f32; 7], Matrix6<f32>)>,
    {
        let mut t = Self::default();
        t.refill(version, samples)?;
        Ok(t)
    }

    /// [`TrajectoryTable::from_samples`] in place (no 20 KB table passed by value: the
    /// Cortex-M targets build their table where it lives). On error the table is left empty.
    ///
    /// # Errors
    /// As [`TrajectoryTable::from_samples`].
    pub fn refill<I>(&mut self, version: u16, samples: I) -> Result<(), TableError>
    where
        I: IntoIterator<Item = (f32, [f32; 7], Matrix6<f32>)>,
    {
        let out = &mut self.samples;
        out.clear();
        self.version = version;
        let r = Self::fill(out, samples);
        if r.is_err() {
            out.clear();
        }
        r
    }

    /// Whether `samples` would make a valid table ([`TrajectoryTable::from_samples`] would
    /// succeed), without building it: a node validates an upload before it rebuilds its table
    /// in place ([`crate::Controller::load_table`]), so a rejected upload leaves the table in
    /// use untouched and no second 20 KB table is needed, in memory or on the stack.
    ///
    /// # Errors
    /// As [`TrajectoryTable::from_samples`].
    pub fn check<I>(samples: I) -> Result<(), TableError>
    where
        I: IntoIterator<Item = (f32, [f32; 7], Matrix6<f32>)>,
    {
        let mut n = 0usize;
        Self::scan(samples, |_| {
            n += 1;
            if n > MAX_TABLE {
                Err(TableError::TooLarge)
            } else {
                Ok(())
            }
        })
    }

    fn fill<I>(out: &mut Vec<TableSample, MAX_TABLE>, samples: I) -> Result<(), TableError>
    where
        I: IntoIterator<Item = (f32, [f32; 7], Matrix6<f32>)>,
    {
        Self::scan(samples, |s| out.push(s).map_err(|_| TableError::TooLarge))
    }

    /// Validates `samples` in order and hands each built sample to `keep`: the one
    /// definition of a valid table, for [`TrajectoryTable::check`] and the fill.
    fn scan<I>(
        samples: I,
        mut keep: impl FnMut(TableSample) -> Result<(), TableError>,
    ) -> Result<(), TableError>
    where
        I: IntoIterator<Item = (f32, [f32; 7], Matrix6<f32>)>,
    {
        let mut last_t: Option<f32> = None;
        for (index, (t, mean, cov)) in samples.into_iter().enumerate() {
            let bad = |error| TableError::BadSample { index, error };
            let pose = Pose::from_array(mean).map_err(bad)?;
            let gaussian = Gaussian::new(pose, cov).map_err(bad)?;
            if !t.is_finite() || last_t.is_some_and(|p| p >= t) {
                return Err(TableError::TimesNotIncreasing);
            }
            last_t = Some(t);
            keep(TableSample { t, gaussian })?;
        }
        if last_t.is_none() {
            return Err(TableError::Empty);
        }
        Ok(())
    }

    /// The samples, in time order.
    pub fn samples(&self) -> &[TableSample] {
        &self.samples
    }

    /// The upload version this table came with.
    pub fn version(&self) -> u16 {
        self.version
    }
}

/// The trajectory expert at the end-effector pose: `(μ_PB, Σ_PB, t)` with `t` the interpolated
/// normalised time, or `None` if the table is empty or the interpolation is not finite.
pub fn expert(table: &TrajectoryTable, x_ee: &Pose<f32>) -> Option<(Pose<f32>, Matrix6<f32>, f32)> {
    let s = table.samples();
    let p = x_ee.position;
    let d2 = |i: usize| {
        s.get(i)
            .map(|x| (x.gaussian.mean().position - p).norm_squared())
    };
    let mut best = 0;
    let mut best_d = f32::INFINITY;
    for (i, x) in s.iter().enumerate() {
        let d = (x.gaussian.mean().position - p).norm_squared();
        if d < best_d {
            best_d = d;
            best = i;
        }
    }
    let first = s.get(best)?;
    // The nearer of the two time neighbours (if any).
    let prev = best.checked_sub(1).and_then(|i| d2(i).map(|d| (i, d)));
    let next = d2(best + 1).map(|d| (best + 1, d));
    let other = match (prev, next) {
        (Some(a), Some(b)) => Some(if a.1 <= b.1 { a.0 } else { b.0 }),
        (Some(a), None) => Some(a.0),
        (None, Some(b)) => Some(b.0),
        (None, None) => None,
    };
    let Some(other) = other else {
        let g = &first.gaussian;
        return Some((*g.mean(), *g.cov(), first.t));
    };
    let (ia, ib) = if other < best {
        (other, best)
    } else {
        (best, other)
    };
    let (a, b) = (s.get(ia)?, s.get(ib)?);
    let (ma, mb) = (a.gaussian.mean(), b.gaussian.mean());
    let seg = mb.position - ma.position;
    let len2 = seg.norm_squared();
    let u = if len2 > 0.0 {
        (seg.dot(&(p - ma.position)) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mu = ma.exp(&(ma.log(mb) * u));
    let ca = ma.transport_covariance(&mu, a.gaussian.cov());
    let cb = mb.transport_covariance(&mu, b.gaussian.cov());
    let cov = ca * (1.0 - u) + cb * u;
    let t = a.t + (b.t - a.t) * u;
    (mu.is_finite() && cov.iter().all(|c| c.is_finite())).then_some((mu, cov, t))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_errors_have_distinct_messages() {
        let all = [
            TableError::Empty,
            TableError::TooLarge,
            TableError::BadSample {
                index: 7,
                error: MathError::NotPositiveDefinite,
            },
            TableError::TimesNotIncreasing,
        ];
        // Exhaustive: a new variant does not compile until it is listed above.
        for e in &all {
            match e {
                TableError::Empty
                | TableError::TooLarge
                | TableError::BadSample { .. }
                | TableError::TimesNotIncreasing => {}
            }
        }
        let dyns = all.each_ref().map(|e| e as &dyn core::error::Error);
        crate::testing::assert_distinct_messages(&dyns);
        // The offending sample and the cause are named.
        let m = crate::testing::message(&all[2]);
        assert!(
            m.contains("sample 7") && m.contains("positive definite"),
            "{m}"
        );
    }
}
