#!/usr/bin/env python3
"""Checks a `host-sim run` report.json against the physics and the bus, for CI.

Usage: scripts/check-sim-report.py OUT/report.json [--bus socketcan:vcan0]
                                     [--fixtures none|vision|multimodal] [--inserted]

Fails (exit 1) when the trial was aborted, the firmware did not answer every tick with its
torque commands, a frame error occurred without fault injection, the firmware was left
running, restarted, missed a heartbeat of the simulated nodes or ran a fixture while it said
it was unconfigured, or an insertion claims success outside seed 000's tolerance (0.7 mm,
4 deg yaw, 2 deg tilt) or into the damaged connector E.

--fixtures NAME also requires that condition, with each of its fixtures enabled in the
uploaded configuration and fed by a source (camera experts for vision, a trajectory table
for the trajectory): a trial whose fixtures silently stayed off would otherwise pass.
--inserted requires that the trial reached full insertion in the target connector.
"""
import json
import sys


def main() -> int:
    args = sys.argv[1:]
    if not args:
        print(__doc__)
        return 2
    path = args[0]
    want_bus = None
    if "--bus" in args:
        want_bus = args[args.index("--bus") + 1]
    want_fixtures = None
    if "--fixtures" in args:
        want_fixtures = args[args.index("--fixtures") + 1]
        if want_fixtures not in ("none", "vision", "multimodal"):
            print(f"unknown --fixtures {want_fixtures}")
            return 2
    want_inserted = "--inserted" in args
    with open(path) as f:
        r = json.load(f)
    t = r["per_trial"][0] if "per_trial" in r else r
    errors = []

    def check(cond, what):
        if not cond:
            errors.append(what)

    check(r.get("aborted") is None, f"aborted: {r.get('aborted')}")
    if want_bus:
        check(t["bus"] == want_bus, f"bus {t['bus']} != {want_bus}")
    ticks = t["ticks"]
    check(ticks > 100, f"only {ticks} ticks")
    check(t["frames_rx"] >= 2 * ticks, f"frames_rx {t['frames_rx']} < 2 x {ticks} ticks")
    check(t["frames_tx"] >= 3 * ticks, f"frames_tx {t['frames_tx']} < 3 x {ticks} ticks")
    check(t["frame_errors"] == 0, f"{t['frame_errors']} frame errors without fault injection")
    if want_fixtures:
        check(t["fixtures"] == want_fixtures, f"fixtures {t['fixtures']} != {want_fixtures}")
        vision = want_fixtures in ("vision", "multimodal")
        trajectory = want_fixtures == "multimodal"
        en = t["fixtures_enabled"]
        check(en["vision"] == vision, f"vision fixture enabled {en['vision']} != {vision}")
        check(
            en["trajectory"] == trajectory,
            f"trajectory fixture enabled {en['trajectory']} != {trajectory}",
        )
        if vision:
            check(t.get("vision_source"), "vision enabled but no vision source")
        if trajectory:
            check(t.get("trajectory_source"), "trajectory enabled but no trajectory table")
    if want_inserted:
        check(t.get("inserted"), f"not inserted (failure: {t.get('failure')})")
        if t.get("inserted"):
            check(
                t.get("inserted_connector") == t["target_connector"],
                f"inserted into {t.get('inserted_connector')}, not the target "
                f"{t['target_connector']}",
            )
    # Nothing restarts the firmware in this run; the node must never run a fixture while it
    # says it is unconfigured, and it must have heard every simulated node's heartbeat.
    check(t.get("restarts") == 0, f"firmware restarts: {t.get('restarts')}")
    check(
        t.get("unconfigured_fixture_ticks") == 0,
        f"ticks with a fixture on while NOT_CONFIGURED: {t.get('unconfigured_fixture_ticks')}",
    )
    check(t.get("heartbeat_lost") == 0, f"heartbeat_lost bits: {t.get('heartbeat_lost')}")
    check(t.get("heartbeats_lost") == 0, f"heartbeats lost: {t.get('heartbeats_lost')}")
    check(t.get("heartbeats_sent", 0) > 0, "the simulated nodes sent no heartbeat")
    exit_ = t.get("firmware_exit") or ""
    check("SIGTERM" in exit_ or "exited" in exit_, f"firmware exit: {exit_!r}")
    if t.get("inserted"):
        check(t.get("inserted_connector") != "E", "inserted into the damaged connector E")
        if t.get("success"):
            check(t["position_error_mm"] <= 0.7, f"position error {t['position_error_mm']} mm")
            check(t["yaw_error_deg"] <= 4.0, f"yaw error {t['yaw_error_deg']} deg")
            check(t["tilt_error_deg"] <= 2.0, f"tilt error {t['tilt_error_deg']} deg")
    print(
        f"report {path}: bus {t['bus']}, fixtures {t['fixtures']} "
        f"(vision {t['fixtures_enabled']['vision']}: {t.get('vision_source')}, "
        f"trajectory {t['fixtures_enabled']['trajectory']}: {t.get('trajectory_source')}), "
        f"{ticks} ticks, {t['sim_time_s']:.1f} s simulated, "
        f"rx {t['frames_rx']} tx {t['frames_tx']}, "
        f"frame errors {t['frame_errors']}, inserted {t.get('inserted')} "
        f"({t.get('inserted_connector')}), success {t.get('success')}, "
        f"tick compute p99 {t['tick_compute_us'].get('p99')} us, "
        f"restarts {t.get('restarts')}, heartbeat_lost {t.get('heartbeat_lost')}"
    )
    for e in errors:
        print("FAIL:", e)
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
