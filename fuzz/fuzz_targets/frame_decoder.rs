//! Feeds arbitrary sequences of CAN frames to the wire decoder.
//!
//! Input: records of `[flags][id lo][id hi][dlc][dt ms][data …]` until the input ends:
//! `flags` bit 0 = FD, bit 1 = 29-bit id, bit 2 = BRS; `dlc` low nibble is the DLC (FD length
//! table; classic frames take at most 8); `dt` advances the reassembler clock by `dt` ms.
//! A record whose data runs past the input is cut to the bytes left (and dropped when that is
//! not a valid length).
//!
//! Oracles: nothing panics; every complete message re-encodes to frames that decode to the
//! same message (authenticated kinds signed with the public key: both reassemblers are bus
//! monitors, they do not verify, so any key and freshness do); the counters account for every
//! frame.
#![no_main]

use libfuzzer_sys::fuzz_target;
use shared::frame::{FD_LENGTHS, Frame};
use shared::wire::Reassembler;
use shared::wire::codec::encode_frames_signed;
use shared::wire::secoc::{Freshness, Key, Signer};

fuzz_target!(|data: &[u8]| {
    let mut r = Reassembler::<4>::default();
    let mut signer = Signer::new(&Key::INSECURE_PUBLIC);
    signer.observe(Freshness::default());
    let mut now_us = 0u64;
    let mut rest = data;
    let mut pushed = 0u32;
    while let Some((head, tail)) = rest.split_first_chunk::<5>() {
        let [flags, lo, hi, dlc, dt] = *head;
        let fd = flags & 1 != 0;
        let ext = flags & 2 != 0;
        let brs = flags & 4 != 0;
        let mut id = u32::from(u16::from_le_bytes([lo, hi]));
        if !ext {
            id &= 0x7FF;
        }
        let want = FD_LENGTHS[usize::from(dlc & 0x0F)];
        let want = if fd { want } else { want.min(8) };
        let len = want.min(tail.len());
        let (payload, next) = tail.split_at(len);
        rest = next;
        now_us += u64::from(dt) * 1000;
        let Ok(frame) = Frame::new(id, ext, fd, brs, payload) else {
            continue;
        };
        pushed += 1;
        if let Ok(Some(msg)) = r.push(&frame, now_us) {
            let frames =
                encode_frames_signed(&msg, 7, &mut signer).expect("a decoded message re-encodes");
            let mut again = Reassembler::<1>::default();
            let mut out = None;
            for f in &frames {
                out = again.push(f, 0).expect("re-encoded frames decode");
            }
            assert_eq!(out.as_ref(), Some(&msg));
        }
    }
    let c = r.counters();
    assert_eq!(
        c.frames_ok.wrapping_add(c.errors().wrapping_sub(c.timeout)),
        pushed
    );
});
