#!/usr/bin/env bash
# Fault figures for docs/BENCHMARKS.md, in one invocation, with the shipped release binaries:
#   1. lockstep, 100 random faults over all roles and kinds (environment stops included) under
#      restart-and-wait, checked with --verify: differences from the fault-free run (goal 0);
#   2. paced at 1 kHz: detection p50/p99 and back-in-loop p50/max per role and fault kind
#      (fixed kills of every role, then a random mix), and beside it the kernel's floor:
#      SIGKILL to pidfd readable for a role process, measured by scripts/kill_floor.py alone;
#   3. orchestrator kills: time until the last role is gone, what stays registered; and the
#      stopped-role orchestrator kill (env and the hand-started TD3 SIGSTOPped first: 0 left);
#   4. environment resume from its snapshot: back in the loop after a kill at step 1k, 100k, 1M;
#   5. what a malformed answer costs in lockstep: a TD3 that answers every 20th step with a bad
#      magic against the same run without (elapsed difference per malformed frame; goal 1 ms);
#   6. the catch-up policy table: the same paced 1 kHz chaos run, its orchestrator SIGSTOPped for
#      1.5 s mid-run, under each --late policy: late steps, worst lateness, periods skipped,
#      re-anchors, and the min/median interval between releases after the stall.
#   7. foreign frames: `copilot inject` publishing TD3 frames (another run's id, the previous
#      step, a step a million ahead, a flood of all three) into a lockstep run, checked with
#      --verify: differences from the fault-free run (goal 0) and the rejections by sender.
#   8. the schedules that once hung the loop (livelock, last step), 50 tries each:
#      scripts/bench_bounds.sh (hangs and differing runs; goal 0).
#
#   scripts/bench_faults.sh [OUT_DIR]       # default target/bench-faults
#   COPILOT_BIN=path/to/copilot ...         # use another copilot binary (role binaries beside it)
#   BENCH_FAULTS_QUICK=1 ...                # resume at 1k and 100k only (skip the 1M-step run)
#   BENCH_FAULTS_ONLY=catch-up ...          # part 6 alone
#   COPILOT_EXPORT_BIN=path/to/copilot-export  # part 6's reader of the run files (default: beside copilot)
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-target/bench-faults}"
mkdir -p "$out"
if [ -z "${COPILOT_BIN:-}" ]; then
  cargo build --release -q --bins
  COPILOT_BIN=target/release/copilot
