//! The fixtures' energy tank: passivity of the fixture port whatever the experts do.
//!
//! Seed 000's fixtures are springs whose stiffness follows the experts' precision (eq. (11))
//! and whose attractor switches between experts (the MoE gates, eq. (7)–(10)), an expert
//! appearing or vanishing, the trajectory table being replaced. Each such change can put
//! energy into the spring that no motion of the arm put there, and a switching spring can
//! pump energy into the arm without bound (Ferraguti, Secchi, Fantuzzi, "A tank-based
//! approach to impedance control with variable stiffness", ICRA 2013). The tank bounds it:
//! it starts full at `tank_capacity`; the power the fixture delivers to the arm, `P = w·ẋ`
//! (wrench felt over the last period times the TCP twist), is drawn from it and the power the
//! fixture absorbs refills it up to the capacity, and so does the energy the coupling's damper
//! dissipates (the controller's own dissipation, which Ferraguti et al. store in the tank:
//! the controller as a whole stays passive). Below `tank_low` the fixture wrench is
//! scaled by `level / tank_low`, so at an empty tank the fixtures exert nothing. Hence the
//! energy the fixtures deliver never exceeds `tank_capacity` plus what they and the coupling
//! damper absorbed before, plus at most one period's energy (the step that empties the tank) — the energy-budget form
//! of passivity (Franken, Stramigioli, Misra, Secchi, Macchelli, "Bilateral telemanipulation
//! with time delays: a two-layer approach combining passivity and transparency", IEEE T-RO
//! 27(4), 2011), observed in discrete time as Hannaford and Ryu's passivity observer
//! ("Time-domain passivity control of haptic interfaces", IEEE T-RA 18(1), 2002).

use nalgebra::Vector6;

/// The tank.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tank {
    level: f32,
    capacity: f32,
}

impl Tank {
    /// A full tank of `capacity` J.
    pub fn new(capacity: f32) -> Self {
        Self {
            level: capacity,
            capacity,
        }
    }

    /// A new capacity (a new configuration); the level is kept, capped at it.
    pub fn set_capacity(&mut self, capacity: f32) {
        self.capacity = capacity;
        if self.level.is_nan() || self.level > capacity {
            self.level = capacity;
        }
    }

    /// Energy left (J).
    pub fn level(&self) -> f32 {
        self.level
    }

    /// Accounts one period: `felt` is the fixture wrench `[f; m]` the arm felt during it,
    /// `twist` the TCP twist `[v; ω]` (same frame), `dt` its length, `dissipated` the energy
    /// (J, ≥ 0) the controller's own dampers took out of the arms in it (the coupling's
    /// `D`), which the tank stores as Ferraguti et al. do. Returns the scale in [0, 1] for
    /// the next fixture wrench: 1 above `low` J, `level / low` below.
    pub fn step(
        &mut self,
        felt: &Vector6<f32>,
        twist: &Vector6<f32>,
        dt: f32,
        low: f32,
        dissipated: f32,
    ) -> f32 {
        let e = felt.dot(twist) * dt - if dissipated > 0.0 { dissipated } else { 0.0 };
        if e.is_finite() {
            self.level -= e;
        } else {
            // A non-finite twist says nothing about the energy: empty the tank (safe side).
            self.level = 0.0;
        }
        if self.level < 0.0 {
            self.level = 0.0;
        } else if self.level > self.capacity {
            self.level = self.capacity;
        }
        if self.level >= low {
            1.0
        } else if low > 0.0 {
            self.level / low
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_and_refills_within_capacity() {
        let mut t = Tank::new(2.0);
        let w = Vector6::new(10.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let v = Vector6::new(0.1, 0.0, 0.0, 0.0, 0.0, 0.0);
        // 1 W for 1.5 s: 1.5 J out of 2.
        for _ in 0..1500 {
            assert_eq!(t.step(&w, &v, 1e-3, 0.25, 0.0), 1.0);
        }
        assert!((t.level() - 0.5).abs() < 1e-3);
        // Absorbing refills, never past the capacity.
        for _ in 0..5000 {
            t.step(&w, &(-v), 1e-3, 0.25, 0.0);
        }
        assert_eq!(t.level(), 2.0);
        // Drawn below `low`, the scale falls linearly to zero.
        for _ in 0..1900 {
            t.step(&w, &v, 1e-3, 0.25, 0.0);
        }
        let s = t.step(&w, &v, 1e-3, 0.25, 0.0);
        assert!(s < 1.0 && (s - t.level() / 0.25).abs() < 1e-6, "{s}");
        for _ in 0..200 {
            t.step(&w, &v, 1e-3, 0.25, 0.0);
        }
        assert_eq!(t.step(&w, &v, 1e-3, 0.25, 0.0), 0.0);
    }

    #[test]
    fn a_non_finite_twist_empties_the_tank() {
        let mut t = Tank::new(2.0);
        let w = Vector6::repeat(1.0);
        assert_eq!(t.step(&w, &Vector6::repeat(f32::NAN), 1e-3, 0.5, 0.0), 0.0);
        assert_eq!(t.level(), 0.0);
    }
}
