//! The SecOC verifier (`shared::wire::secoc::Verifier`) against a model of what it must
//! accept (`docs/security.md`): a legitimate sender signs frames of the authenticated data
//! ids, some lost, and the input mixes in replays, tampered copies, forgeries (any trailer),
//! frames signed for another boot or epoch or with another key, freshness resynchronisations
//! and epochs the receiver starts itself.
//!
//! Oracle: a frame is accepted **exactly** when it is a legitimate frame delivered for the
//! first time whose counter lies 1 to 256 above the last one accepted for its data id (SecOC's
//! 8-bit reconstruction window), or the legitimate `FreshnessSync` of the current epoch; the
//! verifier's freshness (boot, epoch) and counters match the model after every operation;
//! every rejection is counted once, by reason and by data id.
#![no_main]

use arbitrary::Arbitrary;
use libfuzzer_sys::fuzz_target;
use shared::wire::ids::FRESHNESS_SYNC;
use shared::wire::secoc::{
    AUTH_IDS, AUTHENTICATED_IDS, Freshness, Key, Sign, Signer, TRAILER_LEN, Verifier, Verify,
};

#[derive(Arbitrary, Debug)]
enum Op {
    /// The legitimate sender signs `data` for data id `id`; `deliver` false: lost on the way.
    Send {
        id: u8,
        data: Vec<u8>,
        deliver: bool,
    },
    /// `lost` (at most 600) frames of data id `id` lost in a row: gaps across the 8-bit window
    /// without long inputs.
    Lose { id: u8, lost: u16 },
    /// The `n`-th legitimate frame signed so far, again.
    Replay { n: u16 },
    /// The `n`-th legitimate frame with bit `bit` of its bytes or trailer flipped.
    Tamper { n: u16, bit: u16 },
    /// Any bytes and any trailer under data id `id`.
    Forge {
        id: u8,
        data: Vec<u8>,
        trailer: [u8; TRAILER_LEN],
    },
    /// Signed with the right key for another boot or epoch.
    Stale {
        id: u8,
        data: Vec<u8>,
        boot: u8,
        epoch: u8,
    },
    /// Signed with another key for the right freshness.
    OtherKey { id: u8, data: Vec<u8>, key: u8 },
    /// The sender asks for a new epoch (`FreshnessSync`), delivered or lost.
    Resync { deliver: bool },
    /// The receiver starts an epoch itself (a bus fault); the sender follows or not yet.
    NewEpoch { follow: bool },
}

#[derive(Arbitrary, Debug)]
struct Input {
    boot: u32,
    ops: Vec<Op>,
}

fn key() -> Key {
    Key::new([0x5C; 16]).expect("not all 0xFF")
}

/// A legitimate frame: data id, bytes, trailer, and its counter.
#[derive(Clone)]
struct Signed {
    id: u16,
    data: Vec<u8>,
    trailer: [u8; TRAILER_LEN],
    counter: u32,
    fresh: Freshness,
}

fn id_of(i: u8) -> (usize, u16) {
    // FreshnessSync has its own operation: the data kinds are the other eight.
    let n = AUTH_IDS - 1;
    let slot = usize::from(i) % n;
    (slot, AUTHENTICATED_IDS[slot])
}

struct Model {
    fresh: Freshness,
    /// Last accepted counter per data id (receiver).
    latest: [u32; AUTH_IDS],
    accepted: u32,
    rejected: u32,
    rejected_by_id: [u32; AUTH_IDS],
}

impl Model {
    fn reject(&mut self, slot: usize) {
        self.rejected += 1;
        self.rejected_by_id[slot] += 1;
    }
}