fi
bin_dir="$(dirname "$COPILOT_BIN")"
run() {
  local name="$1"; shift
  echo "== $name: $*" >&2
  "$COPILOT_BIN" chaos --bin-dir "$bin_dir" --json "$out/$name.json" "$@" > "$out/$name.txt" 2> "$out/$name.log"
  tail -n 4 "$out/$name.txt" >&2
}
# 6. Catch-up after a stall: one paced 1 kHz run per policy, its orchestrator stopped 1.5 s once
# every role answered step 0 and 1 s of steps ran (the run's events on stderr say when).
catch_up() {
  local steps=6000 stall=1.5
  for policy in anchor skip burst; do
    local name="catchup-$policy"
    echo "== $name: chaos --rate 1000 --steps $steps --late $policy, orchestrator SIGSTOP ${stall} s" >&2
    rm -f "$out/$name.run"
    RUST_LOG=warn,copilot_runtime=info "$COPILOT_BIN" chaos --bin-dir "$bin_dir" --rate 1000 --steps "$steps" \
      --seed 5 --late "$policy" --run "bench-$name-$$" --record "$out/$name.run" --json "$out/$name.json" \
      > "$out/$name.txt" 2> "$out/$name.log" &
    local pid=$!
    until grep -q "every role answered step 0" "$out/$name.log" 2>/dev/null; do
      kill -0 "$pid" 2>/dev/null || { echo "$name ended before it was ready" >&2; cat "$out/$name.log" >&2; exit 1; }
      sleep 0.05
    done
    sleep 1
    kill -STOP "$pid"; sleep "$stall"; kill -CONT "$pid"
    wait "$pid"
    "${COPILOT_EXPORT_BIN:-$bin_dir/copilot-export}" "$out/$name.run" --out "$out/$name.csv" > /dev/null
  done
  python3 - "$out" "$stall" <<'PY'
import csv, json, os, statistics, sys
out, stall = sys.argv[1], float(sys.argv[2])
print(f"catch-up after a {stall} s orchestrator SIGSTOP, paced 1 kHz (release = the next state's t_state_sent):")
print(f"{'policy':<7} {'late steps':>10} {'worst late (ms)':>15} {'skipped':>8} {'re-anchors':>10} {'min (us)':>9} {'median (us)':>11}  {'< 0.5 ms':>8}  (intervals of the 500 releases after the stall)")
table = {}
for policy in ["anchor", "skip", "burst"]:
    name = f"catchup-{policy}"
    r = json.load(open(os.path.join(out, name + ".json")))
    l = r["lateness"]
    rows = list(csv.DictReader(open(os.path.join(out, name + ".csv"))))
    e = [int(x["t_state_sent"]) for x in rows]
    stall_row = max(range(1, len(e)), key=lambda i: e[i] - e[i - 1])
    after = [e[i] - e[i - 1] for i in range(stall_row + 1, min(len(e), stall_row + 501))]
    t = {"late_steps": l["late_steps"], "worst_late_ms": l["worst_late_ns"] / 1e6, "periods_skipped": l["periods_skipped"],
         "reanchors": l["reanchors"], "stall_gap_ms": (e[stall_row] - e[stall_row - 1]) / 1e6,
         "after_min_us": min(after) / 1e3, "after_median_us": statistics.median(after) / 1e3,
         "after_below_half_period": sum(1 for x in after if x < 500_000), "steps": r["steps_done"]}
    table[policy] = t
    print(f"{policy:<7} {t['late_steps']:>10} {t['worst_late_ms']:>15.1f} {t['periods_skipped']:>8} {t['reanchors']:>10} {t['after_min_us']:>9.1f} {t['after_median_us']:>11.1f}  {t['after_below_half_period']:>8}")
json.dump(table, open(os.path.join(out, "catch-up.json"), "w"), indent=1)
print(f"catch-up table: {os.path.join(out, 'catch-up.json')}")
PY
}
if [ "${BENCH_FAULTS_ONLY:-}" = "catch-up" ]; then
  catch_up
  exit 0
fi
# 1. Determinism under faults: restart-and-wait (config/faults/chaos.toml), verified.
run lockstep-random100 --steps 20000 --seed 7 --random 100 --env invisible --verify
# 2. Paced 1 kHz: the fallbacks; restarts at once (config/faults/bench.toml).
kills=()
for i in $(seq 1 10); do
  j=0
  for r in env human td3 blocker; do
    kills+=(--kill "$r@$(( i * 400 + j * 100 + 50 ))")
    j=$(( j + 1 ))
  done
done
run paced-1khz-kills --steps 4400 --seed 1 --rate 1000 --faults config/faults/bench.toml "${kills[@]}"
run paced-1khz-random --steps 20000 --seed 9 --rate 1000 --faults config/faults/bench.toml --random 60
echo "== kill-floor" >&2
python3 scripts/kill_floor.py "$COPILOT_BIN" --trials 20 --json "$out/kill-floor.json" >&2
# 3. The orchestrator killed.
echo "== orchestrator-kills" >&2
"$COPILOT_BIN" chaos --orchestrator-kills 10 --json "$out/orchestrator-kills.json" > "$out/orchestrator-kills.txt"
tail -n 1 "$out/orchestrator-kills.txt" >&2
# The stopped-role orchestrator kill: the environment (the orchestrator's child) and the TD3 role
# (started by hand) SIGSTOPped first; every role must be gone and nothing registered after the
# next run's cleanup (0 left).
echo "== stopped-orchestrator-kills" >&2
"$COPILOT_BIN" chaos --orchestrator-kills 10 --stop-roles env,td3 --json "$out/stopped-orchestrator-kills.json" > "$out/stopped-orchestrator-kills.txt"
tail -n 1 "$out/stopped-orchestrator-kills.txt" >&2
# 4. Environment resume at growing step counts.
resume_steps=(1000 100000 1000000)
if [ "${BENCH_FAULTS_QUICK:-0}" = "1" ]; then resume_steps=(1000 100000); fi
for n in "${resume_steps[@]}"; do
  run "resume-$n" --steps $(( n + 500 )) --seed 3 --kill "env@$n"
