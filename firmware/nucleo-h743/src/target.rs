//! The board: clocks, FDCAN1, the executors, the loop, the watchdog (target only).
//!
//! Contexts, highest priority first (NVIC priorities, lower number = higher):
//!
//! | context | priority | what |
//! |---|---|---|
//! | FDCAN1 IT0 (embassy's handler) | P1 | wakes the receive and transmit tasks |
//! | I/O executor (`InterruptExecutor` on the unused UART4 vector) | P2 | `rx_task`: the 3-deep hardware RX FIFOs into a 64-frame queue; `tx_task`: torque commands first, then the rest, into the FDCAN's transmit queue (priority mode) |
//! | TIM2 (embassy-time driver) | P3 | the alarm of the next deadline |
//! | tick executor (`InterruptExecutor` on the unused UART5 vector) | P4 | `tick_task`: the 1 kHz loop of `firmware/linux`'s realtime mode — drain the receive queue into `Node::receive`, bus health into `Node::set_bus_health`, `Node::tick`, overruns, IWDG |
//! | thread mode | — | `wfi` |
//!
//! The node is touched by the tick task only, so it needs no lock; the queues between the
//! contexts are embassy-sync channels (critical-section mutex).

use core::mem::MaybeUninit;
use core::sync::atomic::{AtomicBool, AtomicU32, Ordering};

use cortex_m::peripheral::DWT;
use cortex_m_rt::entry;
use defmt::{error, info, warn};
use defmt_rtt as _;
use embassy_executor::InterruptExecutor;
use embassy_futures::select::{Either, select};
use embassy_stm32::can::config::{
    DataBitTiming, FrameTransmissionConfig, GlobalFilter, NominalBitTiming, TxBufferMode,
};
use embassy_stm32::can::frame::{FdFrame, Header};
use embassy_stm32::can::{self, CanConfigurator, CanRx, CanTx, OperatingMode};
use embassy_stm32::interrupt;
use embassy_stm32::interrupt::{InterruptExt, Priority};
use embassy_stm32::peripherals::{self, IWDG1};
use embassy_stm32::rng::{self, Rng};
use embassy_stm32::wdg::IndependentWatchdog;
use embassy_stm32::{Config, bind_interrupts, pac, rcc};
use embassy_sync::blocking_mutex::raw::CriticalSectionRawMutex;
use embassy_sync::channel::Channel;
use embassy_time::{Instant, Timer};
use embedded_can::{ExtendedId, Id, StandardId};

use firmware::node::Node;
use firmware_nucleo_h743::bittiming::{self, BitTiming, FdTiming};
use firmware_nucleo_h743::frame::{Parts, TxClass, tx_class};
use firmware_nucleo_h743::schedule::Schedule;
use firmware_nucleo_h743::watchdog::FeedPolicy;
use firmware_nucleo_h743::{
    PERIOD_US, STATUS_DIVIDER, WATCHDOG_LATE_LIMIT, WATCHDOG_TIMEOUT_US, boot, clocks, cost, health,
};
use shared::frame::Frame;
use shared::kinematics::ArmModel;
use shared::wire::messages::CostUnit;
use shared::wire::secoc::{KEY_LEN, Key};

bind_interrupts!(struct Irqs {
    FDCAN1_IT0 => can::IT0InterruptHandler<peripherals::FDCAN1>;
    FDCAN1_IT1 => can::IT1InterruptHandler<peripherals::FDCAN1>;
    RNG => rng::InterruptHandler<peripherals::RNG>;
});

static EXECUTOR_IO: InterruptExecutor = InterruptExecutor::new();
static EXECUTOR_TICK: InterruptExecutor = InterruptExecutor::new();

#[interrupt]
unsafe fn UART4() {
    // SAFETY: the vector of the I/O executor, which was started on UART4 (nothing else uses
    // the UART).
    unsafe { EXECUTOR_IO.on_interrupt() }
}

#[interrupt]
unsafe fn UART5() {
    // SAFETY: as above, for the tick executor.
    unsafe { EXECUTOR_TICK.on_interrupt() }
}

