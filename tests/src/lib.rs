//! What the cross-process integration tests in `tests/tests/` add to the host harness of
//! `shared_host::harness` (peer, firmware process, uploads): a bus of their own per test.
//!
//! The harness's peer plays the simulator's part with scripted inputs only — a test
//! instrument, not a simulator (that is `host-sim`).

use std::path::PathBuf;
use std::sync::atomic::{AtomicU32, Ordering};

use shared_host::any::BusSpec;
use shared_host::harness::workspace_binary;

/// The firmware host binary (built first when the tests run under cargo).
///
/// # Panics
/// When it cannot be built or found: the tests cannot run without it.
pub fn firmware_binary() -> PathBuf {
    match workspace_binary("firmware-linux", "vf-firmware") {
        Ok(p) => p,
        Err(e) => panic!("vf-firmware: {e}"),
    }
}

/// A bus for this test: `VF_TEST_CAN=<iface>` selects SocketCAN (used inside the vcan VM),
/// otherwise a userspace bus with a name unique to this process and call.
pub fn test_bus(tag: &str) -> BusSpec {
    static N: AtomicU32 = AtomicU32::new(0);
    match std::env::var("VF_TEST_CAN") {
        Ok(i) if !i.is_empty() => BusSpec::SocketCan(i),
        _ => BusSpec::Userspace(format!(
            "it-{tag}-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        )),
    }
}
