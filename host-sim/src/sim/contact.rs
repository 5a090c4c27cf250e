//! Contact between the subsystem's connector face (the remote TCP) and the CubeSat backplane
//! (seed 000 §VI-C, Fig. 7), and the insertion criteria.
//!
//! The model is a penalty (spring-damper) contact evaluated every integration substep:
//!
//! - **Board and connector tops** are horizontal faces: below a face the TCP is pushed up by
//!   `k (z_face − z) − d ż` (only pushing, never pulling), with Coulomb friction `μ F_n`
//!   against the lateral velocity (regularised below [`V_SLIP`]).
//! - **Mating.** A TCP that reaches a connector's top face *aligned within seed 000's
//!   tolerance* — lateral ≤ [`cubesat::TOL_POSITION`], yaw ≤ [`cubesat::TOL_YAW`], tilt ≤
//!   [`cubesat::TOL_TILT`], with the connector's 180° rotation taken into account — drops into
//!   it, unless the connector is damaged. Inside, the housing's walls sit at exactly that
//!   clearance (stiff springs beyond it, laterally and in yaw/tilt), the contacts resist with a
//!   constant insertion friction [`INSERTION_FRICTION`], and the bottom stop is at
//!   [`cubesat::MATING_DEPTH`]. Pulling the TCP back above the top face releases it.
//! - **Jam.** A misaligned (or damaged) connector is just a face: the subsystem sits on it
//!   and the reason is recorded ([`JamReason`]).
//!
//! Insertion is complete when the TCP is at the bottom stop ([`InsertionOutcome`]); its
//! position and angle errors at that moment are reported as measured, not assumed.

use nalgebra::{Vector3, Vector6};
use serde::Serialize;
use shared::Pose;

use crate::scenario::cubesat::{self, Connector};

/// Normal stiffness of board and connector faces (N/m).
pub(crate) const K_FACE: f64 = 3.0e4;
/// Normal damping of the faces (N·s/m).
pub(crate) const D_FACE: f64 = 200.0;
/// Coulomb friction coefficient, aluminium on FR-4/plastic.
pub(crate) const MU: f64 = 0.3;
/// Slip velocity below which friction is regularised (m/s).
pub(crate) const V_SLIP: f64 = 2e-3;
/// Lateral stiffness of the housing walls beyond the clearance (N/m).
pub(crate) const K_WALL: f64 = 1.0e5;
/// Damping of the housing walls (N·s/m).
pub(crate) const D_WALL: f64 = 300.0;
/// Angular stiffness of the housing beyond the angular clearance (N·m/rad).
pub(crate) const K_WALL_ROT: f64 = 60.0;
/// Angular damping inside the housing (N·m·s/rad).
pub(crate) const D_WALL_ROT: f64 = 0.5;
/// Friction of the connector contacts during mating (N), opposing the insertion motion.
pub(crate) const INSERTION_FRICTION: f64 = 3.0;
/// Half size of the subsystem's connector face (m): the same part as on the board.
const HALF: [f64; 2] = [
    cubesat::CONNECTOR_SIZE[0] / 2.0,
    cubesat::CONNECTOR_SIZE[1] / 2.0,
];
/// Depth at which a TCP counts as fully mated (m below contact), leaving room for the stop's
/// spring deflection.
pub(crate) const FULL_DEPTH: f64 = cubesat::MATING_DEPTH - 0.2e-3;

/// Pose error of a TCP with respect to a connector's contact pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub(crate) struct Alignment {
    /// Lateral offset in the connector's frame, x along its long side (m).
    pub lateral: [f64; 2],
    /// Lateral distance (m).
    pub lateral_norm: f64,
    /// Rotation about the insertion axis, signed (rad).
    pub yaw: f64,
    /// Angle between TCP z and the insertion axis (rad).
    pub tilt: f64,
    /// Height of the TCP above the connector's top face (m).
    pub height: f64,
}