/// Received frames waiting for the next tick (64: more than a camera frame's share of one
/// period at 5 Mbit/s).
static RX: Channel<CriticalSectionRawMutex, Frame, RX_CAPACITY> = Channel::new();
/// The receive queue's length.
const RX_CAPACITY: usize = 64;
/// Torque commands waiting for the transmit queue (served first).
static TX_TORQUE: Channel<CriticalSectionRawMutex, Frame, 4> = Channel::new();
/// Every other frame the node sends.
static TX_BULK: Channel<CriticalSectionRawMutex, Frame, 32> = Channel::new();

/// The node's slot: about 98 KB, a static in AXI SRAM (`memory.x`, section `.axisram`, not
/// zeroed at reset: `Node::place` writes every field), never a stack value.
#[unsafe(link_section = ".axisram.node")]
static mut NODE: MaybeUninit<Node> = MaybeUninit::uninit();
/// Set when the slot has been handed out (once).
static NODE_TAKEN: AtomicBool = AtomicBool::new(false);

/// Frames lost because the receive queue was full.
static RX_DROPPED: AtomicU32 = AtomicU32::new(0);
/// Received frames the project cannot represent (remote frames, bad lengths).
static RX_INVALID: AtomicU32 = AtomicU32::new(0);
/// Protocol errors the FDCAN reported on receive (FDCAN_PSR.LEC/DLEC).
static BUS_ERRORS: AtomicU32 = AtomicU32::new(0);
/// Torque commands written while the hardware queue was full: each displaced a pending
/// lower-priority frame (embassy-stm32 0.6 returns a displaced frame only when it is a
/// classic one; a displaced FD frame is lost).
static TX_DISPLACED: AtomicU32 = AtomicU32::new(0);

unsafe extern "C" {
    /// The first 16 bytes of the key sector (`memory.x`).
    static __vf_key: [u8; KEY_LEN];
}

/// The provisioned key (`firmware/cortex-m/src/key.rs`: all `0xFF` or all zero is none).
fn provisioned_key() -> Option<Key> {
    // SAFETY: `__vf_key` is the start of the KEY flash region, 16 readable bytes the program
    // never writes; any bit pattern is a valid `[u8; 16]`.
    let bytes = unsafe { core::ptr::read_volatile(&raw const __vf_key) };
    boot::key_from_region(bytes)
}

/// The clock tree of [`clocks`].
fn clock_config() -> Config {
    use rcc::{
        AHBPrescaler, APBPrescaler, Hse, HseMode, Hsi48Config, Pll, PllDiv, PllMul, PllPreDiv,
        PllSource, Sysclk, VoltageScale, mux,
    };
    let mut c = Config::default();
    c.rcc.hse = Some(Hse {
        freq: embassy_stm32::time::Hertz(clocks::HSE_HZ),
        mode: HseMode::Bypass,
    });
    c.rcc.hsi48 = Some(Hsi48Config {
        sync_from_usb: false,
    });
    c.rcc.pll1 = Some(Pll {
        source: PllSource::HSE,
        prediv: PllPreDiv::DIV1,
        mul: PllMul::MUL100,
        fracn: None,
        divp: Some(PllDiv::DIV2),
        divq: Some(PllDiv::DIV10),
        divr: None,
    });
    c.rcc.sys = Sysclk::PLL1_P;
    c.rcc.d1c_pre = AHBPrescaler::DIV1;
    c.rcc.ahb_pre = AHBPrescaler::DIV2;
    c.rcc.apb1_pre = APBPrescaler::DIV2;
    c.rcc.apb2_pre = APBPrescaler::DIV2;
    c.rcc.apb3_pre = APBPrescaler::DIV2;
    c.rcc.apb4_pre = APBPrescaler::DIV2;
    c.rcc.voltage_scale = VoltageScale::Scale1;
    c.rcc.mux.fdcansel = mux::Fdcansel::PLL1_Q;
    c.rcc.mux.rngsel = mux::Rngsel::HSI48;
    c
}

