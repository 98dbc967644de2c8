#!/usr/bin/env python3
"""Load a run exported by `copilot export`, print and plot its latency per stage and its executed
path.

    copilot export RUN --out run.parquet          # or run.csv, run.jsonl
    python scripts/examples/analyse_run.py run.parquet --plot run.png

Given several exports of one run (say run.parquet run.csv run.jsonl), it also checks that every
format reads and that they hold the same rows. `--json` prints the figures as one JSON object.
Needs pandas, pyarrow (for Parquet) and matplotlib (for --plot): scripts/requirements.txt.
The columns are documented in docs/DESIGN.md, "Exported runs".
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

AGENTS = ["human", "td3", "blocker"]


def events_path(path: Path) -> Path:
    """run.parquet -> run.events.parquet (Parquet and CSV keep the events beside the steps)."""
    return path.with_name(f"{path.stem}.events{path.suffix}")


def load(path):
    """(steps, events, header) of an export; header is None for CSV (it carries none)."""
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt == "parquet":
        import pyarrow.parquet as pq

        meta = pq.read_metadata(path).metadata or {}
        header = meta.get(b"copilot.header")
        return (
            pd.read_parquet(path),
            pd.read_parquet(events_path(path)),
            json.loads(header) if header else None,
        )
    if fmt == "csv":
        return pd.read_csv(path), pd.read_csv(events_path(path)), None
    if fmt == "jsonl":
        tables = {"steps": [], "events": []}
        header = None
        with open(path) as f:
            for line in f:
                row = json.loads(line)
                table = row.pop("table")
                if table == "run":
                    header = row["header"]
                elif table in tables:
                    tables[table].append(row)
        return pd.DataFrame(tables["steps"]), pd.DataFrame(tables["events"]), header
    sys.exit(f"{path}: unknown format {fmt!r} (.parquet, .csv or .jsonl)")


def delta(later, earlier):
    """later - earlier in ns where both happened (nonzero) and in order, else NaN."""
    later = later.astype("float64")
    earlier = earlier.astype("float64")
    ok = (later > 0) & (earlier > 0) & (later >= earlier)
    return (later - earlier).where(ok)


def stages(s):
    """The latency stages of `copilot report` (orchestrator/runfile/src/latency.rs), in ns, one
    Series each; step 0 (process start-up) is left out."""
    s = s[s["step"] > 0]
    out = {}
    online = s["human_source_ns"] > 0
    for a in AGENTS:
        recv, sent, inp = s[f"t_{a}_recv"], s[f"t_{a}_sent"], s[f"t_{a}_input_sent"]
        if a == "human":
            out["state->human"] = delta(recv, inp).where(~online, delta(recv, s["t_state_sent"]))
            out["compute.human"] = delta(sent, recv).where(~online)
            out["state->eeg-block"] = s["human_source_ns"].astype("float64").where(online)
            out["eeg-block->human"] = delta(recv, inp).where(online)
            out["decode.human"] = delta(sent, recv).where(online)
        else:
            out[f"state->{a}"] = delta(recv, inp)
            out[f"compute.{a}"] = delta(sent, recv)
    clean = (s["missed"] == 0) & (s["malformed"] == 0)
    last_in = s[[f"t_{a}_in" for a in AGENTS]].max(axis=1)
    out["all-three-in"] = delta(last_in, s["t_state_sent"]).where(clean)
    out["decision"] = s["decide_ns"].astype("float64").clip(lower=1)
    out["action->env"] = delta(s["t_env_recv"], s["t_action_sent"])
    out["end-to-end"] = delta(s["t_env_recv"], s["t_state_sent"])
    lockstep = s["t_scheduled"] == 0
    out["step"] = delta(s["t_next_state_sent"], s["t_state_sent"]).where(lockstep)
    jitter = (s["t_state_sent"].astype("float64") - s["t_scheduled"].astype("float64")).abs()
    out["jitter"] = jitter.where(~lockstep)
    return {k: v.dropna() for k, v in out.items() if v.notna().any()}


def key_columns(steps):
    """A few columns in one canonical form, to compare the formats row for row."""
    return pd.DataFrame(
        {
            "step": steps["step"].astype("int64"),
            "t_state_sent": steps["t_state_sent"].astype("int64"),
            "player_x": steps["player_x"].astype("int64"),
            "executed": steps["executed"].astype(object).where(steps["executed"].notna(), "hold").astype(str),
            "layer": steps["layer"].astype(str),
            "reward": steps["reward"].astype("float32"),
        }
    ).reset_index(drop=True)


def plot(steps, st, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(13, 5))
    names = list(st)
    ax1.boxplot([st[n] / 1e3 for n in names], showfliers=False)
    ax1.set_xticks(range(1, len(names) + 1), names, rotation=60, ha="right")
    ax1.set_yscale("log")
    ax1.set_ylabel("latency (µs)")
    ax1.set_title("latency per stage (box: p25-p75, whiskers 1.5 IQR)")
    size = int(steps["grid_size"].iloc[0]) if len(steps) else 16
    ax2.plot(steps["player_x"], steps["player_y"], "-", lw=0.6, alpha=0.6, label="player")
    hit = steps[steps["visible_hit"].astype(bool)]
    ax2.plot(hit["target_x"], hit["target_y"], "g*", ms=9, label="visible target reached")
    fail = steps[steps["fail"].astype(bool)]
    ax2.plot(fail["player_x"], fail["player_y"], "rx", ms=7, label="boundary (fail)")
    ax2.set_xlim(-0.5, size - 0.5)
    ax2.set_ylim(size - 0.5, -0.5)  # row 0 at the top, as in the grid
    ax2.set_aspect("equal")
    ax2.set_title("executed path")
    ax2.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=90)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("exports", nargs="+", help="exports of one run (.parquet, .csv, .jsonl)")
    p.add_argument("--plot", help="write the latency and path figure to this PNG")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    a = p.parse_args()
    loaded = {f: load(f) for f in a.exports}
    first = a.exports[0]
    steps, events, header = loaded[first]
    ref = key_columns(steps)
    agree = True
    for f, (s, e, _) in loaded.items():
        if len(s) != len(steps) or len(e) != len(events) or not key_columns(s).equals(ref):
            agree = False
            print(f"{f}: {len(s)} steps, {len(e)} events: differs from {first}", file=sys.stderr)
    st = stages(steps)
    figures = {
        "run": header["run"] if header else None,
        "files": {f: {"steps": len(s), "events": len(e), "columns": len(s.columns)} for f, (s, e, _) in loaded.items()},
        "agree": agree,
        "latency_us": {
            k: {"n": int(len(v)), "p50": float(np.percentile(v, 50)) / 1e3, "p99": float(np.percentile(v, 99)) / 1e3}
            for k, v in st.items()
        },
        "path": {
            "moves": int(steps["executed"].notna().sum()),
            "holds": int(steps["executed"].isna().sum()),
            "visible_hits": int(steps["visible_hit"].astype(bool).sum()),
            "fails": int(steps["fail"].astype(bool).sum()),
            "layers": {str(k): int(v) for k, v in steps["layer"].value_counts().items()},
        },
    }
    if a.plot:
        plot(steps, st, a.plot)
        figures["plot"] = a.plot
    if a.json:
        print(json.dumps(figures))
    else:
        print(f"{first}: {len(steps)} steps, {len(events)} events" + (f" (run {figures['run']})" if header else ""))
        print(f"  {'stage':<18} {'n':>7} {'p50 µs':>10} {'p99 µs':>10}")
        for k, v in figures["latency_us"].items():
            print(f"  {k:<18} {v['n']:>7} {v['p50']:>10.1f} {v['p99']:>10.1f}")
        pth = figures["path"]
        print(f"  path: {pth['moves']} moves, {pth['holds']} holds, {pth['visible_hits']} visible targets, {pth['fails']} fails")
        if len(loaded) > 1:
            print(f"  {len(loaded)} formats: {'the same rows' if agree else 'DIFFERENT rows'}")
    return 0 if agree else 1


if __name__ == "__main__":
    sys.exit(main())
