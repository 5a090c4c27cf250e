//! CAN FD bit timing from the FDCAN kernel clock, hardware-independent.
//!
//! A bit is `1 + seg1 + seg2` time quanta (sync segment, propagation + phase segment 1, phase
//! segment 2) of `prescaler` kernel-clock periods each; the sample point sits after
//! `1 + seg1` quanta. [`compute`] searches every prescaler that divides the kernel clock
//! exactly into the bit rate (no rate error at all, which CAN FD's data phase needs) and
//! keeps the one whose sample point is closest to the target, preferring the smaller
//! prescaler (more quanta per bit: finer sample point and SJW; CiA 601-3 recommends the
//! lowest data-phase prescaler for transmitter delay compensation). SJW = phase segment 2
//! (the largest the rules allow, CiA 601-3), clamped to the register's range.
//!
//! Register ranges of the STM32H7 FDCAN (RM0433, FDCAN_NBTP / FDCAN_DBTP; the field widths
//! are those of stm32-metapac's `can_fdcan_h7`, generated from ST's SVD): each field holds
//! the value minus one, so NBRP 1..=512, NTSEG1 1..=256, NTSEG2 1..=128, NSJW 1..=128, DBRP
//! 1..=32, DTSEG1 1..=32, DTSEG2 1..=16, DSJW 1..=16. embassy-stm32 0.6 masks the *value*
//! to the field width before subtracting one (`nbrp() & 0x1FF`, then `- 1`), so the top value
//! of each field (512, 128, 32, 16; and NTSEG1 256, which does not fit its `u8`) would wrap
//! to 0 and underflow: [`DRIVER_NOMINAL`] and [`DRIVER_DATA`] are the ranges the driver can
//! pass, one less at the top, and the firmware uses those.

/// Inclusive ranges of one phase's timing fields (lengths in quanta, not register values).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Prescaler (kernel clock periods per time quantum).
    pub prescaler: (u32, u32),
    /// Time segment 1 (propagation + phase segment 1), quanta.
    pub seg1: (u32, u32),
    /// Time segment 2 (phase segment 2), quanta.
    pub seg2: (u32, u32),
    /// Synchronisation jump width, quanta.
    pub sjw: (u32, u32),
}

/// RM0433 FDCAN_NBTP (nominal / arbitration phase).
pub const RM0433_NOMINAL: Limits = Limits {
    prescaler: (1, 512),
    seg1: (1, 256),
    seg2: (1, 128),
    sjw: (1, 128),
};

/// RM0433 FDCAN_DBTP (data phase).
pub const RM0433_DATA: Limits = Limits {
    prescaler: (1, 32),
    seg1: (1, 32),
    seg2: (1, 16),
    sjw: (1, 16),
};

/// What embassy-stm32 0.6's `NominalBitTiming` can pass to FDCAN_NBTP (see the module doc).
pub const DRIVER_NOMINAL: Limits = Limits {
    prescaler: (1, 511),
    seg1: (1, 255),
    seg2: (1, 127),
    sjw: (1, 127),
};

/// What embassy-stm32 0.6's `DataBitTiming` can pass to FDCAN_DBTP.
pub const DRIVER_DATA: Limits = Limits {
    prescaler: (1, 31),
    seg1: (1, 31),
    seg2: (1, 15),
    sjw: (1, 15),
};

/// The transmitter delay compensation offset field (FDCAN_TDCR.TDCO, 7 bits, in kernel-clock
/// periods).
pub const TDCO_MAX: u32 = 127;

/// One phase's timing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BitTiming {
    /// Kernel clock periods per quantum.
    pub prescaler: u32,
    /// Time segment 1, quanta.
    pub seg1: u32,
    /// Time segment 2, quanta.
    pub seg2: u32,
    /// Synchronisation jump width, quanta.
    pub sjw: u32,
}

impl BitTiming {
    /// Quanta per bit.
    pub const fn quanta(&self) -> u32 {
        1 + self.seg1 + self.seg2
    }

    /// The bit rate this timing gives at `clock_hz`, rounded down.
    pub const fn bitrate(&self, clock_hz: u32) -> u32 {
        clock_hz / (self.prescaler * self.quanta())
    }

    /// Sample point in per mille of the bit.
    pub const fn sample_point_permille(&self) -> u32 {
        (1 + self.seg1) * 1000 / self.quanta()
    }

