//! Traffic logs in the format of `candump -L` (and `candump -l` files), so a log of the
//! userspace bus can be read, replayed (`canplayer`), or diffed with a log taken by
//! `candump` on a real or `vcan` interface, and the other way round.
//!
//! One frame per line:
//!
//! ```text
//! (1700000000.123456) vcan0 123#DEADBEEF          classic, standard id
//! (1700000000.123457) vcan0 12345678#01           classic, extended id (8 hex digits)
//! (1700000000.123458) vcan0 123##1DEADBEEF        FD: "##", flags nibble, data
//! ```
//!
//! The FD flags nibble is the kernel's `canfd_frame.flags`: bit 0 `CANFD_BRS`, bit 1
//! `CANFD_ESI` (bit 2, `CANFD_FDF`, which newer kernels set, is accepted and implied).
//! [`Frame`] has no ESI, so [`LogEntry::esi`] carries it through a round trip. Data may
//! contain `.` separators (as `cansend` accepts). Remote, error and classic-DLC>8
//! (`_x` suffix) frames are valid candump but have no [`Frame`]: the parser reports them
//! as typed errors rather than guessing.

use std::fmt;
use std::io::{self, BufRead, Write};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use shared::bus::{BusHealth, CanBus};
use shared::frame::{FD_LENGTHS, Frame, FrameError, MAX_CLASSIC_LEN, MAX_EXTENDED_ID};

const CAN_ERR_FLAG: u32 = 0x2000_0000;
const CANFD_BRS: u8 = 0x01;
const CANFD_ESI: u8 = 0x02;

/// One logged frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogEntry {
    /// Time since the Unix epoch (written with microsecond resolution, as candump does).
    pub timestamp: Duration,
    /// Interface name (`vcan0`, or the userspace bus name).
    pub interface: String,
    /// The frame.
    pub frame: Frame,
    /// FD error state indicator (`CANFD_ESI`), which [`Frame`] does not model.
    pub esi: bool,
}

impl LogEntry {
    /// An entry without ESI.
    pub fn new(timestamp: Duration, interface: impl Into<String>, frame: Frame) -> Self {
        Self {
            timestamp,
            interface: interface.into(),
            frame,
            esi: false,
        }
    }
}

impl fmt::Display for LogEntry {
    /// `(SECONDS.MICROS) IFACE FRAME`, without a line break.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "({}.{:06}) {} {}",
            self.timestamp.as_secs(),
            self.timestamp.subsec_micros(),
            self.interface,
            CandumpFrame {
                frame: &self.frame,
                esi: self.esi
            }
        )
    }
}

/// Displays a frame in candump's compact form (`123#DEADBEEF`, `123##1DEADBEEF`).
#[derive(Debug, Clone, Copy)]
pub struct CandumpFrame<'a> {
    /// The frame.
    pub frame: &'a Frame,
    /// ESI flag for FD frames.
    pub esi: bool,
}

impl fmt::Display for CandumpFrame<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let fr = self.frame;
        if fr.is_extended() {
            write!(f, "{:08X}#", fr.id())?;
        } else {
            write!(f, "{:03X}#", fr.id())?;
        }
        if fr.is_fd() {
            let flags = if fr.brs() { CANFD_BRS } else { 0 } | if self.esi { CANFD_ESI } else { 0 };
            write!(f, "#{flags:X}")?;
        }
        for b in fr.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

/// What is wrong with a log line.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum ParseErrorKind {
    /// The line does not start with `(SECONDS.FRACTION)`.
    BadTimestamp,
    /// No interface name after the timestamp.
    MissingInterface,
    /// No frame after the interface name.
    MissingFrame,
    /// The frame has no `#` between identifier and data.
    MissingSeparator,
    /// The identifier is not 3 (standard) or 8 (extended) hex digits, or out of range.
    BadId,
    /// `##` not followed by a hex flags nibble.
    BadFdFlags,
    /// Data is not an even number of hex digits (optionally `.`-separated).
    BadData,
    /// More data bytes than the frame kind allows.
    TooLong,
    /// A remote (RTR) frame: valid candump, but not a [`Frame`].
    RemoteFrame,
    /// An error frame (`CAN_ERR_FLAG` in the identifier).
    ErrorFrame,
    /// A classic frame with a DLC above 8 (`_x` suffix).
    Len8Dlc,
    /// The frame itself is invalid (e.g. an FD length such as 9 bytes).
    Frame(FrameError),
    /// Text after the frame.
    TrailingText,
    /// Reading the input failed.
    Io(io::ErrorKind),
}

