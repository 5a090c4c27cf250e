//! The node's AES-128 key in a flash region of its own (`docs/security.md`).
//!
//! Each board's `memory.x` reserves a region `KEY` (on the STM32 boards a whole erase sector)
//! outside the firmware's `FLASH` and defines `__vf_key` at its start. Nothing is linked
//! there, so flashing a new firmware never overwrites the key: it is provisioned once per
//! device (`probe-rs download --binary-format bin --base-address <__vf_key> key.bin`; under
//! QEMU `-device loader,file=key.bin,addr=<__vf_key>`, as `scripts/deploy-build.sh` does).

use shared::wire::secoc::{KEY_LEN, Key};

unsafe extern "C" {
    /// The first 16 bytes of the key region (a linker symbol, `memory.x`).
    static __vf_key: [u8; KEY_LEN];
}

/// The provisioned key; `None` when the sector holds none — erased flash (all `0xFF`) or
/// memory that reads all zero (an emulator's unwritten RAM; all zero is also the public
/// insecure key, which a device must not run with by accident).
pub fn provisioned() -> Option<Key> {
    // SAFETY: `__vf_key` is the start of the KEY region, 16 readable bytes the program never
    // writes; any bit pattern is a valid `[u8; 16]`, and the volatile load reads what the
    // provisioning stored there.
    let bytes = unsafe { core::ptr::read_volatile(&raw const __vf_key) };
    if bytes == [0; KEY_LEN] {
        return None;
    }
    Key::new(bytes)
}
