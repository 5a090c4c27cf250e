//! The statistics of a campaign: success rates with Wilson intervals, bootstrap intervals of
//! times, paired tests on per-seed differences.
//!
//! A campaign runs every condition on the same seeds, so conditions are compared *paired*:
//! the Wilcoxon signed-rank test and a paired bootstrap on the per-seed differences of times,
//! McNemar's exact test on the seeds where exactly one of two conditions succeeded. All
//! functions are pure and refuse bad input (empty, NaN, `n = 0`, a level outside (0, 1)) with a
//! [`StatsError`] instead of a NaN or a panic. The deterministic tests match
//! `scipy.stats` / `statsmodels` / numpy (`tests/reference/gen_campaign_stats_refs.py`); the
//! bootstrap is seeded (ChaCha8), so a campaign's report is reproducible.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Why a statistic was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum StatsError {
    /// No observations.
    #[error("no observations")]
    Empty,
    /// An observation is NaN or infinite.
    #[error("observation {index} is {value}, not a finite number")]
    NonFinite {
        /// Its position in the input.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A confidence level outside the open interval (0, 1).
    #[error("confidence level {0} is not in (0, 1)")]
    Level(f64),
    /// A probability outside the open interval (0, 1) given to a quantile.
    #[error("probability {0} is not in (0, 1)")]
    Probability(f64),
    /// A proportion of zero trials.
    #[error("no trials (n = 0)")]
    NoTrials,
    /// More successes than trials.
    #[error("{successes} successes out of {n} trials")]
    TooManySuccesses {
        /// Successes given.
        successes: u64,
        /// Trials given.
        n: u64,
    },
    /// A bootstrap of zero resamples.
    #[error("a bootstrap needs at least one resample")]
    NoResamples,
    /// Every difference is zero: the signed-rank (or sign) test has nothing to rank.
    #[error("all {0} differences are zero: nothing to rank")]
    AllZero(usize),
    /// McNemar's test without discordant pairs (`b = c = 0`): the two conditions never
    /// disagreed, and the test has no count to judge.
    #[error("no discordant pairs (b = c = 0)")]
    NoDiscordant,
    /// A binomial test of more than [`MAX_BINOMIAL_N`] trials (the exact tail sum takes
    /// `min(k, n − k)` steps).
    #[error("{0} trials: more than the exact binomial test sums")]
    TooLarge(u64),
}

/// The most trials [`mcnemar_exact`] and [`sign_test`] sum exactly.
pub const MAX_BINOMIAL_N: u64 = 100_000_000;

/// Result of this module.
pub type Result<T> = std::result::Result<T, StatsError>;

/// A two-sided confidence interval around a point estimate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    /// The point estimate (the proportion, or the statistic of the sample itself).
    pub estimate: f64,
    /// Lower bound.
    pub lo: f64,
    /// Upper bound.
    pub hi: f64,
    /// Confidence level, e.g. 0.95.
    pub level: f64,
}

fn check_level(level: f64) -> Result<()> {
    if level > 0.0 && level < 1.0 {
        Ok(())
    } else {
        Err(StatsError::Level(level))
    }
}

fn check_finite(xs: &[f64]) -> Result<()> {
    if xs.is_empty() {
        return Err(StatsError::Empty);
    }
    match xs.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(StatsError::NonFinite {
            index,
            value: xs[index],
        }),
        None => Ok(()),
    }
}

// ---------------------------------------------------------------------------------------------
// The normal distribution
// ---------------------------------------------------------------------------------------------

/// `P(Z > x)` for `x ≥ 0`, `Z` standard normal, to about 1e-15 relative: `½ erfc(x/√2)` by the
/// series of Abramowitz & Stegun 7.1.6 (positive terms, no cancellation) where `x/√2 < 1.5`,
/// and by Laplace's continued fraction (A&S 7.1.14, modified Lentz) in the tail, where
/// `1 − erf` would cancel.
fn upper_tail(x: f64) -> f64 {
    if x == f64::INFINITY {
        return 0.0;
    }
    const FRAC_1_SQRT_PI: f64 = 0.564_189_583_547_756_3;
    let u = x * std::f64::consts::FRAC_1_SQRT_2;
    let gauss = (-0.5 * x * x).exp(); // e^{-u²}
    if u < 1.5 {
        // erf(u) = 2/√π e^{-u²} Σ_k 2^k u^{2k+1} / (1·3···(2k+1))
        let u2 = u * u;
        let (mut term, mut sum) = (u, u);
        for k in 1..200 {
            term *= 2.0 * u2 / f64::from(2 * k + 1);
            sum += term;
            if term <= sum * 1e-17 {
                break;
            }
        }
        0.5 * (1.0 - 2.0 * FRAC_1_SQRT_PI * gauss * sum)
    } else {
        // √π e^{u²} erfc(u) = 1/(u + (1/2)/(u + 1/(u + (3/2)/(u + …))))
        let tiny = 1e-300;
        let (mut f, mut c, mut d) = (u, u, 0.0);
        for j in 1..10_000 {
            let a = 0.5 * f64::from(j);
            d = u + a * d;
            if d.abs() < tiny {
                d = tiny;
            }
            d = 1.0 / d;
            c = u + a / c;
            if c.abs() < tiny {
                c = tiny;
            }
            let delta = c * d;
            f *= delta;
            if (delta - 1.0).abs() < 1e-16 {
                break;
            }
        }
        0.5 * FRAC_1_SQRT_PI * gauss / f
    }
}

