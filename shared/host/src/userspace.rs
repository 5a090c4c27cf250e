//! The project's own virtual CAN bus: vcan-like broadcast between processes on one machine,
//! with no privileges and no broker. It is the **default bus of the product**: the firmware
//! process and the simulator process meet on it when the kernel has no SocketCAN (as on the
//! development machines) or nobody may create a `vcan` interface.
//!
//! # Delivery rule
//! Every frame a node sends reaches every *other* node that had joined before the send;
//! never the sender itself. That is what a `vcan` raw socket does with default options
//! (other sockets on the host receive a frame, the sending socket does not unless it sets
//! `CAN_RAW_RECV_OWN_MSGS`), so code moves between this bus and SocketCAN unchanged.
//! Frames from one sender arrive at each receiver in the order they were sent; there is
//! no global order between senders (as on vcan, where two sockets race). Classic and FD
//! frames (with BRS) travel unchanged.
//!
//! # Design: one Unix datagram socket per node in a per-bus directory
//! A bus named `NAME` is a directory (see [`bus_dir`]); each node binds one datagram socket
//! file in it, `IIIIIIII.qN.sock` (its random 32-bit node id in hex and its receive-queue
//! length). Sending a frame writes one datagram to every other node's socket, through one
//! connected, non-blocking socket per peer. Why this and not the alternatives:
//! * **no broker** — nothing to start first, nothing whose death takes the bus down;
//! * **no privileges, no `unsafe`** — plain files and `std::os::unix::net`;
//! * **the kernel does the hard parts**: message boundaries, per-pair FIFO order, wake-ups
//!   for a blocking [`UserspaceBus::recv_timeout`], and crash detection (a dead process's
//!   socket is closed by the kernel, so sending to it fails with `ECONNREFUSED`).
//!   A shared-memory ring would need `unsafe` `mmap`, hand-made futex wake-ups and
//!   recovery from a producer that died half-way through a slot.
//!
//! Join and leave: a node appears by binding its file and disappears by unlinking it on
//! drop. Senders notice both through the directory's mtime, which they `stat` before each
//! send (and re-scan while the mtime is too recent to be trusted, since file systems stamp
//! with a coarse clock). A crashed node leaves a *stale* file: the first node that gets
//! `ECONNREFUSED` from it (on connect while scanning, or on send) unlinks it.
//!
//! # Bounded queues, counted drops, a sender that never blocks
//! Linux bounds a datagram socket's receive queue at `net.unix.max_dgram_qlen` + 1
//! datagrams (10 + 1 by default, root-only to change) — too short for a burst of one tick's
//! frames. So each link also has a FIFO in the sender, of the length the receiver
//! advertised in its file name ([`JoinOptions::queue_len`], default
//! [`DEFAULT_QUEUE_LEN`]): a frame the kernel queue refuses (`EAGAIN`) waits there and is
//! flushed, in order, on the sender's next `send`, `recv`, `recv_timeout` or
//! [`UserspaceBus::flush`]. When that FIFO is full too, the frame is dropped *for that
//! receiver only* and counted ([`UserspaceStats::dropped`] at the sender; the receiver sees
//! the gap in the sender's sequence numbers, [`UserspaceStats::rx_lost`]). The per-peer
//! sockets keep one stuck receiver from exhausting the send buffer the others use. The
//! receive queue of a node is therefore at least `queue_len` frames plus the kernel's 11,
//! and a node that must not lose frames calls `recv` (or `flush`) at least once a tick.
//!
//! # Wire format (version 1)
//! Every datagram is exactly [`WIRE_LEN`] = 92 bytes, little-endian:
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 2 | magic `b"VF"` |
//! | 2 | 1 | version, `1` |
//! | 3 | 1 | flags: bit 0 extended id, bit 1 FD, bit 2 BRS (FD only); others zero |
//! | 4 | 4 | CAN identifier (11 or 29 bits, no flag bits) |
//! | 8 | 4 | sender's node id |
//! | 12 | 4 | sender's sequence number (one counter per sender, wraps) |
//! | 16 | 8 | send time, nanoseconds since the Unix epoch (`CLOCK_REALTIME`) |
//! | 24 | 1 | payload length (a valid classic or FD length) |
//! | 25 | 3 | reserved, zero |
//! | 28 | 64 | payload, zero-padded |
//!
//! A receiver discards (and counts, [`UserspaceStats::rx_malformed`]) any datagram that is
//! not exactly this.

use std::collections::{HashMap, VecDeque};
use std::fmt;
use std::fs;
use std::hash::{BuildHasher, Hasher};
use std::io::{self, ErrorKind};
use std::os::unix::fs::{DirBuilderExt, MetadataExt};
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use shared::bus::{BusHealth, CanBus};
use shared::frame::{Frame, FrameError, MAX_FD_LEN};

/// Size of every datagram on the bus.
pub const WIRE_LEN: usize = 92;
/// First two bytes of every datagram.
pub const WIRE_MAGIC: [u8; 2] = *b"VF";
/// Wire format version this code speaks.
pub const WIRE_VERSION: u8 = 1;
/// Per-receiver queue length (frames) a node advertises unless told otherwise: a few ticks
/// of the worst-case traffic of the product at 1 kHz.
pub const DEFAULT_QUEUE_LEN: usize = 1024;
/// Largest per-receiver queue a node may advertise.
pub const MAX_QUEUE_LEN: usize = 1 << 16;

