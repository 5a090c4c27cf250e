//! `vf-pil`: the firmware node on an emulated Cortex-M, in the loop with the simulator
//! (processor-in-the-loop, `docs/deploy.md, Processor in the loop`).
//!
//! The same [`firmware::node::Node`] as `vf-firmware`, with the same lockstep gate
//! ([`firmware::lockstep::Lockstep`]); its CAN frames cross the CMSDK APB UART0 of the MPS2
//! board as COBS packets ([`shared::wire::serial`]), which QEMU connects to a host socket; a
//! bridge in `shared-host` relays them to the bus (`shared_host::serial_bridge`). The host's
//! bytes may be striped over UARTs 0–3 (receive lanes; QEMU takes one byte per UART at a
//! time, so four lanes carry about twice as much as one).
//!
//! - **Receive**: UART bytes are polled into the serial decoder; each frame goes to
//!   [`Node::receive`] at the lockstep clock (the time of the last SYNC), and the gate's
//!   released ticks to [`Node::tick`] at their SYNC's time. Bad packets are counted, never
//!   fatal.
//! - **Idle**: while no tick runs, [`Node::idle`], and [`Node::announce`] every
//!   [`ANNOUNCE_PERIOD_US`] of the SysTick clock (so the simulator can sign its first SYNC).
//! - **Key** from the `KEY` region (`key.rs`, provisioned by QEMU's loader), **boot counter**
//!   from the 32-bit word at `__vf_boot` (the `BOOT` region of the memory map, written by the
//!   host with `-device loader,addr=<__vf_boot>,data=<n>,data-len=4` on every start); the
//!   number of receive lanes from the word after it, `__vf_lanes`: the host stripes its bytes
//!   over UARTs 0..lanes (0, nothing written: UART0 alone).
//! - **Timing**: under `-icount shift=0` SysTick counts instructions (÷ 40 on mps2; calibrated
//!   at boot like `vf-golden`). Every `Node::tick` and the `Node::receive` work before it are
//!   measured and kept; when the host sends the end marker ([`Control::End`]) the node commands
//!   its safe state ([`Node::shutdown`]) and the image prints the summary (`pil-…` lines: max,
//!   percentiles, histograms, the worst tick and what it contained) over semihosting and
//!   exits with status 0.
//!
//! On the host the binary is a stub so that `cargo build --workspace` links.
#![cfg_attr(target_os = "none", no_std, no_main)]

#[cfg(not(target_os = "none"))]
fn main() {
    eprintln!("vf-pil is a Cortex-M image: build it with scripts/deploy-build.sh mps2-an386");
}

#[cfg(all(
    target_os = "none",
    any(feature = "mps2-an386", feature = "mps2-an500")
))]
mod key;
#[cfg(all(
    target_os = "none",
    any(feature = "mps2-an386", feature = "mps2-an500")
))]
mod measure;

/// Other boards have no UART0 at this address nor a BOOT word: the image only says so.
#[cfg(all(
    target_os = "none",
    not(any(feature = "mps2-an386", feature = "mps2-an500"))
))]
mod image {
    use cortex_m_semihosting::{debug, hprintln};

    #[cortex_m_rt::entry]
    fn main() -> ! {
        hprintln!("vf-pil runs on the QEMU MPS2 boards only (mps2-an386, mps2-an500)");
        debug::exit(debug::EXIT_FAILURE);
        loop {}
    }

    #[panic_handler]
    fn panic(_: &core::panic::PanicInfo) -> ! {
        loop {}
    }
}

#[cfg(all(
    target_os = "none",
    any(feature = "mps2-an386", feature = "mps2-an500")
))]
mod image {
    use core::mem::MaybeUninit;
    use core::panic::PanicInfo;

