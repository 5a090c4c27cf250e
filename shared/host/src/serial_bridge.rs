//! The processor-in-the-loop bridge (`docs/deploy.md, Processor in the loop`): CAN frames between a byte stream — the
//! emulated MCU's UART, which QEMU connects to a Unix socket — and a bus ([`BusSpec`]: the
//! userspace bus or SocketCAN).
//!
//! Each frame crosses the stream as one COBS packet ([`shared::wire::serial`]). The bridge
//! is a thread: it decodes what the UART sends and puts every frame on the bus, and encodes
//! every frame of the bus onto the UART. Bad packets are counted ([`BridgeStats`]), never
//! fatal. [`Bridge::finish`] sends the end marker ([`Control::End`]) after everything the bus
//! had, relays what the target sends in answer (its safe-state commands) until the stream
//! closes, and returns the figures, the UART throughput among them.
//!
//! The host's bytes may go over several UARTs ([`Lanes`]: byte `i` on lane `i mod n`, the
//! order the image reads them in); the target answers on the first. QEMU's CMSDK UART takes
//! one byte at a time from its socket, so four lanes carry about twice as much as one
//! (`docs/deploy.md, Processor in the loop`).
//!
//! [`Relay`] is the thread's loop without threads and sockets: any `Read + Write` stream and
//! any [`CanBus`], one step at a time — what the unit tests drive.

use std::io::{self, ErrorKind, Read, Write};
use std::os::unix::net::UnixStream;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use shared::bus::CanBus;
use shared::wire::serial::{self, Control, Decoder, MAX_WIRE, Packet, SerialCounters};

use crate::any::BusSpec;

/// What the bridge carried.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct BridgeStats {
    /// Frames from the bus onto the UART.
    pub to_target_frames: u64,
    /// Their bytes on the UART (COBS packets with delimiters).
    pub to_target_bytes: u64,
    /// Frames from the UART onto the bus.
    pub from_target_frames: u64,
    /// Their bytes on the UART.
    pub from_target_bytes: u64,
    /// Packets from the UART that did not decode (by reason in `serial`).
    pub bad_packets: u64,
    /// Control packets from the target (none are defined that way: counted, ignored).
    pub control_from_target: u64,
    /// Frames the bus refused.
    pub bus_send_errors: u64,
    /// The decoder's counters.
    #[serde(skip)]
    pub serial: SerialCounters,
    /// Wall time the bridge ran (s). (The socket buffers what QEMU has not taken yet, so the
    /// bridge cannot time the UART itself: `scripts/pil-uart-throughput.py` measures it.)
    pub wall_s: f64,
}

/// The bridge's loop, one step at a time: `stream` is the UART, `bus` the bus.
pub struct Relay<S, B> {
    stream: S,
    bus: B,
    dec: Decoder,
    stats: BridgeStats,
}

/// What one [`Relay::step`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Progress {
    /// Bytes read from the stream.
    pub read: usize,
    /// Frames written onto the stream.
    pub written: usize,
    /// The stream reached its end (the target stopped).
    pub eof: bool,
}

impl<S: Read + Write, B: CanBus> Relay<S, B> {
    /// A relay between `stream` (non-blocking reads: `WouldBlock` is "nothing yet") and `bus`.
    pub fn new(stream: S, bus: B) -> Self {
        Self {
            stream,
            bus,
            dec: Decoder::new(),
            stats: BridgeStats::default(),
        }
    }

    /// The figures so far.
    pub fn stats(&self) -> BridgeStats {
        BridgeStats {
            serial: *self.dec.counters(),
            ..self.stats
        }
    }

    /// The bus.
    pub fn bus_mut(&mut self) -> &mut B {
        &mut self.bus
    }

    fn write_packet(&mut self, p: &Packet) -> io::Result<()> {
        let mut buf = [0u8; MAX_WIRE];
        let n = serial::encode(p, &mut buf);
        self.stream.write_all(buf.get(..n).unwrap_or(&[]))?;
        self.stream.flush()?;
        self.stats.to_target_bytes += n as u64;
        Ok(())
    }