/// The standard normal distribution function `Φ(x)` (NaN for NaN).
#[must_use]
pub fn normal_cdf(x: f64) -> f64 {
    if x.is_nan() {
        f64::NAN
    } else if x < 0.0 {
        upper_tail(-x)
    } else {
        1.0 - upper_tail(x)
    }
}

/// The standard normal quantile `Φ⁻¹(p)`, by Wichura's algorithm AS 241 (PPND16, Applied
/// Statistics 37(3), 1988): three rational approximations, about 1e-16 relative — the one
/// R's `qnorm` uses.
///
/// # Errors
/// [`StatsError::Probability`] unless `0 < p < 1`.
// The coefficients as published (20 digits), so the transcription can be checked against the
// paper; the compiler rounds them to the nearest f64.
#[allow(clippy::excessive_precision)]
pub fn normal_quantile(p: f64) -> Result<f64> {
    if !(p > 0.0 && p < 1.0) {
        return Err(StatsError::Probability(p));
    }
    let horner = |c: &[f64], x: f64| c.iter().rev().fold(0.0, |acc, &k| acc * x + k);
    let q = p - 0.5;
    if q.abs() <= 0.425 {
        const A: [f64; 8] = [
            3.387_132_872_796_366_608,
            1.331_416_678_917_843_774_5e2,
            1.971_590_950_306_551_442_7e3,
            1.373_169_376_550_946_112_5e4,
            4.592_195_393_154_987_145_7e4,
            6.726_577_092_700_870_085_3e4,
            3.343_057_558_358_812_810_5e4,
            2.509_080_928_730_122_672_7e3,
        ];
        const B: [f64; 8] = [
            1.0,
            4.231_333_070_160_091_125_2e1,
            6.871_870_074_920_579_083e2,
            5.394_196_021_424_751_107_7e3,
            2.121_379_430_158_659_586_7e4,
            3.930_789_580_009_271_061e4,
            2.872_908_573_572_194_267_4e4,
            5.226_495_278_852_854_561e3,
        ];
        let r = 0.180_625 - q * q;
        return Ok(q * horner(&A, r) / horner(&B, r));
    }
    let tail = if q < 0.0 { p } else { 1.0 - p };
    let mut r = (-tail.ln()).sqrt();
    let z = if r <= 5.0 {
        const C: [f64; 8] = [
            1.423_437_110_749_683_577_34,
            4.630_337_846_156_545_295_9,
            5.769_497_221_460_691_405_5,
            3.647_848_324_763_204_605_04,
            1.270_458_252_452_368_382_58,
            2.417_807_251_774_506_117_7e-1,
            2.272_384_498_926_918_458_33e-2,
            7.745_450_142_783_414_076_4e-4,
        ];
        const D: [f64; 8] = [
            1.0,
            2.053_191_626_637_758_821_87,
            1.676_384_830_183_803_849_4,
            6.897_673_349_851_000_045_5e-1,
            1.481_039_764_274_800_745_9e-1,
            1.519_866_656_361_645_719_66e-2,
            5.475_938_084_995_344_946e-4,
            1.050_750_071_644_416_843_24e-9,
        ];
        r -= 1.6;
        horner(&C, r) / horner(&D, r)
    } else {
        const E: [f64; 8] = [
            6.657_904_643_501_103_777_2,
            5.463_784_911_164_114_369_9,
            1.784_826_539_917_291_335_8,
            2.965_605_718_285_048_912_3e-1,
            2.653_218_952_657_612_309_3e-2,
            1.242_660_947_388_078_438_6e-3,
            2.711_555_568_743_487_578_15e-5,
            2.010_334_399_292_288_132_65e-7,
        ];
        const F: [f64; 8] = [
            1.0,
            5.998_322_065_558_879_376_9e-1,
            1.369_298_809_227_358_053_1e-1,
            1.487_536_129_085_061_485_25e-2,
            7.868_691_311_456_132_591e-4,
            1.846_318_317_510_054_681_8e-5,
            1.421_511_758_316_445_888_7e-7,
            2.044_263_103_389_939_785_64e-15,
        ];
        r -= 5.0;
        horner(&E, r) / horner(&F, r)
    };
    Ok(if q < 0.0 { -z } else { z })
}

