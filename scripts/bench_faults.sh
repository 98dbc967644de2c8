#!/usr/bin/env bash
# Fault-injection figures for docs/BENCHMARKS.md: detection latency of SIGKILL / SIGTERM /
# SIGSTOP per role and the time a restarted process needs to be back in the loop, in lockstep
# and paced at 1 kHz, with the shipped release binaries.
#
#   scripts/bench_faults.sh [OUT_DIR]       # default target/bench-faults
#   COPILOT_BIN=path/to/copilot ...         # use another copilot binary (role binaries beside it)
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-target/bench-faults}"
mkdir -p "$out"
if [ -z "${COPILOT_BIN:-}" ]; then
  cargo build --release -q -p copilot-cli -p copilot-env -p copilot-human \
    -p copilot-td3 -p copilot-blocker --bins
  COPILOT_BIN=target/release/copilot
fi
bin_dir="$(dirname "$COPILOT_BIN")"
run() {
  local name="$1"; shift
  echo "== $name: $*" >&2
  "$COPILOT_BIN" chaos --bin-dir "$bin_dir" --faults config/faults/bench.toml --json "$out/$name.json" "$@" > "$out/$name.txt"
  cat "$out/$name.txt"
}
# Kills of each role at fixed steps: the detection distribution of SIGKILL by pidfd.
kills=()
for i in $(seq 1 10); do
  j=0
  for r in env human td3 blocker; do
    kills+=(--kill "$r@$(( i * 400 + j * 100 + 50 ))")
    j=$(( j + 1 ))
  done
done
run lockstep-kills --steps 4400 --seed 1 "${kills[@]}"
run paced-1khz-kills --steps 4400 --seed 1 --rate 1000 "${kills[@]}"
# A random mix of kills, terms and stops.
run lockstep-random --steps 4000 --seed 7 --random 40
python3 - "$out" <<'PY'
import json, sys, statistics as st, os
out = sys.argv[1]
def q(v, p):
    v = sorted(v)
    if not v: return float("nan")
    k = (len(v) - 1) * p
    i = int(k); j = min(i + 1, len(v) - 1)
    return v[i] + (v[j] - v[i]) * (k - i)
print(f"{'run':<18} {'fault':<13} {'n':>3} {'det p50':>9} {'det p90':>9} {'det max':>9} {'back p50':>10} {'back max':>10}  (us)")
for name in ["lockstep-kills", "paced-1khz-kills", "lockstep-random"]:
    r = json.load(open(os.path.join(out, name + ".json")))
    groups = {}
    for f in r["faults"]:
        kind = f["fault"]["kind"] if isinstance(f["fault"]["kind"], str) else "stop"
        g = groups.setdefault(f"{f['fault']['role']}:{kind}", ([], []))
        if f["detection_us"] is not None: g[0].append(f["detection_us"])
        if f["back_in_loop_us"] is not None: g[1].append(f["back_in_loop_us"])
    for kind, (d, b) in sorted(groups.items()):
        print(f"{name:<18} {kind:<13} {len(d):>3} {q(d,.5):>9.0f} {q(d,.9):>9.0f} {max(d) if d else float('nan'):>9.0f} {q(b,.5):>10.0f} {max(b) if b else float('nan'):>10.0f}")
    print(f"{'':<18} lost {r['lost_steps']}, duplicated {r['duplicated_steps']}, degraded {r['degraded_steps']}, restarts {sum(r['restarts'].values())}, survived {r['orchestrator_survived']}")
PY
