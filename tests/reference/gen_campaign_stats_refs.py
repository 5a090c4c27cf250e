#!/usr/bin/env python3
"""Reference values for host-sim's campaign statistics (host-sim/src/campaign/stats.rs).

What it does
------------
Records inputs and the outputs of independent implementations for:

* the standard normal quantile and distribution function (`scipy.special.ndtri`, `ndtr`);
* Wilson score intervals (`statsmodels.stats.proportion.proportion_confint(method='wilson')`,
  checked here against the closed form in numpy);
* the Wilcoxon signed-rank test, `scipy.stats.wilcoxon(d, zero_method='wilcox',
  correction=False, alternative='two-sided', method='auto')`: exact cases (n = 10, 20, 50, no
  ties or zeros), exhaustive sign-flip cases (n <= 13 with ties or zeros, where 'auto' runs a
  permutation test) and normal-approximation cases (n = 80; n = 30 with ties; n = 60 with
  ties and zeros). Which method 'auto' took is read off by comparing its p-value with those
  of method='exact' / 'asymptotic' / PermutationMethod(); W+ is the statistic of
  alternative='greater', z the `zstatistic` of method='asymptotic';
* the Hodges-Lehmann estimate (numpy median of the Walsh averages);
* `describe`: numpy mean, std(ddof=1), median, percentile 25/75 (default 'linear'), min, max;
* McNemar's exact test, `scipy.stats.binomtest(b, b + c, 0.5).pvalue`.

`host-sim/tests/campaign_stats.rs` reads `host-sim/tests/data/campaign_stats_refs.json` and
compares to 1e-9 relative (exact p-values to 1e-12).

How to rerun
------------
From the workspace root:

    python3 -m venv /tmp/venv && /tmp/venv/bin/pip install scipy numpy statsmodels
    /tmp/venv/bin/python tests/reference/gen_campaign_stats_refs.py
    # tested: scipy 1.17.1, numpy 2.4.6, statsmodels 0.15.0

The inputs come from a FIXED seed; the JSON is committed, the Rust tests need no Python.
Note that scipy's 'auto' rules changed over versions (the permutation branch for small n with
ties is recent): regenerate with the version the Rust code documents.
"""

from __future__ import annotations

import json
import os

import numpy as np
import scipy
import statsmodels
from scipy import special, stats
from statsmodels.stats.proportion import proportion_confint

SEED = 20240517
OUT = os.path.join(
    os.path.dirname(os.path.abspath(__file__)),
    "..",
    "..",
    "host-sim",
    "tests",
    "data",
    "campaign_stats_refs.json",
)


def wilson_closed_form(k, n, level):
    z = -special.ndtri((1.0 - level) / 2.0)
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(centre - half, 0.0), min(centre + half, 1.0)


def wilson_cases():
    out = []
    for k, n in [(0, 10), (1, 10), (5, 10), (10, 10), (3, 7), (17, 20), (1, 1000), (999, 1000),
                 (40, 50), (1, 1), (123, 456)]:
        for level in [0.95, 0.9, 0.99, 0.8]:
            lo, hi = proportion_confint(k, n, alpha=1.0 - level, method="wilson")
            clo, chi = wilson_closed_form(k, n, level)
            assert abs(lo - clo) <= 1e-12 and abs(hi - chi) <= 1e-12, (k, n, level)
            out.append({"successes": k, "n": n, "level": level, "lo": float(lo), "hi": float(hi)})
    return out


def walsh_median(d):
    d = np.asarray(d)
    i, j = np.triu_indices(len(d))
    return float(np.median((d[i] + d[j]) / 2.0))


def wilcoxon_case(label, d):
    d = np.asarray(d, dtype=float)
    auto = stats.wilcoxon(d, zero_method="wilcox", correction=False, alternative="two-sided",
                          method="auto")
    asym = stats.wilcoxon(d, zero_method="wilcox", correction=False, alternative="two-sided",
                          method="asymptotic")
    greater = stats.wilcoxon(d, zero_method="wilcox", correction=False, alternative="greater",
                             method="asymptotic")
    nz = d[d != 0]
    has_ties = len(np.unique(np.abs(nz))) < len(nz)
    candidates = {"Normal": float(asym.pvalue)}
    if not has_ties and len(nz) == len(d):
        candidates["Exact"] = float(stats.wilcoxon(d, method="exact").pvalue)
    if len(d) <= 13:
        candidates["Permutation"] = float(
            stats.wilcoxon(d, method=stats.PermutationMethod()).pvalue)
    p = float(auto.pvalue)
    matches = [m for m, q in candidates.items() if abs(q - p) <= 1e-15 * max(p, 1e-300)]
    assert matches, (label, p, candidates)
    # The exact and the permutation p-values coincide where both apply; prefer the name of the
    # branch 'auto' documents.
    method = matches[0] if len(matches) == 1 else ("Exact" if "Exact" in matches else matches[0])
    n_used = len(nz)
    w_plus = float(greater.statistic)
    return {
        "label": label,
        "diffs": d.tolist(),
        "n_used": n_used,
        "n_zero": int(len(d) - n_used),
        "w_plus": w_plus,
        "w_minus": n_used * (n_used + 1) / 2.0 - w_plus,
        "statistic": float(auto.statistic),
        "pvalue": p,
        "method": method,
        "z": float(asym.zstatistic) if method == "Normal" else None,
        "hodges_lehmann": walsh_median(d),
        "median": float(np.median(d)),
    }


