//! Authenticated frames after AUTOSAR SecOC: AES-128-CMAC over data id ‖ payload ‖ freshness.
//!
//! Every frame that changes what the controller does (SYNC, the vision frames, the table
//! uploads, [`FreshnessSync`](super::messages::FreshnessSync)) ends with a 5-byte
//! **authenticator trailer**:
//!
//! | trailer byte | field |
//! |---|---|
//! | 0 | low 8 bits of the sender's message counter (the transmitted freshness value) |
//! | 1..5 | the CMAC truncated to its 32 most significant bits |
//!
//! The MAC is computed over `data id (2 B LE) ‖ every frame byte before the trailer ‖ full
//! freshness value (12 B)`, where the full freshness value is the **receiver's** boot counter
//! (u32 LE) ‖ its freshness epoch (u32 LE) ‖ the 32-bit message counter of that data id (LE).
//! This is SecOC profile 1 ("24Bit-CMAC-8Bit-FV": CMAC/AES-128, 8 bits of freshness sent, the
//! receiver reconstructing the rest) with two changes, argued in `docs/security.md`: the MAC
//! is 32 bits instead of 24 (CAN FD has the room; 2⁻³² per forged frame), and the freshness
//! value starts with the receiver's announced boot counter and epoch, the role profile 3's
//! trip and reset counters play, so a frame captured before a restart or a resynchronisation
//! never verifies after it.
//!
//! * [`Signer`] — the sending side (host, perception): learns `(boot, epoch)` from the
//!   controller's `Status`, keeps one counter per data id and restarts them when either changes.
//! * [`Verifier`] — the controller: reconstructs the counter from its last accepted one
//!   (SecOC's rule: the received low bits above the last ones keep the high bits, otherwise
//!   the high bits advance by one), accepts a frame only if the MAC verifies at that value,
//!   then remembers it. A replay therefore always reconstructs to a value ahead of the last
//!   accepted one and fails the MAC: forged and replayed frames are both `mac_failed`.
//! * Resynchronisation: an authenticated `FreshnessSync { boot, epoch }` (counter value 0,
//!   valid once, in the epoch it names) or the controller's own bus-off recovery starts a new
//!   epoch: all counters restart at 1 and every sender follows the epoch in `Status`.
//!
//! No allocation, no panic; the key schedule is expanded once and cloned per frame.

use aes::Aes128;
use cmac::{Cmac, KeyInit, Mac};

use super::error::WireError;
use super::ids::{
    FRESHNESS_SYNC, SYNC, TABLE_BEGIN, TABLE_CHUNK, TABLE_COMMIT, VISION_CLEAR, VISION_EXPERT,
    VISION_FRAME_END, VISION_REMOVE,
};

/// Bytes of an AES-128 key.
pub const KEY_LEN: usize = 16;
/// Bytes of the truncated MAC sent.
pub const MAC_LEN: usize = 4;
/// Bytes of the transmitted freshness value.
pub const FV_LEN: usize = 1;
/// Bytes of the authenticator trailer at the end of every authenticated frame.
pub const TRAILER_LEN: usize = FV_LEN + MAC_LEN;
/// Bytes of the full freshness value in the MAC input: boot ‖ epoch ‖ counter.
pub const FULL_FV_LEN: usize = 12;

/// The authenticated data ids, one freshness counter each (index = position).
pub const AUTHENTICATED_IDS: [u16; 9] = [
    SYNC,
    VISION_EXPERT,
    VISION_FRAME_END,
    VISION_REMOVE,
    VISION_CLEAR,
    TABLE_BEGIN,
    TABLE_CHUNK,
    TABLE_COMMIT,
    FRESHNESS_SYNC,
];
/// Number of authenticated data ids.
pub const AUTH_IDS: usize = AUTHENTICATED_IDS.len();

/// The freshness counter slot of data id `id`, `None` when frames of `id` are not
/// authenticated.
// Indexing below `len()` in a const loop (no iterator in const fn).
#[allow(clippy::indexing_slicing)]
pub const fn slot(id: u16) -> Option<usize> {
    let mut i = 0;
    while i < AUTH_IDS {
        if AUTHENTICATED_IDS[i] == id {
            return Some(i);
        }
        i += 1;
    }
    None
}

/// True when frames of identifier `id` carry an authenticator trailer.
pub const fn is_authenticated(id: u16) -> bool {
    slot(id).is_some()
}

