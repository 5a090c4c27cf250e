//! An emulated arm's joint drives as a CAN node: each cycle they publish the arm's
//! [`JointState`] and apply the last [`TorqueCommand`] addressed to their arm (seed 000 §III-A:
//! torque-controlled, gravity-compensated arms; `τ = Jᵀw` is computed by the controller).
//!
//! Two arms exist, as in the paper (Fig. 2, two KUKA LWR4s):
//! - the **remote arm** (arm 0) carries the gripper, the CubeSat subsystem and the in-hand
//!   camera CAM1 (Fig. 7). Their combined rigid body is [`remote_payload`], and the TCP is
//!   the subsystem's connector face, [`remote_tool`] from the flange;
//! - the **input device** (arm 1) is a second LWR4 whose TCP is the handle the operator holds,
//!   [`input_tool`] from the flange, with a light handle payload ([`input_payload`]).
//!
//! The firmware must use the same tool transforms for its kinematics, or its `x_ee` is not the
//! pose the vision experts and the trajectory table describe.
//!
//! Drive behaviour: a command with `ENABLE` is applied (saturated at the torque limits by the
//! dynamics); `SAFE_STOP` or no `ENABLE` applies the drives' own joint damping
//! [`BRAKE_DAMPING`] instead (the brakes of a real LWR); a missing command is held for
//! [`HOLD_TICKS`] cycles and then replaced by the same damping, with `COMMAND_STALE` set in the
//! joint state flags.
//!
//! Like every CAN node of the setup the drives announce themselves with a `Status` heartbeat
//! at 10 Hz ([`ArmNode::heartbeat`]); the controller watches it and reports a silent node in
//! its own `Status::heartbeat_lost`.

use nalgebra::{Matrix3, UnitQuaternion, Vector3, Vector6};
use shared::Pose;
use shared::kinematics::{ArmModel, JOINTS, JointVector};
use shared::wire::messages::{
    JointState, Message, NodeState, Status, TorqueCommand, joint_flags, torque_flags,
};
use shared::wire::{Arm, NodeRole};

use super::dynamics::{ArmDynamics, JointStateF64, Payload};
use super::link::RoleFrames;

/// Flange → remote TCP: the gripper (0.12 m) plus the held subsystem down to its connector
/// face (0.08 m) along the flange z axis: 0.20 m, no rotation. The TCP's z axis is the
/// insertion direction (see `scenario::cubesat`).
pub(crate) const REMOTE_TOOL_Z: f64 = 0.20;
/// Flange → input handle: a 0.10 m handle along the flange z axis.
pub(crate) const INPUT_TOOL_Z: f64 = 0.10;
/// Cycles a command is held when the next one is missing.
pub(crate) const HOLD_TICKS: u32 = 3;
/// Joint damping of the drives when not enabled or in safe stop (N·m·s/rad).
pub(crate) const BRAKE_DAMPING: f64 = 20.0;

/// [`REMOTE_TOOL_Z`] as a pose in the flange frame.
pub(crate) fn remote_tool() -> Pose<f64> {
    Pose::new(
        Vector3::new(0.0, 0.0, REMOTE_TOOL_Z),
        UnitQuaternion::identity(),
    )
}

/// [`INPUT_TOOL_Z`] as a pose in the flange frame.
pub(crate) fn input_tool() -> Pose<f64> {
    Pose::new(
        Vector3::new(0.0, 0.0, INPUT_TOOL_Z),
        UnitQuaternion::identity(),
    )
}

/// A solid box's inertia about its centre (kg·m²).
fn cuboid(m: f64, x: f64, y: f64, z: f64) -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(
        m * (y * y + z * z) / 12.0,
        m * (x * x + z * z) / 12.0,
        m * (x * x + y * y) / 12.0,
    ))
}

/// Several rigid bodies as one payload (parallel-axis theorem).
fn merge(bodies: &[(f64, Vector3<f64>, Matrix3<f64>)]) -> Payload {
    let mass: f64 = bodies.iter().map(|b| b.0).sum();
    let com = bodies.iter().map(|b| b.1 * b.0).sum::<Vector3<f64>>() / mass;
    let inertia = bodies
        .iter()
        .map(|(m, c, i)| {
            let d = c - com;
            i + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * *m
        })
        .sum();
    Payload { mass, com, inertia }
}

/// The remote arm's end-of-arm payload, flange frame, our estimate of Fig. 7's hardware:
/// a 0.9 kg parallel gripper (0.08 × 0.08 × 0.12 m box centred 0.06 m out), the 0.25 kg
/// CubeSat subsystem (a 0.095 × 0.09 × 0.02 m board stack hanging 0.16 m out), and a 0.1 kg
/// camera CAM1 beside the gripper (0.05 m off-axis, 0.06 m out).
pub(crate) fn remote_payload() -> Payload {
    merge(&[
        (
            0.9,
            Vector3::new(0.0, 0.0, 0.06),
            cuboid(0.9, 0.08, 0.08, 0.12),
        ),
        (
            0.25,
            Vector3::new(0.0, 0.0, 0.16),
            cuboid(0.25, 0.095, 0.09, 0.02),
        ),
        (
            0.1,
            Vector3::new(0.05, 0.0, 0.06),
            cuboid(0.1, 0.03, 0.03, 0.04),
        ),
    ])
}

