//! When the independent watchdog is fed: only after a tick that completed in time.
//!
//! The loop asks [`FeedPolicy::after_tick`] once per tick with whether the tick finished
//! within its period and how many whole periods were skipped before it. An in-time tick
//! feeds the IWDG; a late one does not. After [`FeedPolicy::limit`] late or skipped
//! periods in a row the policy **latches**: it never feeds again, so the IWDG resets the
//! MCU within its timeout (the drives' own command timeout then holds the arms, and the
//! node comes back in its safe state with a new boot value). A loop that stops altogether
//! stops asking, and the IWDG fires the same way.
//!
//! The IWDG timeout must exceed the longest gap between two feeds the policy allows while it
//! has not latched: `limit` periods of late ticks plus one period ([`FeedPolicy::max_gap_periods`]).

/// The feeding rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FeedPolicy {
    limit: u32,
    late_run: u32,
    latched: bool,
    fed: u64,
    withheld: u64,
}

impl FeedPolicy {
    /// Stops feeding for good after `limit` (at least 1) late or skipped periods in a row.
    pub const fn new(limit: u32) -> Self {
        Self {
            limit: if limit == 0 { 1 } else { limit },
            late_run: 0,
            latched: false,
            fed: 0,
            withheld: 0,
        }
    }

    /// The limit.
    pub const fn limit(&self) -> u32 {
        self.limit
    }

    /// The longest gap between two feeds, in periods, before the policy latches: the IWDG
    /// timeout must be longer than this many periods.
    pub const fn max_gap_periods(&self) -> u32 {
        self.limit + 1
    }

    /// After a tick: `in_time` when it completed within its period, `skipped` whole periods
    /// missed before the next deadline. True when the loop should feed the IWDG now.
    pub fn after_tick(&mut self, in_time: bool, skipped: u64) -> bool {
        if self.latched {
            self.withheld += 1;
            return false;
        }
        let late = u64::from(!in_time).saturating_add(skipped);
        if late == 0 {
            self.late_run = 0;
        } else {
            let late = u32::try_from(late).unwrap_or(u32::MAX);
            self.late_run = self.late_run.saturating_add(late);
        }
        if self.late_run >= self.limit {
            self.latched = true;
        }
        let feed = in_time && skipped == 0 && !self.latched;
        if feed {
            self.fed += 1;
        } else {
            self.withheld += 1;
        }
        feed
    }

    /// True once the policy has stopped feeding for good.
    pub const fn latched(&self) -> bool {
        self.latched
    }

    /// Late or skipped periods in a row so far.
    pub const fn late_run(&self) -> u32 {
        self.late_run
    }

    /// Feeds given and withheld.
    pub const fn counts(&self) -> (u64, u64) {
        (self.fed, self.withheld)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn feeds_only_in_time_ticks() {
        let mut p = FeedPolicy::new(3);
        assert!(p.after_tick(true, 0));
        assert!(!p.after_tick(false, 0));
        assert!(p.after_tick(true, 0), "one late tick and back: not latched");
        assert!(!p.after_tick(false, 0));
        assert!(!p.after_tick(false, 0));
        assert!(p.after_tick(true, 0), "two late: still feeding after");
        assert!(!p.latched());
        assert_eq!(p.counts(), (3, 3));
    }

    #[test]
    fn latches_after_limit_late_in_a_row() {
        let mut p = FeedPolicy::new(3);
        for _ in 0..3 {
            assert!(!p.after_tick(false, 0));
        }
        assert!(p.latched());
        for _ in 0..100 {
            assert!(!p.after_tick(true, 0), "latched: never feeds again");
        }
    }

    #[test]
    fn skipped_periods_count_as_late() {
        let mut p = FeedPolicy::new(5);
        // In time but 2 periods skipped before it: withheld, run = 2.
        assert!(!p.after_tick(true, 2));
        assert_eq!(p.late_run(), 2);
        assert!(p.after_tick(true, 0));
        assert_eq!(p.late_run(), 0);
        // A stall of 10 periods latches at once.
        assert!(!p.after_tick(false, 10));
        assert!(p.latched());
        let mut q = FeedPolicy::new(2);
        assert!(!q.after_tick(false, u64::MAX));
        assert!(q.latched());
    }

    #[test]
    fn zero_limit_is_one_and_gap_bound() {
        let mut p = FeedPolicy::new(0);
        assert_eq!(p.limit(), 1);
        assert!(!p.after_tick(false, 0));
        assert!(p.latched());
        assert_eq!(FeedPolicy::new(5).max_gap_periods(), 6);
    }
}