    use crate::measure::{CALIBRATION_NOPS, SYST_MASK, calibrate, counts, stack_high_water};
    use cortex_m::peripheral::SYST;
    use cortex_m::peripheral::syst::SystClkSource;
    use cortex_m_rt::entry;
    use cortex_m_semihosting::{debug, hprint, hprintln};
    use firmware::Mode;
    use firmware::controller::flags;
    use firmware::lockstep::Lockstep;
    use firmware::node::{ANNOUNCE_PERIOD_US, Node};
    use heapless::Vec;
    use shared::frame::Frame;
    use shared::kinematics::ArmModel;
    use shared::wire::ids::MessageKind;
    use shared::wire::messages::CostUnit;
    use shared::wire::serial::{self, Control, Decoder, MAX_WIRE, Packet};

    /// SysTick counts per µs: the MPS2 boards' 25 MHz system clock (under `-icount shift=0`
    /// one instruction is 1 ns of virtual time and one count 40 instructions).
    const COUNTS_PER_US: u64 = 25;
    /// Ticks whose costs are kept for the percentiles (two minutes at 1 kHz); the maximum,
    /// the mean and the worst tick's context cover every tick.
    const KEEP: usize = 120_000;
    /// Histogram bin widths (instructions).
    const TICK_BIN: u32 = 2_000;
    const RECEIVE_BIN: u32 = 50_000;
    /// The budget of one 1 ms tick that the node's `LoopTiming` reports measure against, in
    /// instructions: the deployment board's core clock × 1 ms, one instruction per cycle
    /// (STM32F405 at 168 MHz for the Cortex-M4F, STM32H743 at 480 MHz for the Cortex-M7).
    #[cfg(feature = "mps2-an386")]
    const TICK_BUDGET_INSTRUCTIONS: u32 = 168_000;
    #[cfg(not(feature = "mps2-an386"))]
    const TICK_BUDGET_INSTRUCTIONS: u32 = 480_000;

    unsafe extern "C" {
        /// The boot counter word (memory.x `BOOT` region), written by the host per start.
        static __vf_boot: u32;
        /// The number of receive lanes (memory.x: the word after the boot counter).
        static __vf_lanes: u32;
    }

    /// The CMSDK APB UARTs of the MPS2 boards (QEMU hw/char/cmsdk-apb-uart.c and
    /// hw/arm/mps2.c; Arm DDI0479C): DATA +0, STATE +4 (bit 0 TX full, bit 1 RX full), CTRL +8
    /// (bit 0 TX enable, bit 1 RX enable), BAUDDIV +0x10 (≥ 16). Polled; one byte each way at
    /// a time. The image transmits on UART0 only. It receives on the first `lanes` of UARTs
    /// 0–3: byte `i` of the host's stream arrives on UART `i mod lanes` (QEMU hands each UART
    /// one byte at a time, so more lanes carry more; `docs/deploy.md, Processor in the loop`).
    struct Uart {
        lanes: usize,
        next: usize,
    }

    /// Receive lanes at most: UARTs 0–3 (UART4, at 0x4000_9000, is not used).
    const MAX_LANES: usize = 4;
    const UARTS: [usize; MAX_LANES] = [0x4000_4000, 0x4000_5000, 0x4000_6000, 0x4000_7000];
    const UART0: usize = 0x4000_4000;
    const DATA: usize = 0;
    const STATE: usize = 0x4;
    const CTRL: usize = 0x8;
    const BAUDDIV: usize = 0x10;
    const TX_FULL: u32 = 1 << 0;
    const RX_FULL: u32 = 1 << 1;

    impl Uart {
        /// Enables UART0 and the other receive lanes (`lanes` clamped to 1..=4).
        fn init(lanes: u32) -> Self {
            let lanes = (lanes as usize).clamp(1, MAX_LANES);
            for &base in UARTS.iter().take(lanes) {
                // SAFETY: the UART registers of the MPS2 memory map; nothing else uses them.
                unsafe {
                    core::ptr::write_volatile((base + BAUDDIV) as *mut u32, 16);
                    core::ptr::write_volatile((base + CTRL) as *mut u32, 0b11);
                }
            }
            Self { lanes, next: 0 }
        }

