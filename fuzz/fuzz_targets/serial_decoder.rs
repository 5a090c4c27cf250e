//! Feeds an arbitrary byte stream to the PIL serial link's decoder (`shared::wire::serial`),
//! byte by byte as the UART does.
//!
//! Input: the stream itself.
//!
//! Oracles: nothing panics; every decoded packet encodes back to exactly the bytes that made
//! it (COBS is canonical and the packet layout has no free bits: one packet, one encoding);
//! a packet or an error comes exactly at each `0x00` that ends a non-empty run, and the
//! decoder's counters account for every one of them; after the stream, a valid frame behind
//! a delimiter decodes (the decoder resynchronises whatever came before).
#![no_main]

use libfuzzer_sys::fuzz_target;
use shared::frame::Frame;
use shared::wire::serial::{Decoder, MAX_WIRE, Packet, encode};

fuzz_target!(|data: &[u8]| {
    let mut d = Decoder::new();
    let mut run: Vec<u8> = Vec::new();
    let mut results = 0u64;
    for &b in data {
        let r = d.feed(b);
        if b == 0 {
            assert_eq!(r.is_some(), !run.is_empty(), "a result exactly at a delimiter ending bytes");
            if let Some(Ok(p)) = r {
                let mut out = [0u8; MAX_WIRE];
                let n = encode(&p, &mut out);
                let mut want = run.clone();
                want.push(0);
                assert_eq!(&out[..n], &want[..], "{p:?} re-encodes to its bytes");
            }
            results += u64::from(r.is_some());
            run.clear();
        } else {
            assert!(r.is_none(), "no result before a delimiter");
            run.push(b);
        }
    }
    let c = *d.counters();
    assert_eq!(c.ok + c.errors(), results, "the counters account for every packet");
    let f = Frame::fd(0x123, &[0xA5; 64]).expect("valid frame");
    let mut out = [0u8; MAX_WIRE];
    let n = encode(&Packet::Frame(f), &mut out);
    let mut last = d.feed(0);
    for &b in &out[..n] {
        if let Some(r) = d.feed(b) {
            last = Some(r);
        }
    }
    assert_eq!(last, Some(Ok(Packet::Frame(f))), "resynchronised");
});
