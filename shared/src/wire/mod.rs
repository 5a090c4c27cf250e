//! The CAN FD wire protocol between the controller firmware and everything else on the bus.
//!
//! Modelled on smoltcp's `wire` module: a *Repr* side of typed values ([`messages`]) and a
//! checked *packet* side that turns untrusted bytes into those values or into a typed
//! [`WireError`] — never a panic, never an allocation.
//!
//! | module | what |
//! |---|---|
//! | [`ids`] | the 11-bit identifier plan (= bus priorities), arms and node roles |
//! | [`messages`] | the typed messages and their flag bits |
//! | [`layout`] | fixed little-endian byte layouts of the cyclic (DBC-described) messages |
//! | [`codec`] | message ⇄ frames: single frames, fragmentation, the [`codec::Reassembler`] |
//! | [`cov`] | covariances as row-major upper triangles (6×6 and 3×3) |
//! | [`table`] | trajectory and guide tables: sample types and their byte encoding |
//! | [`serial`] | CAN frames over a byte stream (COBS + CRC-32C packets): the processor-in-the-loop UART link |
//! | [`secoc`] | authenticated frames (AUTOSAR SecOC style): AES-128-CMAC, freshness, signer and verifier |
//! | [`budget`] | CAN FD frame bit times and the per-bus load of the deployment (bus A, bus B) and of the lockstep simulation |
//!
//! The full specification, with byte offsets, rates and the bus budget, is
//! `docs/protocol.md` at the workspace root; `docs/vf.dbc` describes the cyclic frames.
//!
//! Checksums: fragmented messages and uploaded tables carry a **CRC-32C** (Castagnoli,
//! `CRC-32/ISCSI` in the CRC catalogue: poly `0x1EDC6F41` reflected, init and xorout
//! `0xFFFFFFFF`; check value of `"123456789"` is `0xE3069283`), see [`crc32c`]. Every
//! fixed-layout (cyclic) frame ends with an end-to-end **CRC-16/IBM-3740** (a.k.a.
//! CRC-16/CCITT-FALSE, the CRC of AUTOSAR E2E profiles 5 and 6: poly `0x1021`, init
//! `0xFFFF`, not reflected, xorout `0`; check value `0x29B1`) over the identifier and the
//! payload, see [`e2e_crc16`]: a corrupted cyclic frame is detected on any transport, not
//! only where the CAN controller's own CRC is checked.
#![cfg_attr(
    not(test),
    deny(
        clippy::indexing_slicing,
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::unreachable,
        clippy::todo
    )
)]

pub mod budget;
mod checksum;
pub mod codec;
pub mod cov;
mod error;
pub mod ids;
pub mod layout;
pub mod messages;
pub mod secoc;
pub mod serial;
pub mod table;

pub use checksum::{crc16, crc32c, crc32c_digest, e2e_crc16};
pub use codec::{Encoder, Reassembler, encode};
pub use error::{WireCounters, WireError};
pub use ids::{Arm, MessageKind, NodeRole};
pub use messages::Message;
