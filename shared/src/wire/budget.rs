//! CAN FD frame bit times and the bus load of the protocol's traffic, per bus
//! (`docs/protocol.md`, "Bus budget").
//!
//! A [`Traffic`] describes what crosses one bus (how many arms' cyclic frames, SYNC or not,
//! vision experts, statuses, telemetry); [`Traffic::flows`] turns it into frame shapes and
//! rates, [`Traffic::load_ppm`] into the fraction of bus time they occupy:
//!
//! ```text
//! load = Σ_flows frames_per_s × (bits_arbitration / f_arbitration + bits_data / f_data)
//! ```
//!
//! The deployment has two buses ([`BUS_A`] remote side, [`BUS_B`] input side);
//! [`LOCKSTEP_SIM`] is the single-bus lockstep simulation (with SYNC), for information only.
//! The cyclic frame lengths are those of [`layout`], end-to-end CRC-16 included: SYNC 20 B (with
//! its authenticator trailer), joint state 64 B, torque command 20 B (i16 torques), status 48 B.
//!
//! Field sizes from ISO 11898-1:2015 for an 11-bit identifier (FD base format, BRS set):
//!
//! * **arbitration phase** (nominal rate): SOF 1 + identifier 11 + RRS 1 + IDE 1 + FDF 1 +
//!   res 1 + BRS 1 = 17 bits, worst-case dynamic stuff bits ⌊(17 − 1)/4⌋ = 4, and after the
//!   data phase ACK slot 1 + ACK delimiter 1 + EOF 7 + intermission 3 = 12 bits:
//!   **33 bits** (29 without stuffing);
//! * **data phase** (data rate): ESI 1 + DLC 4 + 8·n data bits, worst-case dynamic stuff bits
//!   ⌊(5 + 8n)/4⌋, then the CRC field — stuff count 4 + CRC 17 (n ≤ 16) or 21 (n > 16) +
//!   fixed stuff bits 6 or 7 — and the CRC delimiter 1: **5 + 8n + ⌊(5 + 8n)/4⌋ + 28 (or 33)**.
//!
//! Worst-case stuffing means one stuff bit per 4 bits after the first, the pattern
//! `00000 1111 0000 …`; the split of the stuff bits between the two phases charges every stuff
//! bit of the 17 arbitration bits to the slow phase, an upper bound.
//!
//! A classic CAN 2.0A frame (all at the nominal rate) has 47 + 8n bits of which 34 + 8n are
//! stuffed: 47 + 8n + ⌊(33 + 8n)/4⌋ bits in the worst case.

use super::layout;
use crate::frame::MAX_CLASSIC_LEN;

/// Bit counts of one frame, per phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameBits {
    /// Bits sent at the arbitration (nominal) rate.
    pub arbitration: u32,
    /// Bits sent at the data rate (0 for classic frames).
    pub data: u32,
}

/// Arbitration and data bit rates, bit/s.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BitRates {
    /// Nominal (arbitration) rate.
    pub arbitration_bps: u32,
    /// Data-phase rate.
    pub data_bps: u32,
}

/// The project's bus: 1 Mbit/s arbitration, 5 Mbit/s data.
pub const NOMINAL_RATES: BitRates = BitRates {
    arbitration_bps: 1_000_000,
    data_bps: 5_000_000,
};

/// Bits of one CAN FD frame with an 11-bit identifier, BRS set and `len` payload bytes (a
/// valid FD length), with worst-case (`stuffed = true`) or no dynamic bit stuffing.
pub const fn fd_frame_bits(len: usize, stuffed: bool) -> FrameBits {
    let n = len as u32;
    let head = 17;
    let tail = 12;
    let arb_stuff = if stuffed { (head - 1) / 4 } else { 0 };
    let data_raw = 5 + 8 * n;
    let data_stuff = if stuffed { data_raw / 4 } else { 0 };
    let crc_field = if len <= 16 { 4 + 17 + 6 } else { 4 + 21 + 7 };
    FrameBits {
        arbitration: head + arb_stuff + tail,
        data: data_raw + data_stuff + crc_field + 1,
    }
}

/// Bits of one classic CAN 2.0A frame with `len` ≤ 8 payload bytes.
pub const fn classic_frame_bits(len: usize, stuffed: bool) -> FrameBits {
    let n = if len > MAX_CLASSIC_LEN { 8 } else { len as u32 };
    let stuff = if stuffed { (34 + 8 * n - 1) / 4 } else { 0 };
    FrameBits {
        arbitration: 47 + 8 * n + stuff,
        data: 0,
    }
}

