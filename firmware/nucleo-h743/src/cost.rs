//! Per-tick cost in CPU cycles (DWT CYCCNT): maximum and a histogram over the budget.
//!
//! The lead is adding `Node::record_tick_cost(cost, budget)` and a `LoopTiming` wire message to
//! the core; until the board crate calls it, the figures live here and are logged over defmt.

/// Histogram bins: `BINS - 1` bins of `budget / 8` each (0–12.5 %, …, up to 187.5 % of the
/// budget), the last one everything above.
pub const BINS: usize = 16;

/// Tick costs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickCost {
    /// Largest cost seen, cycles.
    pub max: u32,
    /// Ticks recorded.
    pub count: u64,
    /// Ticks over the budget.
    pub over_budget: u64,
    /// Ticks per bin.
    pub bins: [u32; BINS],
}

impl Default for TickCost {
    fn default() -> Self {
        Self::new()
    }
}

impl TickCost {
    /// Nothing recorded.
    pub const fn new() -> Self {
        Self {
            max: 0,
            count: 0,
            over_budget: 0,
            bins: [0; BINS],
        }
    }

    /// The bin of `cost` against `budget` (a zero budget puts everything in the last bin).
    pub fn bin(cost: u32, budget: u32) -> usize {
        let width = u64::from(budget) / 8;
        if width == 0 {
            return BINS - 1;
        }
        usize::try_from(u64::from(cost) / width)
            .unwrap_or(BINS - 1)
            .min(BINS - 1)
    }

    /// Records one tick's `cost` against `budget` (cycles per period).
    pub fn record(&mut self, cost: u32, budget: u32) {
        self.max = self.max.max(cost);
        self.count = self.count.saturating_add(1);
        if cost > budget {
            self.over_budget = self.over_budget.saturating_add(1);
        }
        if let Some(b) = self.bins.get_mut(Self::bin(cost, budget)) {
            *b = b.saturating_add(1);
        }
    }
}

/// Cycles between two reads of a wrapping 32-bit counter.
pub const fn elapsed(start: u32, end: u32) -> u32 {
    end.wrapping_sub(start)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn max_bins_and_budget() {
        let budget = 400_000;
        let mut c = TickCost::new();
        c.record(10_000, budget); // 2.5 %: bin 0
        c.record(60_000, budget); // 15 %: bin 1
        c.record(400_000, budget); // 100 %: bin 8, not over
        c.record(400_001, budget); // over
        c.record(u32::MAX, budget); // far over: last bin
        assert_eq!(c.max, u32::MAX);
        assert_eq!(c.count, 5);
        assert_eq!(c.over_budget, 2);
        assert_eq!(c.bins[0], 1);
        assert_eq!(c.bins[1], 1);
        assert_eq!(c.bins[8], 2);
        assert_eq!(c.bins[BINS - 1], 1);
        assert_eq!(c.bins.iter().map(|&b| u64::from(b)).sum::<u64>(), c.count);
    }

    #[test]
    fn zero_budget_and_wrapping_counter() {
        assert_eq!(TickCost::bin(0, 0), BINS - 1);
        assert_eq!(TickCost::bin(5, 7), BINS - 1);
        assert_eq!(elapsed(u32::MAX - 9, 10), 20);
        assert_eq!(elapsed(100, 350), 250);
    }
}
