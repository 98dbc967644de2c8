#!/usr/bin/env python3
"""Reference values for the study's statistics, computed by SciPy.

Reads a JSON file {"wilcoxon": [{"x": [...], "y": [...]}, ...], "pearson": [...]} and writes
{"scipy": version, "wilcoxon": [{"statistic", "pvalue"} | {"error"}], "pearson": [{"r", "pvalue"} | {"error"}]}.
Default options throughout: scipy.stats.wilcoxon(x, y) and scipy.stats.pearsonr(x, y).
NaN is written as null. Used by orchestrator/study/src/stats/scipy_check.rs.

    python stats_check.py --input cases.json --out results.json
"""
import argparse
import json
import math
import warnings

import scipy
import scipy.stats as st


def num(v):
    v = float(v)
    return None if math.isnan(v) else v


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--input", required=True)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    with open(a.input) as f:
        cases = json.load(f)
    out = {"scipy": scipy.__version__, "wilcoxon": [], "pearson": []}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for c in cases.get("wilcoxon", []):
            try:
                r = st.wilcoxon(c["x"], c["y"])
                out["wilcoxon"].append({"statistic": num(r.statistic), "pvalue": num(r.pvalue)})
            except ValueError as e:
                out["wilcoxon"].append({"error": str(e)})
        for c in cases.get("pearson", []):
            try:
                r = st.pearsonr(c["x"], c["y"])
                out["pearson"].append({"r": num(r.statistic), "pvalue": num(r.pvalue)})
            except ValueError as e:
                out["pearson"].append({"error": str(e)})
    with open(a.out, "w") as f:
        json.dump(out, f)


if __name__ == "__main__":
    main()
