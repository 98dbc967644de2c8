#!/usr/bin/env bash
# EEG decoder benchmark: our release decoder and the project's scikit-learn reference decoder
# scripts/peers/eeg_decoder.py (NumPy/SciPy/scikit-learn 1.9.1, single-threaded BLAS) on the
# same trials and folds, in one invocation, for 600 x 19 x 200 (synthetic Kaya-like subject)
# and 288 x 22 x 750 (synthetic BCI-IV-2a-like subject). Prints per shape the seconds of
# features, CV and total for both, the ratios peer/ours, and the peak RSS of both processes
# (/usr/bin/time -v). Ours runs on one thread (the like-for-like figure against the
# single-threaded peer) and on every core (`copilot calibrate`'s default; the results are
# bit-identical). Each side runs REPEAT times; per-stage times are the minimum over the runs,
# peak RSS the maximum.
#
# usage: scripts/bench_eeg.sh [--json PATH] [--repeat N] [--seed S] [--kaya-file FILE.mat]
#   --kaya-file: also calibrate that Kaya-format recording with `copilot calibrate` and report
#                its size and our peak RSS (goal: below twice the file's size).
# env:   COPILOT_VENV (default ~/.cache/copilot/venv), PEERS (default scripts/peers).
set -euo pipefail
cd "$(dirname "$0")/.."

JSON=""
REPEAT=3
SEED=1
KAYA_FILE=""
while [ $# -gt 0 ]; do
  case "$1" in
    --json) JSON="$2"; shift 2 ;;
    --repeat) REPEAT="$2"; shift 2 ;;
    --seed) SEED="$2"; shift 2 ;;
    --kaya-file) KAYA_FILE="$2"; shift 2 ;;
    -h|--help) sed -n 2,15p "$0"; exit 0 ;;
    *) echo "bench_eeg.sh: unknown argument '$1' (try --help)" >&2; exit 2 ;;
  esac
done

VENV="${COPILOT_VENV:-$HOME/.cache/copilot/venv}"
PEERS="${PEERS:-scripts/peers}"
PEER="$PEERS/eeg_decoder.py"
[ -f "$PEER" ] || { echo "bench_eeg.sh: $PEER not found (set PEERS=DIR)" >&2; exit 1; }
[ -x /usr/bin/time ] || { echo "bench_eeg.sh: /usr/bin/time (GNU time) is needed for peak memory" >&2; exit 1; }
COPILOT_VENV="$VENV" bash scripts/setup_venv.sh

cargo build -q --release -p copilot-human --example eeg_bench
if [ -n "$KAYA_FILE" ]; then cargo build -q --release -p copilot-cli --bin copilot; fi
BENCH=target/release/examples/eeg_bench

TMP="$(mktemp -d)"
trap 'rm -rf "$TMP"' EXIT
# Before the exports below: GNU nproc honours OMP_NUM_THREADS.
NCPU="$(nproc)"
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1

# time_run OUT_JSON RSS_FILE cmd...: stdout's last line to OUT_JSON, peak RSS (kB) to RSS_FILE.
time_run() {
  local out="$1" rss="$2"; shift 2
  /usr/bin/time -v -o "$TMP/time.txt" "$@" > "$TMP/stdout.txt"
  tail -n 1 "$TMP/stdout.txt" > "$out"
  awk -F': ' '/Maximum resident set size/ {print $2}' "$TMP/time.txt" > "$rss"
}

RESULTS="$TMP/results.jsonl"
: > "$RESULTS"
for spec in "kaya 600x19x200" "bci2a 288x22x750"; do
  set -- $spec
  preset="$1"; shape="$2"
  dir="$TMP/$preset"
  "$BENCH" export "$preset" 1 "$SEED" "$dir"
  for r in $(seq 1 "$REPEAT"); do
    echo "[$shape] run $r/$REPEAT: ours, 1 thread ..." >&2
    time_run "$TMP/ours-$preset-$r.json" "$TMP/ours-$preset-$r.rss" "$BENCH" run "$dir" svd 1
    echo "[$shape] run $r/$REPEAT: ours, $NCPU threads ..." >&2
    time_run "$TMP/par-$preset-$r.json" "$TMP/par-$preset-$r.rss" "$BENCH" run "$dir" svd "$NCPU"
    echo "[$shape] run $r/$REPEAT: peer ..." >&2
    time_run "$TMP/peer-$preset-$r.json" "$TMP/peer-$preset-$r.rss" \
      "$VENV/bin/python" "$PEER" --input "$dir"
  done
  python3 - "$TMP" "$preset" "$shape" "$REPEAT" "$NCPU" >> "$RESULTS" <<'PY'
