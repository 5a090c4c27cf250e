//! `vf-nopanic`: a link-time proof that no panic survives in the code that handles untrusted
//! input — the tick, the upload decoders and the CAN node.
//!
//! `main` drives, forever, with every input read through volatile loads from mailboxes the
//! program never writes (so the optimiser can assume nothing about them) and every result
//! written through volatile stores (so nothing is dead code):
//!
//! - **the tick** ([`firmware::Controller::step`], `drive_controller`): any joint values,
//!   NaNs included, any vision updates up to a full frame, any hold reasons; on a controller
//!   that holds any configuration `set_config` accepts (also the co-manipulation variant:
//!   `comanipulation` with the guides enabled), any trajectory table or none, and guides in
//!   any slot index — installed whole (`set_guide`), built in place from any samples
//!   (`load_guide`, what the golden replay and the sweep use), removed, or all cleared
//!   (`clear_guides`) — so the guide tick runs too, in teleoperation and co-manipulation;
//! - **the upload decoders** (`drive_controller`): `shared::wire::table::decode_config`,
//!   `decode_table` for trajectory and for guide samples, on any bytes of any length up to
//!   the receiver's capacity, and what the node builds from them:
//!   `TrajectoryTable::from_samples` and `firmware::guides::GuideTable::from_samples` (also
//!   on typed samples, NaNs included, which the decoders would have rejected first);
//! - **the CAN node** ([`firmware::node::Node`], `drive_node`): `Node::receive` with any
//!   frame the `Frame` constructor accepts (any identifier, standard or extended, classic or
//!   FD, bit-rate switch, any length, any bytes) at any time, `Node::tick` at any time, the
//!   target's reports (`set_bus_health`, `note_tx_error`, `note_overrun`), `shutdown`,
//!   `configure`, and a restart (a new node with any status divider and boot counter).
//!
//! The panic handler calls a function that does not exist. After fat LTO, if any panic call
//! site is still reachable from any of these (an index check, an `unwrap`, an integer
//! division by zero, a `copy_from_slice` length check…) the handler is referenced and the
//! link fails with `undefined symbol: __vf_tick_can_panic`. A successful link of this image
//! is the proof. What it does not cover: the target's own loop and bus driver, and the
//! workloads (`golden`, `sweep`) that only the timing image runs.
//!
//! Built by `scripts/deploy-build.sh` and `.ci/run` (feature `nopanic-check`, profile
//! `deploy`: only an optimised LTO build can prove anything); it is never run. When the link
//! fails on that symbol, `deploy-build.sh` builds it again with `--features
//! nopanic-diagnose` (a panic handler that links) and lists the panic call sites with their
//! inline chains (`scripts/nopanic-sites.py`, into `target/deploy/<board>/nopanic-sites.txt`).
#![cfg_attr(target_os = "none", no_std, no_main)]

#[cfg(not(target_os = "none"))]
fn main() {
    eprintln!("vf-nopanic is a link-time check for the Cortex-M target");
}

#[cfg(target_os = "none")]
mod key;

#[cfg(target_os = "none")]
mod image {
    use core::mem::MaybeUninit;
    use core::panic::PanicInfo;
    use core::ptr::{addr_of, addr_of_mut, read_volatile, write_volatile};

    use cortex_m_rt::entry;
    use firmware::config::Config;
    use firmware::golden::MAX_VISION_PER_TICK;
    use firmware::guides::GuideTable;
    use firmware::node::{Event, Node};
    use firmware::trajectory::{MAX_TABLE, TrajectoryTable};
    use firmware::{Controller, Inputs, JointState, Outputs, VisionInput};
    use shared::bus::BusHealth;
    use shared::frame::{Frame, MAX_FD_LEN};
    use shared::kinematics::ArmModel;
    use shared::wire::cov::unpack6;
    use shared::wire::table::{
        self, GUIDE_CAPACITY, GuideSample, RECEIVER_CAPACITY, TrajectorySample,
    };

