//! Feeds datagrams to the userspace bus decoder (`shared_host::userspace::decode`), what
//! every process on the default bus does with each datagram its socket receives.
//!
//! Input: the datagram bytes (any length; the bus's are 92 bytes).
//!
//! Oracles:
//! - nothing panics; a rejection is a typed `WireError` (and `BadSize` names the length);
//! - Ok ⇒ `encode` of the result decodes to the same header and frame, and the encoding
//!   equals the input in every byte the format defines (magic, version, flags, identifier,
//!   sender, sequence, time, length and the frame's data); only the reserved bytes and the
//!   bytes after the data may differ (the encoder writes zeros there).
#![no_main]

use libfuzzer_sys::fuzz_target;
use shared_host::userspace::{WIRE_LEN, WireError, decode, encode};

fuzz_target!(|data: &[u8]| {
    match decode(data) {
        Ok((header, frame)) => {
            let bytes = encode(&frame, &header);
            assert_eq!(decode(&bytes), Ok((header, frame)));
            let len = frame.data().len();
            assert_eq!(bytes[..25], data[..25], "defined header bytes differ");
            assert_eq!(bytes[28..28 + len], data[28..28 + len], "data differs");
            assert!(
                bytes[25..28]
                    .iter()
                    .chain(&bytes[28 + len..])
                    .all(|&b| b == 0)
            );
        }
        Err(WireError::BadSize(n)) => {
            assert_eq!(n, data.len());
            assert_ne!(n, WIRE_LEN);
        }
        Err(_) => assert_eq!(data.len(), WIRE_LEN),
    }
});
