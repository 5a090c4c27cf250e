//! Runs the timing sweep ([`firmware::sweep`]) for one expert count on the host, each measured
//! tick inside `measured_tick`, so that callgrind can count every tick on its own:
//!
//! ```sh
//! valgrind --tool=callgrind --collect-atstart=no --toggle-collect='*measured_tick*' \
//!     --dump-after='sweep_count::measured_tick' target/release/examples/sweep_count 16
//! ```
//! writes one profile per tick (in sweep order: variant 0..VARIANTS, then tick); its
//! `totals:` line is that tick's instruction count. `scripts/timing.sh` takes the maximum.
//! The same scenarios, in the same order, run in the Cortex-M image under QEMU.
//!
//! A second argument selects the variants: `teleop` (the default: the six teleoperation
//! variants, what `scripts/timing.sh` counts), `guides` or `comanipulation` (the variant with
//! the library of guides, teleoperated or co-manipulated; `firmware::sweep::GUIDES_VARIANT`),
//! or `all`.

use firmware::sweep::{
    ALL_VARIANTS, COMANIPULATION_VARIANT, GUIDES_VARIANT, MEASURED, Scenario, VARIANTS,
};
use firmware::{Controller, Inputs};

#[inline(never)]
fn measured_tick(c: &mut Controller, now: u64, i: &Inputs<'_>) -> f32 {
    let out = c.step(now, i);
    out.tau_remote[0] + out.tau_input[0]
}

fn main() {
    let n: usize = match std::env::args().nth(1).map(|s| s.parse()) {
        Some(Ok(n)) if n <= firmware::vision::MAX_EXPERTS => n,
        _ => {
            eprintln!(
                "usage: sweep_count EXPERTS (0..={})",
                firmware::vision::MAX_EXPERTS
            );
            std::process::exit(2)
        }
    };
    let variants = match std::env::args().nth(2).as_deref() {
        None | Some("teleop") => 0..VARIANTS,
        Some("guides") => GUIDES_VARIANT..GUIDES_VARIANT + 1,
        Some("comanipulation") => COMANIPULATION_VARIANT..COMANIPULATION_VARIANT + 1,
        Some("all") => 0..ALL_VARIANTS,
        Some(other) => {
            eprintln!(
                "usage: sweep_count EXPERTS [teleop|guides|comanipulation|all] (got {other:?})"
            );
            std::process::exit(2)
        }
    };
    let nv = variants.len();
    let mut c = Box::new(Controller::lwr4_default().expect("default config is valid"));
    let mut acc = 0.0f32;
    let mut frames = Vec::new();
    for v in variants {
        let s = Scenario::new(&mut c, n, v).expect("sweep config is valid");
        s.run(&mut c, |c, now, i, frame| {
            acc += measured_tick(c, now, i);
            frames.push(frame);
        });
    }
    let frame_ticks: Vec<String> = frames
        .iter()
        .enumerate()
        .filter(|(_, f)| **f)
        .map(|(i, _)| i.to_string())
        .collect();
    println!(
        "experts={n} variants={nv} measured={MEASURED} ticks={} frame_ticks={} checksum={acc}",
        frames.len(),
        frame_ticks.join(",")
    );
}