impl Alignment {
    /// The TCP `x` relative to connector `c`.
    pub(crate) fn of(x: &Pose<f64>, c: &Connector) -> Self {
        let contact = c.contact();
        let rc = contact.orientation.to_rotation_matrix();
        let d = rc.inverse() * (x.position - contact.position);
        let rel = (contact.orientation.inverse() * x.orientation).to_rotation_matrix();
        let m = rel.matrix();
        let tilt = m[(2, 2)].clamp(-1.0, 1.0).acos();
        let yaw = m[(1, 0)].atan2(m[(0, 0)]);
        // The contact frame's z points down into the board: height is −z in that frame.
        Self {
            lateral: [d.x, d.y],
            lateral_norm: (d.x * d.x + d.y * d.y).sqrt(),
            yaw,
            tilt,
            height: -d.z,
        }
    }

    /// Within seed 000's insertion tolerance (lateral, yaw, tilt; height not checked).
    pub(crate) fn within_tolerance(&self) -> bool {
        self.lateral_norm <= cubesat::TOL_POSITION
            && self.yaw.abs() <= cubesat::TOL_YAW
            && self.tilt <= cubesat::TOL_TILT
    }

    /// The footprints of the TCP's connector and this connector overlap (rectangles, the
    /// TCP's turned by the relative yaw).
    pub(crate) fn overlaps(&self) -> bool {
        let (s, c) = (self.yaw.sin().abs(), self.yaw.cos().abs());
        let hx = HALF[0] * c + HALF[1] * s;
        let hy = HALF[0] * s + HALF[1] * c;
        self.lateral[0].abs() < HALF[0] + hx && self.lateral[1].abs() < HALF[1] + hy
    }

    /// The angle error reported for an insertion: the larger of yaw and tilt (rad).
    pub(crate) fn angle_error(&self) -> f64 {
        self.yaw.abs().max(self.tilt)
    }
}

/// Why the subsystem sits on a connector instead of entering it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum JamReason {
    /// Lateral offset beyond tolerance.
    Lateral,
    /// Rotation about the insertion axis beyond tolerance (e.g. a 180° connector approached
    /// unrotated).
    Yaw,
    /// Tilt beyond tolerance.
    Tilt,
    /// The connector is damaged (E).
    Damaged,
}

impl JamReason {
    fn of(a: &Alignment, c: &Connector) -> Self {
        if c.damaged {
            JamReason::Damaged
        } else if a.lateral_norm > cubesat::TOL_POSITION {
            JamReason::Lateral
        } else if a.yaw.abs() > cubesat::TOL_YAW {
            JamReason::Yaw
        } else {
            JamReason::Tilt
        }
    }
}

/// A completed insertion.
///
/// Seed 000's tolerance is the alignment the subsystem needs to *enter* the connector; the
/// contact model makes it the capture condition, so `entry` is within it for every mating.
/// Inside, the housing walls sit at that clearance, so the alignment at full depth can exceed
/// it only by the walls' elastic deflection (tens of µm under the operator's lateral push);
/// it is reported as measured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub(crate) struct InsertionOutcome {
    /// Connector letter.
    pub connector: char,
    /// Alignment when the TCP entered the connector.
    pub entry: Alignment,
    /// Alignment at full depth.
    pub alignment: Alignment,
    /// The entry alignment was within tolerance.
    pub within_tolerance: bool,
}

/// What the contact is doing this instant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ContactState {
    /// Not touching anything.
    Free,
    /// On the board surface (between connectors).
    Board,
    /// Sitting on a connector's top face.
    Jammed {
        /// Connector letter.
        connector: char,
        /// Why it does not enter.
        reason: JamReason,
    },
    /// Inside a connector.
    Mating {
        /// Connector letter.
        connector: char,
        /// Depth below the top face (m).
        depth: f64,
    },
}

/// The backplane with its connectors, and the contact state that persists between substeps.
#[derive(Debug, Clone)]
pub struct Backplane {
    connectors: [Connector; 6],
    mating: Option<usize>,
    entry: Option<Alignment>,
    state: ContactState,
    /// Largest normal force seen (N).
    pub max_normal_force: f64,
}