        #[inline(always)]
        fn state(base: usize) -> u32 {
            // SAFETY: as in `init`; reading STATE has no side effect.
            unsafe { core::ptr::read_volatile((base + STATE) as *const u32) }
        }

        /// The next byte of the host's stream, if its lane has it.
        #[inline(always)]
        fn read(&mut self) -> Option<u8> {
            let base = UARTS.get(self.next).copied().unwrap_or(UART0);
            if Self::state(base) & RX_FULL == 0 {
                return None;
            }
            self.next = (self.next + 1) % self.lanes;
            // SAFETY: as in `init`; reading DATA takes the byte and clears RX full.
            Some(unsafe { core::ptr::read_volatile((base + DATA) as *const u32) } as u8)
        }

        fn write(bytes: &[u8]) {
            for &b in bytes {
                while Self::state(UART0) & TX_FULL != 0 {}
                // SAFETY: as in `init`.
                unsafe { core::ptr::write_volatile((UART0 + DATA) as *mut u32, u32::from(b)) };
            }
        }

        fn send(f: &Frame) {
            let mut buf = [0u8; MAX_WIRE];
            let n = serial::encode_frame(f, &mut buf);
            Self::write(buf.get(..n).unwrap_or(&[]));
        }
    }

    /// Between two polls of an empty UART: plain instructions, no device access. Every MMIO
    /// read takes QEMU's big lock, which its main loop needs to hand the UART the next byte
    /// from the socket: a tight polling loop starves it.
    #[inline(never)]
    fn backoff() {
        // SAFETY: nops only.
        unsafe { core::arch::asm!(".rept 4000", "nop", ".endr", options(nomem, nostack)) }
    }

    /// The SysTick as a 64-bit clock (counts), extended by polling more often than it wraps
    /// (2^24 counts = 671 M instructions; the loop polls every few thousand).
    struct Clock {
        last: u32,
        total: u64,
    }

    impl Clock {
        fn now(&mut self) -> u64 {
            let v = SYST::get_current();
            self.total += u64::from(self.last.wrapping_sub(v) & SYST_MASK);
            self.last = v;
            self.total
        }

        fn now_us(&mut self) -> u64 {
            self.now() / COUNTS_PER_US
        }
    }

    /// Frames the node sends during one call: sent after it, so the measured cost is the
    /// node's and not the UART's.
    type OutQueue = Vec<Frame, 16>;

    fn flush(q: &mut OutQueue) -> u32 {
        let n = q.len() as u32;
        for f in q.iter() {
            Uart::send(f);
        }
        q.clear();
        n
    }

    /// What arrived between two ticks (the context of a tick's cost).
    #[derive(Clone, Copy, Default)]
    struct Between {
        frames: u32,
        vision_frames: u32,
        frame_end: bool,
        commits: u32,
        receive_counts: u32,
    }

    /// The worst tick (or receive) and its context.
    #[derive(Clone, Copy, Default)]
    struct Worst {
        counts: u32,
        tick: u32,
        time_us: u64,
        ctx: Between,
        experts: usize,
        flags: u32,
        safe: bool,
        uploads_ok_delta: u32,
    }

    struct Stats {
        n: u64,
        sum: u64,
        worst: Worst,
    }

    impl Stats {
        const fn new() -> Self {
            Self {
                n: 0,
                sum: 0,
                worst: Worst {
                    counts: 0,
                    tick: 0,
                    time_us: 0,
                    ctx: Between {
                        frames: 0,
                        vision_frames: 0,
                        frame_end: false,
                        commits: 0,
                        receive_counts: 0,
                    },
                    experts: 0,
                    flags: 0,
                    safe: false,
                    uploads_ok_delta: 0,
                },
            }
        }
    }

