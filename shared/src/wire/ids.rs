//! The 11-bit CAN identifier plan and the node roles.
//!
//! On CAN the identifier is also the bus priority: during arbitration the lowest identifier
//! wins, so the plan orders message groups by how late they may arrive. Every identifier has
//! exactly one sending role (two nodes sending different data under one identifier would
//! collide in arbitration), so the identifier alone tells the receiver what the payload is and
//! who sent it.
//!
//! | range | group | ids in use | sender | rate |
//! |---|---|---|---|---|
//! | `0x000–0x00F` | reserved (future emergency stop) | — | — | — |
//! | `0x010–0x01F` | tick | `0x010` [`SYNC`] | host (the simulator) | 1 kHz, lockstep simulation only |
//! | `0x020–0x02F` | torque commands, `0x020 + arm` | `0x020`, `0x021` | controller | 1 kHz each |
//! | `0x030–0x03F` | joint states, `0x030 + arm` | `0x030`, `0x031` | arm drives | 1 kHz each |
//! | `0x100–0x1FF` | vision experts | `0x100`–`0x103` | perception PC | 30 Hz frames |
//! | `0x200–0x2FF` | status / heartbeat (`0x200 + node`), telemetry, guide telemetry | `0x200`–`0x204`, `0x220`–`0x222` | every node / controller | 100 Hz / 10 Hz |
//! | `0x300–0x3FF` | reserved (was the configuration message; configuration is now a table upload) | — | — | — |
//! | `0x400–0x4FF` | table upload (trajectory, guides, configuration), freshness resynchronisation | `0x400`–`0x402`, `0x404`, `0x410`, `0x411` | host / controller | on upload, on (re)start |
//! | `0x500–0x7FF` | unassigned | — | — | — |
//!
//! The deployment has two buses (bus A: controller, remote drives, perception, host; bus B:
//! controller, input drives, see [`crate::wire::budget`]); each carries a subset of this one
//! plan, so an identifier means the same on both.
//!
//! Arms: index 0 is the **remote** robot (the one the fixtures act on), index 1 the
//! **input device** (the haptic master). Each has [`JOINTS`] joints.

use serde::{Deserialize, Serialize};

use postcard::experimental::max_size::MaxSize;

/// Joints per arm.
pub const JOINTS: usize = 7;
/// Number of arms on the bus.
pub const ARMS: usize = 2;

/// One of the two arms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize)]
#[repr(u8)]
pub enum Arm {
    /// The remote (slave) robot, index 0: the fixture wrench acts on it.
    Remote = 0,
    /// The haptic input device (master), index 1.
    Input = 1,
}

impl Arm {
    /// Both arms, in index order.
    pub const ALL: [Arm; ARMS] = [Arm::Remote, Arm::Input];

    /// The arm with wire index `i` (0 remote, 1 input).
    pub const fn from_index(i: u8) -> Option<Arm> {
        match i {
            0 => Some(Arm::Remote),
            1 => Some(Arm::Input),
            _ => None,
        }
    }

    /// The wire index.
    pub const fn index(self) -> u8 {
        self as u8
    }
}

/// The role of a node on the bus; also its index in the status/heartbeat range.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize)]
#[repr(u8)]
pub enum NodeRole {
    /// The firmware controller (MCU): sends torque commands, status, telemetry, table acks.
    Controller = 0,
    /// The remote arm's joint drives: send the remote arm's joint states.
    RemoteDrives = 1,
    /// The input device's joint drives: send the input device's joint states.
    InputDrives = 2,
    /// The camera / perception PC: sends vision experts.
    Perception = 3,
    /// The host PC / simulator: uploads tables (trajectory, guides, configuration).
    Host = 4,
}

impl NodeRole {
    /// All roles, in index order.
    pub const ALL: [NodeRole; 5] = [
        NodeRole::Controller,
        NodeRole::RemoteDrives,
        NodeRole::InputDrives,
        NodeRole::Perception,
        NodeRole::Host,
    ];

    /// The role with index `i`.
    pub const fn from_index(i: u8) -> Option<NodeRole> {
        match i {
            0 => Some(NodeRole::Controller),
            1 => Some(NodeRole::RemoteDrives),
            2 => Some(NodeRole::InputDrives),
            3 => Some(NodeRole::Perception),
            4 => Some(NodeRole::Host),
            _ => None,
        }
    }

    /// The index (status id offset).
    pub const fn index(self) -> u8 {
        self as u8
    }

    /// The drives node of `arm`.
    pub const fn drives_of(arm: Arm) -> NodeRole {
        match arm {
            Arm::Remote => NodeRole::RemoteDrives,
            Arm::Input => NodeRole::InputDrives,
        }
    }
}

