#!/usr/bin/env bash
# The loop's waiting has a bound (issue 29, items 1-3): the fault schedules that once hung it,
# TRIES times each with the release binaries. Per schedule: hangs (the run hit its watchdog or
# failed), runs whose steps differ from the fault-free run of the same seed (`--verify`), and
# the wall time per try. Called by scripts/bench_faults.sh; runs on its own too:
#
#   scripts/bench_bounds.sh [OUT_DIR] [TRIES]     # default target/bench-faults, 50
#   COPILOT_BIN=path/to/copilot ...               # another copilot binary (roles beside it)
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-target/bench-faults}/bounds"
tries="${2:-50}"
mkdir -p "$out"
if [ -z "${COPILOT_BIN:-}" ]; then
  cargo build --release -q --bins
  COPILOT_BIN=target/release/copilot
fi
bin_dir="$(dirname "$COPILOT_BIN")"
schedules=(
  "livelock-td3|--steps 600 --seed 77 --stop td3@300+5 --stop env@301+5 --verify"
  "livelock-blocker|--steps 600 --seed 77 --stop blocker@300+5 --stop env@301+5 --verify"
  "last-stop|--steps 500 --stop env@499+1 --verify"
  "last-kills|--steps 500 --kill env@100 --kill env@200 --kill env@499 --verify"
  "last-term|--steps 4000 --term human@3999"
)
for entry in "${schedules[@]}"; do
  name="${entry%%|*}"
  read -r -a args <<< "${entry#*|}"
  echo "== $name: ${args[*]} ($tries tries)" >&2
  for i in $(seq 1 "$tries"); do
    t0=$(date +%s.%N)
    rc=0
    "$COPILOT_BIN" chaos --bin-dir "$bin_dir" --run "bb-$name-$i" --json "$out/$name-$i.json" \
      "${args[@]}" > "$out/$name-$i.txt" 2> "$out/$name-$i.log" || rc=$?
    t1=$(date +%s.%N)
    echo "$name $i $rc $t0 $t1" >> "$out/tries.txt"
  done
done
# Every scheme under the random schedule that stopped at step 1134.
for scheme in td3 eeg-nb eeg-fb co-nb co-ppb co-fb co-fb-sp eeg-nb-sc; do
  name="random4242-$scheme"
  echo "== $name" >&2
  t0=$(date +%s.%N)
  rc=0
  "$COPILOT_BIN" chaos --bin-dir "$bin_dir" --run "bb-$name" --json "$out/$name-1.json" --scheme "$scheme" \
    --steps 3000 --random 100 --seed 4242 --verify > "$out/$name-1.txt" 2> "$out/$name-1.log" || rc=$?
  t1=$(date +%s.%N)
  echo "$name 1 $rc $t0 $t1" >> "$out/tries.txt"
done
python3 - "$out" <<'PY'
import json, os, sys, collections
out = sys.argv[1]
rows = collections.OrderedDict()
for line in open(os.path.join(out, "tries.txt")):
    name, i, rc, t0, t1 = line.split()
    group = "random4242 (8 schemes)" if name.startswith("random4242") else name
    r = rows.setdefault(group, {"tries": 0, "hangs_or_failures": 0, "differing_runs": 0, "differing_steps": 0, "wall_s": []})
    r["tries"] += 1
    r["wall_s"].append(float(t1) - float(t0))
    if rc != "0":
        r["hangs_or_failures"] += 1
        continue
    try:
        v = json.load(open(os.path.join(out, f"{name}-{i}.json"))).get("verification")
    except (OSError, ValueError):
        v = None
    if v:
        d = v["against_fault_free"]["differing_steps"] + v["resimulation"]["differing_steps"]
        r["differing_steps"] += d
        r["differing_runs"] += d > 0
print(f"{'schedule':<24} {'tries':>5} {'hangs':>5} {'differ':>6} {'wall p50 s':>10} {'wall max s':>10}")
summary = {}
for g, r in rows.items():
    w = sorted(r.pop("wall_s"))
    r["wall_p50_s"], r["wall_max_s"] = w[len(w) // 2], w[-1]
    summary[g] = r
    print(f"{g:<24} {r['tries']:>5} {r['hangs_or_failures']:>5} {r['differing_runs']:>6} {r['wall_p50_s']:>10.2f} {r['wall_max_s']:>10.2f}")
json.dump(summary, open(os.path.join(out, "summary.json"), "w"), indent=1)
print(f"summary: {os.path.join(out, 'summary.json')}")
PY
