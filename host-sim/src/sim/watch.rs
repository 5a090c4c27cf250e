//! What the simulator learns about the firmware from the firmware's own `Status` and
//! `Telemetry`, beyond the torques: that it restarted (so its uploads are gone and must be
//! sent again), which heartbeats it missed, and whether it ever ran a fixture while it said
//! it was unconfigured.
//!
//! **Restart.** A restarted node starts from nothing: safe until configured, `Status` with
//! `NOT_CONFIGURED` and `config_version` 0, and (on targets with a boot counter) a new `boot`.
//! The watch takes the boot of the first controller `Status` after the uploads were
//! acknowledged and flags a restart when a later one shows another boot, `NOT_CONFIGURED` or
//! `config_version == 0`. One restart is flagged once: further statuses are not judged until
//! the engine has uploaded again ([`FirmwareWatch::uploaded`]). No stale status can be judged
//! after an upload: the harness's upload passes over everything that arrives before the last
//! acknowledgement, and the node answers in order, so what follows was sent by a configured
//! node.
//!
//! **Unconfigured fixtures.** The node's promise is that nothing runs on defaults: a tick whose
//! `Status` says `NOT_CONFIGURED` must show a zero fixture wrench and no active fixture in its
//! `Telemetry`. Both are sent in the same tick with the same `tick` field, one after the other,
//! so they pair by that field; every pair is counted, the unconfigured ones, and those that
//! broke the promise.

use shared::wire::NodeRole;
use shared::wire::messages::{Message, status_flags};

/// The watch over one trial's firmware.
#[derive(Debug, Clone, Default)]
pub(crate) struct FirmwareWatch {
    /// The uploads have been acknowledged (statuses before that say nothing of a restart).
    uploaded: bool,
    /// Boot of the firmware the last uploads went to: the first status after them.
    boot: Option<u32>,
    /// A restart was seen and the uploads have not been sent again yet.
    restart_pending: bool,
    /// Restarts seen.
    pub(crate) restarts: u32,
    /// Uploads sent again after a restart and acknowledged.
    pub(crate) reuploads: u32,
    /// Controller statuses seen.
    pub(crate) statuses: u64,
    /// Wire errors the firmware reported before its restarts (each incarnation counts from 0).
    errors_before: u64,
    /// The latest wire error count of the current incarnation.
    errors: Option<u32>,
    /// Union of `heartbeat_lost` over every controller status.
    pub(crate) heartbeat_lost: u8,
    /// Status waiting for its telemetry: tick, unconfigured.
    status: Option<(u32, bool)>,
    /// Telemetry waiting for its status: tick, a fixture wrench or active fixture.
    telemetry: Option<(u32, bool)>,
    /// Status/telemetry pairs of one tick.
    pub(crate) pairs: u64,
    /// Pairs whose status said `NOT_CONFIGURED`.
    pub(crate) unconfigured_ticks: u64,
    /// Pairs whose status said `NOT_CONFIGURED` and whose telemetry showed a fixture on.
    pub(crate) unconfigured_fixture_ticks: u64,
    /// The first tick of those, for the report.
    pub(crate) first_unconfigured_fixture_tick: Option<u32>,
}

impl FirmwareWatch {
    /// All uploads acknowledged by the firmware (the first ones of the trial).
    pub(crate) fn uploaded(&mut self) {
        self.uploaded = true;
        self.boot = None;
        self.restart_pending = false;
    }

    /// The uploads were sent again after a restart and acknowledged.
    pub(crate) fn reuploaded(&mut self) {
        self.reuploads += 1;
        self.uploaded();
    }

    /// A restart was seen and the uploads must go again.
    pub(crate) fn restart_pending(&self) -> bool {
        self.restart_pending
    }

    /// The firmware's wire errors over all its incarnations in this trial.
    pub(crate) fn firmware_errors(&self) -> Option<u64> {
        self.errors.map(|e| self.errors_before + u64::from(e))
    }

    /// Takes one message from the bus.
    pub(crate) fn take(&mut self, m: &Message) {
        match m {
            Message::Status(s) if s.node == NodeRole::Controller => {
                self.statuses += 1;
                self.heartbeat_lost |= s.heartbeat_lost;
                let unconfigured =
                    s.flags & status_flags::NOT_CONFIGURED != 0 || s.config_version == 0;
                if self.uploaded && !self.restart_pending {
                    let boot_changed = *self.boot.get_or_insert(s.boot) != s.boot;
                    if boot_changed || unconfigured {
                        self.restarts += 1;
                        self.restart_pending = true;
                        self.errors_before += u64::from(self.errors.unwrap_or(0));
                        self.errors = None;
                    }
                }
                self.errors = Some(s.errors);
                self.status = Some((s.tick, s.flags & status_flags::NOT_CONFIGURED != 0));
                self.pair();
            }
            Message::Telemetry(t) => {
                let on = t.active != 0 || t.wrench.iter().any(|w| *w != 0.0);
                self.telemetry = Some((t.tick, on));
                self.pair();
            }
            _ => {}
        }
    }

