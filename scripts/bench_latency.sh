#!/usr/bin/env bash
# Runtime latency benchmark of the multi-process copilot (docs/BENCHMARKS.md, "Runtime latency").
#
# In one invocation: lockstep over iceoryx2; paced at 100 Hz and 1 kHz; the same lockstep loop
# over Unix domain sockets (--transport uds) as the baseline; 1, 2 and 4 concurrent lockstep runs
# (each its own run prefix); peak RSS of every process; and RSS growth over a long run.
# Writes one JSON document (default: bench/latency.json) plus each run's --json output beside it.
#
# Placement: every latency-sensitive run (lockstep, 1 kHz, UDS) is measured twice, with the
# scheduler's default placement and with the real-time placement: `chrt -f 50 taskset -c 0`
# around `copilot run`, which every role process inherits (SCHED_FIFO priority 50, all five
# processes on CPU 0). On this VM an idle vCPU halts, and waking a process on the other, halted
# vCPU costs an inter-processor interrupt through the hypervisor (~20-30 us per hop); on one CPU
# each hop is a plain context switch, and SCHED_FIFO keeps builds and other jobs from delaying a
# step. The real-time placement needs CAP_SYS_NICE (root); without it the script says so and
# measures the default placement only. PLACEMENT=default skips it.
#
# Usage: scripts/bench_latency.sh [OUT.json]
# Environment (step counts; the issue's full sizes are the defaults):
#   LOCKSTEP_STEPS=100000 PACED_100_STEPS=100000 PACED_1K_STEPS=100000 UDS_STEPS=100000
#   SCALE_STEPS=50000 LONG_STEPS=1000000 SCHEME=co-fb ENV=invisible
#   BIN_DIR=target/release (the binaries; built with `cargo build --release --bins` if missing)
set -euo pipefail

cd "$(dirname "$0")/.."
OUT=${1:-bench/latency.json}
OUTDIR=$(dirname "$OUT")
mkdir -p "$OUTDIR"
LOCKSTEP_STEPS=${LOCKSTEP_STEPS:-100000}
PACED_100_STEPS=${PACED_100_STEPS:-100000}
PACED_1K_STEPS=${PACED_1K_STEPS:-100000}
UDS_STEPS=${UDS_STEPS:-100000}
SCALE_STEPS=${SCALE_STEPS:-50000}
LONG_STEPS=${LONG_STEPS:-1000000}
SCHEME=${SCHEME:-co-fb}
PLACEMENT=${PLACEMENT:-both}
RT_PREFIX=(chrt -f 50 taskset -c 0)
if [ "$PLACEMENT" != default ] && ! "${RT_PREFIX[@]}" true 2>/dev/null; then
  echo "note: '${RT_PREFIX[*]}' is not permitted here (needs CAP_SYS_NICE); default placement only" >&2
  PLACEMENT=default
fi
ENV=${ENV:-invisible}
BIN_DIR=${BIN_DIR:-target/release}
COPILOT="$BIN_DIR/copilot"
if [ ! -x "$COPILOT" ] || [ ! -x "$BIN_DIR/copilot-env" ]; then
  cargo build --release -p copilot-env -p copilot-human -p copilot-td3 -p copilot-blocker \
    -p copilot-cli --bins
fi
REC_DIR=$(mktemp -d)
trap 'rm -rf "$REC_DIR"' EXIT
TAG="b$$"

# Run copilot under a sampler that records the peak RSS (VmHWM) of copilot and of each child.
# $1 = name, rest = copilot arguments. Writes $OUTDIR/$1.json (copilot --json) and $OUTDIR/$1.rss.
# With PREFIX set (an array), copilot runs under it (the real-time placement).
PREFIX=()
run_measured() {
  local name=$1; shift
  ${PREFIX[@]+"${PREFIX[@]}"} "$COPILOT" run --scheme "$SCHEME" --env "$ENV" --run "$TAG-$name" \
    --json "$OUTDIR/$name.json" "$@" > "$OUTDIR/$name.txt" &
  local pid=$!
  local rss="$OUTDIR/$name.rss"; : > "$rss"
  # Sample every 200 ms (not a spin): VmHWM is the kernel's own peak, so sampling only has to
  # see each process once before it exits.
  while kill -0 "$pid" 2>/dev/null; do
    for p in $pid $(pgrep -P "$pid" || true); do
      if [ -r "/proc/$p/status" ]; then
        c=$(tr -d '\0' < "/proc/$p/comm" 2>/dev/null || echo gone)
        if [ "$p" = "$pid" ]; then c=orchestrator; elif [ "$c" = copilot ]; then c=uds-role; fi
        awk -v p="$p" -v c="$c" '/^VmHWM/ {print c, p, $2}' "/proc/$p/status" 2>/dev/null >> "$rss" || true
      fi
    done
    sleep 0.2
  done
  wait "$pid"
  # Keep the peak per process name.
  sort -k1,1 -k3,3n "$rss" | awk '{peak[$1]=$3} END {for (k in peak) print k, peak[k]}' > "$rss.peak"
}

