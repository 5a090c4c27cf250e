//! The boot value (part of every SecOC freshness value) and the provisioned key.

use shared::wire::secoc::{KEY_LEN, Key};

/// How many words the boot value is drawn from at most before the firmware gives up.
pub const BOOT_ATTEMPTS: usize = 8;

/// The first nonzero word the hardware RNG delivered (`None` entries are words the RNG
/// refused: a seed or clock error), trying at most [`BOOT_ATTEMPTS`]. `None` when the RNG
/// gave nothing usable: the firmware then runs its node without a key (it rejects every
/// command) rather than with a predictable boot value.
pub fn boot_value(words: impl IntoIterator<Item = Option<u32>>) -> Option<u32> {
    words
        .into_iter()
        .take(BOOT_ATTEMPTS)
        .flatten()
        .find(|&w| w != 0)
}

/// The key in the key region's bytes, as `firmware/cortex-m/src/key.rs` reads it: all `0xFF`
/// (erased flash) or all zero (the public insecure key) is no key.
pub fn key_from_region(bytes: [u8; KEY_LEN]) -> Option<Key> {
    if bytes == [0; KEY_LEN] {
        return None;
    }
    Key::new(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boot_value_is_nonzero_or_none() {
        assert_eq!(boot_value([Some(0), Some(0), Some(7)]), Some(7));
        assert_eq!(boot_value([None, Some(0x8000_0000)]), Some(0x8000_0000));
        assert_eq!(boot_value([None; 3]), None);
        assert_eq!(boot_value(core::iter::repeat(Some(0))), None);
        // Only BOOT_ATTEMPTS words are looked at.
        let late = (0..).map(|i| Some(u32::from(i >= BOOT_ATTEMPTS)));
        assert_eq!(boot_value(late), None);
    }

    #[test]
    fn key_region() {
        assert!(key_from_region([0xFF; KEY_LEN]).is_none());
        assert!(key_from_region([0; KEY_LEN]).is_none());
        let mut b = [0xFF; KEY_LEN];
        b[3] = 0;
        assert_eq!(key_from_region(b).map(|k| *k.bytes()), Some(b));
    }
}