impl fmt::Display for ParseErrorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParseErrorKind::BadTimestamp => {
                f.write_str("expected a timestamp \"(SECONDS.MICROS)\"")
            }
            ParseErrorKind::MissingInterface => f.write_str("missing interface name"),
            ParseErrorKind::MissingFrame => f.write_str("missing frame"),
            ParseErrorKind::MissingSeparator => f.write_str("frame has no '#'"),
            ParseErrorKind::BadId => f.write_str("identifier must be 3 or 8 hex digits in range"),
            ParseErrorKind::BadFdFlags => f.write_str("'##' must be followed by a hex flags digit"),
            ParseErrorKind::BadData => f.write_str("data must be pairs of hex digits"),
            ParseErrorKind::TooLong => f.write_str("too many data bytes for the frame kind"),
            ParseErrorKind::RemoteFrame => f.write_str("remote frames are not supported"),
            ParseErrorKind::ErrorFrame => f.write_str("error frames are not supported"),
            ParseErrorKind::Len8Dlc => f.write_str("classic frames with DLC > 8 are not supported"),
            ParseErrorKind::Frame(e) => write!(f, "invalid frame: {e}"),
            ParseErrorKind::TrailingText => f.write_str("unexpected text after the frame"),
            ParseErrorKind::Io(k) => write!(f, "read error: {k}"),
        }
    }
}

/// A malformed log line, with its 1-based line number.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParseError {
    /// Line number, counting from 1.
    pub line: usize,
    /// What is wrong.
    pub kind: ParseErrorKind,
}

impl fmt::Display for ParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "candump log line {}: {}", self.line, self.kind)
    }
}

impl std::error::Error for ParseError {}

fn hex_digit(c: u8) -> Option<u8> {
    (c as char).to_digit(16).map(|d| d as u8)
}

fn parse_hex_u32(s: &str) -> Option<u32> {
    if s.is_empty() || !s.bytes().all(|c| c.is_ascii_hexdigit()) {
        return None;
    }
    u32::from_str_radix(s, 16).ok()
}

/// Parses candump's compact frame (`123#DEADBEEF`, `12345678##1AA`); returns the frame and
/// the FD ESI flag.
///
/// # Errors
/// [`ParseErrorKind`] saying what is wrong.
pub fn parse_frame(s: &str) -> Result<(Frame, bool), ParseErrorKind> {
    let (id_text, rest) = s.split_once('#').ok_or(ParseErrorKind::MissingSeparator)?;
    let id = parse_hex_u32(id_text).ok_or(ParseErrorKind::BadId)?;
    let extended = match id_text.len() {
        3 => false,
        8 => true,
        _ => return Err(ParseErrorKind::BadId),
    };
    if extended && id & CAN_ERR_FLAG != 0 {
        return Err(ParseErrorKind::ErrorFrame);
    }
    if id > MAX_EXTENDED_ID || (!extended && id > shared::frame::MAX_STANDARD_ID) {
        return Err(ParseErrorKind::BadId);
    }
    if rest.starts_with(['R', 'r']) {
        return Err(ParseErrorKind::RemoteFrame);
    }
    let (fd, flags, data_text) = match rest.strip_prefix('#') {
        Some(fd_rest) => {
            let flags = fd_rest
                .bytes()
                .next()
                .and_then(hex_digit)
                .ok_or(ParseErrorKind::BadFdFlags)?;
            (true, flags, &fd_rest[1..])
        }
        None => (false, 0, rest),
    };
    if !fd && data_text.contains('_') {
        return Err(ParseErrorKind::Len8Dlc);
    }
    let mut data = [0u8; 64];
    let mut len = 0;
    let mut digits = data_text.bytes().filter(|&c| c != b'.');
    while let Some(hi) = digits.next() {
        let lo = digits.next().ok_or(ParseErrorKind::BadData)?;
        let byte = hex_digit(hi)
            .zip(hex_digit(lo))
            .map(|(h, l)| (h << 4) | l)
            .ok_or(ParseErrorKind::BadData)?;
        if len == data.len() || (!fd && len == MAX_CLASSIC_LEN) {
            return Err(ParseErrorKind::TooLong);
        }
        data[len] = byte;
        len += 1;
    }
    if data_text.starts_with('.') || data_text.ends_with('.') || data_text.contains("..") {
        return Err(ParseErrorKind::BadData);
    }
    debug_assert!(!fd || len <= *FD_LENGTHS.last().unwrap_or(&64));
    let frame = Frame::new(id, extended, fd, flags & CANFD_BRS != 0, &data[..len])
        .map_err(ParseErrorKind::Frame)?;
    Ok((frame, fd && flags & CANFD_ESI != 0))
}

