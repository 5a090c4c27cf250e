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

/// The clock tree (src/target.rs sets exactly this): the Nucleo's 8 MHz HSE (the ST-LINK's
/// MCO, bypass mode) into PLL1 with DIVM = 1, DIVN = 100: VCO 800 MHz; DIVP = 2: 400 MHz
/// system clock (VOS1, allowed on every silicon revision of the STM32H743); DIVQ = 10:
/// 80 MHz FDCAN kernel clock (FDCANSEL = PLL1_Q).
pub mod clocks {
    /// HSE on the Nucleo-H743ZI (ST-LINK MCO).
    pub const HSE_HZ: u32 = 8_000_000;
    /// PLL1 DIVM.
    pub const PLL1_M: u32 = 1;
    /// PLL1 DIVN.
    pub const PLL1_N: u32 = 100;
    /// PLL1 DIVP (system clock).
    pub const PLL1_P: u32 = 2;
    /// PLL1 DIVQ (FDCAN kernel clock).
    pub const PLL1_Q: u32 = 10;
    /// VCO frequency.
    pub const VCO_HZ: u32 = HSE_HZ / PLL1_M * PLL1_N;
    /// System (CPU) clock.
    pub const SYSCLK_HZ: u32 = VCO_HZ / PLL1_P;
    /// FDCAN kernel clock.
    pub const FDCAN_HZ: u32 = VCO_HZ / PLL1_Q;
    /// CPU cycles per control period: the tick's budget.
    pub const BUDGET_CYCLES: u32 = (SYSCLK_HZ as u64 * super::PERIOD_US / 1_000_000) as u32;

    const _: () = assert!(
        VCO_HZ >= 192_000_000 && VCO_HZ <= 836_000_000,
        "RM0433 wide VCO range"
    );
    const _: () = assert!(SYSCLK_HZ <= 400_000_000, "VOS1 limit on all revisions");

    #[cfg(test)]
    mod tests {
        use super::*;

        #[test]
        fn tree() {
            assert_eq!(VCO_HZ, 800_000_000);
            assert_eq!(SYSCLK_HZ, 400_000_000);
            assert_eq!(FDCAN_HZ, 80_000_000);
            assert_eq!(BUDGET_CYCLES, 400_000);
            let t = crate::bittiming::fd_timing(
                FDCAN_HZ,
                crate::bittiming::NOMINAL_BPS,
                crate::bittiming::NOMINAL_SP,
                crate::bittiming::DATA_BPS,
                crate::bittiming::DATA_SP,
            )
            .unwrap();
            assert_eq!(t.nominal.bitrate(FDCAN_HZ), 1_000_000);
            assert_eq!(t.data.bitrate(FDCAN_HZ), 5_000_000);
        }
    }
}