const FLAG_EXTENDED: u8 = 1;
const FLAG_FD: u8 = 2;
const FLAG_BRS: u8 = 4;
const HEADER_LEN: usize = 28;
/// File systems stamp mtimes with a coarse clock (a jiffy, ≤ 10 ms); a directory listing
/// taken less than this after the mtime it was taken at may miss a change with the same stamp.
const RACY_MTIME: Duration = Duration::from_millis(25);
/// While frames wait in a sender-side queue, `recv_timeout` wakes this often to flush them.
const PENDING_RETRY: Duration = Duration::from_micros(200);
/// Longest `sun_path` (108 bytes with the terminating NUL).
const MAX_SOCKET_PATH: usize = 107;

/// The per-datagram metadata next to the frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WireHeader {
    /// Node id of the sender.
    pub sender: u32,
    /// Sender's sequence number (consecutive per sender; a gap means a lost frame).
    pub seq: u32,
    /// Send time, nanoseconds since the Unix epoch.
    pub sent_at_ns: u64,
}

/// Why a datagram is not a valid version-1 frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum WireError {
    /// Not [`WIRE_LEN`] bytes.
    BadSize(usize),
    /// Does not start with [`WIRE_MAGIC`].
    BadMagic,
    /// Another wire version.
    BadVersion(u8),
    /// Unknown flag bits, or BRS without FD.
    BadFlags(u8),
    /// The identifier or length is not a valid frame.
    Frame(FrameError),
}

impl fmt::Display for WireError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            WireError::BadSize(n) => write!(f, "datagram of {n} bytes, expected {WIRE_LEN}"),
            WireError::BadMagic => f.write_str("bad magic"),
            WireError::BadVersion(v) => write!(f, "wire version {v}, expected {WIRE_VERSION}"),
            WireError::BadFlags(b) => write!(f, "bad flags {b:#04x}"),
            WireError::Frame(e) => write!(f, "invalid frame: {e}"),
        }
    }
}

impl std::error::Error for WireError {}

/// Encodes `frame` with `header` in the version-1 wire format.
pub fn encode(frame: &Frame, header: &WireHeader) -> [u8; WIRE_LEN] {
    let mut b = [0u8; WIRE_LEN];
    b[0..2].copy_from_slice(&WIRE_MAGIC);
    b[2] = WIRE_VERSION;
    let flag = |on: bool, bit: u8| if on { bit } else { 0 };
    b[3] = flag(frame.is_extended(), FLAG_EXTENDED)
        | flag(frame.is_fd(), FLAG_FD)
        | flag(frame.brs(), FLAG_BRS);
    b[4..8].copy_from_slice(&frame.id().to_le_bytes());
    b[8..12].copy_from_slice(&header.sender.to_le_bytes());
    b[12..16].copy_from_slice(&header.seq.to_le_bytes());
    b[16..24].copy_from_slice(&header.sent_at_ns.to_le_bytes());
    let data = frame.data();
    b[24] = data.len() as u8;
    b[HEADER_LEN..HEADER_LEN + data.len()].copy_from_slice(data);
    b
}

/// Decodes a version-1 datagram.
///
/// # Errors
/// [`WireError`] when `buf` is not exactly one valid datagram.
pub fn decode(buf: &[u8]) -> Result<(WireHeader, Frame), WireError> {
    if buf.len() != WIRE_LEN {
        return Err(WireError::BadSize(buf.len()));
    }
    if buf[0..2] != WIRE_MAGIC {
        return Err(WireError::BadMagic);
    }
    if buf[2] != WIRE_VERSION {
        return Err(WireError::BadVersion(buf[2]));
    }
    let flags = buf[3];
    if flags & !(FLAG_EXTENDED | FLAG_FD | FLAG_BRS) != 0
        || (flags & FLAG_BRS != 0 && flags & FLAG_FD == 0)
    {
        return Err(WireError::BadFlags(flags));
    }
    let word = |at: usize| u32::from_le_bytes([buf[at], buf[at + 1], buf[at + 2], buf[at + 3]]);
    let len = usize::from(buf[24]);
    if len > MAX_FD_LEN {
        return Err(WireError::Frame(FrameError::BadLength));
    }
    let frame = Frame::new(
        word(4),
        flags & FLAG_EXTENDED != 0,
        flags & FLAG_FD != 0,
        flags & FLAG_BRS != 0,
        &buf[HEADER_LEN..HEADER_LEN + len],
    )
    .map_err(WireError::Frame)?;
    let header = WireHeader {
        sender: word(8),
        seq: word(12),
        sent_at_ns: u64::from(word(16)) | (u64::from(word(20)) << 32),
    };
    Ok((header, frame))
}

/// How to join a bus.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct JoinOptions {
    /// This node's receive-queue length in frames, kept by each sender for it (see the
    /// module docs); `0` leaves only the kernel's short queue. At most [`MAX_QUEUE_LEN`].
    pub queue_len: usize,
    /// Base directory for bus directories instead of the default (see [`bus_dir`]); tests
    /// use it to keep their buses apart.
    pub base_dir: Option<PathBuf>,
}

impl Default for JoinOptions {
    fn default() -> Self {
        Self {
            queue_len: DEFAULT_QUEUE_LEN,
            base_dir: None,
        }
    }
}

