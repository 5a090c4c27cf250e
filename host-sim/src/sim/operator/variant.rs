//! Operator variants for the sensitivity analysis of a campaign: does the ranking of the
//! conditions hold for another kind of operator?

use serde::{Deserialize, Serialize};

use super::OperatorParams;

/// How an operator differs from the calibrated one ([`OperatorParams::default`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OperatorVariant {
    /// The calibrated operator.
    Baseline,
    /// Never trusts or yields to guidance: fights every fixture with full corrections.
    NoTrust,
    /// Motor noise, tremor, drift and the estimate errors of the target ×0.5.
    NoiseHalf,
    /// The same ×2.
    NoiseDouble,
    /// Movements 1.5× slower: Fitts intercept and slope, reaction pauses ×1.5, descent speed
    /// and push rate ÷1.5.
    Slow,
    /// Movements 1.5× faster (the inverse factors).
    Fast,
}

impl OperatorVariant {
    /// Every variant, baseline first.
    pub const ALL: [Self; 6] = [
        Self::Baseline,
        Self::NoTrust,
        Self::NoiseHalf,
        Self::NoiseDouble,
        Self::Slow,
        Self::Fast,
    ];

    /// The variant's name on the command line and in records.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Baseline => "baseline",
            Self::NoTrust => "no-trust",
            Self::NoiseHalf => "noise-half",
            Self::NoiseDouble => "noise-double",
            Self::Slow => "slow",
            Self::Fast => "fast",
        }
    }

    /// The variant named `s`.
    ///
    /// # Errors
    /// The names that exist, when `s` is none of them.
    pub fn parse(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|v| v.name() == s)
            .ok_or_else(|| {
                let names: Vec<&str> = Self::ALL.iter().map(|v| v.name()).collect();
                format!("no operator variant {s:?}; one of {}", names.join(", "))
            })
    }

    /// `p` changed as this variant says.
    #[must_use]
    pub fn apply(self, mut p: OperatorParams) -> OperatorParams {
        let noise = |p: &mut OperatorParams, f: f64| {
            p.motor_noise *= f;
            p.tremor_amp *= f;
            p.drift[0] *= f;
            p.estimate_sigma_pos *= f;
            p.estimate_sigma_yaw *= f;
        };
        let tempo = |p: &mut OperatorParams, f: f64| {
            p.fitts_a *= f;
            p.fitts_b *= f;
            p.pause = [p.pause[0] * f, p.pause[1] * f];
            p.descent_speed /= f;
            p.push_rate /= f;
        };
        match self {
            Self::Baseline => {}
            Self::NoTrust => {
                p.f_trust = f64::INFINITY;
                p.yield_tau = 0.0;
            }
            Self::NoiseHalf => noise(&mut p, 0.5),
            Self::NoiseDouble => noise(&mut p, 2.0),
            Self::Slow => tempo(&mut p, 1.5),
            Self::Fast => tempo(&mut p, 1.0 / 1.5),
        }
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_bad_ones_list_the_choices() {
        for v in OperatorVariant::ALL {
            assert_eq!(OperatorVariant::parse(v.name()), Ok(v));
        }
        let e = OperatorVariant::parse("sleepy").unwrap_err();
        assert!(e.contains("no-trust") && e.contains("fast"), "{e}");
    }

    #[test]
    fn variants_change_what_they_say() {
        let b = OperatorParams::default();
        assert_eq!(
            format!("{:?}", OperatorVariant::Baseline.apply(b)),
            format!("{b:?}")
        );
        let n = OperatorVariant::NoiseDouble.apply(b);
        assert_eq!(n.motor_noise, 2.0 * b.motor_noise);
        assert_eq!(n.estimate_sigma_pos, 2.0 * b.estimate_sigma_pos);
        let s = OperatorVariant::Slow.apply(b);
        assert!(s.fitts_b > b.fitts_b && s.descent_speed < b.descent_speed);
        let t = OperatorVariant::NoTrust.apply(b);
        assert!(t.f_trust.is_infinite() && t.yield_tau == 0.0);
    }
}
