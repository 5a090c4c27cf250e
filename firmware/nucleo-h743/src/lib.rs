//! The hardware-independent parts of the Nucleo-H743ZI firmware (`vf-nucleo-h743`), compiled
//! and tested on the host: CAN FD bit timing from the FDCAN kernel clock, the frame
//! conversion and transmit classes, the loop's deadlines, the watchdog feeding policy, the
//! per-tick cycle histogram, the bus health mapping, the boot value and the key region.
//! `src/main.rs` is the target around them (embassy-stm32); see `docs/board-nucleo-h743.md`.
#![no_std]
#![deny(
    clippy::indexing_slicing,
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic
)]
#![cfg_attr(
    test,
    allow(
        clippy::indexing_slicing,
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic
    )
)]

pub mod bittiming;
pub mod boot;
pub mod cost;
pub mod frame;
pub mod health;
pub mod schedule;
pub mod watchdog;

/// The control period (1 kHz).
pub const PERIOD_US: u64 = 1000;
/// Late or skipped periods in a row after which the IWDG is no longer fed.
pub const WATCHDOG_LATE_LIMIT: u32 = 5;
/// The IWDG timeout, µs: longer than the policy's largest gap between feeds
/// ([`watchdog::FeedPolicy::max_gap_periods`] periods).
pub const WATCHDOG_TIMEOUT_US: u32 = 20_000;
/// Status and telemetry every N ticks (as `vf-firmware`'s default).
pub const STATUS_DIVIDER: u32 = 10;

const _: () = assert!(
    WATCHDOG_TIMEOUT_US as u64 > (WATCHDOG_LATE_LIMIT as u64 + 1) * PERIOD_US,
    "the IWDG must not fire while the policy still feeds"
);