    /// True when every field lies in `limits`.
    pub const fn within(&self, limits: &Limits) -> bool {
        const fn in_range(v: u32, r: (u32, u32)) -> bool {
            v >= r.0 && v <= r.1
        }
        in_range(self.prescaler, limits.prescaler)
            && in_range(self.seg1, limits.seg1)
            && in_range(self.seg2, limits.seg2)
            && in_range(self.sjw, limits.sjw)
            && self.sjw <= self.seg2
    }

    /// The transmitter delay compensation offset that puts the secondary sample point at this
    /// timing's sample point (`prescaler × (1 + seg1)` kernel-clock periods after the
    /// measured transmitter delay; FDCAN_TDCR.TDCO), `None` when it does not fit the field.
    pub const fn tdc_offset(&self) -> Option<u32> {
        let o = self.prescaler * (1 + self.seg1);
        if o <= TDCO_MAX { Some(o) } else { None }
    }
}

/// Why no timing exists.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BitTimingError {
    /// A bit rate or clock of zero.
    Zero,
    /// The clock is too slow for the rate: fewer quanta per bit than the fields' minimum.
    ClockTooSlow,
    /// No prescaler in range divides the clock exactly into the rate with a quanta count the
    /// segments can hold.
    NoExactDivisor,
    /// The target sample point is not inside (0, 100) %.
    BadSamplePoint,
}

impl core::fmt::Display for BitTimingError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::Zero => "bit rate or clock is zero",
            Self::ClockTooSlow => "kernel clock too slow for the bit rate",
            Self::NoExactDivisor => {
                "no prescaler divides the kernel clock exactly into the bit rate"
            }
            Self::BadSamplePoint => "sample point must lie strictly between 0 and 1000 per mille",
        })
    }
}

/// The timing for `bitrate` at `clock_hz` with the sample point closest to `sample_permille`
/// inside `limits` (see the module doc for the search).
///
/// # Errors
/// [`BitTimingError`] when none exists.
pub fn compute(
    clock_hz: u32,
    bitrate: u32,
    sample_permille: u32,
    limits: &Limits,
) -> Result<BitTiming, BitTimingError> {
    if clock_hz == 0 || bitrate == 0 {
        return Err(BitTimingError::Zero);
    }
    if sample_permille == 0 || sample_permille >= 1000 {
        return Err(BitTimingError::BadSamplePoint);
    }
    let min_q = 1 + limits.seg1.0 + limits.seg2.0;
    let max_q = 1 + limits.seg1.1 + limits.seg2.1;
    if clock_hz / bitrate < min_q {
        return Err(BitTimingError::ClockTooSlow);
    }
    let mut best: Option<(u32, BitTiming)> = None;
    for prescaler in limits.prescaler.0..=limits.prescaler.1 {
        let per_bit = match prescaler.checked_mul(bitrate) {
            Some(p) if p <= clock_hz => p,
            _ => break,
        };
        if !clock_hz.is_multiple_of(per_bit) {
            continue;
        }
        let q = clock_hz / per_bit;
        if q < min_q || q > max_q {
            continue;
        }
        // Phase segment 2 from the sample point, rounded to the nearest quantum, then pushed
        // into range (seg1 takes the rest).
        let seg2_ideal = (q * (1000 - sample_permille) + 500) / 1000;
        let seg2_lo = limits.seg2.0.max((q - 1).saturating_sub(limits.seg1.1));
        let seg2_hi = limits.seg2.1.min((q - 1).saturating_sub(limits.seg1.0));
        if seg2_lo > seg2_hi {
            continue;
        }
        // max/min, not clamp: clamp's min > max panic would stay in the image.
        let seg2 = seg2_ideal.max(seg2_lo).min(seg2_hi);
        let seg1 = q - 1 - seg2;
        let sjw = seg2.max(limits.sjw.0).min(limits.sjw.1);
        let t = BitTiming {
            prescaler,
            seg1,
            seg2,
            sjw,
        };
        // Error in 1/1000 of a per mille, so that one quantum's difference always counts.
        let sp = (1 + seg1) * 1_000_000 / q;
        let err = sp.abs_diff(sample_permille * 1000);
        if best.is_none_or(|(e, _)| err < e) {
            best = Some((err, t));
        }
    }
    best.map(|(_, t)| t).ok_or(BitTimingError::NoExactDivisor)
}

/// Nominal and data timing of a CAN FD bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FdTiming {
    /// Arbitration phase.
    pub nominal: BitTiming,
    /// Data phase (bit-rate switch).
    pub data: BitTiming,
    /// FDCAN_TDCR.TDCO for the data phase.
    pub tdc_offset: u32,
}

