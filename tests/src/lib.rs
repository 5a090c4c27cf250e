//! What the cross-process integration tests in `tests/tests/` add to the host harness of
//! `shared_host::harness` (peer, firmware process, uploads): a bus of their own per test.
//!
//! The harness's peer plays the simulator's part with scripted inputs only — a test
//! instrument, not a simulator (that is `host-sim`).

use std::path::{Path, PathBuf};
use std::process::Command;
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

/// A binary of this workspace built with the `vmtest` profile (optimised, no LTO), for the
/// tests that run `host-sim` for seconds of simulated time: a 3 s `--fixtures none` lockstep
/// trial took 64 s with the unoptimised dev build (21 ms per tick) and 0.65 s with the vmtest
/// build, measured on this project's 2-core machine. Under cargo (`CARGO` set) the package is built first —
/// a no-op when fresh, and `.ci/run` builds the same profile for the vcan VM anyway; outside
/// cargo the binary already in `target/vmtest/` is used.
///
/// # Panics
/// When it cannot be built or found: the test cannot run without it.
pub fn optimised_binary(package: &str, bin: &str) -> PathBuf {
    // target/<profile>/deps/<test> → target/
    let exe = std::env::current_exe().expect("the test's own path");
    let target = exe
        .ancestors()
        .find(|d| d.file_name().is_some_and(|n| n == "deps"))
        .and_then(Path::parent)
        .and_then(Path::parent)
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("target"));
    if let Ok(cargo) = std::env::var("CARGO") {
        let st = Command::new(cargo)
            .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
            .args(["build", "-q", "-p", package, "--profile", "vmtest"])
            .status()
            .expect("running cargo build");
        assert!(
            st.success(),
            "cargo build -p {package} --profile vmtest failed ({st})"
        );
    }
    let path = target.join("vmtest").join(bin);
    assert!(
        path.exists(),
        "{} not found: build it with `cargo build -p {package} --profile vmtest`",
        path.display()
    );
    path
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

/// A fresh key for one test's firmware, written to `dir/vf.key` (mode 600; a key file left
/// there by an earlier run of the same test is replaced): the key the test's peer signs with,
/// and the argument that hands it to the firmware.
///
/// # Panics
/// When the file cannot be written: the test cannot run without it.
pub fn test_key(dir: &Path) -> (shared::wire::secoc::Key, shared_host::harness::KeyArg) {
    let _ = std::fs::remove_file(dir.join("vf.key"));
    match shared_host::harness::fresh_key(dir) {
        Ok(k) => k,
        Err(e) => panic!("test key: {e}"),
    }
}

/// SplitMix64: the tests' seeded random numbers (no generator crate for a few draws).
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// The next number.
    #[allow(clippy::should_implement_trait)]
    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: u64, hi: u64) -> u64 {
        lo + self.next() % (hi - lo)
    }
}