/// The two-sided critical value `z` of `level`: `Φ⁻¹(1 − α/2)` with `α = 1 − level`, computed as
/// `−Φ⁻¹(α/2)` (the small tail is the accurate side, as statsmodels' `norm.isf(α/2)`).
fn critical_z(level: f64) -> Result<f64> {
    check_level(level)?;
    Ok(-normal_quantile((1.0 - level) / 2.0)?)
}

// ---------------------------------------------------------------------------------------------
// Proportions
// ---------------------------------------------------------------------------------------------

/// The Wilson score interval of `successes` out of `n` (Wilson 1927, JASA 22): the set of `p`
/// that a two-sided score test at `level` does not reject. Unlike the Wald interval it never
/// leaves [0, 1] and keeps close to nominal coverage at 0 or `n` successes and small `n`
/// (Brown, Cai & DasGupta 2001) — the usual case for a campaign's success rate.
///
/// # Errors
/// [`StatsError::NoTrials`] for `n = 0`, [`StatsError::TooManySuccesses`], [`StatsError::Level`].
pub fn wilson(successes: u64, n: u64, level: f64) -> Result<Interval> {
    if n == 0 {
        return Err(StatsError::NoTrials);
    }
    if successes > n {
        return Err(StatsError::TooManySuccesses { successes, n });
    }
    let z = critical_z(level)?;
    let (k, nf) = (successes as f64, n as f64);
    let p = k / nf;
    let z2 = z * z;
    let denom = 1.0 + z2 / nf;
    let centre = (p + z2 / (2.0 * nf)) / denom;
    let half = z * (p * (1.0 - p) / nf + z2 / (4.0 * nf * nf)).sqrt() / denom;
    // At 0 (n) successes the bound is exactly 0 (1); the formula leaves a rounding residue.
    let lo = if successes == 0 {
        0.0
    } else {
        (centre - half).max(0.0)
    };
    let hi = if successes == n {
        1.0
    } else {
        (centre + half).min(1.0)
    };
    Ok(Interval {
        estimate: p,
        lo,
        hi,
        level,
    })
}

/// Two-sided exact binomial test of `k` out of `n` at `p = ½`: `min(1, 2 P(X ≤ min(k, n−k)))`
/// (the distribution is symmetric, so "as or less likely" is both tails). Exact integer sums
/// while `C(n, i)` fits a `u128` (n ≤ 120), otherwise terms relative to the largest one.
fn binom_half_two_sided(k: u64, n: u64) -> Result<f64> {
    if n > MAX_BINOMIAL_N {
        return Err(StatsError::TooLarge(n));
    }
    let k = k.min(n - k);
    if 2 * k == n {
        return Ok(1.0);
    }
    if n <= 120 {
        let (mut c, mut sum) = (1u128, 1u128); // C(n, 0)
        for i in 1..=u128::from(k) {
            c = c * (u128::from(n) + 1 - i) / i;
            sum += c;
        }
        // sum ≤ 2^119: one rounding in the conversion, the division by 2^n is exact.
        let p = 2.0 * (sum as f64) * 0.5f64.powi(n as i32);
        return Ok(p.min(1.0));
    }
    // t_k = C(n, k) 2^-n as a product with a separate binary exponent (no over/underflow),
    // then t_{i-1} = t_i · i / (n − i + 1) downwards: a sum of decreasing terms.
    let (mut v, mut e) = (1.0f64, 0i64);
    for i in 1..=k {
        v *= (n - k + i) as f64 / i as f64;
        while v > 2f64.powi(512) {
            v *= 2f64.powi(-512);
            e += 512;
        }
    }
    let mut scale = e - n as i64;
    while scale < -512 {
        v *= 2f64.powi(-512);
        scale += 512;
    }
    let tk = v * 2f64.powi(scale as i32);
    let (mut t, mut sum) = (tk, tk);
    for i in (1..=k).rev() {
        t *= i as f64 / (n - i + 1) as f64;
        sum += t;
    }
    Ok((2.0 * sum).min(1.0))
}

