//! The firmware's end-effector frames and the conversions of every pose the simulator hands
//! the firmware (vision experts, `x_targ`, trajectory samples) into them.

use nalgebra::Matrix6;
use shared::Pose;
use shared::wire::cov::{pack6, unpack6};
use shared::wire::table::TrajectorySample;

use super::arm_node::{input_tool, remote_tool};

/// What the firmware takes as each arm's end effector: the tool transforms of *its*
/// kinematic models (flange → end effector), sent in the configuration upload
/// (`Config::remote_tool`, `Config::input_tool`). The simulator's physical TCPs are the
/// subsystem's connector face ([`remote_tool`]) and the handle ([`input_tool`]), so every pose
/// it hands the firmware — vision expert means and covariances, `x_targ`, trajectory samples —
/// is re-expressed in the firmware's end-effector frame ([`FirmwareFrames::to_fw`],
/// [`FirmwareFrames::cov_to_fw`]), and the initial input-device configuration makes the
/// *firmware's* coupling error of eq. (1) zero. When the firmware uses the same tools, set
/// them here and the conversion is the identity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FirmwareFrames {
    /// The firmware's remote-arm tool, flange frame.
    pub remote_tool: Pose<f64>,
    /// The firmware's input-device tool, flange frame.
    pub input_tool: Pose<f64>,
}

impl Default for FirmwareFrames {
    fn default() -> Self {
        Self {
            remote_tool: Pose::identity(),
            input_tool: Pose::identity(),
        }
    }
}

/// `a ∘ b` for poses (b expressed in a's frame).
pub(crate) fn compose(a: &Pose<f64>, b: &Pose<f64>) -> Pose<f64> {
    Pose::new(
        a.position + a.orientation * b.position,
        a.orientation * b.orientation,
    )
}

pub(crate) fn inverse(a: &Pose<f64>) -> Pose<f64> {
    let qi = a.orientation.inverse();
    Pose::new(-(qi * a.position), qi)
}

impl FirmwareFrames {
    /// The simulator's own tools (connector face, handle): no conversion of poses needed.
    pub(crate) fn sim_tools() -> Self {
        Self {
            remote_tool: remote_tool(),
            input_tool: input_tool(),
        }
    }

    /// `D = T_phys⁻¹ T_fw`: the firmware's end effector in the physical TCP frame.
    fn offset(&self) -> Pose<f64> {
        compose(&inverse(&remote_tool()), &self.remote_tool)
    }

    /// A remote TCP pose (physical) as the firmware's end-effector pose: `x · D`.
    pub fn to_fw(&self, x_tcp: &Pose<f64>) -> Pose<f64> {
        compose(x_tcp, &self.offset())
    }

    /// A tangent covariance at the TCP pose `x_tcp` moved to the firmware's end effector: a
    /// rotation `δθ` (world) moves the end-effector point by `δθ × r`, `r = R_tcp d`, so
    /// `Σ' = A Σ Aᵀ` with `A = [[I, −[r]×], [0, I]]`.
    pub(crate) fn cov_to_fw(&self, x_tcp: &Pose<f64>, cov: &Matrix6<f64>) -> Matrix6<f64> {
        let r = x_tcp.orientation * self.offset().position;
        let mut a = Matrix6::identity();
        a.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(-shared::kinematics::adjoint::skew(&r)));
        a * cov * a.transpose()
    }

    /// A trajectory sample (TCP frame) in the firmware's frame.
    pub(crate) fn sample_to_fw(&self, s: &TrajectorySample) -> TrajectorySample {
        let Ok(mean) = Pose::from_array(s.mean.map(f64::from)) else {
            return *s;
        };
        let cov = unpack6::<f64>(&s.cov_upper);
        TrajectorySample {
            t: s.t,
            mean: to_f32(self.to_fw(&mean).to_array()),
            cov_upper: pack6(&self.cov_to_fw(&mean, &cov)),
        }
    }
}

/// `f64` values as the wire's `f32`.
pub(crate) fn to_f32<const N: usize>(a: [f64; N]) -> [f32; N] {
    a.map(|x| x as f32)
}