/// An AES-128 key. `Debug` shows only its [`Key::check`] value, never the key.
#[derive(Clone, PartialEq, Eq)]
pub struct Key([u8; KEY_LEN]);

impl Key {
    /// The all-zero key, public by definition: what `--insecure-no-auth` runs with. Frames
    /// still carry a MAC (which then only detects corruption, like a 32-bit check), but anyone
    /// on the bus can compute it.
    pub const INSECURE_PUBLIC: Key = Key([0; KEY_LEN]);

    /// `bytes` as a key; `None` for all `0xFF` (erased flash: no key provisioned).
    pub fn new(bytes: [u8; KEY_LEN]) -> Option<Key> {
        if bytes.iter().all(|&b| b == 0xFF) {
            None
        } else {
            Some(Key(bytes))
        }
    }

    /// The key's bytes (for writing a key file).
    pub fn bytes(&self) -> &[u8; KEY_LEN] {
        &self.0
    }

    /// True for [`Key::INSECURE_PUBLIC`].
    pub fn is_insecure(&self) -> bool {
        self.0 == [0; KEY_LEN]
    }

    /// Key check value: the first 16 bits of CMAC_K("vf-secoc key check"), announced in the
    /// controller's `Status` so a peer with another key fails at start with a clear error
    /// instead of being ignored frame by frame. 16 bits say nothing useful about the key.
    pub fn check(&self) -> u16 {
        let mut m = <Cmac<Aes128> as KeyInit>::new(&self.0.into());
        m.update(b"vf-secoc key check");
        let t = m.finalize().into_bytes();
        let (head, _) = t.split_first_chunk::<2>().unwrap_or((&[0; 2], &[]));
        u16::from_le_bytes(*head)
    }
}

impl core::fmt::Debug for Key {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "Key(check {:#06x})", self.check())
    }
}

/// What the receiver announces and every MAC includes: its boot counter and its freshness
/// epoch within that boot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Freshness {
    /// The receiver's boot counter (`Status::boot`).
    pub boot: u32,
    /// The receiver's freshness epoch (`Status::epoch`): 0 after boot, +1 per resync.
    pub epoch: u32,
}

/// The untruncated CMAC of one frame.
fn full_mac(
    cmac: &Cmac<Aes128>,
    id: u16,
    data: &[u8],
    fresh: Freshness,
    counter: u32,
) -> Cmac<Aes128> {
    let mut m = cmac.clone();
    m.update(&id.to_le_bytes());
    m.update(data);
    let mut fv = [0u8; FULL_FV_LEN];
    let (b, rest) = fv.split_at_mut(4);
    let (e, c) = rest.split_at_mut(4);
    b.copy_from_slice(&fresh.boot.to_le_bytes());
    e.copy_from_slice(&fresh.epoch.to_le_bytes());
    c.copy_from_slice(&counter.to_le_bytes());
    m.update(&fv);
    m
}

/// SecOC's freshness reconstruction: the counter whose low 8 bits are `low`, nearest above
/// `latest`. `None` when the counter space is exhausted (resynchronise).
pub const fn reconstruct(latest: u32, low: u8) -> Option<u32> {
    let high = latest & !0xFF;
    if (low as u32) > (latest & 0xFF) {
        Some(high | low as u32)
    } else {
        match high.checked_add(0x100) {
            Some(h) => Some(h | low as u32),
            None => None,
        }
    }
}

/// The sending side's seam: the trailer for one frame of data id `id` whose bytes before the
/// trailer are `data`.
pub trait Sign {
    /// The 5-byte trailer (and the sender's freshness counter advanced).
    ///
    /// # Errors
    /// [`WireError::NoFreshness`] when the receiver's freshness is not known yet (no `Status`
    /// heard) or the counter is exhausted; [`WireError::Encode`] when this side cannot sign.
    fn sign(&mut self, id: u16, data: &[u8]) -> Result<[u8; TRAILER_LEN], WireError>;
}

/// The receiving side's seam: checks the trailer of one frame of data id `id`.
pub trait Verify {
    /// `Ok` when the frame is authentic and fresh (the freshness state then advances).
    ///
    /// # Errors
    /// [`WireError::Unauthentic`].
    fn verify(
        &mut self,
        id: u16,
        data: &[u8],
        trailer: &[u8; TRAILER_LEN],
    ) -> Result<(), WireError>;
}

