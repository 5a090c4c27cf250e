//! The FDCAN's fault confinement state as the node's [`BusHealth`].

use shared::bus::BusHealth;

/// Error counter level of the warning state (ISO 11898-1: 96).
pub const WARNING_LEVEL: u8 = 96;

/// The health from FDCAN_PSR (bus-off `BO`, error-passive `EP`) and FDCAN_ECR (transmit and
/// receive error counters).
pub fn from_status(bus_off: bool, error_passive: bool, tec: u8, rec: u8) -> BusHealth {
    if bus_off {
        BusHealth::BusOff
    } else if error_passive {
        BusHealth::Passive
    } else if tec >= WARNING_LEVEL || rec >= WARNING_LEVEL {
        BusHealth::Warning
    } else {
        BusHealth::Active
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn states() {
        assert_eq!(from_status(false, false, 0, 0), BusHealth::Active);
        assert_eq!(from_status(false, false, 95, 95), BusHealth::Active);
        assert_eq!(from_status(false, false, 96, 0), BusHealth::Warning);
        assert_eq!(from_status(false, false, 0, 127), BusHealth::Warning);
        assert_eq!(from_status(false, true, 130, 0), BusHealth::Passive);
        assert_eq!(from_status(true, true, 255, 0), BusHealth::BusOff);
        assert!(from_status(false, true, 0, 0).is_fault());
        assert!(!from_status(false, false, 200, 0).is_fault());
    }
}