/// Which phase failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FdTimingError {
    /// The arbitration phase.
    Nominal(BitTimingError),
    /// The data phase.
    Data(BitTimingError),
    /// The data phase's sample point is too far into the bit for TDCO's 7 bits.
    TdcOffset,
}

/// The project's bus: 1 Mbit/s arbitration at 80 % sample point, 5 Mbit/s data at 75 %
/// (CiA 601-3 style figures), with transmitter delay compensation, at `clock_hz` with the
/// driver's ranges.
///
/// # Errors
/// [`FdTimingError`] naming the phase.
pub fn fd_timing(
    clock_hz: u32,
    nominal_bps: u32,
    nominal_sp: u32,
    data_bps: u32,
    data_sp: u32,
) -> Result<FdTiming, FdTimingError> {
    let nominal = compute(clock_hz, nominal_bps, nominal_sp, &DRIVER_NOMINAL)
        .map_err(FdTimingError::Nominal)?;
    let data = compute(clock_hz, data_bps, data_sp, &DRIVER_DATA).map_err(FdTimingError::Data)?;
    let tdc_offset = data.tdc_offset().ok_or(FdTimingError::TdcOffset)?;
    Ok(FdTiming {
        nominal,
        data,
        tdc_offset,
    })
}

/// The bus of this firmware: 1 Mbit/s / 80 %, 5 Mbit/s / 75 %.
pub const NOMINAL_BPS: u32 = 1_000_000;
/// Nominal sample point, per mille.
pub const NOMINAL_SP: u32 = 800;
/// Data-phase bit rate.
pub const DATA_BPS: u32 = 5_000_000;
/// Data-phase sample point, per mille.
pub const DATA_SP: u32 = 750;

#[cfg(test)]
mod tests {
    use super::*;

    const MHZ: u32 = 1_000_000;

    #[test]
    fn project_bus_at_80_mhz() {
        let t = fd_timing(80 * MHZ, NOMINAL_BPS, NOMINAL_SP, DATA_BPS, DATA_SP).unwrap();
        assert_eq!(
            t.nominal,
            BitTiming {
                prescaler: 1,
                seg1: 63,
                seg2: 16,
                sjw: 16
            }
        );
        assert_eq!(
            t.data,
            BitTiming {
                prescaler: 1,
                seg1: 11,
                seg2: 4,
                sjw: 4
            }
        );
        assert_eq!(t.nominal.bitrate(80 * MHZ), 1_000_000);
        assert_eq!(t.data.bitrate(80 * MHZ), 5_000_000);
        assert_eq!(t.nominal.sample_point_permille(), 800);
        assert_eq!(t.data.sample_point_permille(), 750);
        assert_eq!(t.tdc_offset, 12);
        assert!(t.nominal.within(&RM0433_NOMINAL) && t.data.within(&RM0433_DATA));
    }

    #[test]
    fn exact_rates_and_sample_points_over_clocks() {
        for clock in [20, 40, 60, 80, 100, 120, 160, 200] {
            let clock = clock * MHZ;
            for (bps, sp, lim) in [
                (125_000, 875, DRIVER_NOMINAL),
                (250_000, 875, DRIVER_NOMINAL),
                (500_000, 800, DRIVER_NOMINAL),
                (1_000_000, 800, DRIVER_NOMINAL),
                (2_000_000, 750, DRIVER_DATA),
                (4_000_000, 750, DRIVER_DATA),
                (5_000_000, 750, DRIVER_DATA),
            ] {
                let Ok(t) = compute(clock, bps, sp, &lim) else {
                    continue;
                };
                assert!(t.within(&lim), "{t:?}");
                // Exact: the clock divides into the rate with no remainder.
                assert_eq!(clock % (t.prescaler * t.quanta()), 0);
                assert_eq!(t.bitrate(clock), bps);
                // Within half a quantum of the target.
                let half_q = 500 / t.quanta() + 1;
                assert!(
                    t.sample_point_permille().abs_diff(sp) <= half_q,
                    "{clock} {bps} {t:?}"
                );
                assert_eq!(t.sjw, t.seg2.min(lim.sjw.1));
            }
        }
    }

    #[test]
    fn five_mbit_data_phase_needs_a_clock_it_divides() {
        // 5 Mbit/s from 80, 40 and 20 MHz (16, 8, 4 quanta), never from 64 or 48 MHz.
        for clock in [80, 40, 20] {
            assert!(compute(clock * MHZ, DATA_BPS, DATA_SP, &DRIVER_DATA).is_ok());
        }
        assert_eq!(
            compute(64 * MHZ, DATA_BPS, DATA_SP, &DRIVER_DATA),
            Err(BitTimingError::NoExactDivisor)
        );
        assert_eq!(
            compute(48 * MHZ, 7_000_000, DATA_SP, &DRIVER_DATA),
            Err(BitTimingError::NoExactDivisor)
        );
    }

