//! What every host program that drives the firmware over the bus needs, written once: the
//! simulator (`host-sim`), the cross-process tests (`tests/`) and any tool of a user's.
//!
//! | module | what |
//! |---|---|
//! | [`peer`] | [`Peer`]: a bus endpoint that speaks the protocol (encoder, reassembler, counters, candump log) |
//! | [`process`] | [`FirmwareProcess`]: `vf-firmware` as a child with typed arguments, SIGTERM-then-kill, exit status |
//! | [`qemu`] | [`QemuFirmware`]: the PIL image `vf-pil` under QEMU with its serial bridge to the bus, its timing summary |
//! | [`upload`] | [`upload()`]: a table or configuration upload with one timeout and resend policy |
//!
//! The typed timing report that `vf-firmware` writes and its readers parse is
//! [`crate::timing::TimingReport`].

pub mod peer;
pub mod process;
pub mod qemu;
pub mod upload;

pub use peer::{AuthSetupError, KeyMismatch, LogTo, Peer, PeerError, Polling, RecvTimeout};
pub use process::{
    FirmwareArgs, FirmwareProcess, KeyArg, LoopMode, Output, RxFaults, Stopped, workspace_binary,
};

/// A fresh key written to `dir/vf.key` (mode 600) for a firmware started by a test or a run:
/// returns the key and the argument that hands it to the firmware.
///
/// # Errors
/// [`crate::keyfile::KeyFileError`].
pub fn fresh_key(
    dir: &std::path::Path,
) -> Result<(shared::wire::secoc::Key, KeyArg), crate::keyfile::KeyFileError> {
    let key = crate::keyfile::generate()?;
    let path = dir.join("vf.key");
    crate::keyfile::write(&path, &key)?;
    Ok((key, KeyArg::File(path)))
}
pub use qemu::{PilReport, QemuArgs, QemuError, QemuFirmware};
pub use upload::{UploadError, UploadPolicy, UploadStats, encode_config, upload};