/// Time on the wire of a frame, nanoseconds (rounded up).
pub const fn frame_time_ns(bits: FrameBits, rates: BitRates) -> u64 {
    let a = (bits.arbitration as u64 * 1_000_000_000).div_ceil(rates.arbitration_bps as u64);
    let d = (bits.data as u64 * 1_000_000_000).div_ceil(rates.data_bps as u64);
    a + d
}

/// One line of a traffic model: a frame shape sent at a rate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Flow {
    /// What it is.
    pub name: &'static str,
    /// Payload bytes.
    pub len: usize,
    /// CAN FD (`true`) or classic.
    pub fd: bool,
    /// Frames per second.
    pub frames_per_s: u32,
}

impl Flow {
    /// Bus time per second of this flow, ns, worst-case stuffing.
    pub const fn ns_per_s(&self, rates: BitRates) -> u64 {
        let bits = if self.fd {
            fd_frame_bits(self.len, true)
        } else {
            classic_frame_bits(self.len, true)
        };
        frame_time_ns(bits, rates) * self.frames_per_s as u64
    }
}

/// Frame of [`crate::wire::messages::Sync`]: FD, [`layout::SYNC_LEN`] bytes and the
/// authenticator trailer ([`crate::wire::secoc::TRAILER_LEN`]).
pub const SYNC_FRAME_LEN: usize = layout::SYNC_LEN + crate::wire::secoc::TRAILER_LEN;
/// Frame of [`crate::wire::messages::JointState`]: FD, [`layout::JOINT_STATE_LEN`] bytes.
pub const JOINT_STATE_FRAME_LEN: usize = layout::JOINT_STATE_LEN;
/// Frame of [`crate::wire::messages::TorqueCommand`]: FD, [`layout::TORQUE_LEN`] bytes.
pub const TORQUE_FRAME_LEN: usize = layout::TORQUE_LEN;
/// Frame of [`crate::wire::messages::Status`]: FD, [`layout::STATUS_LEN`] bytes.
pub const STATUS_FRAME_LEN: usize = layout::STATUS_LEN;
/// Frame of [`crate::wire::messages::Telemetry`] in the worst case: its 53-byte `MaxSize`
/// padded to the FD length 64.
pub const TELEMETRY_FRAME_LEN: usize = 64;
/// Fragments of one [`crate::wire::messages::VisionExpert`] while the varints of `id` and
/// `stamp_us` take at most 8 bytes together: `id` < 128 with `stamp_us` < 2⁴⁹, or `id` <
/// 16384 with `stamp_us` < 2⁴² (both 64-byte FD frames). The 5-byte authenticator trailer
/// takes the place of the 4-byte CRC-32C, so this bound is one byte tighter than before
/// authentication: ids ≥ 128 with stamps ≥ 2⁴² µs (50.9 days of camera time), and ids ≥ 16384
/// with stamps ≥ 2³⁵ µs (9.5 h), now take three.
pub const EXPERT_FRAMES: u32 = 2;
/// Frame length of each expert fragment.
pub const EXPERT_FRAME_LEN: usize = 64;
/// [`crate::wire::messages::VisionFrameEnd`]: 7 postcard bytes (count + a camera stamp below
/// 2⁴² µs) and the 5-byte authenticator trailer, an FD frame of 12 bytes.
pub const FRAME_END_LEN: usize = 12;

/// What crosses one bus, per second.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Traffic {
    /// What the bus is.
    pub name: &'static str,
    /// Control rate, Hz.
    pub cycle_hz: u32,
    /// Arms whose joint state and torque command cross this bus every cycle.
    pub arms: u32,
    /// A SYNC every cycle (lockstep simulation only).
    pub sync: bool,
    /// Vision experts per camera frame (0: no perception node on this bus).
    pub experts: u32,
    /// Camera frame rate, Hz.
    pub camera_hz: u32,
    /// Controller status rate on this bus, Hz.
    pub controller_status_hz: u32,
    /// Telemetry rate on this bus, Hz (0: nobody on this bus listens).
    pub telemetry_hz: u32,
    /// Nodes other than the controller on this bus (each sends a status).
    pub other_nodes: u32,
    /// Their status rate, Hz.
    pub other_status_hz: u32,
}

/// Number of flows of a [`Traffic`].
pub const FLOWS: usize = 8;