    fn pair(&mut self) {
        let (Some((ts, unconfigured)), Some((tt, on))) = (self.status, self.telemetry) else {
            return;
        };
        if ts != tt {
            return;
        }
        self.status = None;
        self.telemetry = None;
        self.pairs += 1;
        if unconfigured {
            self.unconfigured_ticks += 1;
            if on {
                self.unconfigured_fixture_ticks += 1;
                self.first_unconfigured_fixture_tick.get_or_insert(ts);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use shared::wire::messages::{NodeState, Status, Telemetry, fixture_flags};

    use super::*;

    fn status(tick: u32, boot: u32, flags: u16, config_version: u16, errors: u32) -> Message {
        Message::Status(Status {
            node: NodeRole::Controller,
            tick,
            state: NodeState::Ok,
            flags,
            frames_rx: 0,
            frames_tx: 0,
            errors,
            config_version,
            boot,
            safe_reasons: 0,
            heartbeat_lost: 0,
            epoch: 0,
            key_check: 0,
        })
    }

    fn telemetry(tick: u32, fx: f32, active: u8) -> Message {
        Message::Telemetry(Telemetry {
            tick,
            wrench: [fx, 0.0, 0.0, 0.0, 0.0, 0.0],
            n_experts: 0,
            top_expert: u16::MAX,
            top_weight: 0.0,
            init_weight: 0.0,
            assistance: 0.0,
            active,
            overruns: 0,
            tank: 0.0,
        })
    }

    const NC: u16 = status_flags::NOT_CONFIGURED;

    #[test]
    fn each_restart_is_seen_once_until_the_uploads_go_again() {
        let mut w = FirmwareWatch::default();
        // Before the uploads an unconfigured node is expected, not a restart.
        w.take(&status(10, 7, NC, 0, 0));
        assert_eq!(w.restarts, 0);
        w.uploaded();
        w.take(&status(20, 7, 0, 1, 2));
        assert!(!w.restart_pending());
        // Restarted: unconfigured, counted once however many statuses say so.
        w.take(&status(30, 7, NC, 0, 0));
        w.take(&status(40, 7, NC, 0, 0));
        assert_eq!(w.restarts, 1);
        assert!(w.restart_pending());
        w.reuploaded();
        w.take(&status(50, 7, 0, 1, 1));
        assert_eq!((w.restarts, w.reuploads), (1, 1));
        // Errors of both incarnations add up.
        assert_eq!(w.firmware_errors(), Some(3));
        // config_version 0 alone, and a new boot alone, are restarts too.
        w.take(&status(60, 7, 0, 0, 1));
        assert_eq!(w.restarts, 2);
        w.reuploaded();
        w.take(&status(70, 8, 0, 1, 0));
        w.take(&status(80, 9, 0, 1, 0));
        assert_eq!(w.restarts, 3);
    }

    #[test]
    fn fixtures_on_while_unconfigured_are_counted_by_tick() {
        let mut w = FirmwareWatch::default();
        w.take(&status(10, 0, NC, 0, 0));
        w.take(&telemetry(10, 0.0, 0));
        // A configured tick with a fixture force is fine.
        w.take(&status(20, 0, 0, 1, 0));
        w.take(&telemetry(20, 3.0, fixture_flags::TRAJECTORY));
        // Unconfigured with a force, and unconfigured with an active bit only.
        w.take(&status(30, 0, NC, 0, 0));
        w.take(&telemetry(30, 0.5, 0));
        w.take(&telemetry(40, 0.0, fixture_flags::VISION));
        w.take(&status(40, 0, NC, 0, 0));
        // Status and telemetry of different ticks do not pair.
        w.take(&status(50, 0, NC, 0, 0));
        w.take(&telemetry(60, 1.0, 0));
        assert_eq!(w.pairs, 4);
        assert_eq!(w.unconfigured_ticks, 3);
        assert_eq!(w.unconfigured_fixture_ticks, 2);
        assert_eq!(w.first_unconfigured_fixture_tick, Some(30));
    }
}
