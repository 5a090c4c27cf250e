#!/usr/bin/env python3
"""Summarise `host-sim run --trials N` campaigns (issue 7's Table I figures).

Usage:
    python3 scripts/campaign-summary.py LABEL=DIR[,DIR...] [LABEL=DIR ...]

Each DIR is the `--out` directory of one `host-sim run` (its `report.json`); several
directories under one label are merged, so a campaign split over two processes
(`--seed 1000 --trials 25` and `--seed 1025 --trials 25`) is summarised as one. Prints one
Markdown table row per label:

    success (count and %), manipulation time of the successes (mean, sd, median),
    attempts per trial, position and angle error at entry (mean, max), the largest
    |w_VF|, the median trajectory share of the fused wrench within 1 cm of the target,
    frame errors, and the failed seeds with their reason and jams.

Standard library only. Exits non-zero with a message when a report is missing or
malformed, or when the same seed appears twice under one label.
"""

import json
import statistics as st
import sys
from pathlib import Path


def load(dirs):
    trials = []
    for d in dirs:
        path = Path(d) / "report.json"
        try:
            report = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            sys.exit(f"{path}: {e}")
        per = report.get("per_trial")
        if per is None:  # a single-trial run: the report is the trial
            per = [report]
        trials.extend(per)
    seeds = [t["seed"] for t in trials]
    if len(seeds) != len(set(seeds)):
        sys.exit(f"{dirs}: a seed appears twice")
    return sorted(trials, key=lambda t: t["seed"])


def fmt_row(label, trials):
    ok = [t for t in trials if t["success"]]
    n = len(trials)
    times = [t["manipulation_time_s"] for t in ok]
    pos = [t["position_error_mm"] for t in ok]
    ang = [t["angle_error_deg"] for t in ok]
    att = [t["attempts"] for t in trials]
    share = [
        t["trajectory_force_near_target_n"]
        for t in trials
        if t.get("trajectory_force_near_target_n") is not None
    ]
    frame_errors = sum(t["frame_errors"] for t in trials)
    sd = st.stdev(times) if len(times) > 1 else 0.0
    fails = [
        f"seed {t['seed']}: {t['failure']} ({', '.join(j['connector'] + ' ' + j['reason'] for j in t['jams'])})"
        for t in trials
        if not t["success"]
    ]
    cells = [
        f"`{label}`",
        f"{len(ok)}/{n} ({100 * len(ok) / n:.0f} %)",
        f"{st.mean(times):.1f} s ({sd:.1f}), {st.median(times):.1f} s" if times else "-",
        f"{st.mean(att):.2f}",
        f"{st.mean(pos):.2f} ({max(pos):.2f}) mm" if pos else "-",
        f"{st.mean(ang):.2f}° ({max(ang):.2f}°)" if ang else "-",
        f"{max(t['max_vf_force_n'] for t in trials):.1f} N",
        f"{st.median(share):.2f} N" if share else "-",
        str(frame_errors),
        "; ".join(fails) if fails else "none",
    ]
    return "| " + " | ".join(cells) + " |"


def main(argv):
    if not argv:
        sys.exit(__doc__)
    print(
        "| fixtures | success | manipulation time mean (sd), median | attempts / trial "
        "| position error mean (max) | angle error mean (max) | max |w_VF| "
        "| trajectory share near target (median) | frame errors | failures |"
    )
    print("|" + "---|" * 10)
    for arg in argv:
        label, sep, dirs = arg.partition("=")
        if not sep or not dirs:
            sys.exit(f"expected LABEL=DIR[,DIR...], got {arg!r}")
        print(fmt_row(label, load(dirs.split(","))))


if __name__ == "__main__":
    main(sys.argv[1:])