fn parse_timestamp(tok: &str) -> Option<Duration> {
    let inner = tok.strip_prefix('(')?.strip_suffix(')')?;
    let (secs, frac) = inner.split_once('.')?;
    let all_digits = |s: &str| !s.is_empty() && s.bytes().all(|c| c.is_ascii_digit());
    if !all_digits(secs) || !all_digits(frac) || frac.len() > 9 {
        return None;
    }
    let secs: u64 = secs.parse().ok()?;
    let nanos: u32 = frac.parse::<u32>().ok()? * 10u32.pow(9 - frac.len() as u32);
    Some(Duration::new(secs, nanos))
}

/// Parses one log line (without its line break).
///
/// # Errors
/// [`ParseErrorKind`] saying what is wrong.
pub fn parse_line(line: &str) -> Result<LogEntry, ParseErrorKind> {
    let mut toks = line.split_whitespace();
    let timestamp = toks
        .next()
        .and_then(parse_timestamp)
        .ok_or(ParseErrorKind::BadTimestamp)?;
    let interface = toks.next().ok_or(ParseErrorKind::MissingInterface)?;
    let (frame, esi) = parse_frame(toks.next().ok_or(ParseErrorKind::MissingFrame)?)?;
    // Logs written by candump with `-x` may end in a direction marker: accept, ignore.
    match (toks.next(), toks.next()) {
        (None, _) | (Some("R" | "T"), None) => {}
        _ => return Err(ParseErrorKind::TrailingText),
    }
    Ok(LogEntry {
        timestamp,
        interface: interface.to_owned(),
        frame,
        esi,
    })
}

/// Parses a whole log; blank lines are skipped.
///
/// # Errors
/// The first malformed line, with its number.
pub fn parse_log(text: &str) -> Result<Vec<LogEntry>, ParseError> {
    Reader::new(text.as_bytes()).collect()
}

/// Reads log entries line by line from any [`BufRead`] (a file, a pipe from `candump -L`).
pub struct Reader<R> {
    input: R,
    line: usize,
    buf: String,
}

impl<R: BufRead> Reader<R> {
    /// A reader at line 1 of `input`.
    pub fn new(input: R) -> Self {
        Self {
            input,
            line: 0,
            buf: String::new(),
        }
    }
}

impl<R: BufRead> Iterator for Reader<R> {
    type Item = Result<LogEntry, ParseError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            self.buf.clear();
            self.line += 1;
            match self.input.read_line(&mut self.buf) {
                Ok(0) => return None,
                Ok(_) => {}
                Err(e) => {
                    return Some(Err(ParseError {
                        line: self.line,
                        kind: ParseErrorKind::Io(e.kind()),
                    }));
                }
            }
            let text = self.buf.trim();
            if text.is_empty() {
                continue;
            }
            return Some(parse_line(text).map_err(|kind| ParseError {
                line: self.line,
                kind,
            }));
        }
    }
}

/// Writes log entries, one line each.
pub struct Writer<W: Write> {
    out: W,
}

impl<W: Write> Writer<W> {
    /// A writer to `out` (wrap a file in a `BufWriter`).
    pub fn new(out: W) -> Self {
        Self { out }
    }

    /// Writes one entry and a line break.
    ///
    /// # Errors
    /// The underlying writer's error.
    pub fn write_entry(&mut self, entry: &LogEntry) -> io::Result<()> {
        writeln!(self.out, "{entry}")
    }