/// McNemar's exact test (McNemar 1947) on paired success/failure: `b` seeds where only the
/// first condition succeeded, `c` where only the second did. Under H0 the discordant pairs
/// split as Binomial(b + c, ½); the two-sided p-value is `scipy.stats.binomtest(b, b + c,
/// 0.5).pvalue`. The concordant pairs carry no information on the difference and are not
/// arguments.
///
/// # Errors
/// [`StatsError::NoDiscordant`] for `b = c = 0`, [`StatsError::TooLarge`].
pub fn mcnemar_exact(b: u64, c: u64) -> Result<f64> {
    let n = b.checked_add(c).ok_or(StatsError::TooLarge(u64::MAX))?;
    if n == 0 {
        return Err(StatsError::NoDiscordant);
    }
    binom_half_two_sided(b, n)
}

/// The sign test on paired differences (Dixon & Mood 1946).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SignTest {
    /// Differences > 0.
    pub n_pos: u64,
    /// Differences < 0.
    pub n_neg: u64,
    /// Differences = 0 (dropped).
    pub n_zero: u64,
    /// Two-sided exact binomial p-value on `n_pos` of `n_pos + n_neg`.
    pub p_two_sided: f64,
}

/// The sign test: [`mcnemar_exact`] on the counts of positive and negative differences, zeros
/// dropped. Only the signs count, so it also holds where the differences' distribution is not
/// symmetric (which the signed-rank test assumes).
///
/// # Errors
/// [`StatsError::Empty`], [`StatsError::NonFinite`], [`StatsError::AllZero`],
/// [`StatsError::TooLarge`].
pub fn sign_test(diffs: &[f64]) -> Result<SignTest> {
    check_finite(diffs)?;
    let n_pos = diffs.iter().filter(|&&d| d > 0.0).count() as u64;
    let n_neg = diffs.iter().filter(|&&d| d < 0.0).count() as u64;
    let n_zero = diffs.len() as u64 - n_pos - n_neg;
    if n_pos + n_neg == 0 {
        return Err(StatsError::AllZero(diffs.len()));
    }
    Ok(SignTest {
        n_pos,
        n_neg,
        n_zero,
        p_two_sided: binom_half_two_sided(n_pos, n_pos + n_neg)?,
    })
}

// ---------------------------------------------------------------------------------------------
// Descriptive statistics
// ---------------------------------------------------------------------------------------------

/// The `q`-quantile of sorted `xs` by linear interpolation between order statistics at the
/// virtual index `q (n − 1)` (Hyndman & Fan 1996 type 7; numpy's default `method='linear'`).
fn quantile_sorted(xs: &[f64], q: f64) -> f64 {
    let n = xs.len();
    let h = q * (n - 1) as f64;
    let i = (h.floor() as usize).min(n - 1);
    let t = h - i as f64;
    if i + 1 >= n {
        return xs[n - 1];
    }
    let (a, b) = (xs[i], xs[i + 1]);
    // numpy's `_lerp`: from the nearer end, so t = 1 gives b exactly.
    if t >= 0.5 {
        b - (b - a) * (1.0 - t)
    } else {
        a + (b - a) * t
    }
}

fn sorted(xs: &[f64]) -> Vec<f64> {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    v
}

/// The `q`-quantile of `xs` (type 7, numpy's default linear interpolation).
///
/// # Errors
/// [`StatsError::Empty`], [`StatsError::NonFinite`], [`StatsError::Probability`] unless
/// `0 ≤ q ≤ 1`.
pub fn quantile(xs: &[f64], q: f64) -> Result<f64> {
    check_finite(xs)?;
    if !(0.0..=1.0).contains(&q) {
        return Err(StatsError::Probability(q));
    }
    Ok(quantile_sorted(&sorted(xs), q))
}

/// The median of `xs` (mean of the two middle values for even `n`).
///
/// # Errors
/// [`StatsError::Empty`], [`StatsError::NonFinite`].
pub fn median(xs: &[f64]) -> Result<f64> {
    quantile(xs, 0.5)
}

/// Five-number summary with mean and standard deviation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Number of observations.
    pub n: usize,
    /// Arithmetic mean.
    pub mean: f64,
    /// Sample standard deviation (divisor `n − 1`); `None` for a single observation.
    pub sd: Option<f64>,
    /// Median.
    pub median: f64,
    /// Smallest observation.
    pub min: f64,
    /// Largest observation.
    pub max: f64,
    /// First quartile (type 7).
    pub q1: f64,
    /// Third quartile (type 7).
    pub q3: f64,
}

