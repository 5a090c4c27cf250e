//! The CubeSat subsystem insertion of seed 000 §VI-C (Fig. 7).
//!
//! A 100 mm × 100 mm backplane lies on the table in front of the remote arm. Six connectors
//! sit on it in two rows of three, 30 mm apart:
//!
//! ```text
//!        y ↑      (back)   A     B     C
//!          |      (front)  F     E     D
//!          +——→ x
//! ```
//!
//! - **E**, the middle of the front row, is *damaged*: the trajectory fixture (learned from
//!   demonstrations recorded before the damage) leads there.
//! - **F**, front left, is the connector the operator must insert into.
//! - **B** and **D** are mounted rotated by 180° about the board normal (Fig. 6(d)): the
//!   subsystem only mates with them if the gripper is turned by 180° too.
//!
//! Each connector's [`Connector::insertion`] pose is the tool-centre-point (TCP) pose at full
//! mating: the TCP is the subsystem's connector face, its z axis pointing down into the board
//! (a 180° rotation about world x from the world frame), turned by another 180° about the
//! board normal for the rotated connectors. All poses are in the remote arm's base frame (m).

use nalgebra::{UnitQuaternion, Vector3};
use shared::Pose;

/// Board centre in the remote arm's base frame (m): 0.55 m in front of the base, on a
/// table 0.20 m above the base's mounting plane.
pub(crate) const BOARD_CENTRE: [f64; 3] = [0.55, 0.0, 0.20];
/// Board size (m).
pub(crate) const BOARD_SIZE: [f64; 2] = [0.10, 0.10];
/// Connector footprint (m): long side along x when not rotated.
pub(crate) const CONNECTOR_SIZE: [f64; 2] = [0.020, 0.006];
/// Connector height above the board (m).
pub(crate) const CONNECTOR_HEIGHT: f64 = 0.006;
/// Connector pitch (m).
pub(crate) const PITCH: f64 = 0.030;
/// Length scale `l_x = l_y = l_z` of the gating function eq. (8) for this board (m).
///
/// Seed 000 §VI quotes 0.06 m, but with connectors 30 mm apart (the paper's own figure: the
/// trajectory fixture's target E lies 3 cm from F) a 0.06 m RBF gives a neighbour 25 mm away
/// (after the 5 mm dead zone) a gate of exp(−½·(25/60)²) = 0.92: the experts are weighted almost
/// equally everywhere, eq. (10) adds their spread (σ ≈ 23 mm) to Σ_VS, and eq. (11) (κ = 3·10³)
/// then zeroes the visual-servoing stiffness — no vision guidance at all, which contradicts the
/// paper's "< 1 mm, four orders of magnitude below the trajectory's covariance" near F. The
/// paper says l_i "adjust the gating function to the scale of the problem"; 6 mm makes the
/// neighbour's gate exp(−½·(25/6)²) ≈ 2·10⁻⁴ at the target, so Σ_VS ≈ Σ_F there, while halfway
/// between two connectors the gates are equal and the fixture is soft (switching stays possible).
pub(crate) const GATE_LENGTH: f64 = 0.006;
/// Insertion tolerance (seed 000 §VI-C): lateral position error (m).
pub(crate) const TOL_POSITION: f64 = 0.7e-3;
/// Insertion tolerance: rotation about the insertion axis (rad), 4°.
pub(crate) const TOL_YAW: f64 = 4.0 * core::f64::consts::PI / 180.0;
/// Insertion tolerance: tilt of the insertion axis (rad), 2°.
pub(crate) const TOL_TILT: f64 = 2.0 * core::f64::consts::PI / 180.0;
/// Mating depth: the TCP travels this far below first contact to be inserted (m).
pub(crate) const MATING_DEPTH: f64 = 0.004;
/// Height above the board where the manipulation time starts (seed 000: 10 cm).
pub(crate) const MANIPULATION_START_HEIGHT: f64 = 0.10;

