#!/usr/bin/env bash
# TD3 benchmark: gradient updates per second on one core (batch 256, twin critics, policy delay
# 2, soft target updates) for our release build and for the project's PyTorch reference
# (scripts/peers/td3_torch.py --mode bench --threads 1) in the same invocation, their ratio, and
# the time our training takes to reach the quality bar (greedy TD3, 20 worlds x 1000 steps,
# >= 90% of the oracle's targets, no fail) in both environment variants.
#
# usage: scripts/bench_td3.sh [--json PATH] [--updates N] [--peer-updates N] [--seed S] [--no-train]
#                             [--no-build]  (use the release binaries already in target/)
# env:   COPILOT_VENV (default ~/.cache/copilot/venv): Python venv for the reference; the pins of
#        scripts/requirements-td3.txt (numpy, torch) are installed there from the default PyPI
#        index when missing (torch's Linux wheel pulls its CUDA libraries: several GB, once).
#        PEERS (default scripts/peers).
set -euo pipefail
cd "$(dirname "$0")/.."

JSON=""
UPDATES=20000
PEER_UPDATES=3000
SEED=1
TRAIN=1
BUILD=1
while [ $# -gt 0 ]; do
  case "$1" in
    --json) JSON="$2"; shift 2 ;;
    --updates) UPDATES="$2"; shift 2 ;;
    --peer-updates) PEER_UPDATES="$2"; shift 2 ;;
    --seed) SEED="$2"; shift 2 ;;
    --no-train) TRAIN=0; shift ;;
    --no-build) BUILD=0; shift ;;
    -h|--help) sed -n 2,12p "$0"; exit 0 ;;
    *) echo "bench_td3.sh: unknown argument '$1' (try --help)" >&2; exit 2 ;;
  esac
done

VENV="${COPILOT_VENV:-$HOME/.cache/copilot/venv}"
PEERS="${PEERS:-scripts/peers}"
PEER="$PEERS/td3_torch.py"
[ -f "$PEER" ] || { echo "bench_td3.sh: $PEER not found (set PEERS=DIR)" >&2; exit 1; }

# The reference's pins, from the default index only; a stamp skips the install next time.
REQ=scripts/requirements-td3.txt
STAMP="$VENV/.copilot-requirements-td3"
if [ ! -x "$VENV/bin/python" ]; then
  python3 -m venv "$VENV"
fi
if ! { [ -f "$STAMP" ] && cmp -s "$REQ" "$STAMP" && "$VENV/bin/python" -c "import torch, numpy" 2>/dev/null; }; then
  echo "installing $REQ into $VENV (torch with its CUDA libraries: several GB) ..." >&2
  "$VENV/bin/pip" install -q --disable-pip-version-check -r "$REQ" >&2
  cp "$REQ" "$STAMP"
fi

if [ "$BUILD" = 1 ]; then
  cargo build -q --release -p copilot-td3 --example bench
  cargo build -q --release -p copilot-cli --bin copilot
fi

# One core for both: pin when taskset exists.
PIN=()
if command -v taskset >/dev/null 2>&1; then PIN=(taskset -c 0); fi

TMP="$(mktemp -d)"
trap 'rm -rf "$TMP"' EXIT

echo "ours: $UPDATES updates ..." >&2
"${PIN[@]}" target/release/examples/bench "$UPDATES" > "$TMP/ours.json"
echo "peer: $PEER_UPDATES updates ..." >&2
OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 "${PIN[@]}" "$VENV/bin/python" "$PEER" \
  --mode bench --threads 1 --updates "$PEER_UPDATES" > "$TMP/peer.json"

if [ "$TRAIN" = 1 ]; then
  for v in visible invisible; do
    echo "training TD3 ($v, master seed $SEED) ..." >&2
    # An empty cache of its own: the benchmark times a training, never a cache hit.
    "${PIN[@]}" target/release/copilot train --env "$v" --seed "$SEED" --agent td3 --no-blocker \
      --cache "$TMP/cache" --out "$TMP/$v" --json "$TMP/train-$v.json" > "$TMP/train-$v.txt"
  done
fi

python3 - "$TMP" "$TRAIN" "$JSON" <<'PY'
import json, os, subprocess, sys
tmp, train, out = sys.argv[1], sys.argv[2] == "1", sys.argv[3]
ours = json.load(open(f"{tmp}/ours.json"))
peer = json.loads(open(f"{tmp}/peer.json").read().strip().splitlines()[-1])
model = ""
try:
    for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines():
        if line.startswith("Model name"):
            model = line.split(":", 1)[1].strip()
except OSError:
    pass
res = {
    "machine": {"nproc": os.cpu_count(), "model": model},
    "ours": ours,
    "peer": peer,
    "ratio": round(ours["updates_per_s"] / peer["updates_per_s"], 2),
}
print(f"TD3 gradient updates/s on one core (batch {ours['batch']}, twin critics, policy delay 2):")
print(f"  ours (Rust)      {ours['updates_per_s']:>10.1f}")
print(f"  peer (PyTorch)   {peer['updates_per_s']:>10.1f}   torch {peer.get('torch')}")
print(f"  ratio            {res['ratio']:>10.2f}x   (goal >= 10x)")
if train:
    res["train"] = {}
    for v in ("visible", "invisible"):
        t = json.load(open(f"{tmp}/train-{v}.json"))
        ev, tr = t["evaluation"], t["training"]
        res["train"][v] = {
            "agent": t["agent"], "train_seconds": round(tr["train_seconds"], 2),
            "time_to_bar_s": tr["time_to_bar_s"], "updates": tr["updates"],
            "targets": ev["targets"], "oracle_targets": ev["oracle_targets"],
            "ratio": round(ev["ratio"], 3), "fails": ev["fails"], "meets_bar": ev["meets_bar"],
        }
        r = res["train"][v]
        ttb = "-" if r["time_to_bar_s"] is None else f"{r['time_to_bar_s']:.1f} s"
        print(f"TD3 training, {v}: {r['train_seconds']:.1f} s, {r['updates']} updates; first validation at the bar after {ttb};")
        print(f"  greedy 20 x 1000 steps: {r['targets']} targets vs oracle {r['oracle_targets']} ({r['ratio']:.3f}), {r['fails']} fails, bar {'met' if r['meets_bar'] else 'NOT met'} (goal < 60 s)")
if out:
    tmpf = out + ".tmp"
    with open(tmpf, "w") as f:
        json.dump(res, f, indent=2)
    os.replace(tmpf, out)
    print(f"wrote {out}")
PY
