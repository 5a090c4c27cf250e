//! `vf-golden`: the firmware core on a Cortex-M, checked and timed.
//!
//! 1. Replays the golden scenario (`firmware/golden/inputs.bin`, embedded) through
//!    [`firmware::golden::replay_with`] and prints the hash of every output bit over
//!    semihosting; compares it with `firmware/golden/expected.txt` (the host's result).
//! 2. Reports the stack high-water mark of that run: cortex-m-rt's `paint-stack` filled the
//!    stack with `0xCCCC_CCCC` before `main`; the lowest overwritten word is the deepest the
//!    stack went.
//! 3. Runs the timing sweep ([`firmware::sweep`]) and prints, per scenario, the maximum and
//!    mean SysTick counts per tick, converted to instructions with a calibration run of
//!    4,000 `nop`s. Under QEMU with `-icount shift=0` the SysTick advances once per fixed
//!    number of *instructions* (40 on mps2 at 25 MHz), so these are exact, deterministic
//!    instruction counts at a resolution of one SysTick count. On real silicon the same
//!    numbers are core cycles (SysTick on the processor clock).
//! 4. Measures what authentication costs (`secoc_cost`): the node receiving the signed frames
//!    of the 16-expert scenario and ticking, and the same frames through a verifying and a
//!    non-verifying decoder, with the key provisioned in the `.vf_key` flash section (`key`);
//!    without a key it says so and skips this.
//! 5. Exits through semihosting: status 0 when the hash matched, 1 otherwise.
//!
//! ```sh
//! qemu-system-arm -M mps2-an386 -nographic -semihosting-config enable=on,target=native \
//!     -icount shift=0 -kernel target/deploy/mps2-an386/vf-golden.elf
//! ```
//! On the host the binary is a stub so that `cargo build --workspace` links.
#![cfg_attr(target_os = "none", no_std, no_main)]

#[cfg(not(target_os = "none"))]
fn main() {
    eprintln!("vf-golden is a Cortex-M image: build it with scripts/deploy-build.sh");
}

#[cfg(target_os = "none")]
mod key;
#[cfg(target_os = "none")]
mod measure;
#[cfg(all(
    target_os = "none",
    any(feature = "mps2-an386", feature = "mps2-an500")
))]
mod secoc_cost;

#[cfg(target_os = "none")]
mod image {
    use core::mem::MaybeUninit;
    use core::panic::PanicInfo;

    use crate::measure::{CALIBRATION_NOPS, PAINT, SYST_MASK, calibrate, counts, stack_high_water};
    use cortex_m::peripheral::syst::SystClkSource;
    use cortex_m_rt::entry;
    use cortex_m_semihosting::{debug, hprintln};
    use firmware::Controller;
    use firmware::golden;
    use firmware::node::Node;
    use firmware::sweep::{self, EXPERT_COUNTS, Scenario};
    use shared::kinematics::ArmModel;
    use shared::wire::secoc::Key;

    /// The golden scenario, embedded (the same bytes the host test replays).
    static INPUTS: &[u8] = include_bytes!("../../golden/inputs.bin");
    /// The host's result for it.
    static EXPECTED: &str = include_str!("../../golden/expected.txt");

    /// Paints the free stack below the current stack pointer again (the region the next call
    /// will use), so that the following [`stack_high_water`] measures that call alone.
    #[inline(never)]
    fn repaint_below_sp() -> usize {
        let sp = cortex_m::register::msp::read() as usize;
        let (bottom, _) = crate::measure::stack_region();
        // 64 bytes of headroom for this function's own frame.
        let mut p = bottom;
        while p + 64 < sp {
            // SAFETY: below the stack pointer nothing is live (no interrupts are enabled),
            // and [bottom, sp) lies inside the stack region.
            unsafe { core::ptr::write_volatile(p as *mut u32, PAINT) };
            p += 4;
        }
        sp
    }

    /// The node (≈ 100 KB with its controller) in static memory, built in place
    /// ([`Node::place`]): the golden run and the sweep drive its controller, the
    /// authentication cost its receive path, so the image needs one such static, not two, and
    /// no construction passes it through the stack.
    static mut NODE: MaybeUninit<Node> = MaybeUninit::uninit();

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

