#!/usr/bin/env python3
"""Checks the bus-outage run of scripts/busoff-inside.sh (vcan0 set down and up under a
real-time vf-firmware), for CI.

Usage: scripts/check-busoff.py OUT_DIR

Reads OUT_DIR/timing.json (the firmware's report), firmware.log (its stderr) and feeder.json
(drive_feeder's summary). Fails (exit 1) unless
  the target rode out the outage:
    - the loop ran to its --duration (an interface that is down did not end the process);
    - the firmware saw its bus health go Down and come back Active;
    - the loop kept ticking through the outage: at least 200 sends refused (100 ticks' torque
      commands, a tenth of a 1 s outage at 1 kHz; TCG ran ~600 ticks/s), each one a transmit
      error for the node;
    - the feeder heard the controller's Status before the outage and again after it;
    - no Status carried BUS_FAULT before the outage;
  and the node reacted:
    - it counted the bus fault (node.bus_faults > 0);
    - it reported it: a Status after the link came back carried BUS_FAULT, or the node still
      held it at exit (the report's safe_reasons);
    - it shut down into its safe state: a Status with SHUTDOWN reached the feeder, and the
      report's safe_reasons (the node's last Status) have SHUTDOWN.
The bit values come from the feeder's summary (the contract's constants), not from here.
"""
import json
import os
import sys


def main() -> int:
    if len(sys.argv) != 2:
        print(__doc__)
        return 2
    out = sys.argv[1]
    with open(os.path.join(out, "timing.json")) as f:
        t = json.load(f)
    with open(os.path.join(out, "feeder.json")) as f:
        feeder = json.load(f)
    with open(os.path.join(out, "firmware.log")) as f:
        log = f.read()
    node = t["node"]
    bits = feeder["bits"]
    statuses, bus_fault = feeder["statuses"], feeder["bus_fault"]
    down_at = log.find("bus health Active -> Down")
    up_at = log.find("bus health Down -> Active", down_at if down_at >= 0 else 0)
    checks = [
        ("target", t["exit_reason"] == "duration", f"exit_reason {t['exit_reason']!r}, {t['ticks']} ticks"),
        ("target", down_at >= 0 and up_at > down_at, "health Down, then Active, in firmware.log"),
        ("target", t["tx_errors"] >= 200, f"tx_errors {t['tx_errors']}"),
        ("target", statuses["before"] > 0 and statuses["after"] > 0,
         f"statuses before/down/after {statuses['before']}/{statuses['down']}/{statuses['after']}"),
        ("target", bus_fault["before"] == 0, f"BUS_FAULT before the outage in {bus_fault['before']} statuses"),
        ("node", node["bus_faults"] > 0, f"node.bus_faults {node['bus_faults']}"),
        ("node", bus_fault["after"] > 0 or node["safe_reasons"] & bits["BUS_FAULT"] != 0,
         f"BUS_FAULT in {bus_fault['after']} statuses after the outage; "
         f"safe_reasons at exit {node['safe_reasons']:#06x}"),
        ("node", feeder["shutdown_seen"] and node["safe_reasons"] & bits["SHUTDOWN"] != 0,
         f"SHUTDOWN seen by the feeder {feeder['shutdown_seen']}; "
         f"safe_reasons at exit {node['safe_reasons']:#06x}"),
    ]
    failed = 0
    for who, ok, what in checks:
        print(f"{'ok  ' if ok else 'FAIL'} [{who}] {what}")
        failed += not ok
    print(f"bus outage: {len(checks) - failed} of {len(checks)} checks passed "
          f"(boot {node['boot']}, stalls {node['stalls']}, deadline misses {t['deadline_misses']})")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
