//! The lockstep gate: when a loop driven by the simulator's SYNC frames runs a tick.
//!
//! Tick `k` runs when SYNC `k` and both arms' joint states of `k` are in — whichever arrives
//! last releases it — or, when SYNC `k + 1` arrives first, just before that SYNC is taken:
//! the tick then runs with what it has, and the controller's watchdog sees the missing arm.
//! Its clock is the SYNC's time. Every target that runs in lockstep (`vf-firmware --mode
//! lockstep`, the PIL image `vf-pil`) feeds the [`Event`]s of [`crate::node::Node::receive`]
//! to one [`Lockstep`] and runs [`crate::node::Node::tick`] at each time it returns, so all
//! of them tick on exactly the same frames.
//!
//! Pure: no clock, no I/O, no allocation, no panic.

use crate::node::Event;

/// The gate's state: a SYNC waiting for its joint states, or joint states waiting for their
/// SYNC, and the time of the last SYNC.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Lockstep {
    /// SYNC `(tick, time_us)` whose joint states are not all in yet.
    pending: Option<(u32, u64)>,
    /// Tick whose joint states are complete before its SYNC came.
    ready: Option<u32>,
    /// The time of the last SYNC (µs): the node's clock between ticks.
    now_us: u64,
}

/// One tick to run: the SYNC's tick number and time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Release {
    /// The simulator's tick (of its SYNC).
    pub tick: u32,
    /// The SYNC's time (µs): the tick's clock.
    pub time_us: u64,
}

/// The ticks an event releases, in order (at most two: the previous SYNC's tick, which never
/// got its states, and this one).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Ticks {
    first: Option<Release>,
    second: Option<Release>,
}

impl Ticks {
    fn push(&mut self, t: Release) {
        if self.first.is_none() {
            self.first = Some(t);
        } else {
            self.second = Some(t);
        }
    }

    /// How many ticks to run.
    pub fn len(&self) -> usize {
        usize::from(self.first.is_some()) + usize::from(self.second.is_some())
    }

    /// True when no tick is released.
    pub fn is_empty(&self) -> bool {
        self.first.is_none()
    }
}

impl Iterator for Ticks {
    type Item = Release;

    fn next(&mut self) -> Option<Release> {
        match self.first.take() {
            Some(t) => {
                self.first = self.second.take();
                Some(t)
            }
            None => None,
        }
    }
}

impl Lockstep {
    /// A gate that has seen nothing (clock 0).
    pub const fn new() -> Self {
        Self {
            pending: None,
            ready: None,
            now_us: 0,
        }
    }

    /// The node's clock for frames received between ticks: the time of the last SYNC (0
    /// before the first).
    pub fn now_us(&self) -> u64 {
        self.now_us
    }

    /// True while a SYNC waits for its joint states.
    pub fn waiting(&self) -> bool {
        self.pending.is_some()
    }

    /// Takes the event of one received frame; returns the ticks to run now, in order.
    pub fn on_event(&mut self, ev: Event) -> Ticks {
        let mut run = Ticks::default();
        match ev {
            Event::Sync { tick, time_us } => {
                // The previous SYNC never got both states: its tick runs now, before this one.
                if let Some((k, t)) = self.pending.take() {
                    run.push(Release {
                        tick: k,
                        time_us: t,
                    });
                }
                self.now_us = time_us;
                if self.ready == Some(tick) {
                    self.ready = None;
                    run.push(Release { tick, time_us });
                } else {
                    self.pending = Some((tick, time_us));
                }
            }
            Event::StatesComplete { tick } => match self.pending {
                Some((k, t)) if k == tick => {
                    self.pending = None;
                    run.push(Release {
                        tick: k,
                        time_us: t,
                    });
                }
                _ => self.ready = Some(tick),
            },
            Event::None => {}
        }
        run
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use std::vec::Vec;

    fn sync(tick: u32) -> Event {
        Event::Sync {
            tick,
            time_us: u64::from(tick) * 1000,
        }
    }

    fn states(tick: u32) -> Event {
        Event::StatesComplete { tick }
    }

    fn run(g: &mut Lockstep, ev: Event) -> Vec<u64> {
        g.on_event(ev)
            .map(|r| {
                assert_eq!(u64::from(r.tick) * 1000, r.time_us, "the SYNC's own number");
                r.time_us
            })
            .collect()
    }

    #[test]
    fn a_tick_runs_when_its_sync_and_states_are_in_in_either_order() {
        let mut g = Lockstep::new();
        assert_eq!(run(&mut g, sync(1)), []);
        assert!(g.waiting());
        assert_eq!(g.now_us(), 1000);
        assert_eq!(run(&mut g, Event::None), []);
        assert_eq!(run(&mut g, states(1)), [1000]);
        assert!(!g.waiting());
        // States first, then the SYNC.
        assert_eq!(run(&mut g, states(2)), []);
        assert_eq!(run(&mut g, sync(2)), [2000]);
        assert_eq!(g.now_us(), 2000);
    }

    #[test]
    fn a_sync_without_its_states_ticks_when_the_next_sync_comes() {
        let mut g = Lockstep::new();
        assert_eq!(run(&mut g, sync(1)), []);
        assert_eq!(run(&mut g, sync(2)), [1000]);
        // Both released by one event: the missed tick, then this one.
        assert_eq!(run(&mut g, states(3)), []);
        assert_eq!(run(&mut g, sync(3)), [2000, 3000]);
        let t = Lockstep {
            pending: Some((1, 1000)),
            ready: Some(2),
            now_us: 0,
        }
        .on_event(Event::Sync {
            tick: 2,
            time_us: 6,
        });
        assert_eq!((t.len(), t.is_empty()), (2, false));
    }

    #[test]
    fn states_of_another_tick_do_not_release_the_pending_sync() {
        let mut g = Lockstep::new();
        assert_eq!(run(&mut g, sync(5)), []);
        assert_eq!(run(&mut g, states(4)), [], "late states of tick 4");
        assert!(g.waiting());
        assert_eq!(run(&mut g, states(5)), [5000]);
        // A resent SYNC of a tick already run waits like a new one.
        assert_eq!(run(&mut g, sync(5)), []);
        assert_eq!(run(&mut g, sync(6)), [5000]);
    }
}
