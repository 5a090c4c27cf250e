//! Fixed-memory timing statistics: a 1 µs-resolution histogram, so recording a sample in the
//! loop never allocates, and percentiles are exact to the microsecond up to [`MAX_US`].

use shared_host::timing::Summary;

/// Largest value held at full resolution (µs); larger samples land in the overflow bucket
/// (their exact maximum is still kept).
pub const MAX_US: usize = 100_000;

/// A histogram of durations in microseconds.
pub struct Histogram {
    buckets: Vec<u32>,
    overflow: u64,
    count: u64,
    sum: f64,
    max: f64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl Histogram {
    /// An empty histogram (allocates its buckets once, here).
    pub fn new() -> Self {
        Self {
            buckets: vec![0; MAX_US + 1],
            overflow: 0,
            count: 0,
            sum: 0.0,
            max: 0.0,
        }
    }

    /// Records one sample (µs; negative values count as 0).
    pub fn record(&mut self, us: f64) {
        let us = if us.is_finite() { us.max(0.0) } else { 0.0 };
        let b = us as usize;
        match self.buckets.get_mut(b) {
            Some(c) => *c = c.saturating_add(1),
            None => self.overflow += 1,
        }
        self.count += 1;
        self.sum += us;
        if us > self.max {
            self.max = us;
        }
    }

    fn quantile(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((q * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (us, &c) in self.buckets.iter().enumerate() {
            seen += u64::from(c);
            if seen >= rank {
                return us as f64;
            }
        }
        self.max
    }

    /// The summary.
    pub fn summary(&self) -> Summary {
        Summary {
            count: self.count,
            mean: if self.count > 0 {
                self.sum / self.count as f64
            } else {
                0.0
            },
            p50: self.quantile(0.5),
            p99: self.quantile(0.99),
            p999: self.quantile(0.999),
            max: self.max,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_a_known_sample() {
        let mut h = Histogram::new();
        for us in 1..=1000 {
            h.record(us as f64);
        }
        h.record(250_000.0);
        let s = h.summary();
        assert_eq!(s.count, 1001);
        assert_eq!(s.p50, 501.0);
        assert_eq!(s.p99, 991.0);
        assert_eq!(s.max, 250_000.0);
    }
}