/// A sender that cannot sign: the controller node (it sends no authenticated kind) and tools
/// that only encode unauthenticated frames. Signing fails with [`WireError::Encode`].
#[derive(Debug, Clone, Copy, Default)]
pub struct NoSign;

impl Sign for NoSign {
    fn sign(&mut self, _: u16, _: &[u8]) -> Result<[u8; TRAILER_LEN], WireError> {
        Err(WireError::Encode)
    }
}

/// An optional signer: `None` signs nothing ([`WireError::Encode`], as [`NoSign`]).
impl<S: Sign> Sign for Option<S> {
    fn sign(&mut self, id: u16, data: &[u8]) -> Result<[u8; TRAILER_LEN], WireError> {
        match self {
            Some(s) => s.sign(id, data),
            None => Err(WireError::Encode),
        }
    }
}

/// A receiver that **does not authenticate**: it strips the trailer and accepts the frame.
/// For bus monitors, log checkers and peers that must decode others' traffic; never for a
/// node that acts on it.
#[derive(Debug, Clone, Copy, Default)]
pub struct Unverified;

impl Verify for Unverified {
    fn verify(&mut self, _: u16, _: &[u8], _: &[u8; TRAILER_LEN]) -> Result<(), WireError> {
        Ok(())
    }
}

/// The sending side: one message counter per authenticated data id, in the receiver's
/// current freshness epoch.
#[derive(Clone)]
pub struct Signer {
    cmac: Cmac<Aes128>,
    check: u16,
    fresh: Option<Freshness>,
    counters: [u32; AUTH_IDS],
}

impl core::fmt::Debug for Signer {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Signer")
            .field("key_check", &self.check)
            .field("fresh", &self.fresh)
            .finish_non_exhaustive()
    }
}

impl Signer {
    /// A signer with `key` that has not heard the receiver yet (signing fails with
    /// [`WireError::NoFreshness`] until [`Signer::observe`]).
    pub fn new(key: &Key) -> Self {
        Self {
            cmac: <Cmac<Aes128> as KeyInit>::new(&key.0.into()),
            check: key.check(),
            fresh: None,
            counters: [0; AUTH_IDS],
        }
    }

    /// The key check value of this signer's key (compare with the receiver's `Status`).
    pub fn key_check(&self) -> u16 {
        self.check
    }

    /// The receiver's freshness this signer signs for, once heard.
    pub fn freshness(&self) -> Option<Freshness> {
        self.fresh
    }

    /// Takes the receiver's announced `(boot, epoch)`; a change restarts every counter.
    /// Returns true when it changed.
    pub fn observe(&mut self, fresh: Freshness) -> bool {
        if self.fresh == Some(fresh) {
            return false;
        }
        self.fresh = Some(fresh);
        self.counters = [0; AUTH_IDS];
        true
    }

    /// Forgets the receiver's freshness (it restarted or is being resynchronised): nothing is
    /// signed until the next [`Signer::observe`].
    pub fn forget(&mut self) {
        self.fresh = None;
    }

    /// The counter last used for data id `id` (0: none yet in this epoch).
    pub fn counter(&self, id: u16) -> Option<u32> {
        slot(id).and_then(|i| self.counters.get(i).copied())
    }
}

impl Sign for Signer {
    fn sign(&mut self, id: u16, data: &[u8]) -> Result<[u8; TRAILER_LEN], WireError> {
        let fresh = self.fresh.ok_or(WireError::NoFreshness)?;
        let i = slot(id).ok_or(WireError::Encode)?;
        let c = self.counters.get_mut(i).ok_or(WireError::Encode)?;
        // FreshnessSync is valid once per epoch and always carries counter 0.
        let counter = if id == FRESHNESS_SYNC {
            0
        } else {
            c.checked_add(1).ok_or(WireError::NoFreshness)?
        };
        *c = counter;
        let tag = full_mac(&self.cmac, id, data, fresh, counter)
            .finalize()
            .into_bytes();
        let mut t = [0u8; TRAILER_LEN];
        let (fv, mac) = t.split_at_mut(FV_LEN);
        fv.copy_from_slice(&[counter as u8]);
        mac.copy_from_slice(tag.get(..MAC_LEN).ok_or(WireError::Encode)?);
        Ok(t)
    }
}