/// Tick: [`crate::wire::messages::Sync`], the simulator (host) → all (lockstep simulation only; in
/// real-time operation the torque command is the cycle marker).
pub const SYNC: u16 = 0x010;
/// Torque command of the remote arm; `TORQUE_BASE + arm index`.
pub const TORQUE_BASE: u16 = 0x020;
/// Joint state of the remote arm; `JOINT_STATE_BASE + arm index`.
pub const JOINT_STATE_BASE: u16 = 0x030;
/// One vision expert (multi-frame), perception → controller.
pub const VISION_EXPERT: u16 = 0x100;
/// End of a camera frame's expert set.
pub const VISION_FRAME_END: u16 = 0x101;
/// Removal of one vision expert.
pub const VISION_REMOVE: u16 = 0x102;
/// Removal of all vision experts.
pub const VISION_CLEAR: u16 = 0x103;
/// Status / heartbeat of the controller; `STATUS_BASE + node index`.
pub const STATUS_BASE: u16 = 0x200;
/// Controller telemetry.
pub const TELEMETRY: u16 = 0x220;
/// Guide telemetry (seed 001 library: per-guide weight and phase).
pub const GUIDE_TELEMETRY: u16 = 0x221;
/// The controller loop's tick cost (worst tick, histogram over the budget).
pub const LOOP_TIMING: u16 = 0x222;
/// Start of the reserved range `0x300–0x3FF` (formerly the configuration message; the
/// configuration is now a table upload). No identifier in it is assigned: receivers answer
/// [`crate::wire::WireError::UnknownId`].
pub const RESERVED_CONFIG_RANGE: core::ops::RangeInclusive<u16> = 0x300..=0x3FF;
/// Start of a table upload, host → controller.
pub const TABLE_BEGIN: u16 = 0x400;
/// One chunk of a table upload, host → controller.
pub const TABLE_CHUNK: u16 = 0x401;
/// End of a table upload, host → controller.
pub const TABLE_COMMIT: u16 = 0x402;
/// Freshness resynchronisation request, host → controller (authenticated, `docs/security.md`):
/// the controller starts a new freshness epoch.
pub const FRESHNESS_SYNC: u16 = 0x404;
/// Table accepted, controller → host.
pub const TABLE_ACK: u16 = 0x410;
/// Table rejected, controller → host.
pub const TABLE_NACK: u16 = 0x411;

/// The torque-command identifier of `arm`.
pub const fn torque(arm: Arm) -> u16 {
    TORQUE_BASE + arm as u16
}

/// The joint-state identifier of `arm`.
pub const fn joint_state(arm: Arm) -> u16 {
    JOINT_STATE_BASE + arm as u16
}

/// The status/heartbeat identifier of `node`.
pub const fn status(node: NodeRole) -> u16 {
    STATUS_BASE + node as u16
}

/// The protocol's messages, listed once: every list of messages (the [`MessageKind`] enum,
/// its identifiers and senders, [`crate::wire::Message`] and [`crate::wire::Message::kind`],
/// the codec's framings) is generated from this table by handing it to a generator macro
/// (`message_table!(generator)`), so a new message is one line here plus its payload type.
///
/// One line per message, in the variant order of [`crate::wire::Message`] (its serde order):
/// `Name(Param field)? = ID => sender, encoding;` — `Name` is the kind's variant and the
/// payload type, `Param field` a per-arm / per-node parameter (the payload's `field`, and
/// `ID + field.index()` the identifier), `sender` the one role allowed to send it, `encoding`
/// `fixed` (a [`crate::wire::layout`]) or `postcard`.
macro_rules! message_table {
    ($generator:ident) => {
        $generator! {
            Sync = SYNC => NodeRole::Host, fixed;
            JointState(Arm arm) = JOINT_STATE_BASE => NodeRole::drives_of(arm), fixed;
            TorqueCommand(Arm arm) = TORQUE_BASE => NodeRole::Controller, fixed;
            Status(NodeRole node) = STATUS_BASE => node, fixed;
            Telemetry = TELEMETRY => NodeRole::Controller, postcard;
            GuideTelemetry = GUIDE_TELEMETRY => NodeRole::Controller, postcard;
            VisionExpert = VISION_EXPERT => NodeRole::Perception, postcard;
            VisionFrameEnd = VISION_FRAME_END => NodeRole::Perception, postcard;
            VisionRemove = VISION_REMOVE => NodeRole::Perception, postcard;
            VisionClear = VISION_CLEAR => NodeRole::Perception, postcard;
            TableBegin = TABLE_BEGIN => NodeRole::Host, postcard;
            TableChunk = TABLE_CHUNK => NodeRole::Host, postcard;
            TableCommit = TABLE_COMMIT => NodeRole::Host, postcard;
            TableAck = TABLE_ACK => NodeRole::Controller, postcard;
            TableNack = TABLE_NACK => NodeRole::Controller, postcard;
            FreshnessSync = FRESHNESS_SYNC => NodeRole::Host, postcard;
            LoopTiming = LOOP_TIMING => NodeRole::Controller, postcard;
        }
    };
}
pub(crate) use message_table;

/// Kinds a table line stands for: 1, or one per value of its parameter.
macro_rules! kinds_of_line {
    () => {
        1
    };
    ($param:ident) => {
        $param::ALL.len()
    };
}