    static mut NODE: MaybeUninit<Node> = MaybeUninit::uninit();
    static mut TICK_COSTS: [u32; KEEP] = [0; KEEP];
    static mut RECEIVE_COSTS: [u32; KEEP] = [0; KEEP];

    /// The boot counter the host provisioned (0: none — the image says so).
    fn boot() -> u32 {
        // SAFETY: `__vf_boot` is the first word of the BOOT region, readable, never written by
        // the program; the volatile load reads what the loader stored.
        unsafe { core::ptr::read_volatile(&raw const __vf_boot) }
    }

    /// The receive lanes the host provisioned (0, nothing written: UART0 alone).
    fn lanes() -> u32 {
        // SAFETY: as in `boot`: the second word of the BOOT region, never written by the program.
        unsafe { core::ptr::read_volatile(&raw const __vf_lanes) }
    }

    #[inline(never)]
    fn place_node(
        slot: &'static mut MaybeUninit<Node>,
        boot: u32,
        key: Option<&shared::wire::secoc::Key>,
    ) -> Option<&'static mut Node> {
        // As vf-firmware at its default --rate 1000: the compiled default configuration (1 ms
        // period), the LWR4 models, status every 10 ticks; built in place (no 98 KB
        // temporary on the stack). The host uploads the trial's configuration.
        Node::place(slot, ArmModel::lwr4(), ArmModel::lwr4(), 10, boot, key).ok()
    }

    #[entry]
    fn main() -> ! {
        let Some(mut p) = cortex_m::Peripherals::take() else {
            debug::exit(debug::EXIT_FAILURE);
            loop {}
        };
        p.SYST.set_clock_source(SystClkSource::Core);
        p.SYST.set_reload(SYST_MASK);
        p.SYST.clear_current();
        p.SYST.enable_counter();

        let cal = calibrate();
        let milli = if cal > 0 {
            CALIBRATION_NOPS * 1000 / cal
        } else {
            0
        };
        let key = crate::key::provisioned();
        let boot = boot();
        hprintln!(
            "vf-pil board={} boot={} key={} instr_per_count_milli={}",
            env!("VF_BOARD"),
            boot,
            if key.is_some() {
                "provisioned"
            } else {
                "none (every authenticated frame is rejected)"
            },
            milli
        );
        // SAFETY: the only access to NODE, once.
        let slot = unsafe { &mut *(&raw mut NODE) };
        let Some(node) = place_node(slot, boot, key.as_ref()) else {
            hprintln!("vf-pil: controller construction failed");
            debug::exit(debug::EXIT_FAILURE);
            loop {}
        };
        let uart = Uart::init(lanes());
        hprintln!("vf-pil lanes={}", uart.lanes);
        run(node, milli, uart);
    }

    fn run(node: &mut Node, milli: u32, mut uart: Uart) -> ! {
        let mut clock = Clock {
            last: SYST::get_current(),
            total: 0,
        };
        let mut dec = Decoder::new();
        let mut gate = Lockstep::new();
        let mut q = OutQueue::new();
        let mut between = Between::default();
        let mut tick_stats = Stats::new();
        let mut rx_stats = Stats::new();
        let (mut rx_frames, mut tx_frames, mut ticks, mut overflow) = (0u64, 0u64, 0u64, 0u64);
        let mut last_activity_us = 0u64;
        let mut last_now_us = 0u64;
        hprintln!("pil-ready");
        loop {
            let Some(b) = uart.read() else {
                backoff();
                // Between frames: the announcement, on the SysTick clock.
                let now = clock.now_us();
                let quiet = now.saturating_sub(last_activity_us) >= ANNOUNCE_PERIOD_US;
                let mut out = |f: &Frame| {
                    if q.push(*f).is_err() {
                        overflow += 1;
                        Uart::send(f);
                    }
                };
                if quiet {
                    last_activity_us = now;
                    node.announce(&mut out);
                } else {
                    node.idle(&mut out);
                }
                tx_frames += u64::from(flush(&mut q));
                continue;
            };
            let f = match dec.feed(b) {
                None | Some(Err(_)) => continue,
                Some(Ok(Packet::Control(Control::End))) => break,
                Some(Ok(Packet::Frame(f))) => f,
            };
            rx_frames += 1;
            between.frames += 1;
            match u16::try_from(f.id()).ok().and_then(MessageKind::from_id) {
                Some(MessageKind::VisionExpert) => between.vision_frames += 1,
                Some(MessageKind::VisionFrameEnd) => between.frame_end = true,
                Some(MessageKind::TableCommit) => between.commits += 1,
                _ => {}
            }
            let now_us = gate.now_us();
            last_now_us = now_us;
            let (c, ev) = counts(|| {
                let mut out = |f: &Frame| {
                    if q.push(*f).is_err() {
                        overflow += 1;
                        Uart::send(f);
                    }
                };
                node.receive(&f, now_us, &mut out)
            });
            between.receive_counts = between.receive_counts.saturating_add(c);
            tx_frames += u64::from(flush(&mut q));
            let releases = gate.on_event(ev);
            for r in releases {
                let uploads_before = node.counters().uploads_ok;
                let (c, ()) = counts(|| {
                    let mut out = |f: &Frame| {
                        if q.push(*f).is_err() {
                            overflow += 1;
                            Uart::send(f);
                        }
                    };
                    node.tick(r.time_us, &mut out);
                });
                tx_frames += u64::from(flush(&mut q));
                // The node reports it in its LoopTiming frames (not used by this summary).
                node.record_tick_cost(
                    u32::try_from(instr(u64::from(c), milli)).unwrap_or(u32::MAX),
                    TICK_BUDGET_INSTRUCTIONS,
                    CostUnit::Instructions,
                );
                last_now_us = r.time_us;
                let o = node.last_outputs();
                let w = Worst {
                    counts: c,
                    tick: r.tick,
                    time_us: r.time_us,
                    ctx: between,
                    experts: node.controller().experts().len(),
                    flags: o.status.flags,
                    safe: o.status.mode == Mode::Safe,
                    uploads_ok_delta: node.counters().uploads_ok.saturating_sub(uploads_before),
                };
                let idx = ticks as usize;
                // SAFETY: only this loop touches the cost arrays; `idx` is checked.
                unsafe {
                    if let Some(s) = (*(&raw mut TICK_COSTS)).get_mut(idx) {
                        *s = c;
                    }
                    if let Some(s) = (*(&raw mut RECEIVE_COSTS)).get_mut(idx) {
                        *s = between.receive_counts;
                    }
                }
                record(&mut tick_stats, c, &w);
                let mut wr = w;
                wr.counts = between.receive_counts;
                record(&mut rx_stats, between.receive_counts, &wr);
                ticks += 1;
                between = Between::default();
                last_activity_us = clock.now_us();
            }
        }
        // The end marker: the safe state, as vf-firmware on SIGTERM, then the report.
        let mut out = |f: &Frame| {
            if q.push(*f).is_err() {
                overflow += 1;
                Uart::send(f);
            }
        };
        node.shutdown(last_now_us, &mut out);
        tx_frames += u64::from(flush(&mut q));
        let sc = *dec.counters();
        hprintln!(
            "pil-end ticks={} rx_frames={} tx_frames={} serial_ok={} serial_errors={} bad_cobs={} bad_crc={} bad_length={} bad_flags={} bad_id={} queue_overflow={} frame_errors={} auth_accepted={} auth_rejected={} instr_per_count_milli={} kept={}",
            ticks,
            rx_frames,
            tx_frames,
            sc.ok,
            sc.errors(),
            sc.bad_cobs,
            sc.bad_crc,
            sc.bad_length,
            sc.bad_flags,
            sc.bad_id,
            overflow,
            node.wire_counters().errors(),
            node.auth_counters().accepted,
            node.auth_counters().rejected(),
            milli,
            (ticks as usize).min(KEEP)
        );
        let kept = (ticks as usize).min(KEEP);
        // SAFETY: the loop is over; nothing else touches the arrays.
        let (tc, rc) = unsafe {
            (
                (*(&raw mut TICK_COSTS)).get_mut(..kept).unwrap_or(&mut []),
                (*(&raw mut RECEIVE_COSTS))
                    .get_mut(..kept)
                    .unwrap_or(&mut []),
            )
        };
        report("tick", tc, &tick_stats, milli, TICK_BIN);
        report("receive", rc, &rx_stats, milli, RECEIVE_BIN);
        let (used, region) = stack_high_water();
        hprintln!("pil-stack used={} region={}", used, region);
        hprintln!("pil-done");
        debug::exit(debug::EXIT_SUCCESS);
        loop {}
    }

    fn record(s: &mut Stats, c: u32, w: &Worst) {
        s.n += 1;
        s.sum += u64::from(c);
        if c > s.worst.counts || s.n == 1 {
            s.worst = *w;
        }
    }

    fn instr(counts: u64, milli: u32) -> u64 {
        counts * u64::from(milli) / 1000
    }

    /// The `q`-quantile (per mille) of sorted `v` (nearest rank).
    fn quantile(v: &[u32], per_mille: usize) -> u32 {
        if v.is_empty() {
            return 0;
        }
        let rank = (v.len() * per_mille).div_ceil(1000).max(1);
        v.get(rank - 1).copied().unwrap_or(0)
    }

    fn report(kind: &str, v: &mut [u32], s: &Stats, milli: u32, bin: u32) {
        v.sort_unstable();
        let q = |pm| instr(u64::from(quantile(v, pm)), milli);
        hprintln!(
            "pil-timing kind={} n={} max={} p50={} p99={} p999={} mean={}",
            kind,
            s.n,
            instr(u64::from(s.worst.counts), milli),
            q(500),
            q(990),
            q(999),
            instr(s.sum / s.n.max(1), milli)
        );
        let w = &s.worst;
        hprintln!(
            "pil-worst kind={} tick={} time_us={} instructions={} frames={} vision_frames={} camera_frame={} commits={} uploads_ok={} experts={} vision_active={} trajectory_active={} guides_active={} safe={} receive_instructions={}",
            kind,
            w.tick,
            w.time_us,
            instr(u64::from(w.counts), milli),
            w.ctx.frames,
            w.ctx.vision_frames,
            u8::from(w.ctx.frame_end),
            w.ctx.commits,
            w.uploads_ok_delta,
            w.experts,
            u8::from(w.flags & flags::VISION_ACTIVE != 0),
            u8::from(w.flags & flags::TRAJECTORY_ACTIVE != 0),
            u8::from(w.flags & flags::GUIDES_ACTIVE != 0),
            u8::from(w.safe),
            instr(u64::from(w.ctx.receive_counts), milli)
        );
        // Histogram: bins of `bin` instructions, nonzero bins only, `lo:count`.
        hprint!("pil-hist kind={} width={}", kind, bin);
        let mut i = 0;
        while i < v.len() {
            let b =
                (instr(u64::from(v.get(i).copied().unwrap_or(0)), milli) / u64::from(bin)) as u32;
            let mut n = 0;
            while i < v.len()
                && (instr(u64::from(v.get(i).copied().unwrap_or(0)), milli) / u64::from(bin)) as u32
                    == b
            {
                n += 1;
                i += 1;
            }
            hprint!(" {}:{}", b * bin, n);
        }
        hprintln!("");
    }

    #[panic_handler]
    fn panic(info: &PanicInfo) -> ! {
        hprintln!("PANIC {}", info);
        debug::exit(debug::EXIT_FAILURE);
        loop {}
    }
}