import json, sys
tmp, preset, shape, n = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
def side(name):
    runs = [json.load(open(f"{tmp}/{name}-{preset}-{r}.json")) for r in range(1, n + 1)]
    rss = max(int(open(f"{tmp}/{name}-{preset}-{r}.rss").read()) for r in range(1, n + 1))
    st = lambda k: min(x["seconds"][k] for x in runs)
    # The peer times FC and BP separately; ours does both in one pass.
    feat = lambda x: x["seconds"]["features"] if "features" in x["seconds"] else x["seconds"]["fc_features"] + x["seconds"]["bp_features"]
    return {"features_s": min(feat(x) for x in runs),
            "cv_s": min(x["seconds"]["cv_fc"] + x["seconds"]["cv_bp"] for x in runs),
            "total_s": st("total"), "peak_rss_mib": rss / 1024.0, "accuracy": runs[0]["accuracy"]}
o, q, p = side("ours"), side("par"), side("peer")
keys = ("features_s", "cv_s", "total_s")
print(json.dumps({"preset": preset, "shape": shape, "threads_parallel": int(sys.argv[5]),
                  "ours": o, "ours_parallel": q, "peer": p,
                  "ratio_peer_over_ours": {k: p[k] / o[k] for k in keys},
                  "ratio_peer_over_ours_parallel": {k: p[k] / q[k] for k in keys}}))
PY
done

KAYA_JSON="null"
if [ -n "$KAYA_FILE" ]; then
  echo "calibrating $KAYA_FILE ..." >&2
  /usr/bin/time -v -o "$TMP/time.txt" target/release/copilot calibrate --dataset kaya \
    --path "$KAYA_FILE" --seed "$SEED" --permutations 0 --out "$TMP/kaya-cal" > "$TMP/kaya.txt"
  rss=$(awk -F': ' '/Maximum resident set size/ {print $2}' "$TMP/time.txt")
  size=$(stat -c %s "$KAYA_FILE")
  KAYA_JSON=$(python3 -c "import json,sys; s,r=int(sys.argv[1]),int(sys.argv[2])*1024; print(json.dumps({'file': sys.argv[3], 'file_mib': s/2**20, 'peak_rss_mib': r/2**20, 'rss_over_file': r/s}))" "$size" "$rss" "$KAYA_FILE")
fi

python3 - "$RESULTS" "$KAYA_JSON" "$JSON" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
kaya = json.loads(sys.argv[2])
n = rows[0]["threads_parallel"] if rows else 1
print("EEG decoder: ours (release; 1 thread, and %d threads) vs eeg_decoder.py (sklearn 1.9.1, 1 BLAS thread); seconds, min over runs" % n)
print(f"{'shape':>12} {'stage':>9} {'ours-1t':>9} {'ours-%dt' % n:>9} {'peer':>9} {'peer/1t':>8} {'peer/%dt' % n:>8}")
for r in rows:
    for k, name in (("features_s", "features"), ("cv_s", "CV"), ("total_s", "total")):
        print(f"{r['shape']:>12} {name:>9} {r['ours'][k]:9.4f} {r['ours_parallel'][k]:9.4f} {r['peer'][k]:9.4f}"
              f" {r['ratio_peer_over_ours'][k]:8.1f} {r['ratio_peer_over_ours_parallel'][k]:8.1f}")
    print(f"{r['shape']:>12} {'peak RSS':>9} {r['ours']['peak_rss_mib']:7.1f}Mi {r['ours_parallel']['peak_rss_mib']:7.1f}Mi {r['peer']['peak_rss_mib']:7.1f}Mi")
    a, b = r["ours"]["accuracy"], r["peer"]["accuracy"]
    print(f"{r['shape']:>12} {'accuracy':>9} ours fc/bp/fused {a['fc']:.3f}/{a['bp']:.3f}/{a['fused']:.3f}, peer {b['fc']:.3f}/{b['bp']:.3f}/{b['fused']:.3f}")
if kaya:
    print(f"Kaya-size recording {kaya['file']}: {kaya['file_mib']:.1f} MiB, calibrate peak RSS {kaya['peak_rss_mib']:.1f} MiB ({kaya['rss_over_file']:.2f}x the file)")
if sys.argv[3]:
    with open(sys.argv[3], "w") as fh:
        json.dump({"shapes": rows, "kaya_recording": kaya}, fh, indent=1)
PY