/// The input device's handle: 0.3 kg, a 0.03 × 0.03 × 0.10 m grip centred 0.05 m out.
pub(crate) fn input_payload() -> Payload {
    merge(&[(
        0.3,
        Vector3::new(0.0, 0.0, 0.05),
        cuboid(0.3, 0.03, 0.03, 0.10),
    )])
}

/// Counters of one drive node.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct DriveCounters {
    /// Torque commands accepted.
    pub commands: u64,
    /// Cycles without a fresh command.
    pub stale_cycles: u64,
    /// Cycles in safe stop (or not enabled).
    pub safe_cycles: u64,
    /// Cycles with a joint at a position limit.
    pub limit_cycles: u64,
}

/// One arm's drives.
#[derive(Debug, Clone)]
pub struct ArmNode {
    arm: Arm,
    dynamics: ArmDynamics,
    state: JointStateF64,
    command: Option<TorqueCommand>,
    fresh: bool,
    missing: u32,
    at_limit: bool,
    stale: bool,
    counters: DriveCounters,
}

impl ArmNode {
    /// Drives of `arm` with `dynamics`, at rest at `q0`.
    pub fn new(arm: Arm, dynamics: ArmDynamics, q0: [f64; JOINTS]) -> Self {
        Self {
            arm,
            dynamics,
            state: JointStateF64 {
                q: JointVector::from(q0),
                dq: JointVector::zeros(),
            },
            command: None,
            fresh: false,
            missing: 0,
            at_limit: false,
            stale: false,
            counters: DriveCounters::default(),
        }
    }

    /// The remote arm: LWR4 with [`remote_tool`] and [`remote_payload`].
    pub(crate) fn remote(q0: [f64; JOINTS]) -> Self {
        let model = ArmModel::lwr4()
            .with_tool(remote_tool())
            .unwrap_or_else(|_| ArmModel::lwr4());
        Self::new(
            Arm::Remote,
            ArmDynamics::lwr4(model, Some(remote_payload())),
            q0,
        )
    }

    /// The input device: LWR4 with [`input_tool`] and [`input_payload`].
    pub(crate) fn input(q0: [f64; JOINTS]) -> Self {
        let model = ArmModel::lwr4()
            .with_tool(input_tool())
            .unwrap_or_else(|_| ArmModel::lwr4());
        Self::new(
            Arm::Input,
            ArmDynamics::lwr4(model, Some(input_payload())),
            q0,
        )
    }

    /// Which arm.
    pub(crate) fn arm(&self) -> Arm {
        self.arm
    }

    /// The dynamics model.
    pub fn dynamics(&self) -> &ArmDynamics {
        &self.dynamics
    }

    /// The joint state.
    pub fn state(&self) -> &JointStateF64 {
        &self.state
    }

    /// Counters.
    pub fn counters(&self) -> DriveCounters {
        self.counters
    }

    /// The TCP pose and twist `J q̇`.
    pub(crate) fn tcp(&self) -> (Pose<f64>, Vector6<f64>) {
        let q: [f64; JOINTS] = self.state.q.into();
        let (x, j) = self.dynamics.model().fk_and_jacobian(&q);
        (x, j * self.state.dq)
    }

    /// The joint-state message of this cycle (tick `tick`).
    pub(crate) fn joint_state(&self, tick: u32) -> Message {
        let mut flags = joint_flags::VALID | joint_flags::ENABLED;
        if self.at_limit {
            flags |= joint_flags::AT_LIMIT;
        }
        if self.stale {
            flags |= joint_flags::COMMAND_STALE;
        }
        Message::JointState(JointState {
            arm: self.arm,
            tick,
            q: self.state.q.map(|x| x as f32).into(),
            dq: self.state.dq.map(|x| x as f32).into(),
            flags,
        })
    }

    /// The drives' heartbeat at `tick`: running (`Ok`: they apply commands, or brake on their
    /// own when none comes — that is their normal behaviour, not a fault of theirs), the
    /// frames they sent and received (`frames`, kept by the link), no decoder of their own
    /// (errors 0), nothing uploaded to them (`config_version` 0), and the run's `boot`.
    pub(crate) fn heartbeat(&self, tick: u32, boot: u32, frames: RoleFrames) -> Message {
        Message::Status(Status {
            node: NodeRole::drives_of(self.arm),
            tick,
            state: NodeState::Ok,
            flags: 0,
            frames_rx: frames.rx as u32,
            frames_tx: frames.tx as u32,
            errors: 0,
            config_version: 0,
            boot,
            safe_reasons: 0,
            heartbeat_lost: 0,
            epoch: 0,
            key_check: 0,
        })
    }