/// One backplane connector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Connector {
    /// Letter of Fig. 7.
    pub name: char,
    /// Centre of the connector's top face (m).
    pub centre: [f64; 3],
    /// Mounted rotated by 180° about the board normal.
    pub rotated: bool,
    /// Damaged (cannot be mated; the trajectory fixture's target).
    pub damaged: bool,
}

impl Connector {
    /// The TCP pose at first contact (connector faces touching).
    pub fn contact(&self) -> Pose<f64> {
        let yaw = if self.rotated {
            core::f64::consts::PI
        } else {
            0.0
        };
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * tcp_down();
        Pose::new(Vector3::from(self.centre), q)
    }

    /// The TCP pose at full mating ([`MATING_DEPTH`] below contact).
    pub fn insertion(&self) -> Pose<f64> {
        let mut p = self.contact();
        p.position.z -= MATING_DEPTH;
        p
    }
}

/// The TCP orientation pointing straight down (180° about world x).
pub fn tcp_down() -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), core::f64::consts::PI)
}

/// The six connectors A–F.
pub fn connectors() -> [Connector; 6] {
    let [cx, cy, cz] = BOARD_CENTRE;
    let top = cz + CONNECTOR_HEIGHT;
    let at = |i: f64, j: f64| [cx + i * PITCH, cy + j * PITCH, top];
    [
        Connector {
            name: 'A',
            centre: at(-1.0, 0.5),
            rotated: false,
            damaged: false,
        },
        Connector {
            name: 'B',
            centre: at(0.0, 0.5),
            rotated: true,
            damaged: false,
        },
        Connector {
            name: 'C',
            centre: at(1.0, 0.5),
            rotated: false,
            damaged: false,
        },
        Connector {
            name: 'D',
            centre: at(1.0, -0.5),
            rotated: true,
            damaged: false,
        },
        Connector {
            name: 'E',
            centre: at(0.0, -0.5),
            rotated: false,
            damaged: true,
        },
        Connector {
            name: 'F',
            centre: at(-1.0, -0.5),
            rotated: false,
            damaged: false,
        },
    ]
}

/// The connector with letter `name`.
pub fn connector(name: char) -> Option<Connector> {
    connectors().into_iter().find(|c| c.name == name)
}

/// The approximate PCB location `x_targ` of the initialisation expert (eq. (18)), supplied
/// externally as seed 000 §VI-A-c says: the board centre at connector height, TCP down.
pub fn x_targ() -> Pose<f64> {
    let [cx, cy, cz] = BOARD_CENTRE;
    Pose::new(Vector3::new(cx, cy, cz + CONNECTOR_HEIGHT), tcp_down())
}

/// Where trials start: the TCP 0.25 m above the board, offset towards the base.
pub fn start_pose() -> Pose<f64> {
    let [cx, cy, cz] = BOARD_CENTRE;
    Pose::new(Vector3::new(cx - 0.12, cy + 0.08, cz + 0.25), tcp_down())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_matches_the_paper() {
        let c = connectors();
        assert_eq!(c.iter().filter(|c| c.damaged).count(), 1);
        assert!(connector('E').unwrap().damaged);
        let f = connector('F').unwrap();
        assert!(
            f.centre[0] < BOARD_CENTRE[0] && f.centre[1] < BOARD_CENTRE[1],
            "F is front left"
        );
        assert!(connector('D').unwrap().rotated);
        // Rotated connectors need the TCP turned by 180° about the board normal.
        let (d, e) = (
            connector('D').unwrap().contact(),
            connector('E').unwrap().contact(),
        );
        let angle = d.log(&e).fixed_rows::<3>(3).norm();
        assert!((angle - core::f64::consts::PI).abs() < 1e-9);
        // All on the board.
        for k in c {
            assert!((k.centre[0] - BOARD_CENTRE[0]).abs() < BOARD_SIZE[0] / 2.0);
            assert!((k.centre[1] - BOARD_CENTRE[1]).abs() < BOARD_SIZE[1] / 2.0);
        }
    }
}