/// Why the [`Verifier`] rejected frames, and what it accepted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct AuthCounters {
    /// Frames that verified.
    pub accepted: u32,
    /// Frames whose MAC did not verify at the reconstructed freshness value: forged (no or a
    /// wrong key), replayed (a replay reconstructs ahead of the last accepted counter),
    /// captured before a restart or resync (another boot or epoch), corrupted, or from a
    /// sender that lost freshness sync.
    pub mac_failed: u32,
    /// Frames rejected because no key is provisioned.
    pub unkeyed: u32,
    /// Frames rejected because the counter space of their data id is exhausted.
    pub exhausted: u32,
    /// `FreshnessSync` requests accepted (each starts a new epoch).
    pub resyncs: u32,
    /// Epochs started by the node itself (after a bus fault).
    pub epochs_started: u32,
    /// Rejections per authenticated data id ([`AUTHENTICATED_IDS`] order).
    pub rejected_by_id: [u32; AUTH_IDS],
    /// Frames accepted per authenticated data id ([`AUTHENTICATED_IDS`] order).
    #[serde(default)]
    pub accepted_by_id: [u32; AUTH_IDS],
}

impl AuthCounters {
    /// All rejections.
    pub fn rejected(&self) -> u32 {
        self.mac_failed
            .wrapping_add(self.unkeyed)
            .wrapping_add(self.exhausted)
    }
}

/// The receiving side (the controller): its own boot counter and epoch, and the last
/// accepted counter per data id.
#[derive(Clone)]
pub struct Verifier {
    cmac: Option<Cmac<Aes128>>,
    check: u16,
    fresh: Freshness,
    latest: [u32; AUTH_IDS],
    counters: AuthCounters,
}

impl core::fmt::Debug for Verifier {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Verifier")
            .field("keyed", &self.cmac.is_some())
            .field("key_check", &self.check)
            .field("fresh", &self.fresh)
            .field("counters", &self.counters)
            .finish_non_exhaustive()
    }
}

impl Verifier {
    /// A verifier for a receiver with boot counter `boot` (epoch 0). `key` `None` (nothing
    /// provisioned) rejects every authenticated frame.
    pub fn new(key: Option<&Key>, boot: u32) -> Self {
        Self {
            cmac: key.map(|k| <Cmac<Aes128> as KeyInit>::new(&k.0.into())),
            check: key.map_or(0, Key::check),
            fresh: Freshness { boot, epoch: 0 },
            latest: [0; AUTH_IDS],
            counters: AuthCounters::default(),
        }
    }

    /// The freshness this receiver announces.
    pub fn freshness(&self) -> Freshness {
        self.fresh
    }

    /// The key check value announced in `Status` (0 without a key).
    pub fn key_check(&self) -> u16 {
        self.check
    }

    /// True when a key is provisioned.
    pub fn is_keyed(&self) -> bool {
        self.cmac.is_some()
    }

    /// The counters.
    pub fn counters(&self) -> &AuthCounters {
        &self.counters
    }

    /// Starts a new epoch of its own accord (after a bus fault, when more frames than the
    /// 8-bit freshness window may have been lost): every counter restarts.
    pub fn new_epoch(&mut self) {
        self.counters.epochs_started = self.counters.epochs_started.wrapping_add(1);
        self.advance_epoch();
    }

    fn advance_epoch(&mut self) {
        self.fresh.epoch = self.fresh.epoch.wrapping_add(1);
        self.latest = [0; AUTH_IDS];
    }

    fn reject(&mut self, i: usize, reason: fn(&mut AuthCounters) -> &mut u32) -> WireError {
        let c = reason(&mut self.counters);
        *c = c.wrapping_add(1);
        if let Some(n) = self.counters.rejected_by_id.get_mut(i) {
            *n = n.wrapping_add(1);
        }
        WireError::Unauthentic
    }
}

