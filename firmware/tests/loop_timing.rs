//! `LoopTiming`: the node reports the tick costs its target measured, every
//! `LOOP_TIMING_EVERY` ticks, and nothing when the target measures nothing.

mod common;

use common::Rig;
use shared::wire::messages::{CostUnit, LOOP_TIMING_EVERY, LoopTiming, Message};

fn reports(rig: &Rig) -> Vec<LoopTiming> {
    rig.got
        .iter()
        .filter_map(|m| match m {
            Message::LoopTiming(t) => Some(*t),
            _ => None,
        })
        .collect()
}

#[test]
fn worst_tick_and_histogram_over_the_budget_are_reported_per_window() {
    let mut rig = Rig::new();
    let budget = 480_000;
    let mut seen = Vec::new();
    for k in 1..=2 * LOOP_TIMING_EVERY {
        rig.step();
        seen.extend(reports(&rig));
        // Ticks 1..=100 cost 10 % of the budget, except tick 37 (95 %); later ones 30 %.
        let cost = match k {
            37 => budget / 100 * 95,
            k if k <= LOOP_TIMING_EVERY => budget / 10,
            _ => budget / 10 * 3,
        };
        rig.node.record_tick_cost(cost, budget, CostUnit::Cycles);
    }
    assert_eq!(seen.len(), 2, "one report per {LOOP_TIMING_EVERY} ticks");
    let (a, b) = (seen[0], seen[1]);
    assert_eq!(a.tick, LOOP_TIMING_EVERY);
    assert_eq!(a.unit, CostUnit::Cycles);
    assert_eq!(a.budget, budget);
    assert_eq!((a.max, a.max_tick), (budget / 100 * 95, 37));
    assert_eq!(a.window_max, budget / 100 * 95);
    // The first report covers ticks 1..=99 (tick 100's cost is recorded after its report).
    assert_eq!(a.hist, [98, 0, 0, 0, 0, 0, 0, 1]);
    assert_eq!(b.tick, 2 * LOOP_TIMING_EVERY);
    assert_eq!(
        (b.max, b.max_tick),
        (budget / 100 * 95, 37),
        "max since boot"
    );
    assert_eq!(b.window_max, budget / 10 * 3, "the window's own worst");
    assert_eq!(b.hist, [1, 0, 99, 0, 0, 0, 0, 0]);
}

#[test]
fn a_target_that_measures_nothing_sends_no_report() {
    let mut rig = Rig::new();
    for _ in 0..=LOOP_TIMING_EVERY {
        rig.step();
        assert!(reports(&rig).is_empty());
    }
}