    /// What the "hardware" delivers to the controller each iteration. Never initialised by
    /// the program: from the optimiser's point of view every field can hold anything (read
    /// through volatile loads).
    #[repr(C)]
    struct Mailbox {
        now_us: u64,
        /// Bit 0: `set_config(config)`; 1: a table from `rows`; 2: clear the table; 3, 4: a
        /// remote / input joint state; 5: the co-manipulation variant of `config`; 6: a
        /// guide from `guide_rows` into `guide_slot`; 7: remove guide `guide_slot`;
        /// 8–10: decode `bytes` as a configuration, a trajectory table, a guide table (into
        /// `guide_slot`); 11: a guide from `guide_rows` built in place (`load_guide`);
        /// 12: clear all guides; 16–31: the node's hold reasons.
        flags: u32,
        remote: JointState,
        input: JointState,
        n_vision: u32,
        vision: [VisionInput; MAX_VISION_PER_TICK],
        config: Config,
        n_rows: u32,
        rows: [TrajectorySample; MAX_TABLE],
        guide_slot: u32,
        n_guide_rows: u32,
        /// One more than a guide holds, so `GuideTable::from_samples` sees too long a table.
        guide_rows: [GuideSample; GUIDE_CAPACITY + 1],
        version: u16,
        n_bytes: u32,
        /// An upload's payload, as `TableReceiver::commit` hands it to the node.
        bytes: [u8; RECEIVER_CAPACITY],
    }

    /// A frame as a CAN controller's receive buffer holds it.
    #[repr(C)]
    #[derive(Clone, Copy)]
    struct RawFrame {
        id: u32,
        /// Bit 0: extended identifier; 1: FD; 2: bit-rate switch.
        flags: u32,
        len: u32,
        data: [u8; MAX_FD_LEN],
    }

    /// Frames handed to the node per iteration (its state carries over between iterations,
    /// so any sequence of frames is reachable anyway).
    const FRAMES_PER_ITERATION: usize = 4;

    /// What the bus and the target's loop deliver to the node each iteration.
    #[repr(C)]
    struct NodeMailbox {
        /// Bit 0: restart (a new node); 1: `tick`; 2: `set_bus_health(health)`;
        /// 3: `note_tx_error`; 4: `note_overrun`; 5: `shutdown`; 6: `configure(config)`;
        /// 7: `idle`; 8: `announce`.
        flags: u32,
        status_divider: u32,
        boot: u32,
        /// `BusHealth` by its declaration order (other values: no report).
        health: u32,
        now_us: u64,
        n_frames: u32,
        frames: [RawFrame; FRAMES_PER_ITERATION],
        config: Config,
    }

    static mut MAILBOX: MaybeUninit<Mailbox> = MaybeUninit::uninit();
    static mut NODE_MAILBOX: MaybeUninit<NodeMailbox> = MaybeUninit::uninit();
    static mut OUT: MaybeUninit<Outputs> = MaybeUninit::uninit();
    static mut NODE_OUT: MaybeUninit<Outputs> = MaybeUninit::uninit();
    static mut NODE_FRAME: MaybeUninit<Frame> = MaybeUninit::uninit();
    static mut NODE_EVENT: MaybeUninit<Event> = MaybeUninit::uninit();

    /// A volatile read of `*p` (its bytes are whatever the hardware put there).
    #[inline(always)]
    fn vread<T: Copy>(p: *const T) -> T {
        // SAFETY: `p` points into one of the mailbox statics, which are valid for reads for
        // their whole size; the field types (floats, integers, bool-free Copy structs…) are
        // read as written by the outside world. Enum and bool fields (`VisionInput`,
        // `Config`'s bools) are assumed well-formed, as the wire decoder guarantees for the
        // real image.
        unsafe { read_volatile(p) }
    }

    /// A volatile write of `v` to `*p` (the "hardware" reads it).
    #[inline(always)]
    fn vwrite<T>(p: *mut T, v: T) {
        // SAFETY: `p` points to one of the output statics, valid for writes of a `T`.
        unsafe { write_volatile(p, v) }
    }

    #[cfg(not(feature = "nopanic-diagnose"))]
    unsafe extern "Rust" {
        /// Deliberately undefined: referenced only if a panic survives LTO.
        fn __vf_tick_can_panic() -> !;
    }

    #[entry]
    fn main() -> ! {
        let model = ArmModel::<f32>::lwr4();
        let Ok(mut c) = Controller::new(Config::default(), model, model) else {
            loop {
                core::hint::spin_loop();
            }
        };
        // The node (about 98 KB) lives in this frame, not in a static: as a static it would
        // overflow the STM32F405 layout's 64 KiB of static RAM and fail the link for a reason
        // that is not a panic. The image is linked, never run (with the temporaries of the
        // by-value constructors and tables this frame is about 350 KB, more than any STM32
        // stack here).
        let mut node = None;
        // The decoders' output buffers (the node has its own).
        let mut trajectory = table::TrajectoryTable::new();
        let mut guide = table::GuideTable::new();
        loop {
            drive_controller(&mut c, &mut trajectory, &mut guide);
            drive_node(&mut node);
        }
    }

