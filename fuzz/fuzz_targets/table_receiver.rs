//! Drives `shared::wire::table::TableReceiver` (the controller's upload state machine) with
//! a sequence of begin / chunk / commit / commit-config / abort operations and checks every
//! answer and state against a reference model written from `docs/protocol.md`.
//!
//! Input (`arbitrary`): a payload (raw bytes, or the default configuration with byte
//! patches) and the operations. Begin may announce the payload's length and CRC-32C or any
//! other; a chunk may carry the next slice of the payload, the last chunk again, or any
//! bytes, at the expected sequence number or any other. A whole correct upload of the
//! payload is one operation too, so the commit paths are reached often.
//!
//! The same operations run on two receivers, the controller's (`RECEIVER_CAPACITY`, 7425 B)
//! and a small one (200 B), each against its own model.
//!
//! Oracles, after every operation:
//! - the answer (Ok or the exact `TableNack`) is the model's;
//! - `pending_begin()` is the model's: a nack that abandons the upload leaves the receiver
//!   idle, one for another version (`UnknownVersion`) changes nothing;
//! - a successful commit returns exactly the bytes chunked for that version, whose CRC-32C
//!   equals the announced one, with an ack of that kind and version; `commit_config`
//!   returns the configuration `decode_config` gives for them.
#![no_main]

use libfuzzer_sys::fuzz_target;
use shared::config::Config;
use shared::wire::crc32c;
use shared::wire::messages::{
    NackReason, TABLE_CHUNK_LEN, TableAck, TableBegin, TableChunk, TableCommit, TableKind,
    TableNack,
};
use shared::wire::table::{self, RECEIVER_CAPACITY, TableReceiver, decode_config};
use shared_fuzz::common::{config_bytes, patched};
use shared_fuzz::inputs::table_receiver::{Announce, Bytes, Input, Op, Payload, Seq};

/// The reference: the receiver as `docs/protocol.md` specifies it.
#[derive(Debug, Default)]
struct Model {
    begin: Option<TableBegin>,
    data: Vec<u8>,
    next_seq: u16,
    /// The bytes of the last chunk taken (`None` before the first of an upload).
    last: Option<Vec<u8>>,
}

impl Model {
    fn idle(&mut self) {
        *self = Model::default();
    }

    /// A nack that abandons the upload.
    fn abandon(&mut self, version: u16, reason: NackReason) -> TableNack {
        self.idle();
        TableNack { version, reason }
    }

    fn begin(&mut self, b: &TableBegin, cap: usize) -> Result<(), TableNack> {
        if !b.kind.is_valid() {
            return Err(self.abandon(b.version, NackReason::InvalidKind));
        }
        if u64::from(b.total_len) > table::max_len(b.kind).min(cap) as u64 {
            return Err(self.abandon(b.version, NackReason::TooLong));
        }
        *self = Model {
            begin: Some(*b),
            ..Model::default()
        };
        Ok(())
    }

    fn chunk(&mut self, c: &TableChunk) -> Result<(), TableNack> {
        let Some(b) = self.begin.filter(|b| b.version == c.version) else {
            return Err(TableNack {
                version: c.version,
                reason: NackReason::UnknownVersion,
            });
        };
        if c.seq != self.next_seq {
            // "the last chunk repeated as it was is ignored"
            let again = self.last.as_deref() == Some(c.bytes.as_slice())
                && c.seq.wrapping_add(1) == self.next_seq;
            if again {
                return Ok(());
            }
            return Err(self.abandon(c.version, NackReason::OutOfOrder));
        }
        if self.data.len() + c.bytes.len() > b.total_len as usize {
            return Err(self.abandon(c.version, NackReason::TooLong));
        }
        self.data.extend_from_slice(&c.bytes);
        self.last = Some(c.bytes.to_vec());
        self.next_seq = self.next_seq.wrapping_add(1);
        Ok(())
    }

    fn commit(&mut self, c: &TableCommit) -> Result<(TableAck, Vec<u8>), TableNack> {
        let Some(b) = self.begin.filter(|b| b.version == c.version) else {
            return Err(TableNack {
                version: c.version,
                reason: NackReason::UnknownVersion,
            });
        };
        if self.data.len() != b.total_len as usize {
            return Err(self.abandon(c.version, NackReason::LengthMismatch));
        }
        if crc32c(&self.data) != b.crc32 {
            return Err(self.abandon(c.version, NackReason::CrcMismatch));
        }
        let data = std::mem::take(&mut self.data);
        self.idle();
        Ok((
            TableAck {
                kind: b.kind,
                version: b.version,
            },
            data,
        ))
    }
}

/// One receiver and its model.
struct Pair<const CAP: usize> {
    rx: Box<TableReceiver<CAP>>,
    model: Model,
}

impl<const CAP: usize> Pair<CAP> {
    fn new() -> Self {
        Self {
            rx: Box::new(TableReceiver::new()),
            model: Model::default(),
        }
    }

    fn check_state(&self, op: &Op) {
        assert_eq!(
            self.rx.pending_begin(),
            self.model.begin.as_ref(),
            "CAP {CAP}: state after {op:?}"
        );
        assert_eq!(self.rx.pending(), self.model.begin.map(|b| b.kind));
    }