impl Default for Backplane {
    fn default() -> Self {
        Self::new(cubesat::connectors())
    }
}

/// Contact force: pushing only, spring-damper along the face normal (world +z).
fn face_force(penetration: f64, vz: f64) -> f64 {
    if penetration <= 0.0 {
        0.0
    } else {
        (K_FACE * penetration - D_FACE * vz).max(0.0)
    }
}

/// Regularised Coulomb friction against the lateral velocity `v` (world x, y).
fn friction(fn_: f64, v: &Vector3<f64>) -> Vector3<f64> {
    let vt = Vector3::new(v.x, v.y, 0.0);
    let s = (vt.norm_squared() + V_SLIP * V_SLIP).sqrt();
    -vt * (MU * fn_ / s)
}

impl Backplane {
    /// A backplane with the given connectors.
    pub fn new(connectors: [Connector; 6]) -> Self {
        Self {
            connectors,
            mating: None,
            entry: None,
            state: ContactState::Free,
            max_normal_force: 0.0,
        }
    }

    /// The connectors.
    pub fn connectors(&self) -> &[Connector; 6] {
        &self.connectors
    }

    /// The state after the last [`Backplane::wrench`].
    pub fn state(&self) -> ContactState {
        self.state
    }

    /// The completed insertion, if the TCP is at the bottom of a connector.
    pub(crate) fn insertion(&self, x: &Pose<f64>) -> Option<InsertionOutcome> {
        let c = &self.connectors[self.mating?];
        let entry = self.entry?;
        let a = Alignment::of(x, c);
        (-a.height >= FULL_DEPTH).then(|| InsertionOutcome {
            connector: c.name,
            entry,
            alignment: a,
            within_tolerance: entry.within_tolerance(),
        })
    }

    /// The contact wrench `[f; m about the TCP]` (world axes) on the TCP at pose `x` moving
    /// with twist `v = [linear; angular]`, and the state update.
    pub(crate) fn wrench(&mut self, x: &Pose<f64>, v: &Vector6<f64>) -> Vector6<f64> {
        let lin = Vector3::new(v[0], v[1], v[2]);
        let ang = Vector3::new(v[3], v[4], v[5]);
        let mut f = Vector3::zeros();
        let mut m = Vector3::zeros();

        // Inside a connector: housing walls, insertion friction, bottom stop.
        if let Some(i) = self.mating {
            let c = self.connectors[i];
            let a = Alignment::of(x, &c);
            if a.height > 0.0 {
                self.mating = None;
            } else {
                let contact = c.contact();
                let rc = contact.orientation.to_rotation_matrix();
                // Lateral walls at the clearance, in the connector frame.
                let mut fl = Vector3::zeros();
                if a.lateral_norm > cubesat::TOL_POSITION {
                    let dir = Vector3::new(a.lateral[0], a.lateral[1], 0.0) / a.lateral_norm;
                    let vloc = rc.inverse() * lin;
                    let vn = vloc.x * dir.x + vloc.y * dir.y;
                    fl = -dir * (K_WALL * (a.lateral_norm - cubesat::TOL_POSITION) + D_WALL * vn);
                }
                f += rc * fl;
                // Insertion friction against the vertical motion, bottom stop.
                let depth = -a.height;
                f.z -= INSERTION_FRICTION * (lin.z / (lin.z.abs() + V_SLIP)).clamp(-1.0, 1.0);
                let pen = depth - cubesat::MATING_DEPTH;
                let fn_ = face_force(pen, lin.z);
                f.z += fn_;
                // Angular walls: yaw about the insertion axis and tilt of it.
                let axis_world = rc * Vector3::z();
                let tcp_z = x.orientation * Vector3::z();
                if a.yaw.abs() > cubesat::TOL_YAW {
                    let over = a.yaw.abs() - cubesat::TOL_YAW;
                    m -= axis_world * (a.yaw.signum() * K_WALL_ROT * over);
                }
                if a.tilt > cubesat::TOL_TILT {
                    let k = tcp_z.cross(&axis_world);
                    if k.norm() > 1e-12 {
                        m += k.normalize() * (K_WALL_ROT * (a.tilt - cubesat::TOL_TILT));
                    }
                }
                m -= ang * D_WALL_ROT;
                self.max_normal_force = self.max_normal_force.max(fn_);
                self.state = ContactState::Mating {
                    connector: c.name,
                    depth,
                };
                return Vector6::new(f.x, f.y, f.z, m.x, m.y, m.z);
            }
        }

        // Outside: connector tops first, then the board.
        self.state = ContactState::Free;
        for (i, c) in self.connectors.iter().enumerate() {
            let a = Alignment::of(x, c);
            if !a.overlaps() || a.height > 0.0 {
                continue;
            }
            if !c.damaged && a.within_tolerance() {
                self.mating = Some(i);
                self.entry = Some(a);
                self.state = ContactState::Mating {
                    connector: c.name,
                    depth: -a.height,
                };
                return Vector6::zeros();
            }
            let fn_ = face_force(-a.height, lin.z);
            f.z += fn_;
            f += friction(fn_, &lin);
            self.max_normal_force = self.max_normal_force.max(fn_);
            self.state = ContactState::Jammed {
                connector: c.name,
                reason: JamReason::of(&a, c),
            };
            return Vector6::new(f.x, f.y, f.z, 0.0, 0.0, 0.0);
        }
        let z_board = cubesat::BOARD_CENTRE[2];
        // The table around the board is modelled at the board's height.
        let pen = z_board - x.position.z;
        if pen > 0.0 {
            let fn_ = face_force(pen, lin.z);
            f.z += fn_;
            f += friction(fn_, &lin);
            self.max_normal_force = self.max_normal_force.max(fn_);
            self.state = ContactState::Board;
        }
        Vector6::new(f.x, f.y, f.z, m.x, m.y, m.z)
    }
}

