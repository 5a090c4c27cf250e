//! A table or configuration upload (`TableBegin`, chunks, `TableCommit`) and its answer, with
//! one timeout and resend policy for every host program.
//!
//! The whole upload is sent again until the firmware answers, after a wait that starts at
//! [`UploadPolicy::resend`] and doubles up to [`UploadPolicy::max_resend`] (exponential
//! backoff: quick on a lossy bus, gentle on a firmware that is still starting): on SocketCAN
//! nobody can tell whether a just-started firmware has opened its socket yet (frames before
//! that are lost), and on a lossy bus a lost chunk costs one resend, not the run. A nack that
//! a lost or damaged frame explains (out of order, length or CRC mismatch, unknown version,
//! busy) is answered the same way; one that no resend can cure (too long, does not decode,
//! invalid kind) ends the upload. A curable nack is waited out until the attempt's resend time
//! (the rest of that attempt is still arriving and would only draw more nacks). Resending the
//! same version is harmless: the receiver restarts on every `TableBegin` of it, and re-acks a
//! table it already installed.

use std::fmt;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use shared::config::Config;
use shared::wire::WireError;
use shared::wire::messages::{Message, NackReason, TableKind};
use shared::wire::table;

use super::peer::{Peer, PeerError, RecvTimeout};

/// When to resend and when to give up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UploadPolicy {
    /// Give up after this long without an answer.
    pub timeout: Duration,
    /// Send the whole upload again after this long without an answer (the first wait).
    pub resend: Duration,
    /// The longest wait between two attempts (the backoff doubles up to it).
    pub max_resend: Duration,
    /// Pause between two messages of one attempt (a firmware that polls its bus drains its
    /// receive queue between polls; zero for a bus with deep queues).
    pub pace: Duration,
}

impl Default for UploadPolicy {
    fn default() -> Self {
        Self {
            timeout: Duration::from_secs(15),
            resend: Duration::from_millis(250),
            max_resend: Duration::from_secs(1),
            pace: Duration::ZERO,
        }
    }
}

/// What an acknowledged upload cost.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct UploadStats {
    /// Attempts sent (1 when the first was answered).
    pub attempts: u32,
    /// Nacks that a resend answered (lost or damaged frames).
    pub nacks: u32,
    /// Frames of the attempts that got no answer: the firmware may have missed some or all
    /// of them, so exact frame accounting allows for them.
    pub unanswered_frames: u64,
}

/// Why an upload did not end in an ack.
#[derive(Debug)]
pub enum UploadError<E> {
    /// The bytes cannot be uploaded as this kind (too long, invalid kind).
    Prepare(TableKind, WireError),
    /// The firmware answered with a nack that no resend can cure.
    Rejected {
        /// Table.
        kind: TableKind,
        /// Version.
        version: u16,
        /// The firmware's reason.
        reason: NackReason,
    },
    /// No answer within the policy's timeout.
    Timeout {
        /// Table.
        kind: TableKind,
        /// Version.
        version: u16,
        /// Attempts sent.
        attempts: u32,
        /// The timeout.
        timeout: Duration,
    },
    /// The stop flag was set (Ctrl-C).
    Stopped,
    /// The bus failed.
    Peer(PeerError<E>),
}

impl<E: fmt::Display> fmt::Display for UploadError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            UploadError::Prepare(k, e) => write!(f, "preparing the {k:?} upload: {e}"),
            UploadError::Rejected {
                kind,
                version,
                reason,
            } => write!(
                f,
                "firmware rejected the {kind:?} upload v{version}: {reason:?}"
            ),
            UploadError::Timeout {
                kind,
                version,
                attempts,
                timeout,
            } => write!(
                f,
                "no answer to the {kind:?} upload v{version} within {timeout:?} ({attempts} attempts)"
            ),
            UploadError::Stopped => write!(f, "upload interrupted"),
            UploadError::Peer(e) => write!(f, "{e}"),
        }
    }
}

impl<E: std::error::Error + 'static> std::error::Error for UploadError<E> {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            UploadError::Prepare(_, e) => Some(e),
            UploadError::Peer(e) => Some(e),
            _ => None,
        }
    }
}

impl<E> From<PeerError<E>> for UploadError<E> {
    fn from(e: PeerError<E>) -> Self {
        UploadError::Peer(e)
    }
}

/// The bytes of a configuration upload (`TableKind::Config`).
///
/// # Errors
/// The configuration does not validate, or does not encode.
pub fn encode_config(cfg: &Config) -> Result<Vec<u8>, WireError> {
    let mut buf = vec![0u8; 4096];
    let n = table::encode_config(cfg, &mut buf)?;
    buf.truncate(n);
    Ok(buf)
}

/// Whether a resend can cure a nack: the frames were lost, reordered or damaged on the way,
/// or the firmware could not take the table just then.
fn curable(reason: NackReason) -> bool {
    matches!(
        reason,
        NackReason::UnknownVersion
            | NackReason::OutOfOrder
            | NackReason::LengthMismatch
            | NackReason::CrcMismatch
            | NackReason::Busy
    )
}

/// Uploads `bytes` as table `kind`, version `version`, and waits for the firmware's
/// `TableAck` of that kind and version (other messages received meanwhile are passed over).
///
/// # Errors
/// See [`UploadError`].
pub fn upload<B: RecvTimeout>(
    peer: &mut Peer<B>,
    kind: TableKind,
    version: u16,
    bytes: &[u8],
    policy: &UploadPolicy,
    stop: &AtomicBool,
) -> Result<UploadStats, UploadError<B::Error>> {
    let msgs: Vec<Message> = table::upload(kind, version, bytes)
        .map_err(|e| UploadError::Prepare(kind, e))?
        .collect();
    let deadline = Instant::now() + policy.timeout;
    let mut stats = UploadStats::default();
    let mut wait = policy.resend;
    while Instant::now() < deadline {
        if stop.load(Ordering::Relaxed) {
            return Err(UploadError::Stopped);
        }
        let before = peer.tx();
        for m in &msgs {
            peer.send(m)?;
            if !policy.pace.is_zero() {
                std::thread::sleep(policy.pace);
            }
        }
        stats.attempts += 1;
        let resend_at = (Instant::now() + wait).min(deadline);
        wait = (wait * 2).min(policy.max_resend.max(policy.resend));
        // Until the resend time: an ack ends the upload, an incurable nack fails it, a curable
        // one is counted and waited out (the rest of this attempt is still on its way and
        // would only draw more nacks; resending at once would answer those too).
        let mut nacked = false;
        loop {
            let left = resend_at.saturating_duration_since(Instant::now());
            if left.is_zero() || stop.load(Ordering::Relaxed) {
                break;
            }
            match peer.recv(left.min(Duration::from_millis(50)))? {
                Some(Message::TableAck(a)) if a.version == version && a.kind == kind => {
                    return Ok(stats);
                }
                Some(Message::TableNack(n)) if n.version == version => {
                    if !curable(n.reason) {
                        return Err(UploadError::Rejected {
                            kind,
                            version,
                            reason: n.reason,
                        });
                    }
                    if !nacked {
                        stats.nacks += 1;
                        nacked = true;
                    }
                }
                _ => {}
            }
        }
        stats.unanswered_frames += peer.tx() - before;
    }
    Err(UploadError::Timeout {
        kind,
        version,
        attempts: stats.attempts,
        timeout: policy.timeout,
    })
}