echo "== lockstep, $LOCKSTEP_STEPS steps"
run_measured lockstep --steps "$LOCKSTEP_STEPS" --record "$REC_DIR/lockstep.run"
echo "== paced 1 kHz, $PACED_1K_STEPS steps"
run_measured paced_1khz --steps "$PACED_1K_STEPS" --rate 1000 --record "$REC_DIR/p1k.run"
echo "== uds baseline, $UDS_STEPS steps"
run_measured uds --steps "$UDS_STEPS" --transport uds
if [ "$PLACEMENT" != default ]; then
  PREFIX=("${RT_PREFIX[@]}")
  echo "== real-time placement (${RT_PREFIX[*]}): lockstep, paced 1 kHz, uds baseline"
  run_measured rt_lockstep --steps "$LOCKSTEP_STEPS" --record "$REC_DIR/rt_lockstep.run"
  run_measured rt_paced_1khz --steps "$PACED_1K_STEPS" --rate 1000 --record "$REC_DIR/rt_p1k.run"
  run_measured rt_uds --steps "$UDS_STEPS" --transport uds
  PREFIX=()
fi

echo "== scaling: 1, 2, 4 concurrent lockstep runs of $SCALE_STEPS steps"
SCALE_JSON="[]"
for n in 1 2 4; do
  start=$(date +%s.%N)
  pids=()
  for i in $(seq 1 "$n"); do
    "$COPILOT" run --scheme "$SCHEME" --env "$ENV" --run "$TAG-s$n-$i" --steps "$SCALE_STEPS" \
      --record "$REC_DIR/s$n-$i.run" --json "$OUTDIR/scale_${n}_$i.json" > /dev/null &
    pids+=($!)
  done
  for p in "${pids[@]}"; do wait "$p"; done
  end=$(date +%s.%N)
  SCALE_JSON=$(python3 - "$n" "$start" "$end" "$SCALE_STEPS" "$OUTDIR" "$SCALE_JSON" <<'PY'
import json, sys
n, start, end, steps, outdir, acc = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4]), sys.argv[5], json.loads(sys.argv[6])
runs = [json.load(open(f"{outdir}/scale_{n}_{i}.json")) for i in range(1, n + 1)]
e2e = [r["latency"]["stages"]["end-to-end"] for r in runs]
acc.append({"concurrent_runs": n, "wall_s": end - start,
            "total_steps_per_s": n * steps / (end - start),
            "end_to_end_p50_us": [x["p50_us"] for x in e2e],
            "end_to_end_p99_us": [x["p99_us"] for x in e2e]})
print(json.dumps(acc))
PY
)
done

echo "== long run: $LONG_STEPS lockstep steps, RSS sampled every second"
"$COPILOT" run --scheme "$SCHEME" --env "$ENV" --run "$TAG-long" --steps "$LONG_STEPS" \
  --record "$REC_DIR/long.run" --json "$OUTDIR/long.json" > /dev/null &
LPID=$!
: > "$OUTDIR/long.rss"
t0=$(date +%s.%N)
while kill -0 "$LPID" 2>/dev/null; do
  t=$(python3 -c "import time; print(time.time() - $t0)")
  for p in $LPID $(pgrep -P "$LPID" || true); do
    if [ -r "/proc/$p/status" ]; then
      c=$(tr -d '\0' < "/proc/$p/comm" 2>/dev/null || echo gone)
      if [ "$p" = "$LPID" ]; then c=orchestrator; fi
      awk -v t="$t" -v c="$c" '/^VmRSS/ {print t, c, $2}' "/proc/$p/status" 2>/dev/null >> "$OUTDIR/long.rss" || true
    fi
  done
  sleep 1
done
wait "$LPID"

