#!/usr/bin/env bash
# What a Zenoh bridge adds per hop (docs/BENCHMARKS.md, "The bridge"), in one invocation: the
# same lockstep Co-FB run (stand-in agents) twice, first with every role local, then with the
# TD3 role in its own iceoryx2 domain behind two bridges over loopback TCP
# (docs/DESIGN.md "Deployment"). Both runs are exported (`copilot export --format csv`) and the
# TD3 role's two hops are read per step:
#   observation out: the observation published -> received by TD3 (t_td3_recv - t_td3_input_sent)
#   answer back:     TD3's answer published -> received by the orchestrator (t_td3_in - t_td3_sent)
# Locally each hop is one iceoryx2 delivery; bridged it is iceoryx2 -> bridge -> Zenoh -> bridge
# -> iceoryx2. Prints p50/p99 of both, the difference (what the bridge adds), and writes JSON.
#
#   scripts/bench_bridge.sh [OUT_DIR]        # default target/bench-bridge
#   BIN_DIR=target/release ...               # prebuilt copilot and copilot-bridge
#   BENCH_BRIDGE_STEPS=N ...                 # steps per run (default 5000)
set -euo pipefail
cd "$(dirname "$0")/.."
out="$(mkdir -p "${1:-target/bench-bridge}" && cd "${1:-target/bench-bridge}" && pwd)"
steps="${BENCH_BRIDGE_STEPS:-5000}"
if [ -z "${BIN_DIR:-}" ]; then
  cargo build --release -q -p copilot-cli -p copilot-bridge --bins
  BIN_DIR=target/release
fi
bin="$(cd "$BIN_DIR" && pwd)"
tag="bb$$"
uptime > "$out/load.txt"

"$bin/copilot" run --agents stand-in --scheme co-fb --env invisible --steps "$steps" --seed 1 \
  --quiet --run "$tag-local" --record "$out/local.run" --json "$out/local.json" > /dev/null

# The "remote host": its own iceoryx2 prefix, read from $PWD/config/iceoryx2.toml.
remote="$out/remote"
mkdir -p "$remote/config"
printf '[global]\nprefix = "iox2%s_"\n' "$tag" > "$remote/config/iceoryx2.toml"
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; }
trap cleanup EXIT
(cd "$remote" && exec "$bin/copilot-bridge" --run "$tag-remote" --role td3 --side role \
  --listen tcp/127.0.0.1:0 --json "$out/far.json" > "$out/far.out" 2> "$out/far.err") &
pids+=($!)
for _ in $(seq 100); do grep -q ready "$out/far.out" 2>/dev/null && break; sleep 0.1; done
locator="$(grep -o 'tcp/127.0.0.1:[0-9]*' "$out/far.out" | head -1)"
[ -n "$locator" ] || { echo "the far bridge did not come up: $(cat "$out/far.err")" >&2; exit 1; }
(cd "$remote" && exec "$bin/copilot" role td3 --run "$tag-remote" --seed 1 --policy oracle \
  2> "$out/td3.err") &
pids+=($!)
"$bin/copilot-bridge" --run "$tag-remote" --role td3 --side orchestrator --connect "$locator" \
  --json "$out/near.json" > "$out/near.out" 2> "$out/near.err" &
pids+=($!)
for _ in $(seq 100); do grep -q ready "$out/near.out" 2>/dev/null && break; sleep 0.1; done
"$bin/copilot" run --agents stand-in --scheme co-fb --env invisible --steps "$steps" --seed 1 \
  --quiet --run "$tag-remote" --remote td3 --record "$out/bridged.run" \
  --json "$out/bridged.json" > /dev/null
wait "${pids[@]}" 2>/dev/null || true
uptime >> "$out/load.txt"

for r in local bridged; do
  "$bin/copilot" export "$out/$r.run" --format csv --out "$out/$r.csv" > /dev/null
done
python3 - "$out" <<'PY'
import csv, json, sys
out = sys.argv[1]
def pct(v, q):
    v = sorted(v)
    return v[min(len(v) - 1, max(0, int(round(q / 100 * len(v) + 0.5)) - 1))] / 1000
hops = {"observation out": ("t_td3_recv", "t_td3_input_sent"), "answer back": ("t_td3_in", "t_td3_sent")}
res = {}
for run in ("local", "bridged"):
    rows = list(csv.DictReader(open(f"{out}/{run}.csv")))
    res[run] = {}
    for hop, (b, a) in hops.items():
        d = [int(r[b]) - int(r[a]) for r in rows[1:] if r[a] and r[b] and int(r[a]) and int(r[b])]
        res[run][hop] = {"n": len(d), "p50_us": pct(d, 50), "p99_us": pct(d, 99)}
    e2e = json.load(open(f"{out}/{run}.json"))["latency"]["stages"]["end-to-end"]
    res[run]["end-to-end"] = {"n": e2e["n"], "p50_us": e2e["p50_us"], "p99_us": e2e["p99_us"]}
res["added_by_the_bridge"] = {
    k: {q: round(res["bridged"][k][q] - res["local"][k][q], 1) for q in ("p50_us", "p99_us")}
    for k in list(hops) + ["end-to-end"]
}
res["load"] = open(f"{out}/load.txt").read().strip().splitlines()
print(f"{'hop':<16} {'local p50/p99 us':>20} {'bridged p50/p99 us':>22} {'added p50/p99 us':>20}")
for k in list(hops) + ["end-to-end"]:
    l, b, a = res["local"][k], res["bridged"][k], res["added_by_the_bridge"][k]
    print(f"{k:<16} {l['p50_us']:>9.1f} / {l['p99_us']:<8.1f} {b['p50_us']:>10.1f} / {b['p99_us']:<9.1f} {a['p50_us']:>9.1f} / {a['p99_us']:<8.1f}")
json.dump(res, open(f"{out}/bridge.json", "w"), indent=2)
print(f"written: {out}/bridge.json")
PY