/// Appends the kinds of one table line to `out[n..]` (compile time only, see [`ALL_BY_ID`]).
macro_rules! push_kinds {
    ($out:ident, $n:ident, $name:ident) => {
        $out[$n] = MessageKind::$name;
        $n += 1;
    };
    ($out:ident, $n:ident, $name:ident $param:ident) => {
        let mut i = 0;
        while i < $param::ALL.len() {
            $out[$n] = MessageKind::$name($param::ALL[i]);
            $n += 1;
            i += 1;
        }
    };
}

/// Returns the kind of `id` if it is one of this table line's.
macro_rules! match_id {
    ($id:ident, $name:ident = $base:ident) => {
        if $id == $base {
            return Some(MessageKind::$name);
        }
    };
    ($id:ident, $name:ident ($param:ident) = $base:ident) => {
        if $id >= $base && $id - $base < $param::ALL.len() as u16 {
            if let Some(p) = $param::from_index(($id - $base) as u8) {
                return Some(MessageKind::$name(p));
            }
            return None;
        }
    };
}

macro_rules! message_kind {
    ($( $name:ident $(($param:ident $field:ident))? = $base:ident => $sender:expr, $encoding:ident; )*) => {
        /// What kind of message an identifier carries (the identifier, without the payload).
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[non_exhaustive]
        pub enum MessageKind {
            $(
                #[doc = concat!("[`", stringify!($base), "`]" $(, " + ", stringify!($field))?)]
                $name $(($param))?,
            )*
        }

        /// Number of identifiers in use.
        const KINDS: usize = 0 $( + kinds_of_line!($($param)?) )*;

        /// Every kind, sorted by identifier (evaluated at compile time: the indexing below
        /// cannot fail at run time).
        #[allow(clippy::indexing_slicing)]
        const ALL_BY_ID: [MessageKind; KINDS] = {
            // Placeholders, all overwritten.
            let mut out = [MessageKind::Sync; KINDS];
            let mut n = 0;
            $( push_kinds!(out, n, $name $($param)?); )*
            assert!(n == KINDS);
            // Insertion sort by identifier.
            let mut i = 1;
            while i < KINDS {
                let mut j = i;
                while j > 0 && out[j - 1].id() > out[j].id() {
                    let t = out[j];
                    out[j] = out[j - 1];
                    out[j - 1] = t;
                    j -= 1;
                }
                i += 1;
            }
            out
        };

        impl MessageKind {
            /// Every kind, one per identifier in use, in identifier order (for tables and
            /// exhaustive tests).
            pub const ALL: [MessageKind; KINDS] = ALL_BY_ID;

            /// The kind carried by 11-bit identifier `id`, `None` for an unassigned identifier.
            pub const fn from_id(id: u16) -> Option<MessageKind> {
                $( match_id!(id, $name $(($param))? = $base); )*
                None
            }

            /// The identifier of this kind.
            pub const fn id(self) -> u16 {
                match self {
                    $( MessageKind::$name $(($field))? => $base $( + $field.index() as u16 )?, )*
                }
            }

            /// The one role allowed to send this kind.
            // A line's parameter is bound whether or not its sender depends on it.
            #[allow(unused_variables)]
            pub const fn sender(self) -> NodeRole {
                match self {
                    $( MessageKind::$name $(($field))? => $sender, )*
                }
            }
        }
    };
}
message_table!(message_kind);

// Priorities follow the plan (checked at compile time):
// SYNC < torque < joint state < vision < status < telemetry < (reserved 0x300) < tables.
const _: () = {
    assert!(SYNC < torque(Arm::Remote));
    assert!(torque(Arm::Input) < joint_state(Arm::Remote));
    assert!(joint_state(Arm::Input) < VISION_EXPERT);
    assert!(VISION_CLEAR < status(NodeRole::Controller));
    assert!(status(NodeRole::Host) < TELEMETRY);
    assert!(TELEMETRY < GUIDE_TELEMETRY);
    assert!(GUIDE_TELEMETRY < LOOP_TIMING);
    assert!(LOOP_TIMING < *RESERVED_CONFIG_RANGE.start());
    assert!(*RESERVED_CONFIG_RANGE.end() < TABLE_BEGIN);
    assert!(TABLE_NACK <= 0x7FF);
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_round_trip_and_are_unique() {
        let mut all = MessageKind::ALL.map(|k| k.id());
        for k in MessageKind::ALL {
            assert_eq!(MessageKind::from_id(k.id()), Some(k));
            assert!(k.id() <= 0x7FF);
        }
        all.sort_unstable();
        assert!(all.windows(2).all(|w| w[0] < w[1]), "duplicate id");
    }

    #[test]
    fn unassigned_ids_are_none() {
        for id in [
            0x000, 0x00F, 0x022, 0x032, 0x104, 0x205, 0x301, 0x403, 0x405, 0x7FF,
        ] {
            assert_eq!(MessageKind::from_id(id), None, "{id:#x}");
        }
    }

    #[test]
    fn the_former_config_range_is_reserved() {
        for id in RESERVED_CONFIG_RANGE {
            assert_eq!(MessageKind::from_id(id), None, "{id:#x}");
        }
        assert!(
            MessageKind::ALL
                .iter()
                .all(|k| !RESERVED_CONFIG_RANGE.contains(&k.id()))
        );
    }
}