echo "== paced 100 Hz, $PACED_100_STEPS steps"
run_measured paced_100hz --steps "$PACED_100_STEPS" --rate 100 --record "$REC_DIR/p100.run"

python3 - "$OUT" "$OUTDIR" "$SCALE_JSON" "$PLACEMENT" <<'PY'
import json, sys, platform, os, subprocess
out, outdir, scale, placement = sys.argv[1], sys.argv[2], json.loads(sys.argv[3]), sys.argv[4]
def load(n):
    return json.load(open(f"{outdir}/{n}.json"))
def peaks(n):
    d = {}
    for line in open(f"{outdir}/{n}.rss.peak"):
        c, kb = line.split()
        d[c] = round(int(kb) / 1024, 2)
    return d
def slope(path):
    # Least-squares RSS slope per process (KiB per minute) over the second half of the run.
    series = {}
    for line in open(path):
        t, c, kb = line.split()
        series.setdefault(c, []).append((float(t), int(kb)))
    res = {}
    for c, pts in series.items():
        pts = pts[len(pts) // 2:]
        if len(pts) < 3:
            continue
        n = len(pts); mt = sum(p[0] for p in pts) / n; mk = sum(p[1] for p in pts) / n
        var = sum((p[0] - mt) ** 2 for p in pts)
        b = sum((p[0] - mt) * (p[1] - mk) for p in pts) / var if var else 0.0
        res[c] = {"kib_per_min": round(b * 60, 3), "rss_mib_end": round(pts[-1][1] / 1024, 2), "samples": n}
    return res
cpu = ""
try:
    cpu = [l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")][0]
except Exception:
    pass
doc = {
    "machine": {"cpu": cpu, "cores": os.cpu_count(), "kernel": platform.release()},
    "lockstep": {"latency": load("lockstep")["latency"], "peak_rss_mib": peaks("lockstep")},
    "paced_1khz": {"latency": load("paced_1khz")["latency"], "peak_rss_mib": peaks("paced_1khz")},
    "paced_100hz": {"latency": load("paced_100hz")["latency"], "peak_rss_mib": peaks("paced_100hz")},
    "uds_baseline": {"latency": load("uds")["latency"], "peak_rss_mib": peaks("uds")},
    "scaling": scale,
    "long_run": {"steps": load("long")["steps"], "rss_slope": slope(f"{outdir}/long.rss")},
}
i = doc["lockstep"]["latency"]["stages"]["end-to-end"]; u = doc["uds_baseline"]["latency"]["stages"]["end-to-end"]
doc["summary"] = {"lockstep_e2e_p50_us": i["p50_us"], "lockstep_e2e_p99_us": i["p99_us"],
                  "uds_e2e_p50_us": u["p50_us"], "uds_e2e_p99_us": u["p99_us"],
                  "p99_ratio_uds_over_iceoryx2": u["p99_us"] / i["p99_us"] if i["p99_us"] else None,
                  "paced_1khz_misses": doc["paced_1khz"]["latency"]["deadline_misses"],
                  "paced_100hz_misses": doc["paced_100hz"]["latency"]["deadline_misses"]}
if placement != "default":
    doc["realtime_placement"] = {"prefix": "chrt -f 50 taskset -c 0"}
    for n in ("rt_lockstep", "rt_paced_1khz", "rt_uds"):
        doc["realtime_placement"][n[3:]] = {"latency": load(n)["latency"], "peak_rss_mib": peaks(n)}
    ri = doc["realtime_placement"]["lockstep"]["latency"]["stages"]["end-to-end"]
    ru = doc["realtime_placement"]["uds"]["latency"]["stages"]["end-to-end"]
    doc["summary"].update({"rt_lockstep_e2e_p50_us": ri["p50_us"], "rt_lockstep_e2e_p99_us": ri["p99_us"],
                           "rt_uds_e2e_p50_us": ru["p50_us"], "rt_uds_e2e_p99_us": ru["p99_us"],
                           "rt_p99_ratio_uds_over_iceoryx2": ru["p99_us"] / ri["p99_us"] if ri["p99_us"] else None,
                           "rt_paced_1khz_misses": doc["realtime_placement"]["paced_1khz"]["latency"]["deadline_misses"]})
tmp = out + ".tmp"
json.dump(doc, open(tmp, "w"), indent=2)
os.replace(tmp, out)
print(json.dumps(doc["summary"], indent=2))
PY
echo "written: $OUT"