/// Where the bus `name` lives, so that separate processes find each other:
/// * `base/NAME` when a base directory is given;
/// * else `$VFBUS_DIR/NAME` when `VFBUS_DIR` is set;
/// * else `$XDG_RUNTIME_DIR/vfbus-NAME` (per-user, tmpfs, cleaned at logout);
/// * else `/tmp/vfbus-UID-NAME`.
///
/// # Errors
/// `InvalidInput` for a bad bus name: 1–64 characters of `A-Z a-z 0-9 _ - .`, not starting
/// with `.`; an I/O error when the user id cannot be read.
pub fn bus_dir(name: &str, base: Option<&Path>) -> io::Result<PathBuf> {
    let valid = !name.is_empty()
        && name.len() <= 64
        && !name.starts_with('.')
        && name
            .bytes()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, b'_' | b'-' | b'.'));
    if !valid {
        return Err(io::Error::new(
            ErrorKind::InvalidInput,
            format!(
                "bad userspace bus name {name:?}: use 1-64 characters of A-Z a-z 0-9 _ - . \
                 not starting with '.'"
            ),
        ));
    }
    if let Some(base) = base {
        return Ok(base.join(name));
    }
    if let Some(d) = std::env::var_os("VFBUS_DIR").filter(|d| !d.is_empty()) {
        return Ok(PathBuf::from(d).join(name));
    }
    if let Some(d) = std::env::var_os("XDG_RUNTIME_DIR").filter(|d| !d.is_empty()) {
        let d = PathBuf::from(d);
        if d.is_dir() {
            return Ok(d.join(format!("vfbus-{name}")));
        }
    }
    Ok(PathBuf::from(format!("/tmp/vfbus-{}-{name}", my_uid()?)))
}

fn my_uid() -> io::Result<u32> {
    // The owner of /proc/self is the process's real user: no `unsafe` getuid needed.
    Ok(fs::metadata("/proc/self")
        .map_err(|e| ctx(e, "reading the user id from /proc/self"))?
        .uid())
}

fn ctx(e: io::Error, what: impl fmt::Display) -> io::Error {
    io::Error::new(e.kind(), format!("{what}: {e}"))
}

/// Creates the bus directory (mode 0700) or checks that an existing one is a real directory
/// of ours: a bus directory in a shared `/tmp` must not be someone else's trap.
fn prepare_dir(dir: &Path) -> io::Result<()> {
    fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(dir)
        .map_err(|e| ctx(e, format_args!("creating bus directory {}", dir.display())))?;
    let meta = fs::symlink_metadata(dir)
        .map_err(|e| ctx(e, format_args!("bus directory {}", dir.display())))?;
    if !meta.is_dir() {
        return Err(io::Error::new(
            ErrorKind::InvalidInput,
            format!("bus directory {} is not a directory", dir.display()),
        ));
    }
    let uid = my_uid()?;
    if meta.uid() != uid {
        return Err(io::Error::new(
            ErrorKind::PermissionDenied,
            format!(
                "bus directory {} belongs to uid {}, not to this user (uid {uid})",
                dir.display(),
                meta.uid()
            ),
        ));
    }
    Ok(())
}

fn socket_file_name(id: u32, queue_len: usize) -> String {
    format!("{id:08x}.q{queue_len}.sock")
}

/// `(node id, queue length)` from a socket file name; `None` for anything else.
fn parse_socket_file_name(name: &str) -> Option<(u32, usize)> {
    let stem = name.strip_suffix(".sock")?;
    let (id, q) = stem.split_once(".q")?;
    if id.len() != 8 || q.is_empty() || !q.bytes().all(|c| c.is_ascii_digit()) {
        return None;
    }
    let id = u32::from_str_radix(id, 16).ok()?;
    let q: usize = q.parse().ok()?;
    (q <= MAX_QUEUE_LEN).then_some((id, q))
}

/// A fresh random node id: std's `RandomState` is seeded from the OS per process, mixed
/// with the pid, a per-process counter and the time.
fn random_id() -> u32 {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let mut h = std::hash::RandomState::new().build_hasher();
    h.write_u32(std::process::id());
    h.write_u64(COUNTER.fetch_add(1, Ordering::Relaxed));
    h.write_u128(
        SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos()),
    );
    let v = h.finish();
    (v ^ (v >> 32)) as u32
}

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// The errors that mean "the peer's socket is gone" (closed by exit or crash).
fn peer_gone(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        ErrorKind::ConnectionRefused
            | ErrorKind::NotConnected
            | ErrorKind::ConnectionReset
            | ErrorKind::BrokenPipe
            | ErrorKind::NotFound
    )
}

/// A received frame with the wire metadata.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Received {
    /// The frame.
    pub frame: Frame,
    /// Node id of the sender.
    pub sender: u32,
    /// Sender's sequence number.
    pub seq: u32,
    /// When the sender sent it (its `CLOCK_REALTIME`; same machine, same clock).
    pub sent_at: SystemTime,
}

/// What one peer link has done, as seen by this node as a sender.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PeerInfo {
    /// The peer's node id.
    pub node_id: u32,
    /// The queue length the peer advertised.
    pub queue_len: usize,
    /// Frames waiting in this node for the peer's kernel queue to make room.
    pub queued: usize,
    /// Frames handed to the peer's socket.
    pub delivered: u64,
    /// Frames dropped for this peer because its queue was full.
    pub dropped: u64,
}

/// Counters of one node. Sender-side totals include peers that have since left.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct UserspaceStats {
    /// Frames passed to `send`.
    pub sent: u64,
    /// Copies handed to peers' sockets (one per receiving peer per frame).
    pub delivered: u64,
    /// Copies waiting now in sender-side queues.
    pub queued: usize,
    /// Copies dropped because the receiver's queue was full (or its socket failed).
    pub dropped: u64,
    /// Queued copies thrown away because their receiver left or died.
    pub discarded: u64,
    /// Frames received.
    pub received: u64,
    /// Frames this node missed, from gaps in each sender's sequence numbers.
    pub rx_lost: u64,
    /// Datagrams that were not valid frames.
    pub rx_malformed: u64,
    /// Peers known now.
    pub peers: usize,
    /// Peers seen joining (including those present at our join).
    pub peers_joined: u64,
    /// Peers seen leaving (cleanly or by crashing).
    pub peers_left: u64,
    /// Stale socket files of crashed nodes this node removed.
    pub stale_removed: u64,
}