impl Traffic {
    /// The frame shapes and rates of this traffic (worst-case frame lengths). Table uploads
    /// happen only at setup and are listed with rate 0.
    pub const fn flows(&self) -> [Flow; FLOWS] {
        let hz = self.cycle_hz;
        [
            Flow {
                name: "SYNC",
                len: SYNC_FRAME_LEN,
                fd: true,
                frames_per_s: if self.sync { hz } else { 0 },
            },
            Flow {
                name: "JointState",
                len: JOINT_STATE_FRAME_LEN,
                fd: true,
                frames_per_s: hz * self.arms,
            },
            Flow {
                name: "TorqueCommand",
                len: TORQUE_FRAME_LEN,
                fd: true,
                frames_per_s: hz * self.arms,
            },
            Flow {
                name: "VisionExpert fragments",
                len: EXPERT_FRAME_LEN,
                fd: true,
                frames_per_s: self.experts * self.camera_hz * EXPERT_FRAMES,
            },
            Flow {
                name: "VisionFrameEnd",
                len: FRAME_END_LEN,
                fd: true,
                frames_per_s: if self.experts > 0 { self.camera_hz } else { 0 },
            },
            Flow {
                name: "Status controller",
                len: STATUS_FRAME_LEN,
                fd: true,
                frames_per_s: self.controller_status_hz,
            },
            Flow {
                name: "Status other nodes",
                len: STATUS_FRAME_LEN,
                fd: true,
                frames_per_s: self.other_nodes * self.other_status_hz,
            },
            Flow {
                name: "Telemetry",
                len: TELEMETRY_FRAME_LEN,
                fd: true,
                frames_per_s: self.telemetry_hz,
            },
        ]
    }

    /// Bus load in parts per million of the bus time (1 000 000 = 100 %), worst-case stuffing.
    pub fn load_ppm(&self, rates: BitRates) -> u64 {
        load_ppm(&self.flows(), rates)
    }

    /// The most vision experts per camera frame this bus can carry with everything else
    /// unchanged while its load stays at or below `limit_ppm` (`None` if it is over the limit
    /// without any expert).
    pub fn max_experts(&self, rates: BitRates, limit_ppm: u64) -> Option<u32> {
        let mut t = *self;
        t.experts = 0;
        if t.load_ppm(rates) > limit_ppm {
            return None;
        }
        while t.experts < u32::from(u16::MAX) {
            t.experts += 1;
            if t.load_ppm(rates) > limit_ppm {
                return Some(t.experts - 1);
            }
        }
        Some(t.experts)
    }
}

/// The load target of the issue: 50 % of the bus time at nominal traffic.
pub const LOAD_LIMIT_PPM: u64 = 500_000;

/// Bus A, the remote side: controller, the remote arm's 7 drives, the perception PC and the
/// host. One arm's joint state + torque command per ms, 16 experts × 2 frames at 30 Hz (and
/// their frame end), controller status and telemetry at 100 Hz, the three other nodes'
/// status at 10 Hz; no SYNC (real-time operation); uploads only at setup.
pub const BUS_A: Traffic = Traffic {
    name: "bus A (remote side)",
    cycle_hz: 1000,
    arms: 1,
    sync: false,
    experts: 16,
    camera_hz: 30,
    controller_status_hz: 100,
    telemetry_hz: 100,
    other_nodes: 3,
    other_status_hz: 10,
};

/// Bus B, the input side: controller and the input device's drives. Their joint state +
/// torque command per ms, controller status at 100 Hz, the drives' status at 10 Hz.
pub const BUS_B: Traffic = Traffic {
    name: "bus B (input side)",
    cycle_hz: 1000,
    arms: 1,
    sync: false,
    experts: 0,
    camera_hz: 0,
    controller_status_hz: 100,
    telemetry_hz: 0,
    other_nodes: 1,
    other_status_hz: 10,
};

/// **Not a deployment configuration**: the lockstep simulation, everything on one bus with
/// SYNC (the simulator drives time), for information.
pub const LOCKSTEP_SIM: Traffic = Traffic {
    name: "one bus, lockstep simulation (with SYNC)",
    cycle_hz: 1000,
    arms: 2,
    sync: true,
    experts: 16,
    camera_hz: 30,
    controller_status_hz: 100,
    telemetry_hz: 100,
    other_nodes: 4,
    other_status_hz: 10,
};

/// **Rejected architecture**: everything of the deployment on one bus (no SYNC), the figure
/// that motivates the split into [`BUS_A`] and [`BUS_B`].
pub const ONE_BUS_DEPLOYMENT: Traffic = Traffic {
    name: "one bus, real time (rejected)",
    sync: false,
    ..LOCKSTEP_SIM
};