/// Describes `xs`: mean, sample SD (two-pass), median and quartiles as numpy's
/// `np.percentile` default, min, max.
///
/// # Errors
/// [`StatsError::Empty`], [`StatsError::NonFinite`].
pub fn describe(xs: &[f64]) -> Result<Summary> {
    check_finite(xs)?;
    let s = sorted(xs);
    let n = s.len();
    let mean = xs.iter().sum::<f64>() / n as f64;
    let sd = (n > 1).then(|| {
        let ss: f64 = xs.iter().map(|x| (x - mean) * (x - mean)).sum();
        (ss / (n - 1) as f64).sqrt()
    });
    Ok(Summary {
        n,
        mean,
        sd,
        median: quantile_sorted(&s, 0.5),
        min: s[0],
        max: s[n - 1],
        q1: quantile_sorted(&s, 0.25),
        q3: quantile_sorted(&s, 0.75),
    })
}

// ---------------------------------------------------------------------------------------------
// Bootstrap
// ---------------------------------------------------------------------------------------------

/// The statistic a bootstrap interval is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Statistic {
    /// Arithmetic mean.
    Mean,
    /// Median.
    Median,
}

impl Statistic {
    /// The statistic of `xs` (non-empty, finite); reorders `xs`.
    fn of(self, xs: &mut [f64]) -> f64 {
        match self {
            Self::Mean => xs.iter().sum::<f64>() / xs.len() as f64,
            Self::Median => {
                let n = xs.len();
                let (left, hi, _) = xs.select_nth_unstable_by(n / 2, f64::total_cmp);
                let hi = *hi;
                if n % 2 == 1 {
                    hi
                } else {
                    let lo = left.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                    0.5 * (lo + hi)
                }
            }
        }
    }
}

/// Percentile bootstrap confidence interval of `statistic` (Efron & Tibshirani 1993, ch. 13):
/// `iters` resamples of `xs` with replacement from a ChaCha8 generator seeded with `seed`, the
/// interval between the `α/2` and `1 − α/2` quantiles (type 7) of the resampled statistics.
/// No distributional assumption — campaign times are skewed and bounded below — at the price
/// of slight under-coverage for small `n`. Same input, same seed: same interval.
///
/// # Errors
/// [`StatsError::Empty`], [`StatsError::NonFinite`], [`StatsError::NoResamples`],
/// [`StatsError::Level`].
pub fn bootstrap_ci(
    xs: &[f64],
    statistic: Statistic,
    iters: usize,
    level: f64,
    seed: u64,
) -> Result<Interval> {
    check_finite(xs)?;
    check_level(level)?;
    if iters == 0 {
        return Err(StatsError::NoResamples);
    }
    let n = xs.len();
    let estimate = statistic.of(&mut xs.to_vec());
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut buf = vec![0.0; n];
    let mut stats = Vec::with_capacity(iters);
    for _ in 0..iters {
        for b in &mut buf {
            *b = xs[rng.gen_range(0..n)];
        }
        stats.push(statistic.of(&mut buf));
    }
    stats.sort_by(f64::total_cmp);
    let alpha = 1.0 - level;
    Ok(Interval {
        estimate,
        lo: quantile_sorted(&stats, alpha / 2.0),
        hi: quantile_sorted(&stats, 1.0 - alpha / 2.0),
        level,
    })
}

/// Percentile bootstrap interval of the mean per-seed difference. The resampled unit is the
/// seed (the pair), so the correlation between the two conditions on a seed — the point of
/// running both on the same seeds — is kept; this is [`bootstrap_ci`] of the differences with
/// [`Statistic::Mean`].
///
/// # Errors
/// As [`bootstrap_ci`].
pub fn paired_bootstrap(diffs: &[f64], iters: usize, level: f64, seed: u64) -> Result<Interval> {
    bootstrap_ci(diffs, Statistic::Mean, iters, level, seed)
}

// ---------------------------------------------------------------------------------------------
// Wilcoxon signed-rank test
// ---------------------------------------------------------------------------------------------

/// How the p-value of [`wilcoxon_signed_rank`] was computed (scipy's `method='auto'`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum WilcoxonMethod {
    /// The exact null distribution of `W+` (n ≤ 50, no ties, no zeros).
    Exact,
    /// Exact over all sign flips of the tied midranks (n ≤ 13 with ties or zeros), where
    /// scipy runs an exhaustive `permutation_test`.
    Permutation,
    /// Normal approximation, tie-corrected variance, no continuity correction.
    Normal,
}

