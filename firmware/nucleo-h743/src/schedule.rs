//! The fixed-rate loop's deadlines, as `firmware/linux`'s realtime loop keeps them.
//!
//! Absolute deadlines every `period_us`: the loop waits for [`Schedule::deadline`] (a
//! hardware-timer alarm), drains the bus, gives the node its bus health and ticks; then
//! [`Schedule::finish`] with the time the tick completed. A tick that completed after the end
//! of its period (`deadline + period`) is an overrun (the loop calls `Node::note_overrun`);
//! when the loop has fallen whole periods behind (a stall), those periods are skipped, not
//! caught up in a burst, and counted.

use core::num::NonZeroU64;

/// What one tick's completion means.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Outcome {
    /// The tick completed within its period.
    pub in_time: bool,
    /// Whole periods skipped before the next deadline.
    pub skipped: u64,
}

/// Deadlines at a fixed period.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Schedule {
    period_us: NonZeroU64,
    deadline_us: u64,
    misses: u64,
}

impl Schedule {
    /// The first deadline one period after `start_us`; a period of 0 is taken as 1 µs.
    pub const fn new(start_us: u64, period_us: u64) -> Self {
        let period_us = match NonZeroU64::new(period_us) {
            Some(p) => p,
            None => NonZeroU64::MIN,
        };
        Self {
            period_us,
            deadline_us: start_us.saturating_add(period_us.get()),
            misses: 0,
        }
    }

    /// The next deadline (µs on the loop's clock).
    pub const fn deadline(&self) -> u64 {
        self.deadline_us
    }

    /// The period.
    pub const fn period(&self) -> u64 {
        self.period_us.get()
    }

    /// Deadline misses so far (late ticks plus skipped periods).
    pub const fn misses(&self) -> u64 {
        self.misses
    }

    /// The tick of the current deadline completed at `done_us`: advances to the next deadline.
    pub fn finish(&mut self, done_us: u64) -> Outcome {
        let period = self.period_us.get();
        let end = self.deadline_us.saturating_add(period);
        let in_time = done_us <= end;
        if !in_time {
            self.misses = self.misses.saturating_add(1);
        }
        self.deadline_us = self.deadline_us.saturating_add(period);
        let mut skipped = 0;
        let next_end = self.deadline_us.saturating_add(period);
        if done_us > next_end {
            // Division by a NonZeroU64: no division-by-zero panic path in the image.
            skipped = (done_us - self.deadline_us) / self.period_us;
            self.misses = self.misses.saturating_add(skipped);
            self.deadline_us = self
                .deadline_us
                .saturating_add(skipped.saturating_mul(period));
        }
        Outcome { in_time, skipped }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_time_ticks_advance_by_one_period() {
        let mut s = Schedule::new(0, 1000);
        assert_eq!(s.deadline(), 1000);
        let o = s.finish(1100);
        assert_eq!(
            o,
            Outcome {
                in_time: true,
                skipped: 0
            }
        );
        assert_eq!(s.deadline(), 2000);
        // Exactly at the end of the period still counts as in time.
        assert!(s.finish(3000).in_time);
        assert_eq!(s.misses(), 0);
    }

    #[test]
    fn late_tick_is_a_miss_without_skipping() {
        let mut s = Schedule::new(0, 1000);
        let o = s.finish(2500); // period 1000..2000, done at 2500
        assert_eq!(
            o,
            Outcome {
                in_time: false,
                skipped: 0
            }
        );
        assert_eq!(s.deadline(), 2000); // runs at once, not skipped
        assert_eq!(s.misses(), 1);
    }

    #[test]
    fn a_stall_skips_whole_periods() {
        let mut s = Schedule::new(0, 1000);
        let o = s.finish(10_500); // stalled 9.5 periods
        assert!(!o.in_time);
        assert_eq!(o.skipped, 8);
        assert_eq!(s.deadline(), 10_000);
        assert_eq!(s.misses(), 9);
        // The next tick, done in its period, is in time.
        assert!(s.finish(10_600).in_time);
        assert_eq!(s.deadline(), 11_000);
    }

    #[test]
    fn zero_period_and_saturation() {
        let mut s = Schedule::new(u64::MAX - 1, 0);
        assert_eq!(s.period(), 1);
        assert_eq!(s.deadline(), u64::MAX);
        let _ = s.finish(u64::MAX);
        assert_eq!(s.deadline(), u64::MAX);
    }
}