    #[test]
    fn typed_errors() {
        assert_eq!(
            compute(0, 1, 800, &DRIVER_NOMINAL),
            Err(BitTimingError::Zero)
        );
        assert_eq!(
            compute(80 * MHZ, 0, 800, &DRIVER_NOMINAL),
            Err(BitTimingError::Zero)
        );
        assert_eq!(
            compute(80 * MHZ, MHZ, 1000, &DRIVER_NOMINAL),
            Err(BitTimingError::BadSamplePoint)
        );
        assert_eq!(
            compute(80 * MHZ, MHZ, 0, &DRIVER_NOMINAL),
            Err(BitTimingError::BadSamplePoint)
        );
        // 2 quanta per bit are fewer than sync + seg1 + seg2 (3).
        assert_eq!(
            compute(10 * MHZ, 5 * MHZ, 750, &DRIVER_DATA),
            Err(BitTimingError::ClockTooSlow)
        );
        // 10 kbit/s from 480 MHz: 48,000 clocks per bit > 511 × 383.
        assert_eq!(
            compute(480 * MHZ, 1, 800, &DRIVER_NOMINAL),
            Err(BitTimingError::NoExactDivisor)
        );
        assert!(matches!(
            fd_timing(64 * MHZ, NOMINAL_BPS, 800, DATA_BPS, 750),
            Err(FdTimingError::Data(BitTimingError::NoExactDivisor))
        ));
    }

    #[test]
    fn range_limits_are_respected_at_the_edges() {
        // 1 Mbit/s data from 80 MHz: 80 quanta at prescaler 1 do not fit 1 + 31 + 15 = 47, so
        // the prescaler grows until they do (prescaler 2: 40 = 1 + 29 + 10).
        let t = compute(80 * MHZ, MHZ, 750, &DRIVER_DATA).unwrap();
        assert!(t.within(&DRIVER_DATA));
        assert!(t.quanta() <= 1 + 31 + 15);
        assert_eq!(t.bitrate(80 * MHZ), MHZ);
        // The largest bit the nominal driver range holds: 511 × 383 clocks.
        let clock = 511 * 383 * 1000;
        let t = compute(clock, 1000, 800, &DRIVER_NOMINAL).unwrap();
        assert_eq!((t.prescaler, t.quanta()), (511, 383));
        assert!(t.within(&DRIVER_NOMINAL) && t.within(&RM0433_NOMINAL));
        // One prescaler step beyond the driver's range but inside RM0433's: only the wider
        // limits find it.
        let clock = 512 * 385 * 1000;
        assert!(compute(clock, 1000, 800, &RM0433_NOMINAL).is_ok());
        assert_eq!(
            compute(clock, 1000, 800, &DRIVER_NOMINAL),
            Err(BitTimingError::NoExactDivisor)
        );
        // The driver's limits lie inside the register ranges.
        for (d, r) in [(DRIVER_NOMINAL, RM0433_NOMINAL), (DRIVER_DATA, RM0433_DATA)] {
            for (a, b) in [
                (d.prescaler, r.prescaler),
                (d.seg1, r.seg1),
                (d.seg2, r.seg2),
                (d.sjw, r.sjw),
            ] {
                assert!(a.0 >= b.0 && a.1 < b.1);
            }
        }
    }

    #[test]
    fn sample_point_is_clamped_into_the_segment_ranges() {
        // 95 % at 5 Mbit/s from 80 MHz would want seg2 = 1: allowed; 5 % wants seg1 = 0,
        // clamped to 1.
        let t = compute(80 * MHZ, DATA_BPS, 950, &DRIVER_DATA).unwrap();
        assert_eq!((t.seg1, t.seg2), (14, 1));
        let t = compute(80 * MHZ, DATA_BPS, 50, &DRIVER_DATA).unwrap();
        assert!(t.within(&DRIVER_DATA));
        assert_eq!(t.bitrate(80 * MHZ), DATA_BPS);
    }

    #[test]
    fn tdc_offset_field_limit() {
        let t = BitTiming {
            prescaler: 4,
            seg1: 31,
            seg2: 8,
            sjw: 8,
        };
        assert_eq!(t.tdc_offset(), None);
        let t = BitTiming {
            prescaler: 1,
            seg1: 11,
            seg2: 4,
            sjw: 4,
        };
        assert_eq!(t.tdc_offset(), Some(12));
    }
}