        hprintln!("vf-golden board={}", env!("VF_BOARD"));
        let cal = calibrate();
        // Instructions per SysTick count, in 1/1000 (40.000 on mps2 under -icount shift=0).
        let milli = if cal > 0 {
            CALIBRATION_NOPS * 1000 / cal
        } else {
            0
        };
        hprintln!(
            "calibration nops={} counts={} instr_per_count_milli={}",
            CALIBRATION_NOPS,
            cal,
            milli
        );
        let (empty, ()) = counts(|| ());
        hprintln!("overhead counts={}", empty);

        let key = crate::key::provisioned();
        // SAFETY: the only access to NODE, once, before anything else uses it.
        let slot: &'static mut MaybeUninit<Node> = unsafe { &mut *(&raw mut NODE) };
        let Some(node) = init_node(slot, key.as_ref()) else {
            hprintln!("node construction failed");
            debug::exit(debug::EXIT_FAILURE);
            loop {}
        };
        // Stack high-water marks per phase: each phase starts on a freshly painted stack.
        let (setup_used, size) = stack_high_water();
        repaint_below_sp();
        let ok = golden_run(node.controller_mut());
        let (golden_used, _) = stack_high_water();
        hprintln!(
            "stack setup_used={} golden_used={} region={}",
            setup_used,
            golden_used,
            size
        );
        repaint_below_sp();
        #[cfg(feature = "profile")]
        profile_run(node.controller_mut(), &mut p.SYST);
        #[cfg(not(feature = "profile"))]
        sweep_run(node.controller_mut(), empty);
        let (sweep_used, _) = stack_high_water();
        #[cfg(all(
            not(feature = "profile"),
            any(feature = "mps2-an386", feature = "mps2-an500")
        ))]
        {
            repaint_below_sp();
            secoc_run(node, key.as_ref(), empty);
        }
        #[cfg(all(
            not(feature = "profile"),
            any(feature = "mps2-an386", feature = "mps2-an500")
        ))]
        let (secoc_used, _) = stack_high_water();
        #[cfg(not(all(
            not(feature = "profile"),
            any(feature = "mps2-an386", feature = "mps2-an500")
        )))]
        let secoc_used = 0;
        hprintln!(
            "stack sweep_used={} secoc_used={} total_used={} region={}",
            sweep_used,
            secoc_used,
            setup_used.max(golden_used).max(sweep_used).max(secoc_used),
            size
        );
        hprintln!("done {}", if ok { "ok" } else { "FAILED" });
        debug::exit(if ok {
            debug::EXIT_SUCCESS
        } else {
            debug::EXIT_FAILURE
        });
        loop {}
    }

    /// Builds the node into its static slot ([`Node::place`]: no by-value temporary).
    #[inline(never)]
    fn init_node(
        slot: &'static mut MaybeUninit<Node>,
        key: Option<&Key>,
    ) -> Option<&'static mut Node> {
        Node::place(slot, ArmModel::lwr4(), ArmModel::lwr4(), 10, 1, key).ok()
    }

    /// The golden scenario; prints the hash and the stack depth of the ticks alone.
    #[inline(never)]
    fn golden_run(ctl: &mut Controller) -> bool {
        let mut golden_max = 0u32;
        let mut tick_stack = 0usize;
        let res = golden::replay_with(INPUTS, ctl, |c, now, i| {
            let sp = repaint_below_sp();
            let (d, out) = counts(|| c.step(now, i));
            let (used, _) = stack_high_water();
            let (_, top) = crate::measure::stack_region();
            tick_stack = tick_stack.max(used.saturating_sub((top - sp) as u32) as usize);
            golden_max = golden_max.max(d);
            out
        });
        let expected = golden::parse_expected(EXPECTED);
        let ok = match (res, expected) {
            (Ok(s), Some((ticks, hash))) => {
                let ok = s.ticks == ticks && s.hash == hash;
                hprintln!(
                    "golden ticks={} hash={:#018x} expected={:#018x} flags_seen={:#x} {}",
                    s.ticks,
                    s.hash,
                    hash,
                    s.flags_seen,
                    if ok { "MATCH" } else { "MISMATCH" }
                );
                ok
            }
            (r, e) => {
                hprintln!("golden error: replay={:?} expected={:?}", r, e);
                false
            }
        };
        hprintln!("golden max_counts={}", golden_max);
        hprintln!("stack tick_used={}", tick_stack);
        ok
    }

    /// The authentication measurement's frames and reference decoders (static, see
    /// `secoc_cost::Bench`).
    #[cfg(all(
        not(feature = "profile"),
        any(feature = "mps2-an386", feature = "mps2-an500")
    ))]
    static mut BENCH: MaybeUninit<crate::secoc_cost::Bench> = MaybeUninit::uninit();

    /// What authentication costs: one line, or why it did not run.
    #[cfg(all(
        not(feature = "profile"),
        any(feature = "mps2-an386", feature = "mps2-an500")
    ))]
    #[inline(never)]
    fn secoc_run(node: &mut Node, key: Option<&Key>, empty: u32) {
        let Some(key) = key else {
            hprintln!("secoc key=none (nothing provisioned in .vf_key): cost not measured");
            return;
        };
        // SAFETY: the only access to BENCH, once.
        let bench = crate::secoc_cost::Bench::place(
            unsafe { &mut *(&raw mut BENCH) },
            key,
            node.freshness().boot,
        );
        let Some(scenario) = crate::secoc_cost::prepare(node, scenario_slot()) else {
            hprintln!("secoc setup failed");
            return;
        };
        let mut timed = |f: &mut dyn FnMut()| counts(f).0.saturating_sub(empty);
        let c = crate::secoc_cost::run(node, bench, scenario, key, &mut timed);
        hprintln!(
            "secoc key=provisioned check={:#06x} n=16 frames={} receive_frame_counts={} receive_noframe_counts={} tick_frame_counts={} decode_verified_counts={} decode_unverified_counts={} accepted={} rejected={}",
            key.check(),
            c.frames,
            c.receive_frame,
            c.receive_noframe,
            c.tick_frame,
            c.decode_verified,
            c.decode_unverified,
            c.accepted,
            c.rejected
        );
    }

    /// The scenario of the sweep and of the authentication cost, in static memory (its
    /// camera frame is 3.8 KB): built in place by `Scenario::place`, one at a time.
    static mut SCENARIO: MaybeUninit<Scenario> = MaybeUninit::uninit();

    /// The scenario slot. Each caller is done with the previous scenario before it asks for
    /// the slot again (the image is single-threaded and nothing keeps a scenario).
    fn scenario_slot() -> &'static mut MaybeUninit<Scenario> {
        // SAFETY: see above: no two borrows of the slot are alive at once.
        unsafe { &mut *(&raw mut SCENARIO) }
    }

    /// The timing sweep: one line per scenario.
    #[inline(never)]
    fn sweep_run(ctl: &mut Controller, empty: u32) {
        for &n in &EXPERT_COUNTS {
            // The teleoperation variants, then `guides` and `comanipulation`.
            for v in 0..sweep::ALL_VARIANTS {
                let Some(s) = Scenario::place(scenario_slot(), ctl, n, v) else {
                    hprintln!("sweep n={} v={} setup failed", n, sweep::label(v));
                    continue;
                };
                let (mut max, mut max_nf, mut sum, mut k) = (0u32, 0u32, 0u64, 0u32);
                s.run(ctl, |c, now, i, frame| {
                    let (d, _) = counts(|| c.step(now, i));
                    let d = d.saturating_sub(empty);
                    max = max.max(d);
                    if !frame {
                        max_nf = max_nf.max(d);
                    }
                    sum += u64::from(d);
                    k += 1;
                });
                hprintln!(
                    "sweep n={} v={} ticks={} max_counts={} max_noframe_counts={} mean_counts={}",
                    n,
                    sweep::label(v),
                    k,
                    max,
                    max_nf,
                    sum / u64::from(k.max(1))
                );
            }
        }
        let _ = sweep::MEASURED;
    }

    #[cfg(feature = "profile")]
    #[allow(dead_code)]
    const _SWEEP: fn(&mut Controller, u32) = sweep_run;
    #[cfg(feature = "profile")]
    const SAMPLES: usize = 16384;
    #[cfg(feature = "profile")]
    static mut PCS: [[u32; 2]; SAMPLES] = [[0; 2]; SAMPLES];
    #[cfg(feature = "profile")]
    static mut NPCS: usize = 0;
    /// Which tick `Controller::step` is running: 0 none (the sweep's own input generation,
    /// not sampled), 1 a tick without a camera frame, 2 a camera-frame tick (its samples carry
    /// bit 0 of the PC, always clear in a Thumb PC: `scripts/profile-m4.py --frame`).
    #[cfg(feature = "profile")]
    static mut IN_TICK: u32 = 0;

    /// SysTick handler of the profile build: hands the exception frame to [`sample`].
    #[cfg(feature = "profile")]
    #[unsafe(naked)]
    #[unsafe(no_mangle)]
    pub unsafe extern "C" fn SysTick() {
        core::arch::naked_asm!("mrs r0, msp", "b {f}", f = sym sample);
    }

    /// Records the interrupted PC and LR (words 6 and 5 of the hardware-stacked exception frame).
    #[cfg(feature = "profile")]
    extern "C" fn sample(frame: *const u32) {
        // SAFETY: `frame` is the MSP at exception entry (main runs on the MSP), which points
        // at the stacked r0–r3, r12, lr, pc, xPSR; PCS/NPCS are only touched here and after
        // the interrupt is disabled.
        unsafe {
            let tick = core::ptr::read_volatile(&raw const IN_TICK);
            if tick == 0 {
                return;
            }
            let pc = core::ptr::read_volatile(frame.add(6)) | u32::from(tick == 2);
            // The stacked LR: the caller of a leaf such as `__aeabi_memcpy4`.
            let lr = core::ptr::read_volatile(frame.add(5));
            let n = core::ptr::read_volatile(&raw const NPCS);
            if n < SAMPLES {
                (*(&raw mut PCS))[n] = [pc, lr];
                core::ptr::write_volatile(&raw mut NPCS, n + 1);
            }
        }
    }

    /// The 16-expert sweep with SysTick sampling of `Controller::step` only (warm-up and
    /// measured ticks); prints `pc 0x… 0x…` (PC, LR) lines.
    #[cfg(feature = "profile")]
    #[inline(never)]
    fn profile_run(ctl: &mut Controller, syst: &mut cortex_m::peripheral::SYST) {
        syst.set_reload(97);
        syst.clear_current();
        syst.enable_interrupt();
        for v in 0..sweep::VARIANTS {
            if let Some(s) = Scenario::place(scenario_slot(), ctl, 16, v) {
                s.run(ctl, |c, now, i, frame| {
                    // SAFETY: a plain flag, read by the SysTick handler only.
                    unsafe { core::ptr::write_volatile(&raw mut IN_TICK, 1 + u32::from(frame)) };
                    let _ = core::hint::black_box(c.step(now, i));
                    // SAFETY: as above.
                    unsafe { core::ptr::write_volatile(&raw mut IN_TICK, 0) };
                });
            }
        }
        syst.disable_interrupt();
        // SAFETY: the interrupt is off; nothing else writes PCS/NPCS.
        let n = unsafe { core::ptr::read_volatile(&raw const NPCS) };
        hprintln!("profile samples={}", n);
        for i in 0..n {
            // SAFETY: as above.
            let [pc, lr] = unsafe { (*(&raw const PCS))[i] };
            hprintln!("pc {:#010x} {:#010x}", pc, lr);
        }
    }

    #[panic_handler]
    fn panic(info: &PanicInfo) -> ! {
        hprintln!("PANIC {}", info);
        debug::exit(debug::EXIT_FAILURE);
        loop {}
    }
}
