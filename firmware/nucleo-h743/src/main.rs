//! `vf-nucleo-h743`: the controller node on an STM32H743ZI (Nucleo-H743ZI), on CAN FD.
//!
//! The same sans-IO [`firmware::node::Node`] as `vf-firmware` (`firmware/linux`), with the
//! board around it (`src/target.rs`, embassy-stm32): FDCAN1 at 1 Mbit/s arbitration / 5
//! Mbit/s data, a 1 kHz loop on the TIM2 time driver in a high-priority interrupt
//! executor, the independent watchdog fed only after ticks that completed in time, DWT cycle
//! counts per tick, the key from the `__vf_key` flash sector and a boot value from the RNG.
//! `docs/board-nucleo-h743.md` has the figures, the wiring and what was verified.
//!
//! On the host the binary is a stub (the workspace builds and tests it there); the
//! hardware-independent parts are the library (`src/lib.rs`) and are tested on the host.
#![cfg_attr(target_os = "none", no_std, no_main)]

#[cfg(not(target_os = "none"))]
fn main() {
    eprintln!(
        "vf-nucleo-h743 is the Nucleo-H743ZI firmware: build it with scripts/board-build.sh \
         (or `cargo run --release` in firmware/nucleo-h743 with a board attached)"
    );
}

#[cfg(target_os = "none")]
mod target;