/// Bus load of `flows` in parts per million of the bus time (1 000 000 = 100 %).
pub fn load_ppm(flows: &[Flow], rates: BitRates) -> u64 {
    // ns per second / 1e9 × 1e6 = ns per second / 1000.
    flows.iter().map(|f| f.ns_per_s(rates)).sum::<u64>() / 1000
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_times_match_the_document() {
        // docs/protocol.md, "Bus budget", frame table (1 Mbit/s / 5 Mbit/s).
        let t = |len, s| frame_time_ns(fd_frame_bits(len, s), NOMINAL_RATES);
        let bits = |arbitration, data| FrameBits { arbitration, data };
        assert_eq!(fd_frame_bits(64, true), bits(33, 679));
        assert_eq!((t(64, true), t(64, false)), (168_800, 139_000));
        assert_eq!(fd_frame_bits(48, true), bits(33, 519));
        assert_eq!((t(48, true), t(48, false)), (136_800, 113_400));
        assert_eq!(fd_frame_bits(32, true), bits(33, 359));
        assert_eq!((t(32, true), t(32, false)), (104_800, 87_800));
        assert_eq!(fd_frame_bits(24, true), bits(33, 279));
        assert_eq!((t(24, true), t(24, false)), (88_800, 75_000));
        assert_eq!(fd_frame_bits(20, true), bits(33, 239));
        assert_eq!((t(20, true), t(20, false)), (80_800, 68_600));
        assert_eq!(fd_frame_bits(16, true), bits(33, 194));
        assert_eq!((t(16, true), t(16, false)), (71_800, 61_200));
        assert_eq!(fd_frame_bits(12, true), bits(33, 154));
        assert_eq!((t(12, true), t(12, false)), (63_800, 54_800));
        assert_eq!(classic_frame_bits(8, true).arbitration, 135);
        assert_eq!(classic_frame_bits(7, true).arbitration, 125);
        assert_eq!(classic_frame_bits(7, false).arbitration, 103);
    }

    #[test]
    fn the_model_uses_the_protocol_frame_sizes() {
        use crate::wire::messages::Telemetry;
        use postcard::experimental::max_size::MaxSize;
        assert_eq!(
            (
                SYNC_FRAME_LEN,
                JOINT_STATE_FRAME_LEN,
                TORQUE_FRAME_LEN,
                STATUS_FRAME_LEN
            ),
            (20, 64, 20, 48)
        );
        assert_eq!(
            crate::frame::fd_padded_len(Telemetry::POSTCARD_MAX_SIZE),
            Some(TELEMETRY_FRAME_LEN)
        );
    }

    fn per_flow_us(t: &Traffic) -> [u64; FLOWS] {
        t.flows().map(|f| f.ns_per_s(NOMINAL_RATES) / 1000)
    }

    #[test]
    fn bus_a_is_under_half_load() {
        // µs of bus time per second, flow by flow (docs/protocol.md, per-bus table).
        assert_eq!(
            per_flow_us(&BUS_A),
            [0, 168_800, 80_800, 162_048, 1_914, 13_680, 4_104, 16_880]
        );
        assert_eq!(BUS_A.load_ppm(NOMINAL_RATES), 448_226);
        assert!(BUS_A.load_ppm(NOMINAL_RATES) <= LOAD_LIMIT_PPM);
        // Headroom: five more experts at 30 Hz still fit, a sixth does not.
        assert_eq!(BUS_A.max_experts(NOMINAL_RATES, LOAD_LIMIT_PPM), Some(21));
    }

    #[test]
    fn bus_b_is_under_half_load() {
        assert_eq!(
            per_flow_us(&BUS_B),
            [0, 168_800, 80_800, 0, 0, 13_680, 1_368, 0]
        );
        assert_eq!(BUS_B.load_ppm(NOMINAL_RATES), 264_648);
        assert!(BUS_B.load_ppm(NOMINAL_RATES) <= LOAD_LIMIT_PPM);
    }

    #[test]
    fn one_bus_does_not_fit_two_arms_and_vision() {
        // Lockstep simulation, everything on one bus with SYNC (information only).
        assert_eq!(
            per_flow_us(&LOCKSTEP_SIM),
            [
                80_800, 337_600, 161_600, 162_048, 1_914, 13_680, 5_472, 16_880
            ]
        );
        assert_eq!(LOCKSTEP_SIM.load_ppm(NOMINAL_RATES), 779_994);
        // The same traffic in real time (no SYNC) on one bus: still far over the target …
        assert_eq!(ONE_BUS_DEPLOYMENT.load_ppm(NOMINAL_RATES), 699_194);
        // … two arms' cyclic frames alone take the whole target (49.9 %) …
        let arms_only = Traffic {
            experts: 0,
            controller_status_hz: 0,
            telemetry_hz: 0,
            other_nodes: 0,
            ..ONE_BUS_DEPLOYMENT
        };
        assert_eq!(arms_only.load_ppm(NOMINAL_RATES), 499_200);
        // … so the statuses and telemetry push it over before any vision traffic.
        let no_vision = Traffic {
            experts: 0,
            ..ONE_BUS_DEPLOYMENT
        };
        assert_eq!(no_vision.load_ppm(NOMINAL_RATES), 535_232);
        assert_eq!(
            ONE_BUS_DEPLOYMENT.max_experts(NOMINAL_RATES, LOAD_LIMIT_PPM),
            None
        );
    }
}