    /// One iteration of the controller part: configuration, tables and guides from the
    /// mailbox (typed or as upload bytes through the decoders), then one tick.
    #[inline(always)]
    fn drive_controller(
        c: &mut Controller,
        trajectory: &mut table::TrajectoryTable,
        guide: &mut table::GuideTable,
    ) {
        let mb = addr_of!(MAILBOX).cast::<Mailbox>();
        let out = addr_of_mut!(OUT).cast::<Outputs>();
        // SAFETY (all field projections): `mb` points to a live static of type Mailbox.
        let flags = vread(unsafe { addr_of!((*mb).flags) });
        let version = vread(unsafe { addr_of!((*mb).version) });
        let slot = vread(unsafe { addr_of!((*mb).guide_slot) }) as usize;
        if flags & 1 != 0 {
            let _ = c.set_config(vread(unsafe { addr_of!((*mb).config) }));
        }
        if flags & (1 << 5) != 0 {
            // Seed 001's co-manipulation: no input device, the guides on.
            let mut cfg = vread(unsafe { addr_of!((*mb).config) });
            cfg.comanipulation = true;
            cfg.enable.guides = true;
            let _ = c.set_config(cfg);
        }
        if flags & 2 != 0 {
            let rows: [TrajectorySample; MAX_TABLE] = vread(unsafe { addr_of!((*mb).rows) });
            let n = vread(unsafe { addr_of!((*mb).n_rows) }) as usize;
            let rows = rows
                .iter()
                .take(n)
                .map(|r| (r.t, r.mean, unpack6(&r.cov_upper)));
            if let Ok(t) = TrajectoryTable::from_samples(version, rows) {
                c.set_table(t);
            }
        }
        if flags & 4 != 0 {
            c.clear_table();
        }
        if flags & (1 << 6) != 0 {
            let rows: [GuideSample; GUIDE_CAPACITY + 1] =
                vread(unsafe { addr_of!((*mb).guide_rows) });
            let n = vread(unsafe { addr_of!((*mb).n_guide_rows) }) as usize;
            let rows = rows.get(..n).unwrap_or(&rows);
            if let Ok(t) = GuideTable::from_samples(version, rows) {
                let _ = c.set_guide(slot, t);
            }
        }
        if flags & (1 << 11) != 0 {
            let rows: [GuideSample; GUIDE_CAPACITY + 1] =
                vread(unsafe { addr_of!((*mb).guide_rows) });
            let n = vread(unsafe { addr_of!((*mb).n_guide_rows) }) as usize;
            let _ = c.load_guide(slot, version, rows.iter().take(n).copied());
        }
        if flags & (1 << 7) != 0 {
            let _ = c.remove_guide(slot);
        }
        if flags & (1 << 12) != 0 {
            c.clear_guides();
        }
        if flags & (7 << 8) != 0 {
            let bytes: [u8; RECEIVER_CAPACITY] = vread(unsafe { addr_of!((*mb).bytes) });
            let n = vread(unsafe { addr_of!((*mb).n_bytes) }) as usize;
            let bytes = bytes.get(..n).unwrap_or(&bytes);
            if flags & (1 << 8) != 0
                && let Ok(cfg) = table::decode_config(bytes)
            {
                let _ = c.set_config(cfg);
            }
            if flags & (1 << 9) != 0 && table::decode_table(bytes, trajectory).is_ok() {
                let rows = trajectory
                    .iter()
                    .map(|s| (s.t, s.mean, unpack6(&s.cov_upper)));
                if let Ok(t) = TrajectoryTable::from_samples(version, rows) {
                    c.set_table(t);
                }
            }
            if flags & (1 << 10) != 0
                && table::decode_table(bytes, guide).is_ok()
                && let Ok(t) = GuideTable::from_samples(version, guide)
            {
                let _ = c.set_guide(slot, t);
            }
        }
        let mut vision = [VisionInput::Clear; MAX_VISION_PER_TICK];
        let n = (vread(unsafe { addr_of!((*mb).n_vision) }) as usize).min(vision.len());
        for (i, v) in vision.iter_mut().enumerate().take(n) {
            *v = vread(unsafe { addr_of!((*mb).vision[i]) });
        }
        let inputs = Inputs {
            remote: (flags & 8 != 0).then(|| vread(unsafe { addr_of!((*mb).remote) })),
            input: (flags & 16 != 0).then(|| vread(unsafe { addr_of!((*mb).input) })),
            vision: vision.get(..n).unwrap_or(&vision),
            // Opaque to the optimiser like every other input: the node's hold reasons.
            hold: (flags >> 16) as u16,
        };
        let o = c.step(vread(unsafe { addr_of!((*mb).now_us) }), &inputs);
        vwrite(out, o);
    }