/// A rotation by `angle` about world z applied to the TCP-down orientation (for tests and the
/// operator).
pub fn tcp_down_with_yaw(yaw: f64) -> nalgebra::UnitQuaternion<f64> {
    nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * cubesat::tcp_down()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(c: &Connector, dx: f64, dy: f64, dz: f64, yaw: f64) -> Pose<f64> {
        let p = c.contact();
        let q = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * p.orientation;
        Pose::new(p.position + Vector3::new(dx, dy, dz), q)
    }

    #[test]
    fn alignment_of_the_contact_pose_is_zero() {
        for c in cubesat::connectors() {
            let a = Alignment::of(&c.contact(), &c);
            assert!(
                a.lateral_norm < 1e-12 && a.yaw.abs() < 1e-9 && a.tilt < 1e-6,
                "{a:?}"
            );
            assert!(a.within_tolerance() && a.overlaps());
            let ins = Alignment::of(&c.insertion(), &c);
            assert!((ins.height + cubesat::MATING_DEPTH).abs() < 1e-12);
        }
    }

    #[test]
    fn rotated_connector_needs_the_turned_tcp() {
        let d = cubesat::connector('D').unwrap();
        // The unrotated TCP above D: 180° yaw error.
        let p = Pose::new(d.contact().position, cubesat::tcp_down());
        let a = Alignment::of(&p, &d);
        assert!((a.yaw.abs() - core::f64::consts::PI).abs() < 1e-9);
        assert!(!a.within_tolerance());
        assert!(a.overlaps(), "a 180° turned rectangle overlaps");
    }

    #[test]
    fn aligned_tcp_inserts_into_f() {
        let f = cubesat::connector('F').unwrap();
        let mut b = Backplane::default();
        let v = Vector6::zeros();
        // Lower the TCP through the top face in 0.1 mm steps, 0.5 mm off and 3° turned.
        let mut out = None;
        for k in 0..60 {
            let x = at(
                &f,
                0.4e-3,
                -0.2e-3,
                1e-3 - k as f64 * 1e-4,
                3f64.to_radians(),
            );
            let w = b.wrench(&x, &v);
            assert!(w[2] >= 0.0);
            out = out.or(b.insertion(&x));
        }
        let o = out.expect("inserted");
        assert_eq!(o.connector, 'F');
        assert!(o.within_tolerance);
        assert!((o.alignment.lateral_norm - (0.4e-3f64.hypot(0.2e-3))).abs() < 1e-9);
        assert!((o.entry.lateral_norm - o.alignment.lateral_norm).abs() < 1e-12);
        assert!(o.entry.height <= 0.0 && o.entry.height > -1e-4);
    }

    #[test]
    fn misaligned_tcp_jams_and_is_pushed_back() {
        let f = cubesat::connector('F').unwrap();
        let mut b = Backplane::default();
        let x = at(&f, 1.0e-3, 0.0, -0.5e-3, 0.0);
        let w = b.wrench(&x, &Vector6::zeros());
        assert!((w[2] - K_FACE * 0.5e-3).abs() < 1e-9, "{w}");
        assert_eq!(
            b.state(),
            ContactState::Jammed {
                connector: 'F',
                reason: JamReason::Lateral
            }
        );
        assert!(b.insertion(&at(&f, 1.0e-3, 0.0, -4e-3, 0.0)).is_none());
        // Yaw beyond 4°.
        let x = at(&f, 0.0, 0.0, -0.5e-3, 5f64.to_radians());
        b.wrench(&x, &Vector6::zeros());
        assert!(matches!(
            b.state(),
            ContactState::Jammed {
                reason: JamReason::Yaw,
                ..
            }
        ));
    }

    #[test]
    fn damaged_connector_never_mates() {
        let e = cubesat::connector('E').unwrap();
        let mut b = Backplane::default();
        let w = b.wrench(&at(&e, 0.0, 0.0, -0.3e-3, 0.0), &Vector6::zeros());
        assert!(w[2] > 0.0);
        assert_eq!(
            b.state(),
            ContactState::Jammed {
                connector: 'E',
                reason: JamReason::Damaged
            }
        );
    }

    #[test]
    fn walls_hold_the_clearance_and_lifting_releases() {
        let f = cubesat::connector('F').unwrap();
        let mut b = Backplane::default();
        b.wrench(&at(&f, 0.0, 0.0, -0.1e-3, 0.0), &Vector6::zeros());
        assert!(matches!(
            b.state(),
            ContactState::Mating { connector: 'F', .. }
        ));
        // Pushed 0.2 mm beyond the clearance: the wall pushes back.
        let w = b.wrench(
            &at(&f, cubesat::TOL_POSITION + 0.2e-3, 0.0, -2e-3, 0.0),
            &Vector6::zeros(),
        );
        assert!((w[0] + K_WALL * 0.2e-3).abs() < 1e-6, "{w}");
        // Above the face again: free.
        b.wrench(&at(&f, 0.0, 0.0, 1e-3, 0.0), &Vector6::zeros());
        assert_eq!(b.state(), ContactState::Free);
    }

    #[test]
    fn board_surface_and_friction() {
        let mut b = Backplane::default();
        let x = Pose::new(
            Vector3::new(
                cubesat::BOARD_CENTRE[0],
                cubesat::BOARD_CENTRE[1],
                cubesat::BOARD_CENTRE[2] - 1e-3,
            ),
            cubesat::tcp_down(),
        );
        let w = b.wrench(&x, &Vector6::new(0.1, 0.0, 0.0, 0.0, 0.0, 0.0));
        assert_eq!(b.state(), ContactState::Board);
        assert!((w[2] - 30.0).abs() < 1e-9);
        assert!((w[0] + MU * 30.0 * 0.1 / (0.01f64 + V_SLIP * V_SLIP).sqrt()).abs() < 1e-9);
    }
}