    /// Reads what the stream has, puts its frames on the bus; then every frame the bus has
    /// onto the stream.
    ///
    /// # Errors
    /// The stream's I/O errors (not `WouldBlock`); the bus's receive errors.
    pub fn step(&mut self) -> io::Result<Progress> {
        let mut p = Progress::default();
        let mut buf = [0u8; 4096];
        loop {
            match self.stream.read(&mut buf) {
                Ok(0) => {
                    p.eof = true;
                    break;
                }
                Ok(n) => {
                    p.read += n;
                    self.stats.from_target_bytes += n as u64;
                    for &b in buf.get(..n).unwrap_or(&[]) {
                        match self.dec.feed(b) {
                            None => {}
                            Some(Ok(Packet::Frame(f))) => {
                                self.stats.from_target_frames += 1;
                                if self.bus.send(&f).is_err() {
                                    self.stats.bus_send_errors += 1;
                                }
                            }
                            Some(Ok(Packet::Control(_))) => self.stats.control_from_target += 1,
                            Some(Err(_)) => self.stats.bad_packets += 1,
                        }
                    }
                    if n < buf.len() {
                        break;
                    }
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
        while let Some(f) = self
            .bus
            .recv()
            .map_err(|e| io::Error::other(format!("bus receive: {e:?}")))?
        {
            self.write_packet(&Packet::Frame(f))?;
            self.stats.to_target_frames += 1;
            p.written += 1;
        }
        Ok(p)
    }

    /// Sends the end marker.
    ///
    /// # Errors
    /// The stream's.
    pub fn send_end(&mut self) -> io::Result<()> {
        self.write_packet(&Packet::Control(Control::End))
    }
}

/// The bridge thread between a QEMU UART socket and a bus.
pub struct Bridge {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<io::Result<BridgeStats>>>,
}

/// How long [`Bridge::finish`] relays the target's last frames after the end marker.
pub const FINISH_TIMEOUT: Duration = Duration::from_secs(30);

impl Bridge {
    /// Starts relaying between the UART sockets `uarts` (the first carries both directions,
    /// the others the host's bytes only: [`Lanes`]) and a fresh endpoint on `bus`.
    ///
    /// # Errors
    /// The bus cannot be opened, no socket was given, or one cannot be set non-blocking.
    pub fn start(uarts: Vec<UnixStream>, bus: &BusSpec) -> io::Result<Self> {
        if uarts.is_empty() {
            return Err(io::Error::new(ErrorKind::InvalidInput, "no UART socket"));
        }
        let bus = bus.open()?;
        for u in &uarts {
            u.set_nonblocking(true)?;
        }
        let lanes = Lanes::new(uarts.into_iter().map(UartStream).collect());
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("pil-bridge".into())
            .spawn(move || run(Relay::new(lanes, bus), &flag))?;
        Ok(Self {
            stop,
            thread: Some(thread),
        })
    }

    /// True while the relay runs (false once the target closed the stream or it failed).
    pub fn running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }

    /// Sends the end marker after what the bus still had, relays the target's answer until
    /// it closes the stream (at most [`FINISH_TIMEOUT`]), and returns the figures.
    ///
    /// # Errors
    /// The relay's I/O error, or a relay thread that panicked.
    pub fn finish(mut self) -> io::Result<BridgeStats> {
        self.stop.store(true, Ordering::Relaxed);
        match self.thread.take() {
            Some(t) => t
                .join()
                .map_err(|_| io::Error::other("the bridge thread panicked"))?,
            None => Err(io::Error::other("the bridge was already finished")),
        }
    }
}

impl Drop for Bridge {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A Unix stream whose writes wait for room (the socket is non-blocking for reads; QEMU
/// takes one byte per emulated UART read, so the socket buffer fills under a burst).
struct UartStream(UnixStream);

impl Read for UartStream {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        self.0.read(buf)
    }
}

impl Write for UartStream {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        loop {
            match self.0.write(buf) {
                Err(e) if e.kind() == ErrorKind::WouldBlock => {
                    std::thread::sleep(Duration::from_micros(50));
                }
                r => return r,
            }
        }
    }
    fn flush(&mut self) -> io::Result<()> {
        self.0.flush()
    }
}

/// Several streams as one: reads come from the first, written bytes go round robin (byte
/// `i` of everything written to stream `i mod n`), each lane's share of one write written
/// whole, the lanes in the order of the bytes so a reader taking them in that order never
/// waits for a lane not yet written.
pub struct Lanes<S> {
    lanes: Vec<S>,
    next: usize,
}

impl<S> Lanes<S> {
    /// Over `lanes` (at least one).
    pub fn new(lanes: Vec<S>) -> Self {
        Self { lanes, next: 0 }
    }

    /// The streams.
    pub fn lanes(&self) -> &[S] {
        &self.lanes
    }
}

impl<S: Read> Read for Lanes<S> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        match self.lanes.first_mut() {
            Some(s) => s.read(buf),
            None => Ok(0),
        }
    }
}

impl<S: Write> Write for Lanes<S> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.lanes.len();
        if n == 0 {
            return Err(io::Error::new(ErrorKind::InvalidInput, "no lane"));
        }
        for k in 0..n.min(buf.len()) {
            let lane = (self.next + k) % n;
            let share: Vec<u8> = buf.iter().skip(k).step_by(n).copied().collect();
            if let Some(s) = self.lanes.get_mut(lane) {
                s.write_all(&share)?;
            }
        }
        self.next = (self.next + buf.len()) % n;
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        for s in &mut self.lanes {
            s.flush()?;
        }
        Ok(())
    }
}

