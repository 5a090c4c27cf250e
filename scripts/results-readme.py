#!/usr/bin/env python3
"""Writes the README's campaign figures from the committed campaign folders (docs/results/).

The README marks each generated block:

    <!-- results table docs/results/cubesat-heldout baseline 45 -->
    ... (generated) ...
    <!-- /results -->

Kinds: `table FOLDER VARIANT LIMIT` (the section of the campaign's own summary.md),
`paper FOLDER VARIANT LIMIT` (seed 000's Table I beside this simulator's figures),
`variants FOLDER LIMIT` (one row per operator variant: success and median time per condition,
and whether the ranking of the baseline holds), `provenance FOLDER` (command, git revision,
trials, throughput), `file PATH` (a committed text output, verbatim).

    python3 scripts/results-readme.py            # rewrite README.md
    python3 scripts/results-readme.py --check    # exit 1 if README.md is not up to date
"""
import json
import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
MARK = re.compile(r"(<!-- results (.+?) -->\n)(.*?)(<!-- /results -->)", re.S)


def fmt_limit(x):
    return f"{x:g}"


def section(folder, variant, limit):
    text = (ROOT / folder / "summary.md").read_text()
    head = f"### {variant} operator, {limit} s limit\n"
    if head not in text:
        raise SystemExit(f"{folder}/summary.md has no section {head.strip()!r}")
    body = text.split(head, 1)[1]
    body = body.split("\n### ", 1)[0]
    body = body.split("\nThroughput:", 1)[0]
    return body.strip("\n") + "\n"


def summary(folder):
    return json.loads((ROOT / folder / "campaign.json").read_text())


def ranking(conds):
    """Conditions best first: higher success rate, then lower median task time."""
    def key(c):
        med = c["time"]["median"] if c["time"] else float("inf")
        return (-c["successes"] / max(c["n"], 1), med)
    return [c["condition"] for c in sorted(conds, key=key)]


def variants(folder, limit):
    s = summary(folder)
    rows = [r for r in s["results"] if abs(r["limit_s"] - float(limit)) < 1e-9]
    if not rows:
        raise SystemExit(f"{folder}: no results at {limit} s")
    conds = [c["condition"] for c in rows[0]["conditions"]]
    base = next((r for r in rows if r["variant"] == "baseline"), rows[0])
    base_rank = ranking(base["conditions"])
    out = ["| operator | n per condition | " + " | ".join(
        f"{c}: success, median time" for c in conds) + " | ranking | "
        + " | ".join(f"{p['b']} − {p['a']}: Wilcoxon p" for p in base["paired"]) + " |",
        "|" + "---|" * (3 + len(conds) + len(base["paired"]))]
    for r in rows:
        cells = []
        for c in r["conditions"]:
            med = f"{c['time']['median']:.1f} s" if c["time"] else "–"
            cells.append(f"{c['successes']}/{c['n']}, {med}")
        rank = ranking(r["conditions"])
        same = "same" if rank == base_rank else "differs"
        ps = []
        for p in r["paired"]:
            t = p.get("time_test")
            ps.append("–" if not t else (f"{t['p_two_sided']:.1e}" if t["p_two_sided"] < 1e-4
                                          else f"{t['p_two_sided']:.4f}"))
        n = max(c["n"] for c in r["conditions"])
        out.append(f"| {r['variant']} | {n} | " + " | ".join(cells)
                   + f" | {' > '.join(rank)} ({same}) | " + " | ".join(ps) + " |")
    return "\n".join(out) + "\n"


def provenance(folder):
    s = summary(folder)
    runs = s["runs"]
    revs = sorted({r["git_rev"] for r in runs})
    cmds = []
    for r in runs:
        c = " ".join(pathlib.Path(r["command"][0]).name if i == 0 else a
                     for i, a in enumerate(r["command"]))
        if c not in cmds:
            cmds.append(c)
    tpm = s.get("trials_per_minute")
    lines = [f"Records: `{folder}/` ({s['trials_recorded']} of {s['trials_expected']} trials; "
             f"git revision {', '.join(revs)}"
             + (f"; {tpm:.1f} trials per minute" if tpm else "") + "). Command"
             + ("s" if len(cmds) > 1 else "") + ":", "", "```sh"]
    lines += cmds
    lines += ["```"]
    return "\n".join(lines) + "\n"


# Seed 000 Table I (15 participants, 3 trials each; "in brackets: variance" as printed) and §VI-C.
PAPER = {
    "none": "not possible without fixtures (§VI-C)",
    "vision": "29.0 (18.8) — Prob. Visual-Serv. (IV)",
    "multimodal": "27.8 (18.1) — Prob. Multi-Mod. (V)",
}


def paper(folder, variant, limit):
    s = summary(folder)
    r = next(r for r in s["results"]
             if r["variant"] == variant and abs(r["limit_s"] - float(limit)) < 1e-9)
    out = ["| condition | seed 000 Table I: manip. time (s) | this simulator: success | "
           "manip. time of successes (s): mean (sd), median |", "|---|---|---|---|"]
    for c in r["conditions"]:
        t = c["time"]
        ours = (f"{t['mean']:.1f} ({t['sd']:.1f}), {t['median']:.1f}" if t and t["sd"] is not None
                else "–")
        out.append(f"| {c['condition']} | {PAPER.get(c['condition'], '–')} | "
                   f"{c['successes']}/{c['n']} ({100 * c['rate']:.1f} %) | {ours} |")
    return "\n".join(out) + "\n"


def render(spec):
    kind, *args = spec.split()
    if kind == "table":
        return section(*args)
    if kind == "variants":
        return variants(*args)
    if kind == "file":
        return "```text\n" + (ROOT / args[0]).read_text().rstrip("\n") + "\n```\n"
    if kind == "paper":
        return paper(*args)
    if kind == "provenance":
        return provenance(*args)
    raise SystemExit(f"unknown results block {spec!r}")


def main():
    check = "--check" in sys.argv[1:]
    readme = ROOT / "README.md"
    text = readme.read_text()
    new = MARK.sub(lambda m: m.group(1) + render(m.group(2)) + m.group(4), text)
    if check:
        if new != text:
            print("README.md: campaign figures are not the ones in docs/results/ "
                  "(run python3 scripts/results-readme.py)", file=sys.stderr)
            sys.exit(1)
        print("README.md: campaign figures match docs/results/")
        return
    readme.write_text(new)


if __name__ == "__main__":
    main()