struct Peer {
    id: u32,
    path: PathBuf,
    sock: UnixDatagram,
    queue_len: usize,
    pending: VecDeque<[u8; WIRE_LEN]>,
    delivered: u64,
    dropped: u64,
    gone: bool,
}

impl Peer {
    /// Hands queued frames to the kernel until it refuses.
    fn flush(&mut self) {
        while let Some(front) = self.pending.front() {
            match self.sock.send(front) {
                Ok(_) => {
                    self.pending.pop_front();
                    self.delivered += 1;
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) if peer_gone(&e) => {
                    self.gone = true;
                    break;
                }
                Err(_) => {
                    self.pending.pop_front();
                    self.dropped += 1;
                }
            }
        }
    }

    fn send(&mut self, datagram: &[u8; WIRE_LEN]) {
        self.flush();
        if self.gone {
            return;
        }
        if self.pending.is_empty() {
            loop {
                match self.sock.send(datagram) {
                    Ok(_) => {
                        self.delivered += 1;
                        return;
                    }
                    Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                    Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                    Err(e) if peer_gone(&e) => {
                        self.gone = true;
                        return;
                    }
                    Err(_) => {
                        self.dropped += 1;
                        return;
                    }
                }
            }
        }
        if self.pending.len() < self.queue_len {
            self.pending.push_back(*datagram);
        } else {
            self.dropped += 1;
        }
    }
}

/// One node on a userspace virtual CAN bus. See the [module docs](self).
pub struct UserspaceBus {
    name: String,
    dir: PathBuf,
    path: PathBuf,
    file_name: String,
    inode: u64,
    id: u32,
    queue_len: usize,
    sock: UnixDatagram,
    blocking: bool,
    peers: Vec<Peer>,
    dir_mtime: Option<SystemTime>,
    scanned_at: SystemTime,
    seq: u32,
    expected: HashMap<u32, u32>,
    stats: UserspaceStats,
}

impl fmt::Debug for UserspaceBus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("UserspaceBus")
            .field("name", &self.name)
            .field("node_id", &format_args!("{:08x}", self.id))
            .field("path", &self.path)
            .field("peers", &self.peers.len())
            .finish_non_exhaustive()
    }
}

impl UserspaceBus {
    /// Joins (creating if needed) the bus `name` with default options.
    ///
    /// # Errors
    /// A bad name, or an I/O error creating the directory or binding the socket; the
    /// message says which path.
    pub fn join(name: &str) -> io::Result<Self> {
        Self::join_with(name, &JoinOptions::default())
    }

    /// Joins the bus `name` with `opts`.
    ///
    /// # Errors
    /// As [`UserspaceBus::join`]; `InvalidInput` for a queue length above
    /// [`MAX_QUEUE_LEN`] or a socket path longer than `sun_path` allows.
    pub fn join_with(name: &str, opts: &JoinOptions) -> io::Result<Self> {
        if opts.queue_len > MAX_QUEUE_LEN {
            return Err(io::Error::new(
                ErrorKind::InvalidInput,
                format!("queue_len {} above {MAX_QUEUE_LEN}", opts.queue_len),
            ));
        }
        let dir = bus_dir(name, opts.base_dir.as_deref())?;
        prepare_dir(&dir)?;
        for _ in 0..16 {
            let id = random_id();
            let file_name = socket_file_name(id, opts.queue_len);
            let path = dir.join(&file_name);
            if path.as_os_str().len() > MAX_SOCKET_PATH {
                return Err(io::Error::new(
                    ErrorKind::InvalidInput,
                    format!(
                        "userspace bus socket path {} is longer than {MAX_SOCKET_PATH} bytes: \
                         use a shorter base directory or bus name",
                        path.display()
                    ),
                ));
            }
            let sock = match UnixDatagram::bind(&path) {
                Ok(s) => s,
                Err(e) if e.kind() == ErrorKind::AddrInUse => continue,
                Err(e) => return Err(ctx(e, format_args!("binding {}", path.display()))),
            };
            sock.set_nonblocking(true)?;
            let inode = fs::symlink_metadata(&path)?.ino();
            let mut bus = Self {
                name: name.to_owned(),
                dir: dir.clone(),
                path,
                file_name,
                inode,
                id,
                queue_len: opts.queue_len,
                sock,
                blocking: false,
                peers: Vec::new(),
                dir_mtime: None,
                scanned_at: UNIX_EPOCH,
                seq: 0,
                expected: HashMap::new(),
                stats: UserspaceStats::default(),
            };
            // Another live node with the same id (different queue length) would make the
            // receivers' gap accounting mix two senders: take another id.
            if bus.id_taken()? {
                continue;
            }
            bus.refresh_peers(true)?;
            return Ok(bus);
        }
        Err(io::Error::new(
            ErrorKind::AddrInUse,
            "could not find a free node id on the userspace bus",
        ))
    }