done
# 5. Malformed answers: missing at once, not after the input timeout.
td3_cmd="$COPILOT_BIN role td3 --run {run} --seed {seed}"
run malformed-none --steps 20000 --seed 2 --faults config/faults/bench.toml --cmd "td3=$td3_cmd"
run malformed-every20 --steps 20000 --seed 2 --faults config/faults/bench.toml --cmd "td3=$td3_cmd --bad-magic-every 20"
# 7. Foreign frames: an injector beside a verified lockstep run (it ends when the run's
#    environment is gone).
inject_modes=(wrong-run past-step future-step flood)
for m in "${inject_modes[@]}"; do
  name="inject-$m"
  run_name="bench-inject-$m-$$"
  "$COPILOT_BIN" inject --run "$run_name" --mode "$m" --json "$out/$name-injector.json" > /dev/null 2> "$out/$name-injector.log" &
  inj=$!
  run "$name" --run "$run_name" --steps 20000 --seed 5 --verify
  wait "$inj"
done
python3 - "$out" "${resume_steps[@]}" <<'PY'
import json, sys, os
out, resume = sys.argv[1], sys.argv[2:]
load = lambda n: json.load(open(os.path.join(out, n + ".json")))
def q(v, p):
    v = sorted(v)
    if not v: return float("nan")
    k = (len(v) - 1) * p
    i = int(k); j = min(i + 1, len(v) - 1)
    return v[i] + (v[j] - v[i]) * (k - i)
summary = {}
r = load("lockstep-random100")
v = r["verification"]
summary["lockstep_random100"] = {
    "faults": len(r["faults"]), "detected": sum(f["detection_us"] is not None for f in r["faults"]),
    "steps": r["steps_done"], "degraded": r["degraded_steps"], "restarts": sum(r["restarts"].values()),
    "differences_from_fault_free": v["against_fault_free"]["differing_steps"],
    "resimulation_differences": v["resimulation"]["differing_steps"], "elapsed_s": r["elapsed_s"],
}
print("lockstep, 100 random faults, restart-and-wait:", json.dumps(summary["lockstep_random100"]))
print(f"{'run':<18} {'fault':<13} {'n':>3} {'det p50':>9} {'det p99':>9} {'det max':>9} {'back p50':>10} {'back max':>10}  (us)")
kills = []
for name in ["paced-1khz-kills", "paced-1khz-random"]:
    r = load(name)
    groups = {}
    for f in r["faults"]:
        kind = f["fault"]["kind"] if isinstance(f["fault"]["kind"], str) else "stop"
        g = groups.setdefault(f"{f['fault']['role']}:{kind}", ([], []))
        if f["detection_us"] is not None: g[0].append(f["detection_us"])
        if f["back_in_loop_us"] is not None: g[1].append(f["back_in_loop_us"])
        if kind == "kill" and f["detection_us"] is not None: kills.append(f["detection_us"])
    rows = {}
    for kind, (d, b) in sorted(groups.items()):
        rows[kind] = {"n": len(d), "det_p50_us": q(d, .5), "det_p99_us": q(d, .99), "det_max_us": max(d) if d else None,
                      "back_p50_us": q(b, .5), "back_max_us": max(b) if b else None}
        print(f"{name:<18} {kind:<13} {len(d):>3} {q(d,.5):>9.0f} {q(d,.99):>9.0f} {max(d) if d else float('nan'):>9.0f} {q(b,.5):>10.0f} {max(b) if b else float('nan'):>10.0f}")
    print(f"{'':<18} lost {r['lost_steps']}, duplicated {r['duplicated_steps']}, degraded {r['degraded_steps']}, restarts {sum(r['restarts'].values())}, survived {r['orchestrator_survived']}")
    summary[name] = rows