    fn begin(&mut self, b: &TableBegin) {
        let got = self.rx.begin(b);
        let want = self.model.begin(b, CAP);
        assert_eq!(got, want, "CAP {CAP}: begin {b:?}");
    }

    fn chunk(&mut self, c: &TableChunk) {
        let got = self.rx.chunk(c);
        let want = self.model.chunk(c);
        assert_eq!(
            got,
            want,
            "CAP {CAP}: chunk seq {} len {}",
            c.seq,
            c.bytes.len()
        );
    }

    fn commit(&mut self, c: &TableCommit) {
        let announced = self.model.begin;
        let want = self.model.commit(c);
        match (self.rx.commit(c), want) {
            (Ok((ack, bytes)), Ok((want_ack, want_bytes))) => {
                assert_eq!(ack, want_ack);
                assert_eq!(bytes, &want_bytes[..], "CAP {CAP}: committed bytes");
                let b = announced.expect("a commit follows a begin");
                assert_eq!(crc32c(bytes), b.crc32);
                assert_eq!(bytes.len(), b.total_len as usize);
            }
            (got, want) => assert_eq!(got.map(|_| ()), want.map(|_| ()), "CAP {CAP}: commit"),
        }
    }

    fn commit_config(&mut self, c: &TableCommit) {
        let want = self.model.commit(c).and_then(|(ack, bytes)| {
            let nack = |reason| TableNack {
                version: ack.version,
                reason,
            };
            if ack.kind != TableKind::Config {
                return Err(nack(NackReason::InvalidKind));
            }
            let cfg = decode_config(&bytes).map_err(|_| nack(NackReason::DecodeFailed))?;
            Ok((ack, cfg))
        });
        let got: Result<(TableAck, Config), TableNack> = self.rx.commit_config(c);
        assert_eq!(got, want, "CAP {CAP}: commit_config");
    }
}

fn version_or(v: Option<u16>, model: &Model) -> u16 {
    v.unwrap_or_else(|| model.begin.map_or(0, |b| b.version))
}

fn run<const CAP: usize>(payload: &[u8], ops: &[Op]) {
    let mut p = Pair::<CAP>::new();
    let slice = |i: usize| {
        let start = i.saturating_mul(TABLE_CHUNK_LEN).min(payload.len());
        let end = start.saturating_add(TABLE_CHUNK_LEN).min(payload.len());
        &payload[start..end]
    };
    for op in ops {
        match op {
            Op::Begin {
                kind,
                version,
                len,
                crc,
            } => {
                let b = TableBegin {
                    kind: kind.get(),
                    version: *version,
                    total_len: match len {
                        Announce::Payload => payload.len() as u32,
                        Announce::Raw(v) => *v,
                    },
                    crc32: match crc {
                        Announce::Payload => crc32c(payload),
                        Announce::Raw(v) => *v,
                    },
                };
                p.begin(&b);
            }
            Op::Chunk {
                version,
                seq,
                bytes,
            } => {
                let next = p.model.next_seq;
                let seq = match seq {
                    Seq::Next => next,
                    Seq::Prev => next.wrapping_sub(1),
                    Seq::Raw(v) => *v,
                };
                let data: &[u8] = match bytes {
                    Bytes::Slice(i) => slice(usize::from(*i)),
                    Bytes::NextSlice => slice(usize::from(next)),
                    Bytes::Raw(v) => &v[..v.len().min(TABLE_CHUNK_LEN)],
                };
                let c = TableChunk {
                    version: version_or(*version, &p.model),
                    seq,
                    bytes: heapless::Vec::from_slice(data).expect("cut to a chunk"),
                };
                p.chunk(&c);
            }
            Op::Commit { version } => {
                let c = TableCommit {
                    version: version_or(*version, &p.model),
                };
                p.commit(&c);
            }
            Op::CommitConfig { version } => {
                let c = TableCommit {
                    version: version_or(*version, &p.model),
                };
                p.commit_config(&c);
            }
            Op::Abort => {
                p.rx.abort();
                p.model.idle();
            }
            Op::Upload {
                kind,
                version,
                config,
            } => {
                let Ok(msgs) = table::upload(kind.get(), *version, payload) else {
                    continue;
                };
                let msgs: Vec<_> = msgs.collect();
                let last = msgs.len() - 1;
                for (i, m) in msgs.into_iter().enumerate() {
                    match m {
                        shared::wire::Message::TableBegin(b) => p.begin(&b),
                        shared::wire::Message::TableChunk(c) => p.chunk(&c),
                        shared::wire::Message::TableCommit(c) if i == last => {
                            if *config {
                                p.commit_config(&c)
                            } else {
                                p.commit(&c)
                            }
                        }
                        other => panic!("unexpected upload message {other:?}"),
                    }
                }
            }
        }
        p.check_state(op);
    }
}

fuzz_target!(|input: Input| {
    let payload = match &input.payload {
        Payload::Raw(v) => v.clone(),
        Payload::Config(patches) => patched(config_bytes(&Config::default()), patches),
    };
    let ops = &input.ops[..input.ops.len().min(512)];
    run::<RECEIVER_CAPACITY>(&payload, ops);
    run::<200>(&payload, ops);
});