fn nominal(t: &BitTiming) -> Option<NominalBitTiming> {
    Some(NominalBitTiming {
        prescaler: core::num::NonZeroU16::new(u16::try_from(t.prescaler).ok()?)?,
        seg1: core::num::NonZeroU8::new(u8::try_from(t.seg1).ok()?)?,
        seg2: core::num::NonZeroU8::new(u8::try_from(t.seg2).ok()?)?,
        sync_jump_width: core::num::NonZeroU8::new(u8::try_from(t.sjw).ok()?)?,
    })
}

fn data(t: &BitTiming) -> Option<DataBitTiming> {
    Some(DataBitTiming {
        // Ignored by embassy-stm32 0.6 (it never writes FDCAN_DBTP.TDC or FDCAN_TDCR):
        // `enable_tdc` does it.
        transceiver_delay_compensation: true,
        prescaler: core::num::NonZeroU16::new(u16::try_from(t.prescaler).ok()?)?,
        seg1: core::num::NonZeroU8::new(u8::try_from(t.seg1).ok()?)?,
        seg2: core::num::NonZeroU8::new(u8::try_from(t.seg2).ok()?)?,
        sync_jump_width: core::num::NonZeroU8::new(u8::try_from(t.sjw).ok()?)?,
    })
}

/// Transmitter delay compensation for the data phase (RM0433 FDCAN_DBTP.TDC, FDCAN_TDCR),
/// which embassy-stm32 0.6 does not set: back into INIT with CCE (nothing has been sent yet),
/// TDCO = the data phase's sample point in kernel clocks, TDCF = 0, out of INIT.
fn enable_tdc(offset: u32) {
    let r = pac::FDCAN1;
    r.cccr().modify(|w| w.set_init(true));
    while !r.cccr().read().init() {}
    r.cccr().modify(|w| w.set_cce(true));
    r.tdcr().write(|w| {
        w.set_tdco(offset as u8);
        w.set_tdcf(0);
    });
    r.dbtp().modify(|w| w.set_tdc(true));
    r.cccr().modify(|w| {
        w.set_cce(false);
        w.set_init(false);
    });
    while r.cccr().read().init() {}
}

/// The HAL's frame for one of ours.
fn to_fd(f: &Frame) -> Option<FdFrame> {
    let p = Parts::of(f);
    let id: Id = if p.extended {
        ExtendedId::new(p.id)?.into()
    } else {
        StandardId::new(u16::try_from(p.id).ok()?)?.into()
    };
    let header = if p.fd {
        Header::new_fd(id, p.len, false, p.brs)
    } else {
        Header::new(id, p.len, false)
    };
    FdFrame::new(header, p.payload()).ok()
}

/// Ours for one the HAL received (`None`: a remote frame or one `Frame` cannot hold).
fn from_fd(f: &FdFrame) -> Option<Frame> {
    let h = f.header();
    if h.rtr() {
        return None;
    }
    let (id, extended) = match h.id() {
        Id::Standard(s) => (u32::from(s.as_raw()), false),
        Id::Extended(e) => (e.as_raw(), true),
    };
    let mut p = Parts {
        id,
        extended,
        fd: h.fdcan(),
        brs: h.bit_rate_switching(),
        len: 0,
        data: [0; 64],
    };
    let d = f.data();
    p.data.get_mut(..d.len())?.copy_from_slice(d);
    p.len = u8::try_from(d.len()).ok()?;
    p.frame()
}

/// True while the FDCAN's transmit queue has no free buffer.
fn tx_queue_full() -> bool {
    pac::FDCAN1.txfqs().read().tfqf()
}