    /// One iteration of the CAN node: frames from the bus, the target's reports, a tick.
    ///
    /// Everything the node is given comes through here, construction included, so that an
    /// extension of the node (a key for authenticated frames, another report from the
    /// target) is one change in this function: read the new input from `NodeMailbox` and
    /// pass it.
    #[inline(always)]
    fn drive_node(node: &mut Option<Node>) {
        let mb = addr_of!(NODE_MAILBOX).cast::<NodeMailbox>();
        let outputs = addr_of_mut!(NODE_OUT).cast::<Outputs>();
        let sent = addr_of_mut!(NODE_FRAME).cast::<Frame>();
        let event = addr_of_mut!(NODE_EVENT).cast::<Event>();
        // SAFETY (all field projections): `mb` points to a live static of type NodeMailbox.
        let flags = vread(unsafe { addr_of!((*mb).flags) });
        if node.is_none() || flags & 1 != 0 {
            // Boot or restart: the node as a target builds it, around an unconfigured
            // controller.
            let model = ArmModel::<f32>::lwr4();
            if let Ok(c) = Controller::new(Config::default(), model, model) {
                let divider = vread(unsafe { addr_of!((*mb).status_divider) });
                let boot = vread(unsafe { addr_of!((*mb).boot) });
                // The key as the real firmware reads it: from the key region (any bytes,
                // none provisioned included).
                let key = crate::key::provisioned();
                *node = Some(Node::with_boot(c, divider, boot, key.as_ref()));
            }
        }
        let Some(node) = node.as_mut() else {
            return;
        };
        let now_us = vread(unsafe { addr_of!((*mb).now_us) });
        let mut send = |f: &Frame| vwrite(sent, *f);
        let n = (vread(unsafe { addr_of!((*mb).n_frames) }) as usize).min(FRAMES_PER_ITERATION);
        for i in 0..n {
            let raw: RawFrame = vread(unsafe { addr_of!((*mb).frames[i]) });
            let len = (raw.len as usize).min(MAX_FD_LEN);
            let (extended, fd, brs) = (raw.flags & 1 != 0, raw.flags & 2 != 0, raw.flags & 4 != 0);
            let Ok(frame) = Frame::new(
                raw.id,
                extended,
                fd,
                brs,
                raw.data.get(..len).unwrap_or(&[]),
            ) else {
                continue;
            };
            vwrite(event, node.receive(&frame, now_us, &mut send));
        }
        if flags & 4 != 0 {
            let health = match vread(unsafe { addr_of!((*mb).health) }) {
                0 => Some(BusHealth::Active),
                1 => Some(BusHealth::Warning),
                2 => Some(BusHealth::Passive),
                3 => Some(BusHealth::BusOff),
                4 => Some(BusHealth::Down),
                _ => None,
            };
            if let Some(h) = health {
                node.set_bus_health(h);
            }
        }
        if flags & 8 != 0 {
            node.note_tx_error();
        }
        if flags & 16 != 0 {
            node.note_overrun();
        }
        if flags & 64 != 0 {
            let _ = node.configure(vread(unsafe { addr_of!((*mb).config) }));
        }
        if flags & 2 != 0 {
            let o = node.tick(now_us, &mut send).clone();
            vwrite(outputs, o);
        }
        if flags & 128 != 0 {
            node.idle(&mut send);
        }
        if flags & 256 != 0 {
            node.announce(&mut send);
        }
        if flags & 32 != 0 {
            node.shutdown(now_us, &mut send);
        }
    }

    #[cfg(not(feature = "nopanic-diagnose"))]
    #[panic_handler]
    fn panic(_: &PanicInfo) -> ! {
        // SAFETY: never called when the link succeeds — that is the check.
        unsafe { __vf_tick_can_panic() }
    }

    /// Diagnosis build: links, so `objdump -d` shows which functions still call into
    /// `core::panicking` (and `addr2line -i` on those call sites gives the inline chain).
    #[cfg(feature = "nopanic-diagnose")]
    #[panic_handler]
    fn panic(_: &PanicInfo) -> ! {
        loop {
            core::hint::spin_loop();
        }
    }
}