def unique_abs(rng, n, shift):
    while True:
        d = rng.normal(shift, 1.0, n)
        if len(np.unique(np.abs(d))) == n and np.all(d != 0):
            return d


def wilcoxon_cases(rng):
    cases = [
        wilcoxon_case("exact n=10", unique_abs(rng, 10, 0.4)),
        wilcoxon_case("exact n=20", unique_abs(rng, 20, 0.2)),
        wilcoxon_case("exact n=50", unique_abs(rng, 50, 0.3)),
        wilcoxon_case("exact n=50 strong", unique_abs(rng, 50, 1.2)),
        wilcoxon_case("exact n=12 all positive", np.abs(unique_abs(rng, 12, 0.0)) + 0.01),
        wilcoxon_case("permutation n=12 ties", np.round(rng.normal(0.5, 1.0, 12), 1)),
        wilcoxon_case("permutation n=10 zeros",
                      np.concatenate([unique_abs(rng, 8, 0.5), [0.0, 0.0]])),
        wilcoxon_case("normal n=80", unique_abs(rng, 80, 0.25)),
        wilcoxon_case("normal n=30 ties", np.round(rng.normal(0.3, 1.0, 30), 1)),
        wilcoxon_case("normal n=60 ties zeros", np.round(rng.normal(0.2, 0.5, 60), 1)),
        wilcoxon_case("normal n=80 zeros",
                      np.concatenate([unique_abs(rng, 72, -0.3), np.zeros(8)])),
    ]
    return cases


def describe_cases(rng):
    inputs = [
        [7.0],
        [2.0, 1.0],
        [3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0],
        rng.lognormal(2.0, 0.5, 20).tolist(),
        np.round(rng.normal(30.0, 5.0, 41), 0).tolist(),
    ]
    out = []
    for xs in inputs:
        a = np.asarray(xs)
        out.append({
            "xs": a.tolist(),
            "n": len(a),
            "mean": float(np.mean(a)),
            "sd": float(np.std(a, ddof=1)) if len(a) > 1 else None,
            "median": float(np.median(a)),
            "q1": float(np.percentile(a, 25)),
            "q3": float(np.percentile(a, 75)),
            "min": float(np.min(a)),
            "max": float(np.max(a)),
        })
    return out


def mcnemar_cases():
    out = []
    for b, c in [(0, 1), (1, 0), (0, 10), (3, 7), (7, 3), (5, 5), (3, 4), (12, 30), (40, 60),
                 (0, 120), (0, 200), (150, 250), (500, 620)]:
        out.append({"b": b, "c": c, "pvalue": float(stats.binomtest(b, b + c, 0.5).pvalue)})
    return out


def main():
    rng = np.random.default_rng(SEED)
    ps = [1e-300, 1e-20, 1e-10, 1e-5, 0.001, 0.01, 0.025, 0.05, 0.1, 0.2, 0.3, 0.45, 0.5, 0.55,
          0.8, 0.9, 0.95, 0.975, 0.999, 1 - 1e-9]
    xs = [-37.0, -20.0, -8.0, -5.0, -3.0, -2.5, -2.1, -1.96, -1.5, -1.0, -0.5, -0.1, 0.0, 0.3,
          1.0, 2.0, 4.0, 6.0]
    doc = {
        "generator": "tests/reference/gen_campaign_stats_refs.py",
        "versions": {
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "statsmodels": statsmodels.__version__,
        },
        "seed": SEED,
        "normal_quantile": [{"p": p, "z": float(special.ndtri(p))} for p in ps],
        "normal_cdf": [{"x": x, "p": float(special.ndtr(x))} for x in xs],
        "wilson": wilson_cases(),
        "wilcoxon": wilcoxon_cases(rng),
        "describe": describe_cases(rng),
        "mcnemar": mcnemar_cases(),
    }
    os.makedirs(os.path.dirname(OUT), exist_ok=True)
    with open(OUT, "w") as f:
        json.dump(doc, f, indent=1)
        f.write("\n")
    methods = [c["method"] for c in doc["wilcoxon"]]
    print(f"wrote {os.path.relpath(OUT)} ({os.path.getsize(OUT) // 1024} KiB); "
          f"wilcoxon methods {methods}")


if __name__ == "__main__":
    main()