/// The Wilcoxon signed-rank test of paired differences.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Wilcoxon {
    /// Non-zero differences, the ones ranked.
    pub n_used: usize,
    /// Zero differences, dropped (Wilcoxon's treatment, `zero_method='wilcox'`).
    pub n_zero: usize,
    /// Sum of the ranks of `|d|` of the positive differences (midranks for ties).
    pub w_plus: f64,
    /// Sum of the ranks of the negative differences.
    pub w_minus: f64,
    /// `min(w_plus, w_minus)`, scipy's two-sided statistic.
    pub statistic: f64,
    /// The standardised `−|W+ − n(n+1)/4| / σ` of the normal approximation (scipy's
    /// `zstatistic`); `None` when the p-value is exact.
    pub z: Option<f64>,
    /// Two-sided p-value.
    pub p_two_sided: f64,
    /// How `p_two_sided` was computed.
    pub method: WilcoxonMethod,
}

/// Counts of each sum of a random subset of `weights` (each in or out with probability ½): the
/// null distribution of a signed-rank sum. Index `s` holds the number of the `2^len` subsets
/// summing to `s`; `len ≤ 63` keeps the counts in a `u64`.
fn subset_sum_counts(weights: &[u64]) -> Vec<u64> {
    let total: u64 = weights.iter().sum();
    let mut counts = vec![0u64; total as usize + 1];
    counts[0] = 1;
    let mut reach = 0usize;
    for &w in weights {
        let w = w as usize;
        for s in (w..=reach + w).rev() {
            counts[s] += counts[s - w];
        }
        reach += w;
    }
    counts
}

/// The Wilcoxon signed-rank test (Wilcoxon 1945) of `diffs` against a symmetric distribution
/// about 0, two-sided, as `scipy.stats.wilcoxon(diffs, zero_method='wilcox', correction=False,
/// alternative='two-sided', method='auto')` of scipy 1.17: zeros are dropped, `|d|` ranked
/// with midranks for ties, and with `n = diffs.len()` (zeros included, as scipy counts)
/// * `n ≤ 50`, no ties, no zeros: the exact distribution of `W+`;
/// * `n ≤ 13` with ties or zeros: exact over the `2^n` sign flips of the midranks (scipy's
///   exhaustive permutation test);
/// * otherwise the normal approximation with `σ² = (m(m+1)(2m+1) − Σ(t³ − t)/2) / 24` over the
///   `m` non-zero differences and tie groups of size `t`.
///
/// Robust to the heavy tails of completion times; pairs a condition's per-seed times with
/// another's.
///
/// # Errors
/// [`StatsError::Empty`], [`StatsError::NonFinite`], [`StatsError::AllZero`].
pub fn wilcoxon_signed_rank(diffs: &[f64]) -> Result<Wilcoxon> {
    check_finite(diffs)?;
    let n_total = diffs.len();
    let mut nz: Vec<f64> = diffs.iter().copied().filter(|&d| d != 0.0).collect();
    let n_zero = n_total - nz.len();
    let m = nz.len();
    if m == 0 {
        return Err(StatsError::AllZero(n_total));
    }
    nz.sort_by(|a, b| a.abs().total_cmp(&b.abs()));
    // Doubled midranks (integers): a tie group at sorted positions i..=j has rank (i+j+2)/2.
    let mut rank2 = vec![0u64; m];
    let mut ties_t3 = 0.0;
    let mut has_ties = false;
    let mut i = 0;
    while i < m {
        let mut j = i;
        while j + 1 < m && nz[j + 1].abs() == nz[i].abs() {
            j += 1;
        }
        for r in &mut rank2[i..=j] {
            *r = (i + j + 2) as u64;
        }
        let t = (j - i + 1) as f64;
        if j > i {
            has_ties = true;
            ties_t3 += t * t * t - t;
        }
        i = j + 1;
    }
    let w_plus2: u64 = nz
        .iter()
        .zip(&rank2)
        .filter(|(d, _)| **d > 0.0)
        .map(|(_, r)| r)
        .sum();
    let total2 = (m * (m + 1)) as u64;
    let w_plus = w_plus2 as f64 / 2.0;
    let w_minus = (total2 - w_plus2) as f64 / 2.0;

    let method = if n_total > 50 {
        WilcoxonMethod::Normal
    } else if !has_ties && n_zero == 0 {
        WilcoxonMethod::Exact
    } else if n_total <= 13 {
        WilcoxonMethod::Permutation
    } else {
        WilcoxonMethod::Normal
    };
    let (z, p) = match method {
        WilcoxonMethod::Exact | WilcoxonMethod::Permutation => {
            // m ≤ 50 here: the counts fit a u64 and are exact, so is the p-value.
            let counts = subset_sum_counts(&rank2);
            let le: u64 = counts[..=w_plus2 as usize].iter().sum();
            let ge: u64 = counts[w_plus2 as usize..].iter().sum();
            let all = 2f64.powi(m as i32);
            let p = 2.0 * (le.min(ge) as f64) / all;
            (None, p.min(1.0))
        }
        WilcoxonMethod::Normal => {
            let mf = m as f64;
            let mean = mf * (mf + 1.0) * 0.25;
            let sd = ((mf * (mf + 1.0) * (2.0 * mf + 1.0) - ties_t3 / 2.0) / 24.0).sqrt();
            let z = -((w_plus - mean) / sd).abs();
            (Some(z), 2.0 * normal_cdf(z))
        }
    };
    Ok(Wilcoxon {
        n_used: m,
        n_zero,
        w_plus,
        w_minus,
        statistic: w_plus.min(w_minus),
        z,
        p_two_sided: p,
        method,
    })
}

