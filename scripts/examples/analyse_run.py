#!/usr/bin/env python3
"""Load a run exported by `copilot export`, print and plot its latency per stage and its executed
path.

    copilot export RUN --out run.parquet          # or run.csv, run.jsonl
    python scripts/examples/analyse_run.py run.parquet --plot run.png

Given several exports of one run (say run.parquet run.csv run.jsonl), it also checks that every
format reads and that they hold the same rows. `--engines` computes one latency (the human's
answer in, minus the state sent: a subtraction of two timestamp columns, null where the human did
not answer) with pandas, polars and DuckDB on each Parquet or CSV export and checks they agree.
With a header (Parquet, JSON Lines) it puts the run on the wall clock through the header's clock
anchors. `--json` prints the figures as one JSON object.
Needs pandas, pyarrow (for Parquet), matplotlib (for --plot), polars and duckdb (for --engines):
scripts/requirements.txt. The columns are documented in docs/DESIGN.md, "Exported runs".
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

AGENTS = ["human", "td3", "blocker"]


def loaded_summary(path):
    """The run summary of an export (Parquet metadata, the JSON Lines `summary` line), or None."""
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt == "parquet":
        import pyarrow.parquet as pq

        raw = (pq.read_metadata(path).metadata or {}).get(b"copilot.summary")
        return json.loads(raw) if raw else None
    if fmt == "jsonl":
        with open(path) as f:
            for line in f:
                row = json.loads(line)
                if row.get("table") == "summary":
                    return row.get("summary")
    return None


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
    """later - earlier in ns where both happened (absent times are null) and in order, else NaN.
    Pass the signed `*_rel_ns` columns: no unsigned wrap-around."""
    later = later.astype("float64")
    earlier = earlier.astype("float64")
    return (later - earlier).where(later >= earlier)


def stages(s):
    """The latency stages of `copilot report` (orchestrator/runfile/src/latency.rs), in ns, one
    Series each; step 0 (process start-up) is left out."""
    s = s[s["step"] > 0]
    out = {}
    online = s["human_source_ns"].notna()
    rel = lambda c: s[f"{c}_rel_ns"]  # noqa: E731
    for a in AGENTS:
        recv, sent, inp = rel(f"t_{a}_recv"), rel(f"t_{a}_sent"), rel(f"t_{a}_input_sent")
        if a == "human":
            out["state->human"] = delta(recv, inp).where(~online, delta(recv, rel("t_state_sent")))
            out["compute.human"] = delta(sent, recv).where(~online)
            out["state->eeg-block"] = s["human_source_ns"].astype("float64").where(online)
            out["eeg-block->human"] = delta(recv, inp).where(online)
            out["decode.human"] = delta(sent, recv).where(online)
        else:
            out[f"state->{a}"] = delta(recv, inp)
            out[f"compute.{a}"] = delta(sent, recv)
    clean = (s["missed"] == 0) & (s["malformed"] == 0)
    last_in = s[[f"t_{a}_in_rel_ns" for a in AGENTS]].max(axis=1)
    out["all-three-in"] = delta(last_in, rel("t_state_sent")).where(clean)
    out["decision"] = s["decide_ns"].astype("float64").clip(lower=1)
    out["action->env"] = delta(rel("t_env_recv"), rel("t_action_sent"))
    out["end-to-end"] = delta(rel("t_env_recv"), rel("t_state_sent"))
    lockstep = s["t_scheduled"].isna()
    out["step"] = delta(rel("t_next_state_sent"), rel("t_state_sent")).where(lockstep)
    jitter = (rel("t_state_sent").astype("float64") - rel("t_scheduled").astype("float64")).abs()
    out["jitter"] = jitter.where(~lockstep)
    return {k: v.dropna() for k, v in out.items() if v.notna().any()}


def wall_clock(steps, header, summary):
    """The run on the wall clock, from the header's start anchor (and the summary's end anchor,
    which gives the drift of the monotonic clock against the wall clock over the run)."""
    if not header or "clock" not in header:
        return None
    c = header["clock"]
    to_unix = lambda t: c["unix_ns"] + (int(t) - c["monotonic_ns"])  # noqa: E731
    sent = steps["t_state_sent"].dropna()
    out = {
        "anchor_uncertainty_ns": c["uncertainty_ns"],
        "first_state_unix_ns": to_unix(sent.iloc[0]) if len(sent) else None,
        "last_state_unix_ns": to_unix(sent.iloc[-1]) if len(sent) else None,
    }
    end = (summary or {}).get("clock_end")
    if end and end.get("unix_ns"):
        out["drift_ns"] = (end["unix_ns"] - c["unix_ns"]) - (end["monotonic_ns"] - c["monotonic_ns"])
        out["end_uncertainty_ns"] = end["uncertainty_ns"]
    return out


def human_in_latency(path):
    """median(t_human_in - t_state_sent) in ns by pandas, polars and DuckDB on one Parquet or
    CSV export: the subtraction of two unsigned columns with nulls, which every engine must do
    without wrapping (schema 1's zeros made it 1.8e19 in pandas and polars and an "Overflow in
    subtraction of UINT64" in DuckDB)."""
    import duckdb
    import polars as pl

    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt == "parquet":
        pdf = pd.read_parquet(path)
        pldf = pl.read_parquet(path)
        source = f"read_parquet('{path}')"
    else:
        pdf = pd.read_csv(path)
        pldf = pl.read_csv(path, infer_schema_length=None)
        source = f"read_csv('{path}')"
    out = {"pandas": float((pdf["t_human_in"] - pdf["t_state_sent"]).median())}
    out["polars"] = float(pldf.select((pl.col("t_human_in") - pl.col("t_state_sent")).median()).item())
    out["duckdb"] = float(duckdb.sql(f"SELECT median(t_human_in - t_state_sent) FROM {source}").fetchall()[0][0])
    return out


def key_columns(steps):
    """A few columns in one canonical form, to compare the formats row for row."""
    return pd.DataFrame(
        {
            "step": steps["step"].astype("int64"),
            "t_state_sent": steps["t_state_sent"].astype("Int64"),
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
    p.add_argument("--engines", action="store_true", help="the human's in-latency by pandas, polars and DuckDB")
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
    figures["clock"] = wall_clock(steps, header, loaded_summary(first))
    if a.engines:
        figures["engines"] = {f: human_in_latency(f) for f in a.exports if not f.endswith(".jsonl")}
        for f, e in figures["engines"].items():
            vals = list(e.values())
            if any(v != v or v < 0 or v > 1e12 for v in vals) or max(vals) != min(vals):
                agree = False
                print(f"{f}: the engines disagree or wrap: {e}", file=sys.stderr)
        figures["agree"] = agree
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
        ck = figures["clock"]
        if ck and ck["first_state_unix_ns"] is not None:
            import datetime

            t = datetime.datetime.fromtimestamp(ck["first_state_unix_ns"] / 1e9, datetime.timezone.utc)
            print(f"  first state at {t.isoformat()} (± {ck['anchor_uncertainty_ns']} ns); drift over the run {ck.get('drift_ns', 'n/a')} ns")
        for f, e in figures.get("engines", {}).items():
            print(f"  {f}: median human in-latency {e['pandas'] / 1e3:.1f} µs (pandas = polars = DuckDB: {len(set(e.values())) == 1})")
    return 0 if agree else 1


if __name__ == "__main__":
    sys.exit(main())
