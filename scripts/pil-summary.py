#!/usr/bin/env python3
"""Summary of processor-in-the-loop records (results/pil/, written by `PIL_RECORD=… scripts/pil.sh`).

For each record directory (process/report.json, qemu/report.json, qemu/pil-timing.json) prints
one Markdown row: the trial, whether both targets agree on the torque hash, and the image's
per-tick instructions (max with the worst tick and what it contained, p99.9, p99, median), the
worst receive work between two ticks, and the stack; then each trial's histogram of per-tick
instructions. This is the table of docs/deploy.md
(Processor in the loop, "Every tick of a whole trial").

    python3 scripts/pil-summary.py results/pil/*/
"""
import json
import sys
from pathlib import Path


def load(p: Path):
    try:
        return json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as e:
        sys.exit(f"{p}: {e}")


def outcome(r) -> str:
    if r.get("scenario") == "pick-place":
        if r.get("completed"):
            return f"completed, {len(r.get('disc_times_s') or [])} discs, {r['total_time_s']:.3f} s"
        return str(r.get("failure"))
    if r.get("success"):
        return f"success, {r.get('manipulation_time_s'):.3f} s"
    return str(r.get("failure"))


def what(w) -> str:
    parts = []
    if w.get("camera_frame"):
        parts.append(f"camera frame ({w.get('vision_frames', 0)} fragments)")
    parts.append(f"{w.get('experts', 0)} experts")
    active = [k for k in ("vision", "trajectory", "guides") if w.get(f"{k}_active")]
    parts.append("+".join(active) if active else "no fixture")
    if w.get("commits"):
        parts.append(f"{w['commits']} upload commits")
    if w.get("safe"):
        parts.append("safe state")
    return ", ".join(parts)


def main() -> None:
    dirs = [Path(a) for a in sys.argv[1:]]
    if not dirs:
        sys.exit(__doc__)
    print("| trial | board | outcome (both) | torque hash, commands | ticks "
          "| tick max (which, what) | p99.9 | p99 | median | receive max (before tick) "
          "| receive p99.9 | stack |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    bad = 0
    for d in dirs:
        a = load(d / "process" / "report.json")
        b = load(d / "qemu" / "report.json")
        t = load(d / "qemu" / "pil-timing.json")
        same = a.get("torque_hash") == b.get("torque_hash") and outcome(a) == outcome(b)
        bad += not same
        tick, rx = t["tick"], t["receive"]
        w, rw = tick["worst"], rx["worst"]
        trial = f"{a.get('scenario')} seed {a.get('seed')}, {a.get('sim_time_s')} s"
        hashes = (f"`{b.get('torque_hash')}` ({b.get('torque_commands'):,})" if same
                  else f"DIFFER: `{a.get('torque_hash')}` vs `{b.get('torque_hash')}`")
        print(f"| {trial} | {t.get('board') or d.name} | {outcome(b)} | {hashes} | {tick['n']:,} "
              f"| **{tick['max']:,}** (tick {w.get('tick')}: {what(w)}) | {tick['p999']:,} "
              f"| {tick['p99']:,} | {tick['p50']:,} | {rx['max']:,} (tick {rw.get('tick')}, "
              f"{rw.get('frames')} frames) | {rx['p999']:,} | {t.get('stack_bytes'):,} |")
    print()
    for d in dirs:
        a = load(d / "process" / "report.json")
        t = load(d / "qemu" / "pil-timing.json")
        h = t["tick"]
        bins = ", ".join(f"{lo:,}: {n:,}" for lo, n in h["histogram"])
        print(f"- {a.get('scenario')} seed {a.get('seed')}: ticks per {h['bin_width']:,}-instruction "
              f"bin (lower edge: count): {bins}")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
