//! `vf-nopanic`: a link-time proof that no panic survives in the tick.
//!
//! `main` feeds [`firmware::Controller::step`] with inputs read through volatile loads (so
//! the optimiser cannot know anything about them: any joint values, NaNs included, any
//! vision updates up to a full frame, any configuration and trajectory table, installed
//! or not) and writes the outputs through volatile stores, forever. The panic handler calls
//! a function that does not exist. After fat LTO, if any panic call site is still reachable
//! from `step` (an index check, an `unwrap`, an arithmetic overflow check, a `RefCell`
//! borrow…) the handler is referenced and the link fails with
//! `undefined symbol: __vf_tick_can_panic`. A successful link of this image is the proof.
//!
//! Built by `scripts/deploy-build.sh` and `.ci/run` (feature `nopanic-check`, profile
//! `deploy`: only an optimised LTO build can prove anything); it is never run.
#![cfg_attr(target_os = "none", no_std, no_main)]

#[cfg(not(target_os = "none"))]
fn main() {
    eprintln!("vf-nopanic is a link-time check for the Cortex-M target");
}

#[cfg(target_os = "none")]
mod image {
    use core::mem::MaybeUninit;
    use core::panic::PanicInfo;
    use core::ptr::{addr_of, addr_of_mut, read_volatile, write_volatile};

    use cortex_m_rt::entry;
    use firmware::config::Config;
    use firmware::golden::MAX_VISION_PER_TICK;
    use firmware::trajectory::{MAX_TABLE, TrajectoryTable};
    use firmware::{Controller, Inputs, JointState, Outputs, VisionInput};
    use shared::kinematics::ArmModel;
    use shared::wire::cov::unpack6;
    use shared::wire::table::TrajectorySample;

    /// What the "hardware" delivers each tick. Never initialised by the program: from the
    /// optimiser's point of view every field can hold anything (read through volatile loads).
    #[repr(C)]
    struct Mailbox {
        now_us: u64,
        flags: u32,
        remote: JointState,
        input: JointState,
        n_vision: u32,
        vision: [VisionInput; MAX_VISION_PER_TICK],
        config: Config,
        n_rows: u32,
        rows: [TrajectorySample; MAX_TABLE],
    }

    static mut MAILBOX: MaybeUninit<Mailbox> = MaybeUninit::uninit();
    static mut OUT: MaybeUninit<Outputs> = MaybeUninit::uninit();

    /// A volatile read of `*p` (its bytes are whatever the hardware put there).
    #[inline(always)]
    fn vread<T: Copy>(p: *const T) -> T {
        // SAFETY: `p` points into MAILBOX, which is valid for reads for its whole size; the
        // field types (floats, integers, bool-free Copy structs…) are read as written by the
        // outside world. Enum fields (`VisionInput`, `Config`'s bools) are assumed well-formed,
        // as the wire decoder guarantees for the real image.
        unsafe { read_volatile(p) }
    }

    #[cfg(not(feature = "nopanic-diagnose"))]
    unsafe extern "Rust" {
        /// Deliberately undefined: referenced only if a panic survives LTO.
        fn __vf_tick_can_panic() -> !;
    }

    #[entry]
    fn main() -> ! {
        let mb = addr_of!(MAILBOX).cast::<Mailbox>();
        let out = addr_of_mut!(OUT).cast::<Outputs>();
        let model = ArmModel::<f32>::lwr4();
        let Ok(mut c) = Controller::new(Config::default(), model, model) else {
            loop {}
        };
        loop {
            // SAFETY (all field projections): `mb` points to a live static of type Mailbox.
            let flags = vread(unsafe { addr_of!((*mb).flags) });
            if flags & 1 != 0 {
                let _ = c.set_config(vread(unsafe { addr_of!((*mb).config) }));
            }
            if flags & 2 != 0 {
                let n = (vread(unsafe { addr_of!((*mb).n_rows) }) as usize).min(MAX_TABLE);
                let rows = (0..n).map(|i| {
                    let r: TrajectorySample = vread(unsafe { addr_of!((*mb).rows[i]) });
                    (r.t, r.mean, unpack6(&r.cov_upper))
                });
                if let Ok(t) = TrajectoryTable::from_samples(1, rows) {
                    c.set_table(t);
                }
            }
            if flags & 4 != 0 {
                c.clear_table();
            }
            let mut vision = [VisionInput::Clear; MAX_VISION_PER_TICK];
            let n = (vread(unsafe { addr_of!((*mb).n_vision) }) as usize).min(vision.len());
            for (i, v) in vision.iter_mut().enumerate().take(n) {
                *v = vread(unsafe { addr_of!((*mb).vision[i]) });
            }
            let inputs = Inputs {
                remote: (flags & 8 != 0).then(|| vread(unsafe { addr_of!((*mb).remote) })),
                input: (flags & 16 != 0).then(|| vread(unsafe { addr_of!((*mb).input) })),
                vision: &vision[..n],
                // Opaque to the optimiser like every other input: the node's hold reasons.
                hold: (flags >> 16) as u16,
            };
            let o = c.step(vread(unsafe { addr_of!((*mb).now_us) }), &inputs);
            // SAFETY: `out` points to a static of type Outputs.
            unsafe { write_volatile(out, o) };
        }
    }

    #[cfg(not(feature = "nopanic-diagnose"))]
    #[panic_handler]
    fn panic(_: &PanicInfo) -> ! {
        // SAFETY: never called when the link succeeds — that is the check.
        unsafe { __vf_tick_can_panic() }
    }

    /// Diagnosis build: links, so `objdump -d` shows which functions still call into
    /// `core::panicking` (`scripts/deploy-build.sh` prints them when the check fails).
    #[cfg(feature = "nopanic-diagnose")]
    #[panic_handler]
    fn panic(_: &PanicInfo) -> ! {
        loop {
            core::hint::spin_loop();
        }
    }
}
