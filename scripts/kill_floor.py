#!/usr/bin/env python3
"""The kernel's floor under kill detection: SIGKILL to a role process of a paced `copilot run`
until that process's pidfd is readable, measured by this script alone (no orchestrator code in
the path), beside the same for a bare `sleep` process.

`copilot chaos` reports detection from the signal to the loop acting on the death; this script
gives the part of it that no orchestrator can avoid (the kernel tearing the process down).

usage: scripts/kill_floor.py COPILOT_BIN [--trials N] [--rate HZ] [--json PATH]
"""
import argparse
import json
import os
import select
import signal
import subprocess
import sys
import time


def quantile(v, p):
    v = sorted(v)
    if not v:
        return float("nan")
    k = (len(v) - 1) * p
    i = int(k)
    j = min(i + 1, len(v) - 1)
    return v[i] + (v[j] - v[i]) * (k - i)


def kill_to_readable(pid):
    fd = os.pidfd_open(pid)
    try:
        t0 = time.perf_counter_ns()
        os.kill(pid, signal.SIGKILL)
        select.select([fd], [], [])
        return (time.perf_counter_ns() - t0) / 1e3
    finally:
        os.close(fd)


def role_trials(copilot, trials, rate):
    out = []
    for trial in range(trials):
        run = f"killfloor{os.getpid()}x{trial}"
        p = subprocess.Popen(
            [copilot, "run", "--agents", "stand-in", "--rate", str(rate), "--steps", "10000000", "--run", run],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            deadline = time.monotonic() + 20
            kids = []
            # The four roles are the orchestrator's children once they run.
            while len(kids) < 4 and time.monotonic() < deadline:
                time.sleep(0.2)
                r = subprocess.run(["pgrep", "-P", str(p.pid)], capture_output=True, text=True)
                kids = [int(x) for x in r.stdout.split()]
            if len(kids) < 4:
                raise SystemExit(f"kill_floor: the roles of run {run} did not start")
            time.sleep(1.0)  # well into the paced run
            out.append(kill_to_readable(kids[trial % len(kids)]))
        finally:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    return out


def sleep_trials(trials):
    out = []
    for _ in range(trials):
        p = subprocess.Popen(["sleep", "100"])
        time.sleep(0.05)
        out.append(kill_to_readable(p.pid))
        p.wait()
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("copilot")
    ap.add_argument("--trials", type=int, default=16)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--json")
    a = ap.parse_args()
    if a.trials < 1:
        sys.exit("kill_floor: --trials must be positive")
    role = role_trials(a.copilot, a.trials, a.rate)
    bare = sleep_trials(a.trials)
    res = {}
    for name, v in [("role_process", role), ("sleep_process", bare)]:
        res[name] = {"n": len(v), "p50_us": quantile(v, 0.5), "p99_us": quantile(v, 0.99), "max_us": max(v)}
        print(f"SIGKILL -> pidfd readable, {name:<13}: n {len(v)}, p50 {res[name]['p50_us']:.0f} us, "
              f"p99 {res[name]['p99_us']:.0f} us, max {res[name]['max_us']:.0f} us")
    if a.json:
        tmp = a.json + ".tmp"
        with open(tmp, "w") as f:
            json.dump(res, f, indent=1)
        os.replace(tmp, a.json)


if __name__ == "__main__":
    main()
