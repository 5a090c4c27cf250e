//! The protocol's checksums (parameters in the [`crate::wire`] module docs): CRC-32C of
//! fragmented messages and uploaded tables, the end-to-end CRC-16 of the fixed layouts.

/// The CRC-32C engine (table in flash, 1 KiB).
const CRC32C: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISCSI);

/// CRC-32C of `bytes` (see the module docs for the parameters).
pub fn crc32c(bytes: &[u8]) -> u32 {
    CRC32C.checksum(bytes)
}

/// An incremental CRC-32C, for data that arrives in pieces (table chunks).
pub fn crc32c_digest() -> crc::Digest<'static, u32> {
    CRC32C.digest()
}

/// The CRC-16/IBM-3740 engine of the fixed layouts (table in flash, 512 B).
///
/// Why this polynomial: `0x1021` = (x + 1) · p(x) with p primitive of degree 15, so every
/// odd number of bit errors and every error of 2 or 3 bits is detected (Hamming distance 4)
/// for data words up to 32 751 bits, far beyond the ≤ 64 + 2 bytes it covers here, and every
/// burst of up to 16 bits. It is the CRC of AUTOSAR E2E profiles 5/6 and is in the `crc`
/// catalogue already used for CRC-32C.
const CRC16: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740);

/// CRC-16/IBM-3740 of `bytes` (check value of `"123456789"`: `0x29B1`).
pub fn crc16(bytes: &[u8]) -> u16 {
    CRC16.checksum(bytes)
}

/// The end-to-end CRC of a fixed-layout frame: CRC-16/IBM-3740 over the 11-bit identifier
/// as two little-endian bytes followed by `covered`, the payload bytes before the CRC field.
/// Covering the identifier means a payload delivered under another identifier fails too.
pub fn e2e_crc16(id: u16, covered: &[u8]) -> u16 {
    let mut d = CRC16.digest();
    d.update(&id.to_le_bytes());
    d.update(covered);
    d.finalize()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_check_value() {
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        let mut d = crc32c_digest();
        d.update(b"1234");
        d.update(b"56789");
        assert_eq!(d.finalize(), 0xE306_9283);
    }

    #[test]
    fn crc16_check_value_and_e2e_order() {
        assert_eq!(crc16(b"123456789"), 0x29B1);
        // Identifier first (LE), then the payload.
        assert_eq!(e2e_crc16(0x3231, b"3456789"), 0x29B1);
        assert_ne!(e2e_crc16(0x030, &[1, 2, 3]), e2e_crc16(0x031, &[1, 2, 3]));
    }
}