fuzz_target!(|input: Input| {
    let key = key();
    let mut v = Verifier::new(Some(&key), input.boot);
    let mut s = Signer::new(&key);
    s.observe(v.freshness());
    let mut m = Model {
        fresh: v.freshness(),
        latest: [0; AUTH_IDS],
        accepted: 0,
        rejected: 0,
        rejected_by_id: [0; AUTH_IDS],
    };
    let sync_slot = AUTH_IDS - 1;
    assert_eq!(AUTHENTICATED_IDS[sync_slot], FRESHNESS_SYNC);
    let mut sent: Vec<Signed> = Vec::new();
    // Frames already delivered once (index into `sent`).
    let mut delivered = vec![false; 0];

    for op in input.ops.iter().take(2000) {
        match op {
            Op::Send { id, data, deliver } => {
                let (slot, id) = id_of(*id);
                let Ok(trailer) = s.sign(id, data) else {
                    continue; // counter exhausted: nothing signed
                };
                let counter = s.counter(id).expect("authenticated");
                let f = Signed {
                    id,
                    data: data.clone(),
                    trailer,
                    counter,
                    fresh: s.freshness().expect("observed"),
                };
                sent.push(f.clone());
                delivered.push(false);
                if *deliver {
                    let n = sent.len() - 1;
                    delivered[n] = true;
                    let gap = counter.wrapping_sub(m.latest[slot]);
                    let ok =
                        f.fresh == m.fresh && (1..=256).contains(&gap) && counter > m.latest[slot];
                    let got = v.verify(id, &f.data, &f.trailer);
                    assert_eq!(
                        got.is_ok(),
                        ok,
                        "legitimate frame {counter} of {id:#x}, last {}",
                        m.latest[slot]
                    );
                    if ok {
                        m.latest[slot] = counter;
                        m.accepted += 1;
                    } else {
                        m.reject(slot);
                    }
                }
            }
            Op::Lose { id, lost } => {
                let (_, id) = id_of(*id);
                for _ in 0..(*lost).min(600) {
                    let _ = s.sign(id, b"lost");
                }
            }
            Op::Replay { n } => {
                if sent.is_empty() {
                    continue;
                }
                let i = usize::from(*n) % sent.len();
                let f = &sent[i];
                let slot = secoc_slot(f.id);
                let sync = f.id == FRESHNESS_SYNC;
                // A frame never delivered before is not a replay: it may still be fresh. A
                // freshness request verifies in the epoch it was signed for, once (accepting
                // it ends that epoch).
                let fresh_first = if sync {
                    f.fresh == m.fresh
                } else {
                    !delivered[i]
                        && f.fresh == m.fresh
                        && (1..=256).contains(&f.counter.wrapping_sub(m.latest[slot]))
                        && f.counter > m.latest[slot]
                };
                let got = v.verify(f.id, &f.data, &f.trailer);
                assert_eq!(
                    got.is_ok(),
                    fresh_first,
                    "replay of {} ({:#x})",
                    f.counter,
                    f.id
                );
                delivered[i] = true;
                if fresh_first && sync {
                    m.accepted += 1;
                    m.fresh.epoch = m.fresh.epoch.wrapping_add(1);
                    m.latest = [0; AUTH_IDS];
                } else if fresh_first {
                    m.latest[slot] = f.counter;
                    m.accepted += 1;
                } else {
                    m.reject(slot);
                }
            }
            Op::Tamper { n, bit } => {
                if sent.is_empty() {
                    continue;
                }
                let f = &sent[usize::from(*n) % sent.len()];
                let mut data = f.data.clone();
                let mut trailer = f.trailer;
                let bits = (data.len() + TRAILER_LEN) * 8;
                let b = usize::from(*bit) % bits;
                if b < data.len() * 8 {
                    data[b / 8] ^= 1 << (b % 8);
                } else {
                    let t = b - data.len() * 8;
                    trailer[t / 8] ^= 1 << (t % 8);
                }
                let slot = secoc_slot(f.id);
                assert!(
                    v.verify(f.id, &data, &trailer).is_err(),
                    "a tampered frame verified"
                );
                m.reject(slot);
            }
            Op::Forge { id, data, trailer } => {
                let (slot, id) = id_of(*id);
                assert!(
                    v.verify(id, data, trailer).is_err(),
                    "a forged frame verified"
                );
                m.reject(slot);
            }
            Op::Stale {
                id,
                data,
                boot,
                epoch,
            } => {
                if *boot == 0 && *epoch == 0 {
                    continue;
                }
                let (slot, id) = id_of(*id);
                let mut other = Signer::new(&key);
                other.observe(Freshness {
                    boot: m.fresh.boot.wrapping_add(u32::from(*boot)),
                    epoch: m.fresh.epoch.wrapping_add(u32::from(*epoch)),
                });
                let t = other.sign(id, data).expect("fresh signer");
                assert!(v.verify(id, data, &t).is_err(), "a stale frame verified");
                m.reject(slot);
            }
            Op::OtherKey { id, data, key: k } => {
                let (slot, id) = id_of(*id);
                let mut bytes = [0x5C; 16];
                bytes[0] = k.wrapping_add(1) ^ 0x5C; // never 0x5C: never the right key
                if bytes[0] == 0x5C {
                    bytes[0] = 0;
                }
                let mut other = Signer::new(&Key::new(bytes).expect("not all 0xFF"));
                other.observe(m.fresh);
                let t = other.sign(id, data).expect("fresh signer");
                assert!(
                    v.verify(id, data, &t).is_err(),
                    "another key's frame verified"
                );
                m.reject(slot);
            }
            Op::Resync { deliver } => {
                let f = s.freshness().expect("observed");
                let payload = [f.boot.to_le_bytes(), f.epoch.to_le_bytes()].concat();
                let t = s.sign(FRESHNESS_SYNC, &payload).expect("a request signs");
                sent.push(Signed {
                    id: FRESHNESS_SYNC,
                    data: payload.clone(),
                    trailer: t,
                    counter: 0,
                    fresh: f,
                });
                delivered.push(*deliver);
                if *deliver {
                    let ok = f == m.fresh;
                    assert_eq!(v.verify(FRESHNESS_SYNC, &payload, &t).is_ok(), ok);
                    if ok {
                        m.accepted += 1;
                        m.fresh.epoch = m.fresh.epoch.wrapping_add(1);
                        m.latest = [0; AUTH_IDS];
                        s.observe(v.freshness());
                    } else {
                        m.reject(sync_slot);
                    }
                }
            }
            Op::NewEpoch { follow } => {
                v.new_epoch();
                m.fresh.epoch = m.fresh.epoch.wrapping_add(1);
                m.latest = [0; AUTH_IDS];
                if *follow {
                    s.observe(v.freshness());
                }
            }
        }
        assert_eq!(v.freshness(), m.fresh);
        let c = v.counters();
        assert_eq!(c.accepted, m.accepted);
        assert_eq!(c.rejected(), m.rejected);
        assert_eq!(c.rejected_by_id, m.rejected_by_id);
        assert_eq!(c.unkeyed, 0);
    }
});

fn secoc_slot(id: u16) -> usize {
    shared::wire::secoc::slot(id).expect("authenticated")
}