    /// Writes `frame` seen on `interface` at `timestamp` (since the Unix epoch).
    ///
    /// # Errors
    /// The underlying writer's error.
    pub fn write_frame(
        &mut self,
        timestamp: Duration,
        interface: &str,
        frame: &Frame,
    ) -> io::Result<()> {
        writeln!(
            self.out,
            "({}.{:06}) {interface} {}",
            timestamp.as_secs(),
            timestamp.subsec_micros(),
            CandumpFrame { frame, esi: false }
        )
    }

    /// Flushes the underlying writer.
    ///
    /// # Errors
    /// The underlying writer's error.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// The underlying writer.
    pub fn into_inner(self) -> W {
        self.out
    }
}

/// The wall clock as a candump timestamp.
pub fn wall_clock() -> Duration {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default()
}

/// A bus wrapper that logs every frame it sends (once the inner bus accepted it) and every
/// frame it receives, in one candump stream: the same view `candump` on the interface
/// would give of this node's traffic.
///
/// A failing log must not cost the control loop a frame, so log write errors do not
/// become bus errors: they are counted ([`LoggingBus::log_errors`]) and the last one is
/// kept ([`LoggingBus::take_log_error`]).
pub struct LoggingBus<B, W: Write> {
    inner: B,
    log: Writer<W>,
    interface: String,
    clock: Box<dyn FnMut() -> Duration + Send>,
    logged: u64,
    log_errors: u64,
    last_error: Option<io::Error>,
}

impl<B: CanBus, W: Write> LoggingBus<B, W> {
    /// Logs `inner`'s traffic to `out` under the name `interface`, stamped with the wall clock.
    pub fn new(inner: B, out: W, interface: impl Into<String>) -> Self {
        Self {
            inner,
            log: Writer::new(out),
            interface: interface.into(),
            clock: Box::new(wall_clock),
            logged: 0,
            log_errors: 0,
            last_error: None,
        }
    }

    /// Uses `clock` (time since the Unix epoch, or simulated time) for the timestamps.
    #[must_use]
    pub fn with_clock(mut self, clock: impl FnMut() -> Duration + Send + 'static) -> Self {
        self.clock = Box::new(clock);
        self
    }

    fn log(&mut self, frame: &Frame) {
        let t = (self.clock)();
        match self.log.write_frame(t, &self.interface, frame) {
            Ok(()) => self.logged += 1,
            Err(e) => {
                self.log_errors += 1;
                self.last_error = Some(e);
            }
        }
    }

    /// Lines written so far.
    pub fn logged(&self) -> u64 {
        self.logged
    }

    /// Lines that could not be written.
    pub fn log_errors(&self) -> u64 {
        self.log_errors
    }

    /// The last log write error, if any (cleared by this call).
    pub fn take_log_error(&mut self) -> Option<io::Error> {
        self.last_error.take()
    }

    /// Flushes the log.
    ///
    /// # Errors
    /// The writer's error.
    pub fn flush_log(&mut self) -> io::Result<()> {
        self.log.flush()
    }

    /// The wrapped bus.
    pub fn inner_mut(&mut self) -> &mut B {
        &mut self.inner
    }

    /// Unwraps into the bus and the log writer.
    pub fn into_parts(self) -> (B, W) {
        (self.inner, self.log.into_inner())
    }
}

impl<B: CanBus, W: Write> CanBus for LoggingBus<B, W> {
    type Error = B::Error;

    fn send(&mut self, frame: &Frame) -> Result<(), B::Error> {
        self.inner.send(frame)?;
        self.log(frame);
        Ok(())
    }

    fn recv(&mut self) -> Result<Option<Frame>, B::Error> {
        let f = self.inner.recv()?;
        if let Some(f) = &f {
            self.log(f);
        }
        Ok(f)
    }