fn run<S: Read + Write, B: CanBus>(
    mut r: Relay<S, B>,
    stop: &AtomicBool,
) -> io::Result<BridgeStats> {
    let t0 = Instant::now();
    let finish = |r: &Relay<S, B>| BridgeStats {
        wall_s: t0.elapsed().as_secs_f64(),
        ..r.stats()
    };
    loop {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        let p = r.step()?;
        if p.eof {
            return Ok(finish(&r));
        }
        if p.read == 0 && p.written == 0 {
            std::thread::sleep(Duration::from_micros(20));
        }
    }
    // What the bus still has, then the end marker; then the target's last frames.
    r.step()?;
    r.send_end()?;
    let until = Instant::now() + FINISH_TIMEOUT;
    while Instant::now() < until {
        match r.step() {
            Ok(p) if p.eof => break,
            Ok(p) if p.read == 0 => std::thread::sleep(Duration::from_micros(200)),
            Ok(_) => {}
            // The target exited and the socket is gone: done.
            Err(e) if matches!(e.kind(), ErrorKind::BrokenPipe | ErrorKind::ConnectionReset) => {
                break;
            }
            Err(e) => return Err(e),
        }
    }
    Ok(finish(&r))
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::bus::loopback::Hub;
    use shared::frame::Frame;

    /// A stream: reads from `input` (then `WouldBlock`, or EOF once `closed`), writes into
    /// `output`.
    #[derive(Default)]
    struct Pipe {
        input: std::collections::VecDeque<u8>,
        output: Vec<u8>,
        closed: bool,
    }

    impl Read for Pipe {
        fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
            if self.input.is_empty() {
                return if self.closed {
                    Ok(0)
                } else {
                    Err(ErrorKind::WouldBlock.into())
                };
            }
            let n = buf.len().min(self.input.len());
            for (d, s) in buf.iter_mut().zip(self.input.drain(..n)) {
                *d = s;
            }
            Ok(n)
        }
    }

    impl Write for Pipe {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            self.output.extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    fn wire(f: &Frame) -> Vec<u8> {
        let mut b = [0u8; MAX_WIRE];
        let n = serial::encode_frame(f, &mut b);
        b[..n].to_vec()
    }

    #[test]
    fn lanes_take_the_bytes_round_robin_across_writes() {
        let mut l = Lanes::new(vec![Vec::<u8>::new(), Vec::new(), Vec::new()]);
        l.write_all(&[0, 1, 2, 3]).expect("write");
        l.write_all(&[4, 5]).expect("write");
        l.write_all(&[6, 7, 8, 9, 10]).expect("write");
        assert_eq!(
            l.lanes(),
            [vec![0, 3, 6, 9], vec![1, 4, 7, 10], vec![2, 5, 8]]
        );
        // One lane is the plain stream.
        let mut one = Lanes::new(vec![Vec::<u8>::new()]);
        one.write_all(&[1, 2, 3]).expect("write");
        assert_eq!(one.lanes(), [vec![1, 2, 3]]);
    }

    #[test]
    fn frames_cross_both_ways_and_bad_packets_are_counted() {
        let hub: Hub<2, 8> = Hub::new();
        let mut sim = hub.attach().expect("port");
        let bridge_end = hub.attach().expect("port");
        let from_target = Frame::fd(0x100, &[1; 20]).expect("valid");
        let to_target = Frame::fd(0x200, &[2; 64]).expect("valid");
        let mut pipe = Pipe::default();
        let mut junk = vec![7u8, 7, 7, 0];
        junk.extend(wire(&from_target));
        let mut corrupt = wire(&from_target);
        corrupt[3] ^= 0x40;
        junk.extend(corrupt);
        pipe.input.extend(junk);
        let mut r = Relay::new(pipe, bridge_end);
        sim.send(&to_target).expect("queued");
        let p = r.step().expect("step");
        assert_eq!(p.written, 1);
        assert_eq!(sim.recv().expect("recv"), Some(from_target));
        assert_eq!(sim.recv().expect("recv"), None);
        let s = r.stats();
        assert_eq!(
            (s.from_target_frames, s.bad_packets, s.to_target_frames),
            (1, 2, 1)
        );
        assert_eq!(s.serial.errors(), 2);
        // What went onto the UART decodes to the bus's frame, then the end marker.
        r.send_end().expect("end");
        let mut d = Decoder::new();
        let got: Vec<_> = r.stream.output.iter().filter_map(|&b| d.feed(b)).collect();
        assert_eq!(
            got,
            [
                Ok(Packet::Frame(to_target)),
                Ok(Packet::Control(Control::End))
            ]
        );
        assert_eq!(s.to_target_bytes as usize, wire(&to_target).len());
        r.stream.closed = true;
        assert!(r.step().expect("step").eof);
    }
}