/// The Hodges–Lehmann estimate of the centre of the differences (Hodges & Lehmann 1963): the
/// median of the `n(n+1)/2` Walsh averages `(d_i + d_j)/2, i ≤ j` — the shift the signed-rank
/// test is about, more efficient than the median under near-normal data. O(n²) memory.
///
/// # Errors
/// [`StatsError::Empty`], [`StatsError::NonFinite`].
pub fn hodges_lehmann(diffs: &[f64]) -> Result<f64> {
    check_finite(diffs)?;
    let n = diffs.len();
    let mut walsh = Vec::with_capacity(n * (n + 1) / 2);
    for i in 0..n {
        for j in i..n {
            walsh.push(0.5 * (diffs[i] + diffs[j]));
        }
    }
    walsh.sort_by(f64::total_cmp);
    Ok(quantile_sorted(&walsh, 0.5))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * b.abs().max(1e-300)
    }

    #[test]
    fn normal_quantile_known_values_and_round_trip() {
        // Φ⁻¹(0.975), Φ⁻¹(0.995), Φ⁻¹(1e-10) to 16 digits (tables, e.g. R's qnorm).
        assert!(close(
            normal_quantile(0.975).unwrap(),
            1.959_963_984_540_054,
            1e-15
        ));
        assert!(close(
            normal_quantile(0.995).unwrap(),
            2.575_829_303_548_901,
            1e-15
        ));
        assert!(close(
            normal_quantile(1e-10).unwrap(),
            -6.361_340_902_404_056,
            1e-14
        ));
        assert_eq!(normal_quantile(0.5).unwrap(), 0.0);
        for p in [1e-300, 1e-20, 1e-5, 0.01, 0.2, 0.4, 0.6, 0.9, 0.999_999] {
            let z = normal_quantile(p).unwrap();
            // Φ's relative condition number in the tail is about z²: allow that many ulps.
            let tol = 1e-15 * (4.0 + z * z);
            assert!(
                close(normal_cdf(z), p, tol),
                "p {p}: Φ({z}) = {}",
                normal_cdf(z)
            );
            if p > 1e-15 {
                // 1 − p rounds: symmetry to the precision left in it.
                assert!(close(normal_quantile(1.0 - p).unwrap(), -z, 1e-9));
            }
        }
        for p in [0.0, 1.0, -0.1, 1.5, f64::NAN] {
            assert!(matches!(
                normal_quantile(p),
                Err(StatsError::Probability(_))
            ));
        }
    }

    #[test]
    fn normal_cdf_known_values() {
        // Φ(−1.96), Φ(−5), Φ(−10), Φ(1).
        assert!(close(normal_cdf(-1.96), 0.024_997_895_148_220_435, 1e-14));
        assert!(close(normal_cdf(-5.0), 2.866_515_718_791_939e-7, 1e-14));
        assert!(close(normal_cdf(-10.0), 7.619_853_024_160_527e-24, 1e-13));
        assert!(close(normal_cdf(1.0), 0.841_344_746_068_542_9, 1e-15));
        assert_eq!(normal_cdf(0.0), 0.5);
        assert!(normal_cdf(f64::NAN).is_nan());
        assert_eq!(normal_cdf(-40.0), 0.0);
        assert_eq!(normal_cdf(f64::INFINITY), 1.0);
    }

    #[test]
    fn wilson_bad_input_is_typed() {
        assert_eq!(wilson(0, 0, 0.95), Err(StatsError::NoTrials));
        assert!(matches!(
            wilson(3, 2, 0.95),
            Err(StatsError::TooManySuccesses { .. })
        ));
        for l in [0.0, 1.0, f64::NAN, 95.0] {
            assert!(matches!(wilson(1, 2, l), Err(StatsError::Level(_))));
        }
        let all = wilson(10, 10, 0.95).unwrap();
        assert_eq!(all.hi, 1.0);
        assert!(all.lo > 0.69 && all.lo < 0.73, "{all:?}");
        assert_eq!(wilson(0, 10, 0.95).unwrap().lo, 0.0);
    }

    #[test]
    fn binomial_paths_agree() {
        // The float path against the exact one where both apply.
        for (k, n) in [(3u64, 17u64), (40, 100), (0, 90), (55, 120)] {
            let exact = binom_half_two_sided(k, n).unwrap();
            let kk = k.min(n - k);
            let (mut c, mut sum) = (1.0f64, 1.0f64);
            for i in 1..=kk {
                c *= (n + 1 - i) as f64 / i as f64;
                sum += c;
            }
            let float = (2.0 * sum * 0.5f64.powi(n as i32)).min(1.0);
            assert!(close(exact, float, 1e-13), "{k}/{n}: {exact} vs {float}");
        }
        assert_eq!(mcnemar_exact(0, 0), Err(StatsError::NoDiscordant));
        assert_eq!(mcnemar_exact(5, 5).unwrap(), 1.0);
        assert_eq!(mcnemar_exact(0, 1).unwrap(), 1.0);
        // 2 · 2^-10 for 0 of 10.
        assert_eq!(mcnemar_exact(0, 10).unwrap(), 2.0 / 1024.0);
        // Large n: finite, tiny, symmetric.
        assert_eq!(
            mcnemar_exact(u64::MAX, 1),
            Err(StatsError::TooLarge(u64::MAX))
        );
        let p = mcnemar_exact(400, 600).unwrap();
        assert!(p > 0.0 && p < 1e-9 && p == mcnemar_exact(600, 400).unwrap());
    }

    #[test]
    fn subset_sums_are_wilcoxon_counts() {
        // n = 3, ranks 1..3: sums 0..6 with counts 1 1 1 2 1 1 1.
        assert_eq!(subset_sum_counts(&[1, 2, 3]), vec![1, 1, 1, 2, 1, 1, 1]);
        let c = subset_sum_counts(&(1..=50).collect::<Vec<_>>());
        assert_eq!(c.iter().sum::<u64>(), 1u64 << 50);
    }

    #[test]
    fn wilcoxon_bad_input_is_typed() {
        assert_eq!(wilcoxon_signed_rank(&[]), Err(StatsError::Empty));
        assert_eq!(
            wilcoxon_signed_rank(&[0.0, 0.0]),
            Err(StatsError::AllZero(2))
        );
        assert!(matches!(
            wilcoxon_signed_rank(&[1.0, f64::NAN]),
            Err(StatsError::NonFinite { index: 1, .. })
        ));
        let one = wilcoxon_signed_rank(&[2.5]).unwrap();
        assert_eq!((one.w_plus, one.w_minus, one.p_two_sided), (1.0, 0.0, 1.0));
    }

    #[test]
    fn describe_and_quantile_small_cases() {
        let s = describe(&[3.0, 1.0, 2.0, 4.0]).unwrap();
        assert_eq!(
            (s.n, s.mean, s.median, s.min, s.max),
            (4, 2.5, 2.5, 1.0, 4.0)
        );
        assert_eq!((s.q1, s.q3), (1.75, 3.25));
        assert!(close(s.sd.unwrap(), (5.0f64 / 3.0).sqrt(), 1e-15));
        let one = describe(&[7.0]).unwrap();
        assert_eq!((one.sd, one.q1, one.q3), (None, 7.0, 7.0));
        assert_eq!(describe(&[]), Err(StatsError::Empty));
        assert!(matches!(
            describe(&[1.0, f64::INFINITY]),
            Err(StatsError::NonFinite { index: 1, .. })
        ));
        assert!(matches!(
            quantile(&[1.0], 1.5),
            Err(StatsError::Probability(_))
        ));
        // Walsh averages 1, 1.5, 2, 5, 5.5, 9.
        assert_eq!(hodges_lehmann(&[1.0, 2.0, 9.0]).unwrap(), 3.5);
    }

    #[test]
    fn bootstrap_bad_input_is_typed() {
        assert_eq!(
            bootstrap_ci(&[], Statistic::Mean, 10, 0.95, 1),
            Err(StatsError::Empty)
        );
        assert_eq!(
            bootstrap_ci(&[1.0], Statistic::Mean, 0, 0.95, 1),
            Err(StatsError::NoResamples)
        );
        assert_eq!(
            bootstrap_ci(&[1.0], Statistic::Median, 10, 1.0, 1),
            Err(StatsError::Level(1.0))
        );
        let one = bootstrap_ci(&[4.0], Statistic::Median, 10, 0.9, 1).unwrap();
        assert_eq!((one.estimate, one.lo, one.hi), (4.0, 4.0, 4.0));
        assert_eq!(sign_test(&[0.0]), Err(StatsError::AllZero(1)));
    }
}