#[embassy_executor::task]
async fn rx_task(mut rx: CanRx<'static>) {
    loop {
        match rx.read_fd().await {
            Ok(env) => {
                let (f, _ts) = env.parts();
                match from_fd(&f) {
                    Some(frame) => {
                        if RX.try_send(frame).is_err() {
                            RX_DROPPED.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                    None => {
                        RX_INVALID.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
            Err(_) => {
                BUS_ERRORS.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// Waits for the next frame to send: a torque command whenever one waits.
async fn next_frame() -> Frame {
    if let Ok(f) = TX_TORQUE.try_receive() {
        return f;
    }
    match select(TX_TORQUE.receive(), TX_BULK.receive()).await {
        Either::First(f) | Either::Second(f) => f,
    }
}

#[embassy_executor::task]
async fn tx_task(mut tx: CanTx<'static>) {
    loop {
        let f = next_frame().await;
        let Some(fd) = to_fd(&f) else { continue };
        match tx_class(&f) {
            TxClass::Torque => {
                // Priority: a full queue gives up its lowest-priority pending frame.
                let full = tx_queue_full();
                let displaced = tx.write_fd(&fd).await;
                if full {
                    TX_DISPLACED.fetch_add(1, Ordering::Relaxed);
                }
                if let Some(d) = displaced.as_ref().and_then(from_fd) {
                    let _ = TX_BULK.try_send(d);
                }
            }
            TxClass::Bulk => {
                // Never displace another frame of ours: wait for a free buffer, sending any
                // torque command that arrives meanwhile.
                while tx_queue_full() {
                    if let Ok(t) = TX_TORQUE.try_receive()
                        && let Some(tfd) = to_fd(&t)
                    {
                        TX_DISPLACED.fetch_add(1, Ordering::Relaxed);
                        let _ = tx.write_fd(&tfd).await;
                    } else {
                        Timer::after_micros(20).await;
                    }
                }
                let _ = tx.write_fd(&fd).await;
            }
        }
    }
}

/// The node's output: each frame into its transmit queue; a full queue is a refused send.
fn enqueue(f: &Frame, refused: &mut u32) {
    let ok = match tx_class(f) {
        TxClass::Torque => TX_TORQUE.try_send(*f).is_ok(),
        TxClass::Bulk => TX_BULK.try_send(*f).is_ok(),
    };
    if !ok {
        *refused += 1;
    }
}

/// The bus health from FDCAN_PSR and FDCAN_ECR.
fn bus_health() -> shared::bus::BusHealth {
    let r = pac::FDCAN1;
    let psr = r.psr().read();
    let ecr = r.ecr().read();
    health::from_status(psr.bo(), psr.ep(), ecr.tec(), ecr.rec())
}

/// The loop of `firmware/linux`'s realtime mode on the hardware timer.
#[embassy_executor::task]
async fn tick_task(node: &'static mut Node, mut wdg: IndependentWatchdog<'static, IWDG1>) {
    let mut sched = Schedule::new(Instant::now().as_micros(), PERIOD_US);
    let mut feed = FeedPolicy::new(WATCHDOG_LATE_LIMIT);
    let mut costs = cost::TickCost::new();
    let mut ticks: u64 = 0;
    wdg.unleash();
    loop {
        Timer::at(Instant::from_micros(sched.deadline())).await;
        let now_us = Instant::now().as_micros();
        let c0 = DWT::cycle_count();
        let mut refused = 0u32;
        // What is queued now, at most one queue's worth: frames that keep arriving while
        // these are verified wait for the next period instead of starving the tick.
        for _ in 0..RX_CAPACITY {
            let Ok(f) = RX.try_receive() else { break };
            node.receive(&f, now_us, &mut |o: &Frame| enqueue(o, &mut refused));
        }
        // After the receives, before the tick that acts on it.
        node.set_bus_health(bus_health());
        let c1 = DWT::cycle_count();
        node.tick(now_us, &mut |o: &Frame| enqueue(o, &mut refused));
        let c2 = DWT::cycle_count();
        for _ in 0..refused {
            node.note_tx_error();
        }
        // The node's LoopTiming (on the wire): the cost of Node::tick, as vf-firmware and the
        // QEMU images report it. The board's own histogram (the defmt log): the whole
        // period's work, receives (MAC verification) included.
        node.record_tick_cost(
            cost::elapsed(c1, c2),
            clocks::BUDGET_CYCLES,
            CostUnit::Cycles,
        );
        costs.record(cost::elapsed(c0, c2), clocks::BUDGET_CYCLES);
        let outcome = sched.finish(Instant::now().as_micros());
        if !outcome.in_time {
            node.note_overrun();
        }
        if feed.after_tick(outcome.in_time, outcome.skipped) {
            wdg.pet();
        } else if feed.latched() && feed.counts().1 == 1 {
            error!(
                "{} late periods in a row: the IWDG is no longer fed (reset in {} us)",
                feed.late_run(),
                WATCHDOG_TIMEOUT_US
            );
        }
        ticks += 1;
        if ticks.is_multiple_of(10_000) {
            info!(
                "ticks={} period cycles max={} over_budget={} bins={} misses={} rx_dropped={} rx_invalid={} bus_errors={} tx_displaced={} safe_reasons={:#x}",
                ticks,
                costs.max,
                costs.over_budget,
                costs.bins,
                sched.misses(),
                RX_DROPPED.load(Ordering::Relaxed),
                RX_INVALID.load(Ordering::Relaxed),
                BUS_ERRORS.load(Ordering::Relaxed),
                TX_DISPLACED.load(Ordering::Relaxed),
                node.safe_reasons()
            );
        }
    }
}

/// A 32-bit nonzero boot value from the RNG (`None`: the RNG failed every attempt).
fn boot_value(rng: &mut Rng<'static, peripherals::RNG>) -> Option<u32> {
    let words = (0..boot::BOOT_ATTEMPTS).map(|_| {
        let mut b = [0u8; 4];
        embassy_futures::block_on(rng.async_fill_bytes(&mut b))
            .ok()
            .map(|()| u32::from_le_bytes(b))
    });
    boot::boot_value(words)
}

/// The node, built in its static slot by `Node::place` (in place: no ~98 KB temporary on the
/// stack), with the two LWR4 arm models and the compiled default configuration.
fn build_node(boot: u32, key: Option<&Key>) -> &'static mut Node {
    if NODE_TAKEN.swap(true, Ordering::AcqRel) {
        halt("the node slot was taken twice");
    }
    // SAFETY: the only reference to NODE ever made (NODE_TAKEN guards it), for the rest of
    // the program.
    let Some(slot) = (unsafe { (&raw mut NODE).as_mut() }) else {
        halt("no node slot")
    };
    match Node::place(
        slot,
        ArmModel::lwr4(),
        ArmModel::lwr4(),
        STATUS_DIVIDER,
        boot,
        key,
    ) {
        Ok(node) => node,
        Err(_) => halt("the default controller configuration was refused"),
    }
}

/// Stops here for good (the IWDG is not running yet, so the MCU stays put with the FDCAN
/// silent: the drives see no torque commands and hold their safe state).
fn halt(why: &str) -> ! {
    error!("halted: {}", why);
    loop {
        cortex_m::asm::wfi();
    }
}

#[entry]
fn main() -> ! {
    let Some(mut cp) = cortex_m::Peripherals::take() else {
        halt("core peripherals taken twice")
    };
    cp.SCB.enable_icache();
    cp.SCB.enable_dcache(&mut cp.CPUID);
    cp.DCB.enable_trace();
    DWT::unlock();
    cp.DWT.enable_cycle_counter();

    let p = embassy_stm32::init(clock_config());
    info!("vf-nucleo-h743: sysclk {} Hz", clocks::SYSCLK_HZ);

    // The key and the boot value.
    let mut rng = Rng::new(p.RNG, Irqs);
    let boot = boot_value(&mut rng);
    let key = match boot {
        Some(_) => provisioned_key(),
        None => {
            error!("the RNG gave no boot value: running without a key (every command rejected)");
            None
        }
    };
    let boot = boot.unwrap_or(1);
    match &key {
        Some(k) => info!(
            "key provisioned, check value {:#06x}; boot {:#010x}",
            k.check(),
            boot
        ),
        None => warn!("no key in the key sector: the node rejects every command (NO_KEY)"),
    }

    let node = build_node(boot, key.as_ref());

    // FDCAN1 on PD0 (RX) / PD1 (TX), bit timing from the kernel clock the RCC reports.
    let kernel_hz = rcc::frequency::<peripherals::FDCAN1>().0;
    if kernel_hz != clocks::FDCAN_HZ {
        warn!(
            "FDCAN kernel clock {} Hz, expected {} Hz",
            kernel_hz,
            clocks::FDCAN_HZ
        );
    }
    let timing: FdTiming = match bittiming::fd_timing(
        kernel_hz,
        bittiming::NOMINAL_BPS,
        bittiming::NOMINAL_SP,
        bittiming::DATA_BPS,
        bittiming::DATA_SP,
    ) {
        Ok(t) => t,
        Err(_) => halt("no CAN FD bit timing for this kernel clock"),
    };
    let (Some(nbt), Some(dbt)) = (nominal(&timing.nominal), data(&timing.data)) else {
        halt("bit timing outside the driver's fields")
    };
    info!(
        "FDCAN1 {} Hz: nominal brp {} seg1 {} seg2 {} sjw {}, data brp {} seg1 {} seg2 {} sjw {}, tdco {}",
        kernel_hz,
        timing.nominal.prescaler,
        timing.nominal.seg1,
        timing.nominal.seg2,
        timing.nominal.sjw,
        timing.data.prescaler,
        timing.data.seg1,
        timing.data.seg2,
        timing.data.sjw,
        timing.tdc_offset
    );
    let mut cfg = CanConfigurator::new(p.FDCAN1, p.PD0, p.PD1, Irqs);
    let config = cfg
        .config()
        .set_nominal_bit_timing(nbt)
        .set_data_bit_timing(dbt)
        .set_frame_transmit(FrameTransmissionConfig::AllowFdCanAndBRS)
        .set_tx_buffer_mode(TxBufferMode::Priority)
        .set_global_filter(GlobalFilter::default())
        .set_automatic_retransmit(true)
        .set_automatic_bus_off_recovery(true);
    cfg.set_config(config);
    let can = cfg.start(OperatingMode::NormalOperationMode);
    enable_tdc(timing.tdc_offset);
    let (tx, rx, _props) = can.split();

    let wdg = IndependentWatchdog::new(p.IWDG1, WATCHDOG_TIMEOUT_US);
    // Debug builds: the IWDG stops while the core is halted under the probe (DBGMCU
    // APB4FZ1.IWDG1), so a breakpoint does not reset the board. Release builds leave it
    // running: a halted core is a stalled loop.
    #[cfg(debug_assertions)]
    pac::DBGMCU.apb4fzr1().modify(|w| w.set_iwdg1(true));

    // Priorities: FDCAN IT0 above the I/O executor above the time driver above the tick.
    interrupt::FDCAN1_IT0.set_priority(Priority::P1);
    interrupt::FDCAN1_IT1.set_priority(Priority::P1);
    interrupt::UART4.set_priority(Priority::P2);
    interrupt::TIM2.set_priority(Priority::P3);
    interrupt::UART5.set_priority(Priority::P4);
    let io = EXECUTOR_IO.start(interrupt::UART4);
    let tick = EXECUTOR_TICK.start(interrupt::UART5);
    match (rx_task(rx), tx_task(tx), tick_task(node, wdg)) {
        (Ok(r), Ok(t), Ok(k)) => {
            io.spawn(r);
            io.spawn(t);
            tick.spawn(k);
        }
        _ => halt("a task could not be spawned"),
    }
    info!("running: 1 kHz tick, IWDG {} us", WATCHDOG_TIMEOUT_US);
    loop {
        cortex_m::asm::wfi();
    }
}

/// Debug builds: panic-probe prints the panic over defmt and stops the core under the probe.
#[cfg(debug_assertions)]
use panic_probe as _;

/// Release builds: a panic resets the MCU at once. While it restarts the FDCAN is silent, so
/// the drives' own command timeout holds the arms; the node comes back unconfigured, in its
/// safe state, with a new boot value (every frame signed before the reset is stale).
#[cfg(all(not(debug_assertions), not(feature = "nopanic-check")))]
#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    cortex_m::interrupt::disable();
    defmt::error!("panic: resetting");
    cortex_m::peripheral::SCB::sys_reset()
}

/// The link-time no-panic check (feature `nopanic-check`, release): the handler calls a
/// function that does not exist, so the link fails while any panic call site survives.
#[cfg(all(not(debug_assertions), feature = "nopanic-check"))]
#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    unsafe extern "C" {
        fn __vf_board_can_panic() -> !;
    }
    // SAFETY: never linked; the link fails if this is reachable.
    unsafe { __vf_board_can_panic() }
}