    /// Takes a received message; returns true when it was this arm's torque command.
    pub(crate) fn receive(&mut self, msg: &Message) -> bool {
        match msg {
            Message::TorqueCommand(c) if c.arm == self.arm => {
                self.command = Some(*c);
                self.fresh = true;
                self.counters.commands += 1;
                true
            }
            _ => false,
        }
    }

    /// True when a command arrived since the last [`ArmNode::step`].
    pub(crate) fn has_fresh_command(&self) -> bool {
        self.fresh
    }

    /// The joint torque the drives apply this cycle.
    fn applied_torque(&mut self) -> JointVector<f64> {
        if self.fresh {
            self.missing = 0;
        } else {
            self.missing = self.missing.saturating_add(1);
            self.counters.stale_cycles += 1;
        }
        self.fresh = false;
        self.stale = self.missing > HOLD_TICKS;
        let brake = -self.state.dq * BRAKE_DAMPING;
        match self.command {
            Some(c) if !self.stale => {
                if c.flags & torque_flags::SAFE_STOP != 0 || c.flags & torque_flags::ENABLE == 0 {
                    self.counters.safe_cycles += 1;
                    brake
                } else {
                    JointVector::from(c.tau.map(f64::from))
                }
            }
            _ => {
                self.counters.safe_cycles += 1;
                brake
            }
        }
    }

    /// Integrates one control period `dt` in `substeps`, with a TCP wrench from `wrench(x, v)`
    /// (world axes, moment about the TCP) mapped to joint torques `Jᵀw` every substep.
    pub fn step(
        &mut self,
        dt: f64,
        substeps: usize,
        mut wrench: impl FnMut(&Pose<f64>, &Vector6<f64>) -> Vector6<f64>,
    ) {
        let tau = self.applied_torque();
        let model = *self.dynamics.model();
        let dynamics = &self.dynamics;
        let hit = dynamics.step(&mut self.state, &tau, dt, substeps, |s| {
            let q: [f64; JOINTS] = s.q.into();
            let (x, j) = model.fk_and_jacobian(&q);
            let w = wrench(&x, &(j * s.dq));
            j.transpose() * w
        });
        self.at_limit = hit;
        if hit {
            self.counters.limit_cycles += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn payload_is_plausible() {
        let p = remote_payload();
        assert!((p.mass - 1.25).abs() < 1e-12);
        assert!(p.com.z > 0.05 && p.com.z < 0.1);
        assert!(p.inertia.symmetric_eigenvalues().iter().all(|&e| e > 0.0));
    }

    #[test]
    fn commands_are_applied_held_and_dropped() {
        let mut n = ArmNode::remote(super::super::ik::REST);
        let q0 = n.state().q;
        let mut tau = [0.0f32; 7];
        tau[0] = 5.0;
        let cmd = Message::TorqueCommand(TorqueCommand {
            arm: Arm::Remote,
            tick: 1,
            tau,
            flags: torque_flags::ENABLE,
        });
        assert!(n.receive(&cmd));
        // The input device ignores the remote's command.
        let mut other = ArmNode::input(super::super::ik::REST);
        assert!(!other.receive(&cmd));
        n.step(1e-3, 2, |_, _| Vector6::zeros());
        assert!(n.state().dq[0] > 0.0, "joint 1 accelerates");
        // Held for HOLD_TICKS cycles, then stale and braking.
        for _ in 0..HOLD_TICKS {
            n.step(1e-3, 2, |_, _| Vector6::zeros());
        }
        let Message::JointState(js) = n.joint_state(5) else {
            panic!()
        };
        assert_eq!(js.flags & joint_flags::COMMAND_STALE, 0);
        let v = n.state().dq[0];
        n.step(1e-3, 2, |_, _| Vector6::zeros());
        let Message::JointState(js) = n.joint_state(6) else {
            panic!()
        };
        assert_ne!(js.flags & joint_flags::COMMAND_STALE, 0);
        assert!(n.state().dq[0] < v, "braking");
        assert!(n.state().q[0] > q0[0]);
        assert_eq!(n.counters().commands, 1);
    }

    #[test]
    fn tcp_wrench_moves_the_arm() {
        let mut n = ArmNode::remote(super::super::ik::REST);
        let (x0, _) = n.tcp();
        // Enabled zero-torque command; push the TCP down with 10 N for 50 ms.
        for k in 0..50 {
            n.receive(&Message::TorqueCommand(TorqueCommand {
                arm: Arm::Remote,
                tick: k,
                tau: [0.0; 7],
                flags: torque_flags::ENABLE,
            }));
            n.step(1e-3, 2, |_, _| Vector6::new(0.0, 0.0, -10.0, 0.0, 0.0, 0.0));
        }
        let (x1, _) = n.tcp();
        assert!(
            x1.position.z < x0.position.z - 1e-4,
            "{} {}",
            x0.position.z,
            x1.position.z
        );
    }
}
