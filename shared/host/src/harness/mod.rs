//! What every host program that drives the firmware over the bus needs, written once: the
//! simulator (`host-sim`), the cross-process tests (`tests/`) and any tool of a user's.
//!
//! | module | what |
//! |---|---|
//! | [`peer`] | [`Peer`]: a bus endpoint that speaks the protocol (encoder, reassembler, counters, candump log) |
//! | [`process`] | [`FirmwareProcess`]: `vf-firmware` as a child with typed arguments, SIGTERM-then-kill, exit status |
//! | [`upload`] | [`upload()`]: a table or configuration upload with one timeout and resend policy |
//!
//! The typed timing report that `vf-firmware` writes and its readers parse is
//! [`crate::timing::TimingReport`].

pub mod peer;
pub mod process;
pub mod upload;

pub use peer::{LogTo, Peer, PeerError, Polling, RecvTimeout};
pub use process::{
    FirmwareArgs, FirmwareProcess, LoopMode, Output, RxFaults, Stopped, workspace_binary,
};
pub use upload::{UploadError, UploadPolicy, UploadStats, encode_config, upload};
