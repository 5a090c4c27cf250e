//! The input of `table_receiver`: a payload and the receiver operations.

use arbitrary::Arbitrary;
use serde::Serialize;

use crate::common::Kind;

#[derive(Arbitrary, Serialize, Debug)]
pub enum Payload {
    Raw(Vec<u8>),
    /// The default configuration's bytes with `(offset, value)` patches.
    Config(Vec<(u16, u8)>),
}

#[derive(Arbitrary, Serialize, Debug, Clone, Copy)]
pub enum Announce {
    /// The payload's length / CRC.
    Payload,
    Raw(u32),
}

#[derive(Arbitrary, Serialize, Debug, Clone, Copy)]
pub enum Seq {
    /// The sequence number the model expects next.
    Next,
    /// The one before it (a retransmission).
    Prev,
    Raw(u16),
}

#[derive(Arbitrary, Serialize, Debug, Clone)]
pub enum Bytes {
    /// Slice `i` of the payload (`TABLE_CHUNK_LEN` bytes each).
    Slice(u16),
    /// The payload slice the model expects next.
    NextSlice,
    /// Whatever bytes (cut to `TABLE_CHUNK_LEN`).
    Raw(Vec<u8>),
}

#[derive(Arbitrary, Serialize, Debug, Clone)]
pub enum Op {
    Begin {
        kind: Kind,
        version: u16,
        len: Announce,
        crc: Announce,
    },
    Chunk {
        /// `None`: the version of the upload in progress.
        version: Option<u16>,
        seq: Seq,
        bytes: Bytes,
    },
    Commit {
        version: Option<u16>,
    },
    CommitConfig {
        version: Option<u16>,
    },
    Abort,
    /// Begin, every chunk and commit of the payload as `table::upload` yields them.
    Upload {
        kind: Kind,
        version: u16,
        config: bool,
    },
}

#[derive(Arbitrary, Serialize, Debug)]
pub struct Input {
    pub payload: Payload,
    pub ops: Vec<Op>,
}

/// The enums of this input with their variant counts (for `seed::to_bytes`).
pub const ENUMS: &[(&str, u32)] = &[
    ("Payload", 2),
    ("Announce", 2),
    ("Seq", 3),
    ("Bytes", 3),
    ("Op", 6),
];