    /// The wrapped bus's: logging the traffic changes nothing about the interface's state.
    fn health(&mut self) -> BusHealth {
        self.inner.health()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::bus::fault::SplitMix64;
    use shared::bus::loopback::Hub;

    fn e(line: &str) -> ParseErrorKind {
        parse_line(line).unwrap_err()
    }

    #[test]
    fn formats_like_candump() {
        let t = Duration::new(1_700_000_000, 123_456_789);
        let cases = [
            (
                Frame::classic(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap(),
                "123#DEADBEEF",
            ),
            (Frame::classic(0x7, &[]).unwrap(), "007#"),
            (
                Frame::new(0x1234_5678, true, false, false, &[1]).unwrap(),
                "12345678#01",
            ),
            (
                Frame::fd(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap(),
                "123##1DEADBEEF",
            ),
            (Frame::new(0x42, false, true, false, &[]).unwrap(), "042##0"),
        ];
        for (f, text) in cases {
            let entry = LogEntry::new(t, "vcan0", f);
            assert_eq!(
                entry.to_string(),
                format!("(1700000000.123456) vcan0 {text}")
            );
        }
        let mut esi = LogEntry::new(t, "vcan0", Frame::fd(1, &[0; 12]).unwrap());
        esi.esi = true;
        assert!(esi.to_string().ends_with("001##3000000000000000000000000"));
    }

    #[test]
    fn parses_candump_lines() {
        let en = parse_line("(1700000000.123456) vcan0 123##1DEADBEEF").unwrap();
        assert_eq!(en.timestamp, Duration::new(1_700_000_000, 123_456_000));
        assert_eq!(en.interface, "vcan0");
        assert!(en.frame.is_fd() && en.frame.brs() && !en.esi);
        assert_eq!(en.frame.data(), [0xDE, 0xAD, 0xBE, 0xEF]);
        let en = parse_line("(0.5) can1 1FFFFFFF#11.22.33  ").unwrap();
        assert!(en.frame.is_extended() && !en.frame.is_fd());
        assert_eq!(en.frame.id(), 0x1FFF_FFFF);
        assert_eq!(en.frame.data(), [0x11, 0x22, 0x33]);
        // FDF bit (newer kernels) is implied; ESI carried; lower-case hex; direction marker.
        let en = parse_line("(1.000001) vcan0 0AB##6aabb T").unwrap();
        assert!(en.frame.is_fd() && !en.frame.brs() && en.esi);
    }

    #[test]
    fn rejects_malformed_lines_with_typed_errors() {
        assert_eq!(e("vcan0 123#00"), ParseErrorKind::BadTimestamp);
        assert_eq!(e("(12) vcan0 123#00"), ParseErrorKind::BadTimestamp);
        assert_eq!(e("(1.x) vcan0 123#00"), ParseErrorKind::BadTimestamp);
        assert_eq!(e("(1.0)"), ParseErrorKind::MissingInterface);
        assert_eq!(e("(1.0) vcan0"), ParseErrorKind::MissingFrame);
        assert_eq!(e("(1.0) vcan0 12300"), ParseErrorKind::MissingSeparator);
        assert_eq!(e("(1.0) vcan0 1234#00"), ParseErrorKind::BadId);
        assert_eq!(e("(1.0) vcan0 800#00"), ParseErrorKind::BadId);
        assert_eq!(e("(1.0) vcan0 12G#00"), ParseErrorKind::BadId);
        assert_eq!(e("(1.0) vcan0 20000080#0000"), ParseErrorKind::ErrorFrame);
        assert_eq!(e("(1.0) vcan0 123#R"), ParseErrorKind::RemoteFrame);
        assert_eq!(e("(1.0) vcan0 123##"), ParseErrorKind::BadFdFlags);
        assert_eq!(e("(1.0) vcan0 123##X00"), ParseErrorKind::BadFdFlags);
        assert_eq!(e("(1.0) vcan0 123#ABC"), ParseErrorKind::BadData);
        assert_eq!(e("(1.0) vcan0 123#ZZ"), ParseErrorKind::BadData);
        assert_eq!(e("(1.0) vcan0 123#.AB"), ParseErrorKind::BadData);
        assert_eq!(
            e("(1.0) vcan0 123#000000000000000000"),
            ParseErrorKind::TooLong
        );
        assert_eq!(
            e("(1.0) vcan0 123#0011223344556677_9"),
            ParseErrorKind::Len8Dlc
        );
        assert_eq!(
            e("(1.0) vcan0 123##1001122334455667788"),
            ParseErrorKind::Frame(FrameError::BadLength)
        );
        assert_eq!(e("(1.0) vcan0 123#00 extra"), ParseErrorKind::TrailingText);
        let err = parse_log("(1.0) vcan0 123#00\n\n(2.0) vcan0 123#0\n").unwrap_err();
        assert_eq!(err.line, 3);
        assert_eq!(err.kind, ParseErrorKind::BadData);
        assert_eq!(
            err.to_string(),
            "candump log line 3: data must be pairs of hex digits"
        );
    }

    fn random_frame(rng: &mut SplitMix64) -> Frame {
        let extended = rng.below(2) == 1;
        let id = if extended {
            rng.below(u64::from(MAX_EXTENDED_ID) + 1)
        } else {
            rng.below(0x800)
        } as u32;
        let fd = rng.below(2) == 1;
        let len = if fd {
            FD_LENGTHS[rng.below(16) as usize]
        } else {
            rng.below(9) as usize
        };
        let mut data = [0u8; 64];
        for b in &mut data[..len] {
            *b = rng.below(256) as u8;
        }
        Frame::new(id, extended, fd, rng.below(2) == 1, &data[..len]).unwrap()
    }

    #[test]
    fn write_then_parse_round_trips() {
        let mut rng = SplitMix64::new(0xC0FFEE);
        let mut entries = Vec::new();
        for i in 0..2000u64 {
            let mut en = LogEntry::new(
                Duration::new(1_700_000_000 + i, (rng.below(1_000_000) * 1000) as u32),
                if i % 2 == 0 { "vcan0" } else { "vfbus-sim" },
                random_frame(&mut rng),
            );
            en.esi = en.frame.is_fd() && rng.below(4) == 0;
            entries.push(en);
        }
        let mut w = Writer::new(Vec::new());
        for en in &entries {
            w.write_entry(en).unwrap();
        }
        let text = String::from_utf8(w.into_inner()).unwrap();
        assert_eq!(parse_log(&text).unwrap(), entries);
        // And text → entries → text is the identity for what we write.
        let again: String = parse_log(&text)
            .unwrap()
            .iter()
            .map(|en| format!("{en}\n"))
            .collect();
        assert_eq!(again, text);
    }

    #[test]
    fn logging_bus_logs_both_directions() {
        let hub: Hub<2, 8> = Hub::new();
        let mut tick = 0u64;
        let mut a =
            LoggingBus::new(hub.attach().unwrap(), Vec::new(), "vfbus0").with_clock(move || {
                tick += 1;
                Duration::from_micros(1_700_000_000_000_000 + tick)
            });
        let mut b = hub.attach().unwrap();
        let out = Frame::fd(0x10, &[1, 2]).unwrap();
        let inc = Frame::classic(0x20, &[3]).unwrap();
        a.send(&out).unwrap();
        b.send(&inc).unwrap();
        assert_eq!(a.recv().unwrap(), Some(inc));
        assert_eq!(a.recv().unwrap(), None);
        assert_eq!(b.recv().unwrap(), Some(out));
        assert_eq!(a.logged(), 2);
        let (_, log) = a.into_parts();
        assert_eq!(
            String::from_utf8(log).unwrap(),
            "(1700000000.000001) vfbus0 010##10102\n(1700000000.000002) vfbus0 020#03\n"
        );
    }

    #[test]
    fn log_errors_do_not_lose_frames() {
        struct Broken;
        impl Write for Broken {
            fn write(&mut self, _: &[u8]) -> io::Result<usize> {
                Err(io::Error::other("disk full"))
            }
            fn flush(&mut self) -> io::Result<()> {
                Ok(())
            }
        }
        let hub: Hub<2, 8> = Hub::new();
        let mut a = LoggingBus::new(hub.attach().unwrap(), Broken, "x");
        let mut b = hub.attach().unwrap();
        b.send(&Frame::classic(1, &[]).unwrap()).unwrap();
        assert!(a.recv().unwrap().is_some());
        assert_eq!(a.log_errors(), 1);
        assert_eq!(a.take_log_error().unwrap().to_string(), "disk full");
    }
}