summary["paced_kill_detection_us"] = {"n": len(kills), "p50": q(kills, .5), "p99": q(kills, .99), "max": max(kills)}
print(f"paced 1 kHz, every kill: n {len(kills)}, detection p50 {q(kills,.5):.0f} us, p99 {q(kills,.99):.0f} us (goal 2000), max {max(kills):.0f} us")
floor = load("kill-floor")
summary["kill_floor_us"] = floor
print(f"the kernel's floor, SIGKILL -> pidfd readable (no orchestrator): role process p50 {floor['role_process']['p50_us']:.0f} us, p99 {floor['role_process']['p99_us']:.0f} us; sleep process p50 {floor['sleep_process']['p50_us']:.0f} us")
k = load("orchestrator-kills")
summary["orchestrator_kills"] = {"n": len(k["rounds"]), "last_gone_p50_ms": k["last_gone_p50_ms"], "last_gone_max_ms": k["last_gone_max_ms"],
    "registered_left_max": max(x["registered_left"] for x in k["rounds"]),
    "registered_left_after_cleanup_max": max(x["registered_left_after_cleanup"] for x in k["rounds"])}
print("orchestrator kills:", json.dumps(summary["orchestrator_kills"]))
k = load("stopped-orchestrator-kills")
summary["stopped_role_orchestrator_kills"] = {"n": len(k["rounds"]), "stopped": k["stopped"],
    "roles_left": k["roles_left"], "registered_left_after_cleanup": k["registered_left_after_cleanup"],
    "stopped_roles_killed_by_cleanup": sum(x["stopped_roles_killed"] for x in k["rounds"]),
    "last_gone_p50_ms": k["last_gone_p50_ms"], "last_gone_max_ms": k["last_gone_max_ms"]}
print("the stopped-role orchestrator kill:", json.dumps(summary["stopped_role_orchestrator_kills"]))
summary["env_resume"] = {}
for n in resume:
    r = load(f"resume-{n}")
    f = r["faults"][0]
    summary["env_resume"][n] = {"back_in_loop_ms": f["back_in_loop_us"] / 1e3 if f["back_in_loop_us"] else None,
                                "forwarded_steps": r["env_forwarded_steps"], "snapshot_resumes": r["env_snapshot_resumes"]}
    print(f"environment killed at step {n}: back in the loop after {summary['env_resume'][n]['back_in_loop_ms']:.1f} ms, {r['env_forwarded_steps']} steps fast-forwarded")
a, b = load("malformed-none"), load("malformed-every20")
bad = sum(b["malformed"].get("td3", {}).values())
summary["malformed"] = {"frames": bad, "elapsed_clean_s": a["elapsed_s"], "elapsed_malformed_s": b["elapsed_s"],
                        "cost_per_frame_ms": (b["elapsed_s"] - a["elapsed_s"]) * 1e3 / max(bad, 1)}
print(f"malformed answers: {bad} frames, {a['elapsed_s']:.3f} s clean vs {b['elapsed_s']:.3f} s: {summary['malformed']['cost_per_frame_ms']:.3f} ms per malformed frame")
summary["inject"] = {}
for m in ["wrong-run", "past-step", "future-step", "flood"]:
    r, i = load(f"inject-{m}"), load(f"inject-{m}-injector")
    mine = r["rejected_by_sender"].get("td3", {}).get(str(i["pid"]), {})
    summary["inject"][m] = {"frames_sent": i["frames_sent"], "rejected_from_injector": sum(mine.values()),
                            "late_frames": r["late_frames"], "degraded": r["degraded_steps"],
                            "differences_from_fault_free": r["verification"]["against_fault_free"]["differing_steps"],
                            "elapsed_s": r["elapsed_s"]}
    print(f"injector {m}:", json.dumps(summary["inject"][m]))
json.dump(summary, open(os.path.join(out, "summary.json"), "w"), indent=1)
print(f"summary: {os.path.join(out, 'summary.json')}")
PY
catch_up
# 8. The bounded waits.
COPILOT_BIN="$COPILOT_BIN" scripts/bench_bounds.sh "$out" "${BENCH_BOUNDS_TRIES:-50}"