impl Verify for Verifier {
    fn verify(
        &mut self,
        id: u16,
        data: &[u8],
        trailer: &[u8; TRAILER_LEN],
    ) -> Result<(), WireError> {
        let Some(i) = slot(id) else {
            return Err(WireError::Unauthentic);
        };
        let Some(cmac) = &self.cmac else {
            return Err(self.reject(i, |c| &mut c.unkeyed));
        };
        let (fv, mac) = trailer.split_at(FV_LEN);
        let low = fv.first().copied().unwrap_or(0);
        let latest = self.latest.get(i).copied().unwrap_or(u32::MAX);
        let counter = if id == FRESHNESS_SYNC {
            // Valid once per epoch (accepting it starts the next one), and only with counter
            // 0: any other freshness byte is forged or corrupted, not an exhausted counter.
            if low != 0 {
                return Err(self.reject(i, |c| &mut c.mac_failed));
            }
            0
        } else {
            let Some(counter) = reconstruct(latest, low) else {
                return Err(self.reject(i, |c| &mut c.exhausted));
            };
            counter
        };
        if full_mac(cmac, id, data, self.fresh, counter)
            .verify_truncated_left(mac)
            .is_err()
        {
            return Err(self.reject(i, |c| &mut c.mac_failed));
        }
        self.counters.accepted = self.counters.accepted.wrapping_add(1);
        if let Some(n) = self.counters.accepted_by_id.get_mut(i) {
            *n = n.wrapping_add(1);
        }
        if id == FRESHNESS_SYNC {
            self.counters.resyncs = self.counters.resyncs.wrapping_add(1);
            self.advance_epoch();
        } else if let Some(l) = self.latest.get_mut(i) {
            *l = counter;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const K: Key = Key([7; KEY_LEN]);

    fn pair() -> (Signer, Verifier) {
        let v = Verifier::new(Some(&K), 41);
        let mut s = Signer::new(&K);
        s.observe(v.freshness());
        (s, v)
    }

    #[test]
    fn rfc4493_example_2() {
        // RFC 4493 §4, example 2: 16-byte message.
        let key = [
            0x2b, 0x7e, 0x15, 0x16, 0x28, 0xae, 0xd2, 0xa6, 0xab, 0xf7, 0x15, 0x88, 0x09, 0xcf,
            0x4f, 0x3c,
        ];
        let msg = [
            0x6b, 0xc1, 0xbe, 0xe2, 0x2e, 0x40, 0x9f, 0x96, 0xe9, 0x3d, 0x7e, 0x11, 0x73, 0x93,
            0x17, 0x2a,
        ];
        let mut m = <Cmac<Aes128> as KeyInit>::new(&key.into());
        m.update(&msg);
        let want = [
            0x07, 0x0a, 0x16, 0xb4, 0x6b, 0x4d, 0x41, 0x44, 0xf7, 0x9b, 0xdd, 0x9d, 0xd0, 0x4a,
            0x28, 0x7c,
        ];
        assert_eq!(m.finalize().into_bytes().as_slice(), &want);
    }

    #[test]
    fn reconstruction_follows_secoc() {
        assert_eq!(reconstruct(0, 1), Some(1));
        assert_eq!(reconstruct(0x1FE, 0xFF), Some(0x1FF));
        assert_eq!(reconstruct(0x1FF, 0x00), Some(0x200));
        assert_eq!(reconstruct(0x1FF, 0x05), Some(0x205));
        // A repeat of the last low bits reconstructs one window ahead: never at or behind.
        assert_eq!(reconstruct(0x120, 0x20), Some(0x220));
        assert_eq!(reconstruct(u32::MAX, 3), None);
    }

    #[test]
    fn signed_frames_verify_once_in_order_and_with_gaps() {
        let (mut s, mut v) = pair();
        for n in 0..600u32 {
            let data = n.to_le_bytes();
            let t = s.sign(SYNC, &data).unwrap();
            // Lose some frames (gaps below the 8-bit window).
            if n % 7 == 3 {
                continue;
            }
            assert_eq!(v.verify(SYNC, &data, &t), Ok(()), "frame {n}");
            assert_eq!(v.verify(SYNC, &data, &t), Err(WireError::Unauthentic));
        }
        assert_eq!(v.counters().mac_failed, v.counters().accepted);
    }

    #[test]
    fn forged_wrong_id_wrong_epoch_and_tampered_frames_fail() {
        let (mut s, mut v) = pair();
        let t = s.sign(TABLE_COMMIT, b"\x05").unwrap();
        assert!(v.verify(TABLE_CHUNK, b"\x05", &t).is_err());
        assert!(v.verify(TABLE_COMMIT, b"\x06", &t).is_err());
        let mut bad = t;
        bad[4] ^= 1;
        assert!(v.verify(TABLE_COMMIT, b"\x05", &bad).is_err());
        let mut other = Signer::new(&Key([8; KEY_LEN]));
        other.observe(v.freshness());
        let f = other.sign(TABLE_COMMIT, b"\x05").unwrap();
        assert!(v.verify(TABLE_COMMIT, b"\x05", &f).is_err());
        assert_eq!(v.verify(TABLE_COMMIT, b"\x05", &t), Ok(()));
        // A restart (another boot) invalidates everything captured before it.
        let mut v2 = Verifier::new(Some(&K), 42);
        let t2 = s.sign(TABLE_COMMIT, b"\x05").unwrap();
        assert!(v2.verify(TABLE_COMMIT, b"\x05", &t2).is_err());
        assert_eq!(v2.counters().rejected_by_id[slot(TABLE_COMMIT).unwrap()], 1);
    }

    #[test]
    fn resync_starts_a_new_epoch_once() {
        let (mut s, mut v) = pair();
        for _ in 0..5 {
            let t = s.sign(VISION_CLEAR, b"x").unwrap();
            v.verify(VISION_CLEAR, b"x", &t).unwrap();
        }
        // A restarted sender starts its counters again: rejected until it resynchronises.
        let mut fresh = Signer::new(&K);
        fresh.observe(v.freshness());
        let t = fresh.sign(VISION_CLEAR, b"x").unwrap();
        assert!(v.verify(VISION_CLEAR, b"x", &t).is_err());
        let req = fresh.sign(FRESHNESS_SYNC, b"r").unwrap();
        assert_eq!(v.verify(FRESHNESS_SYNC, b"r", &req), Ok(()));
        assert_eq!(v.freshness().epoch, 1);
        // The same request again (a replay) is stale in the new epoch.
        assert!(v.verify(FRESHNESS_SYNC, b"r", &req).is_err());
        assert!(fresh.observe(v.freshness()));
        let t = fresh.sign(VISION_CLEAR, b"x").unwrap();
        assert_eq!(v.verify(VISION_CLEAR, b"x", &t), Ok(()));
        // The old sender's frames of the previous epoch no longer verify.
        let old = s.sign(VISION_CLEAR, b"x").unwrap();
        assert!(v.verify(VISION_CLEAR, b"x", &old).is_err());
    }

    #[test]
    fn a_freshness_sync_with_a_nonzero_freshness_byte_is_a_mac_failure() {
        let (mut s, mut v) = pair();
        let req = s.sign(FRESHNESS_SYNC, b"r").unwrap();
        assert_eq!(req[0], 0);
        for low in 1..=u8::MAX {
            let mut bad = req;
            bad[0] = low;
            assert_eq!(
                v.verify(FRESHNESS_SYNC, b"r", &bad),
                Err(WireError::Unauthentic)
            );
        }
        let c = *v.counters();
        assert_eq!((c.mac_failed, c.exhausted, c.resyncs), (255, 0, 0));
        assert_eq!(c.rejected_by_id[slot(FRESHNESS_SYNC).unwrap()], 255);
        // Only an exhausted counter space is `exhausted`.
        let mut spent = v.clone();
        spent.latest[slot(SYNC).unwrap()] = u32::MAX;
        let t = s.sign(SYNC, b"a").unwrap();
        assert_eq!(spent.verify(SYNC, b"a", &t), Err(WireError::Unauthentic));
        assert_eq!(spent.counters().exhausted, 1);
        assert_eq!(v.verify(FRESHNESS_SYNC, b"r", &req), Ok(()));
        assert_eq!(v.counters().resyncs, 1);
    }

    #[test]
    fn unkeyed_verifier_rejects_everything_and_signer_needs_freshness() {
        let mut v = Verifier::new(None, 1);
        let (mut s, _) = pair();
        let t = s.sign(SYNC, b"a").unwrap();
        assert!(v.verify(SYNC, b"a", &t).is_err());
        assert_eq!(v.counters().unkeyed, 1);
        assert_eq!(Key::new([0xFF; KEY_LEN]), None);
        let mut blind = Signer::new(&K);
        assert_eq!(blind.sign(SYNC, b"a"), Err(WireError::NoFreshness));
        assert_eq!(NoSign.sign(SYNC, b"a"), Err(WireError::Encode));
    }

    #[test]
    fn key_debug_hides_the_key() {
        use core::fmt::Write;
        let mut s = heapless::String::<64>::new();
        write!(s, "{K:?}").unwrap();
        assert!(s.starts_with("Key(check 0x"), "{s}");
        assert!(!s.contains("7, 7"));
        assert_ne!(K.check(), Key::INSECURE_PUBLIC.check());
    }
}