    fn id_taken(&self) -> io::Result<bool> {
        for entry in fs::read_dir(&self.dir)? {
            let entry = entry?;
            let name = entry.file_name();
            let Some(name) = name.to_str() else { continue };
            if name != self.file_name
                && parse_socket_file_name(name).is_some_and(|(id, _)| id == self.id)
            {
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// This node's random 32-bit id (also the sender id in its datagrams).
    pub fn node_id(&self) -> u32 {
        self.id
    }

    /// The bus name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The bus directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// This node's socket file.
    pub fn socket_path(&self) -> &Path {
        &self.path
    }

    /// The receive-queue length this node advertised.
    pub fn queue_len(&self) -> usize {
        self.queue_len
    }

    /// Counters (see [`UserspaceStats`]).
    pub fn stats(&self) -> UserspaceStats {
        let mut s = self.stats;
        for p in &self.peers {
            s.delivered += p.delivered;
            s.dropped += p.dropped;
            s.queued += p.pending.len();
        }
        s.peers = self.peers.len();
        s
    }

    /// One entry per known peer.
    pub fn peers(&self) -> Vec<PeerInfo> {
        self.peers
            .iter()
            .map(|p| PeerInfo {
                node_id: p.id,
                queue_len: p.queue_len,
                queued: p.pending.len(),
                delivered: p.delivered,
                dropped: p.dropped,
            })
            .collect()
    }

    /// Re-reads the directory and returns the number of other nodes on the bus.
    ///
    /// # Errors
    /// The bus directory cannot be read.
    pub fn peer_count(&mut self) -> io::Result<usize> {
        self.refresh_peers(true)?;
        Ok(self.peers.len())
    }

    /// Waits (re-scanning every millisecond) until at least `n` other nodes are on the bus;
    /// `Ok(false)` on timeout. For start-up: frames sent before a node joined never reach it.
    ///
    /// # Errors
    /// The bus directory cannot be read.
    pub fn wait_for_peers(&mut self, n: usize, timeout: Duration) -> io::Result<bool> {
        let deadline = Instant::now() + timeout;
        loop {
            if self.peer_count()? >= n {
                return Ok(true);
            }
            if Instant::now() >= deadline {
                return Ok(false);
            }
            self.flush();
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Hands frames waiting in sender-side queues to their receivers' sockets as far as
    /// those have room; returns how many still wait. `send` and `recv*` do this too.
    pub fn flush(&mut self) -> usize {
        for p in &mut self.peers {
            if !p.pending.is_empty() {
                p.flush();
            }
        }
        self.reap_gone();
        self.peers.iter().map(|p| p.pending.len()).sum()
    }

    fn has_pending(&self) -> bool {
        self.peers.iter().any(|p| !p.pending.is_empty())
    }

    /// Forgets peers whose socket is gone and removes their (stale) files.
    fn reap_gone(&mut self) {
        if !self.peers.iter().any(|p| p.gone) {
            return;
        }
        let mut i = 0;
        while i < self.peers.len() {
            if self.peers[i].gone {
                let p = self.peers.swap_remove(i);
                self.forget(&p);
                if fs::remove_file(&p.path).is_ok() {
                    self.stats.stale_removed += 1;
                }
            } else {
                i += 1;
            }
        }
    }

    fn forget(&mut self, p: &Peer) {
        self.stats.delivered += p.delivered;
        self.stats.dropped += p.dropped;
        self.stats.discarded += p.pending.len() as u64;
        self.stats.peers_left += 1;
        self.expected.remove(&p.id);
    }

    /// Brings the peer list up to date with the directory when its mtime changed (or is
    /// too recent to trust), or always with `force`.
    fn refresh_peers(&mut self, force: bool) -> io::Result<()> {
        let mtime = fs::metadata(&self.dir)
            .and_then(|m| m.modified())
            .map_err(|e| {
                ctx(
                    e,
                    format_args!("userspace bus directory {}", self.dir.display()),
                )
            })?;
        if !force
            && self.dir_mtime == Some(mtime)
            && self
                .scanned_at
                .duration_since(mtime)
                .is_ok_and(|d| d > RACY_MTIME)
        {
            return Ok(());
        }
        let started = SystemTime::now();
        let mut listed: Vec<(u32, usize, PathBuf)> = Vec::new();
        let entries = fs::read_dir(&self.dir)
            .map_err(|e| ctx(e, format_args!("listing {}", self.dir.display())))?;
        for entry in entries {
            let entry = entry?;
            let name = entry.file_name();
            let Some(name) = name.to_str() else { continue };
            if name == self.file_name {
                continue;
            }
            if let Some((id, q)) = parse_socket_file_name(name) {
                listed.push((id, q, entry.path()));
            }
        }
        // Peers whose file is gone left cleanly (they unlink on drop).
        let mut i = 0;
        while i < self.peers.len() {
            if listed.iter().any(|(_, _, p)| *p == self.peers[i].path) {
                i += 1;
            } else {
                let p = self.peers.swap_remove(i);
                self.forget(&p);
            }
        }
        for (id, queue_len, path) in listed {
            if self.peers.iter().any(|p| p.path == path) {
                continue;
            }
            let sock = UnixDatagram::unbound()?;
            match sock.connect(&path) {
                Ok(()) => {
                    sock.set_nonblocking(true)?;
                    self.peers.push(Peer {
                        id,
                        path,
                        sock,
                        queue_len,
                        pending: VecDeque::new(),
                        delivered: 0,
                        dropped: 0,
                        gone: false,
                    });
                    self.stats.peers_joined += 1;
                }
                Err(e) if e.kind() == ErrorKind::ConnectionRefused => {
                    // Nobody is bound there any more: a node that crashed.
                    if fs::remove_file(&path).is_ok() {
                        self.stats.stale_removed += 1;
                    }
                }
                // Left between listing and connecting, or not ours to use: skip it.
                Err(_) => {}
            }
        }
        self.dir_mtime = Some(mtime);
        self.scanned_at = started;
        Ok(())
    }

    fn set_nonblocking_mode(&mut self) -> io::Result<()> {
        if self.blocking {
            self.sock.set_nonblocking(true)?;
            self.blocking = false;
        }
        Ok(())
    }

    fn set_blocking_wait(&mut self, wait: Duration) -> io::Result<()> {
        if !self.blocking {
            self.sock.set_nonblocking(false)?;
            self.blocking = true;
        }
        self.sock
            .set_read_timeout(Some(wait.max(Duration::from_micros(1))))
    }

    /// One datagram from the socket in its current mode; `None` when none (or timeout).
    fn recv_one(&mut self) -> io::Result<Option<Received>> {
        let mut buf = [0u8; WIRE_LEN + 1];
        loop {
            match self.sock.recv(&mut buf) {
                Ok(n) => match decode(&buf[..n]) {
                    Ok((h, frame)) => {
                        self.account(&h);
                        return Ok(Some(Received {
                            frame,
                            sender: h.sender,
                            seq: h.seq,
                            sent_at: UNIX_EPOCH + Duration::from_nanos(h.sent_at_ns),
                        }));
                    }
                    Err(_) => {
                        self.stats.rx_malformed += 1;
                        if self.blocking {
                            return Ok(None);
                        }
                    }
                },
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                    return Ok(None);
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(ctx(e, format_args!("receiving on {}", self.path.display()))),
            }
        }
    }

    fn account(&mut self, h: &WireHeader) {
        self.stats.received += 1;
        if let Some(expected) = self.expected.insert(h.sender, h.seq.wrapping_add(1)) {
            let gap = h.seq.wrapping_sub(expected);
            if gap != 0 && gap < (1 << 31) {
                self.stats.rx_lost += u64::from(gap);
            }
        }
    }

    /// Like [`CanBus::recv`], with the sender, its sequence number and the send time.
    ///
    /// # Errors
    /// The socket failed (not "no frame": that is `Ok(None)`).
    pub fn recv_meta(&mut self) -> io::Result<Option<Received>> {
        self.flush();
        self.set_nonblocking_mode()?;
        self.recv_one()
    }

    /// Waits up to `timeout` for a frame: the blocking helper for lockstep use (send a
    /// request, wait for the answer). Keeps flushing this node's queued outgoing frames
    /// while it waits. `Ok(None)` on timeout.
    ///
    /// # Errors
    /// The socket failed.
    pub fn recv_timeout(&mut self, timeout: Duration) -> io::Result<Option<Frame>> {
        Ok(self.recv_timeout_meta(timeout)?.map(|r| r.frame))
    }

    /// [`UserspaceBus::recv_timeout`] with the wire metadata.
    ///
    /// # Errors
    /// The socket failed.
    pub fn recv_timeout_meta(&mut self, timeout: Duration) -> io::Result<Option<Received>> {
        let deadline = Instant::now() + timeout;
        loop {
            self.flush();
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                self.set_nonblocking_mode()?;
                return self.recv_one();
            }
            let wait = if self.has_pending() {
                left.min(PENDING_RETRY)
            } else {
                left
            };
            self.set_blocking_wait(wait)?;
            if let Some(r) = self.recv_one()? {
                return Ok(Some(r));
            }
        }
    }
}

impl CanBus for UserspaceBus {
    type Error = io::Error;

    /// Broadcasts `frame` to every other node; never blocks. A receiver whose queue is full
    /// loses this frame (counted); that is not an error, as on a real bus.
    ///
    /// # Errors
    /// Only when the bus directory can no longer be read.
    fn send(&mut self, frame: &Frame) -> io::Result<()> {
        self.refresh_peers(false)?;
        let header = WireHeader {
            sender: self.id,
            seq: self.seq,
            sent_at_ns: now_ns(),
        };
        self.seq = self.seq.wrapping_add(1);
        self.stats.sent += 1;
        let datagram = encode(frame, &header);
        for p in &mut self.peers {
            p.send(&datagram);
        }
        self.reap_gone();
        Ok(())
    }

    fn recv(&mut self) -> io::Result<Option<Frame>> {
        Ok(self.recv_meta()?.map(|r| r.frame))
    }

    /// [`BusHealth::Down`] when this node's socket file is gone or is no longer ours (the
    /// bus directory was removed, or someone unlinked or replaced the file): other nodes
    /// find receivers by listing the directory, so nothing can reach this node any more, and
    /// it must not go on as if it were on the bus. Otherwise [`BusHealth::Active`] — this
    /// bus has no error counters, and a full receiver queue is a counted drop, not a fault.
    /// One `lstat`, cheap enough for once per control period.
    fn health(&mut self) -> BusHealth {
        match fs::symlink_metadata(&self.path) {
            Ok(m) if m.ino() == self.inode => BusHealth::Active,
            _ => BusHealth::Down,
        }
    }
}

impl Drop for UserspaceBus {
    fn drop(&mut self) {
        // Unlink only our own socket file (same inode), never a file someone put there since.
        if fs::symlink_metadata(&self.path).is_ok_and(|m| m.ino() == self.inode) {
            let _ = fs::remove_file(&self.path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_base(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!(
            "vfbus-unit-{tag}-{}-{:08x}",
            std::process::id(),
            random_id()
        ));
        fs::create_dir_all(&d).unwrap();
        d
    }

    fn opts(base: &Path, queue_len: usize) -> JoinOptions {
        JoinOptions {
            queue_len,
            base_dir: Some(base.to_path_buf()),
        }
    }

    #[test]
    fn wire_round_trip_and_rejects() {
        let frames = [
            Frame::classic(0x123, &[0xDE, 0xAD]).unwrap(),
            Frame::new(0x1ABC_DEF0, true, true, false, &[7; 48]).unwrap(),
            Frame::fd(0x7FF, &[0xA5; 64]).unwrap(),
            Frame::classic(0, &[]).unwrap(),
        ];
        for f in frames {
            let h = WireHeader {
                sender: 0xCAFE_F00D,
                seq: 42,
                sent_at_ns: 1_700_000_000_123_456_789,
            };
            let b = encode(&f, &h);
            assert_eq!(decode(&b), Ok((h, f)));
        }
        let good = encode(
            &frames[0],
            &WireHeader {
                sender: 1,
                seq: 2,
                sent_at_ns: 3,
            },
        );
        assert_eq!(decode(&good[..91]), Err(WireError::BadSize(91)));
        let mut b = good;
        b[0] = b'X';
        assert_eq!(decode(&b), Err(WireError::BadMagic));
        b = good;
        b[2] = 2;
        assert_eq!(decode(&b), Err(WireError::BadVersion(2)));
        b = good;
        b[3] = FLAG_BRS;
        assert_eq!(decode(&b), Err(WireError::BadFlags(FLAG_BRS)));
        b = good;
        b[24] = 9; // 9 bytes is no classic length
        assert_eq!(decode(&b), Err(WireError::Frame(FrameError::BadLength)));
    }

    #[test]
    fn names_and_file_names() {
        assert!(bus_dir("", None).is_err());
        assert!(bus_dir("../x", None).is_err());
        assert!(bus_dir(".hidden", None).is_err());
        assert_eq!(
            bus_dir("sim-1", Some(Path::new("/b"))).unwrap(),
            PathBuf::from("/b/sim-1")
        );
        assert_eq!(socket_file_name(0xAB, 64), "000000ab.q64.sock");
        assert_eq!(
            parse_socket_file_name("000000ab.q64.sock"),
            Some((0xAB, 64))
        );
        assert_eq!(parse_socket_file_name("000000ab.q64.sockx"), None);
        assert_eq!(parse_socket_file_name("0000ab.q64.sock"), None);
        assert_eq!(parse_socket_file_name("000000ab.q99999999.sock"), None);
    }

    #[test]
    fn broadcast_not_to_self_fd_and_classic() {
        let base = temp_base("bcast");
        let mut a = UserspaceBus::join_with("b", &opts(&base, 64)).unwrap();
        let mut b = UserspaceBus::join_with("b", &opts(&base, 64)).unwrap();
        let mut c = UserspaceBus::join_with("b", &opts(&base, 64)).unwrap();
        let fd = Frame::new(0x1234_5678, true, true, true, &[9; 12]).unwrap();
        let classic = Frame::classic(0x42, &[1, 2, 3]).unwrap();
        a.send(&fd).unwrap();
        b.send(&classic).unwrap();
        assert_eq!(a.recv().unwrap(), Some(classic));
        assert_eq!(a.recv().unwrap(), None);
        assert_eq!(b.recv().unwrap(), Some(fd));
        assert_eq!(b.recv().unwrap(), None);
        let r1 = c.recv_meta().unwrap().unwrap();
        let r2 = c.recv_meta().unwrap().unwrap();
        let mut got = [(r1.sender, r1.frame), (r2.sender, r2.frame)];
        got.sort_by_key(|g| g.0 != a.node_id());
        assert_eq!(got, [(a.node_id(), fd), (b.node_id(), classic)]);
        assert_eq!(a.stats().delivered, 2);
        fs::remove_dir_all(base).unwrap();
    }

    #[test]
    fn join_and_leave_are_noticed() {
        let base = temp_base("join");
        let mut a = UserspaceBus::join_with("j", &opts(&base, 8)).unwrap();
        assert_eq!(a.peer_count().unwrap(), 0);
        let f = Frame::fd(1, &[1]).unwrap();
        a.send(&f).unwrap(); // nobody there: fine, like vcan with no listener
        let mut b = UserspaceBus::join_with("j", &opts(&base, 8)).unwrap();
        // The very next send reaches the newcomer (mtime check, no polling delay).
        a.send(&f).unwrap();
        assert_eq!(b.recv().unwrap(), Some(f));
        assert_eq!(b.recv().unwrap(), None);
        let b_path = b.socket_path().to_path_buf();
        drop(b);
        assert!(!b_path.exists());
        a.send(&f).unwrap();
        let s = a.stats();
        assert_eq!((s.peers, s.peers_joined, s.peers_left), (0, 1, 1));
        fs::remove_dir_all(base).unwrap();
    }

    #[test]
    fn health_is_down_once_the_socket_file_is_gone() {
        let base = temp_base("health");
        let mut a = UserspaceBus::join_with("h", &opts(&base, 8)).unwrap();
        let mut b = UserspaceBus::join_with("h", &opts(&base, 8)).unwrap();
        assert_eq!(a.health(), BusHealth::Active);
        // Replaced by a stranger's socket, then unlinked: `b` can no longer reach `a`.
        let stranger = base.join("stranger.sock");
        drop(UnixDatagram::bind(&stranger).unwrap());
        fs::rename(&stranger, a.socket_path()).unwrap();
        assert_eq!(a.health(), BusHealth::Down);
        fs::remove_file(a.socket_path()).unwrap();
        assert_eq!(a.health(), BusHealth::Down);
        // The whole bus directory removed.
        assert_eq!(b.health(), BusHealth::Active);
        fs::remove_dir_all(&base).unwrap();
        assert_eq!(b.health(), BusHealth::Down);
    }

    #[test]
    fn stale_socket_file_is_removed() {
        let base = temp_base("stale");
        let dir = bus_dir("s", Some(&base)).unwrap();
        fs::create_dir_all(&dir).unwrap();
        // A socket whose owner has gone: bind, then close without unlinking.
        let stale = dir.join(socket_file_name(0x0BAD_0BAD, 4));
        drop(UnixDatagram::bind(&stale).unwrap());
        assert!(stale.exists());
        let mut a = UserspaceBus::join_with("s", &opts(&base, 8)).unwrap();
        assert!(!stale.exists());
        assert_eq!(a.stats().stale_removed, 1);
        assert_eq!(a.peer_count().unwrap(), 0);
        fs::remove_dir_all(base).unwrap();
    }

    #[test]
    fn peer_dying_after_join_is_reaped_on_send() {
        let base = temp_base("reap");
        let mut a = UserspaceBus::join_with("r", &opts(&base, 8)).unwrap();
        let b = UserspaceBus::join_with("r", &opts(&base, 8)).unwrap();
        assert_eq!(a.peer_count().unwrap(), 1);
        // Simulate a crash: the socket closes, the file stays (no Drop of the bus).
        let path = b.socket_path().to_path_buf();
        crash(b);
        assert!(path.exists());
        a.send(&Frame::classic(1, &[]).unwrap()).unwrap();
        assert!(!path.exists());
        let s = a.stats();
        assert_eq!((s.peers, s.peers_left, s.stale_removed), (0, 1, 1));
        fs::remove_dir_all(base).unwrap();
    }

    /// Closes a node's socket without running its `Drop`, so its file stays behind as
    /// after a crash.
    fn crash(b: UserspaceBus) {
        let mut b = std::mem::ManuallyDrop::new(b);
        let (dummy, _) = UnixDatagram::pair().unwrap();
        drop(std::mem::replace(&mut b.sock, dummy));
    }

    #[test]
    fn full_queue_drops_for_that_receiver_and_sender_never_blocks() {
        let base = temp_base("full");
        let mut a = UserspaceBus::join_with("f", &opts(&base, 0)).unwrap();
        let mut slow = UserspaceBus::join_with("f", &opts(&base, 16)).unwrap();
        let mut big = UserspaceBus::join_with("f", &opts(&base, 4096)).unwrap();
        let n = 2000u32;
        let t0 = Instant::now();
        for i in 0..n {
            a.send(&Frame::fd(i % 0x800, &i.to_le_bytes()).unwrap())
                .unwrap();
        }
        assert!(t0.elapsed() < Duration::from_secs(5), "sender blocked");
        let per = a.peers();
        let slow_info = per.iter().find(|p| p.node_id == slow.node_id()).unwrap();
        let big_info = per.iter().find(|p| p.node_id == big.node_id()).unwrap();
        assert!(slow_info.dropped > 0);
        assert_eq!(big_info.dropped, 0);
        // The big receiver gets everything, in order, as the sender flushes.
        let mut next = 0u32;
        while next < n {
            a.flush();
            while let Some(f) = big.recv().unwrap() {
                assert_eq!(f.data(), next.to_le_bytes());
                next += 1;
            }
        }
        // The slow one got the first frames; what it missed shows as a gap once more arrive.
        let mut slow_got = 0u64;
        loop {
            let left = a.flush();
            while slow.recv().unwrap().is_some() {
                slow_got += 1;
            }
            if left == 0 {
                break;
            }
        }
        // At least its advertised 16 plus the kernel's queue; all the rest dropped and counted.
        assert!(slow_got >= 16, "{slow_got}");
        assert_eq!(slow_got + slow_info.dropped, u64::from(n));
        a.send(&Frame::classic(1, &[]).unwrap()).unwrap();
        assert!(slow.recv().unwrap().is_some());
        assert_eq!(slow.stats().rx_lost, slow_info.dropped);
        assert_eq!(big.stats().rx_lost, 0);
        fs::remove_dir_all(base).unwrap();
    }

    #[test]
    fn recv_timeout_waits_and_flushes() {
        let base = temp_base("timeout");
        let mut a = UserspaceBus::join_with("t", &opts(&base, 256)).unwrap();
        let mut b = UserspaceBus::join_with("t", &opts(&base, 256)).unwrap();
        let t0 = Instant::now();
        assert_eq!(b.recv_timeout(Duration::from_millis(30)).unwrap(), None);
        assert!(t0.elapsed() >= Duration::from_millis(30));
        // More than the kernel queue holds: the rest waits in `a` and is flushed while `a`
        // itself waits in recv_timeout (lockstep), so `b` sees all of it.
        for i in 0..100u8 {
            a.send(&Frame::classic(0x10, &[i]).unwrap()).unwrap();
        }
        assert!(a.stats().queued > 0);
        let waiter = std::thread::spawn(move || {
            let r = a.recv_timeout(Duration::from_secs(10)).unwrap();
            (a, r)
        });
        for i in 0..100u8 {
            let f = b.recv_timeout(Duration::from_secs(10)).unwrap().unwrap();
            assert_eq!(f.data(), [i]);
        }
        b.send(&Frame::classic(0x11, &[]).unwrap()).unwrap();
        let (a, r) = waiter.join().unwrap();
        assert_eq!(r.map(|f| f.id()), Some(0x11));
        assert_eq!(a.stats().queued, 0);
        fs::remove_dir_all(base).unwrap();
    }
}
