#!/usr/bin/env python3
"""A Lab Streaming Layer outlet that replays one EDF run (e.g. tests/data/eegmmidb/S001/S001R04.edf)
as a live float32 EEG stream, for `copilot role eeg --source lsl --stream NAME`.

The values are the project's EDF reader's microvolts bit for bit (agents/human/eeg-files/src/edf.rs and
eegmmidb.rs): each digital int16 value d of a signal becomes, in float64,
    ((d - dig_min) * (phys_max - phys_min) / (dig_max - dig_min) + phys_min) * to_microvolts
(to_microvolts: uV 1, mV 1e3, V 1e6, nV 1e-3, any other unit 1) and is then rounded to float32.
The EDF header is parsed here rather than with MNE because MNE scales to volts with its own
formula: its values, scaled back, would not be the same float32 values. The channels are the
file's signals in file order without the "EDF Annotations" signal (the reader's order); their
labels are cleaned of the dots that pad them ("C3.." -> "C3") and sent in the stream's desc.

Samples are pushed sample-major in chunks of --chunk samples at --speed times the file's rate
(0: as fast as possible). Streaming starts once an inlet is connected (--wait-consumer-s), so the
inlet receives the run from sample 0. Output on stdout, one JSON object per line: `ready` (the
stream is advertised), `streaming` (an inlet connected), `done` (samples pushed).

  lsl_outlet.py --edf FILE --name NAME [--chunk 8] [--speed 1] [--max-samples N]
                [--wait-consumer-s 30] [--linger-s 5] [--loop]

Needs pylsl==1.18.6 and numpy (scripts/requirements.txt).
"""

import argparse
import json
import signal
import sys
import time

import numpy as np
import pylsl

UNITS = {"uV": 1.0, "\u00b5V": 1.0, "\u03bcV": 1.0, "mV": 1e3, "V": 1e6, "nV": 1e-3}


def text(raw: bytes) -> str:
    """As io::text: bytes as Latin-1 characters, NULs and spaces trimmed at the end, leading space."""
    return raw.decode("latin-1").rstrip("\0 ").lstrip()


def read_edf(path: str):
    """(labels, fs, samples x channels float32 microvolts) of the EEG signals of an EDF(+C) file."""
    with open(path, "rb") as f:
        b = f.read()
    if len(b) < 256 or b[:8] != b"0       ":
        raise SystemExit(f"{path}: not an EDF file (it must begin with '0' and 7 spaces)")
    if text(b[192:236]).startswith("EDF+D"):
        raise SystemExit(f"{path}: EDF+D (discontinuous) recordings are not supported")
    header_len = int(text(b[184:192]))
    n_records = int(text(b[236:244]))
    duration = float(text(b[244:252]))
    ns = int(text(b[252:256]))
    if header_len != 256 * (ns + 1) or len(b) < header_len:
        raise SystemExit(f"{path}: header length {header_len} does not fit {ns} signals")

    def field(off: int, length: int, s: int) -> str:
        at = 256 + off * ns + length * s
        return text(b[at:at + length])

    sigs = []
    for s in range(ns):
        sigs.append({
            "label": field(0, 16, s),
            "unit": field(96, 8, s),
            "pmin": float(field(104, 8, s)),
            "pmax": float(field(112, 8, s)),
            "dmin": int(field(120, 8, s)),
            "dmax": int(field(128, 8, s)),
            "spr": int(field(216, 8, s)),
        })
    plus = text(b[192:236]).startswith("EDF+C")
    eeg = [s for s in range(ns) if not (plus and sigs[s]["label"] == "EDF Annotations")]
    if not eeg:
        raise SystemExit(f"{path}: no EEG signal")
    spr = sigs[eeg[0]]["spr"]
    if any(sigs[s]["spr"] != spr for s in eeg):
        raise SystemExit(f"{path}: the EEG signals have different sampling rates")
    record = sum(sig["spr"] for sig in sigs)
    if n_records == -1:
        n_records = (len(b) - header_len) // (2 * record)
    data = np.frombuffer(b, dtype="<i2", count=n_records * record, offset=header_len)
    data = data.reshape(n_records, record)
    offsets = np.cumsum([0] + [sig["spr"] for sig in sigs])
    out = np.empty((n_records * spr, len(eeg)), dtype=np.float32)
    for k, s in enumerate(eeg):
        sig = sigs[s]
        d = data[:, offsets[s]:offsets[s] + spr].reshape(-1).astype(np.float64)
        # The reader's expression, operation by operation, in float64 (IEEE, no fused ops).
        phys = (d - float(sig["dmin"])) * (sig["pmax"] - sig["pmin"]) / float(sig["dmax"] - sig["dmin"]) + sig["pmin"]
        out[:, k] = (phys * UNITS.get(sig["unit"], 1.0)).astype(np.float32)
    labels = [sigs[s]["label"].strip().rstrip(".") for s in eeg]
    return labels, spr / duration, out


def say(**kw) -> None:
    print(json.dumps(kw), flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--edf", required=True, help="the EDF file to replay")
    ap.add_argument("--name", required=True, help="the LSL stream name")
    ap.add_argument("--type", default="EEG", help="the LSL stream type (default EEG)")
    ap.add_argument("--chunk", type=int, default=8, help="samples per push (default 8)")
    ap.add_argument("--speed", type=float, default=1.0,
                    help="multiple of the file's rate to stream at; 0 = as fast as possible")
    ap.add_argument("--max-samples", type=int, default=0, help="stop after this many samples (0: the whole file)")
    ap.add_argument("--loop", action="store_true", help="start over at the end (until --max-samples)")
    ap.add_argument("--wait-consumer-s", type=float, default=30.0,
                    help="wait this long for an inlet before streaming; exit 2 if none came")
    ap.add_argument("--linger-s", type=float, default=5.0,
                    help="keep the outlet open this long after the last push")
    a = ap.parse_args()
    if a.chunk < 1 or a.speed < 0 or a.max_samples < 0:
        ap.error("--chunk must be >= 1, --speed and --max-samples >= 0")

    stop = {"now": False}

    def on_signal(_sig, _frame):
        stop["now"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)

    labels, fs, x = read_edf(a.edf)
    n_total = x.shape[0] if a.max_samples == 0 else a.max_samples
    if not a.loop:
        n_total = min(n_total, x.shape[0])

    info = pylsl.StreamInfo(a.name, a.type, x.shape[1], fs, pylsl.cf_float32, f"copilot-replay-{a.name}")
    chans = info.desc().append_child("channels")
    for lab in labels:
        ch = chans.append_child("channel")
        ch.append_child_value("label", lab)
        ch.append_child_value("unit", "microvolts")
        ch.append_child_value("type", "EEG")
    info.desc().append_child_value("source_file", a.edf)
    outlet = pylsl.StreamOutlet(info, a.chunk, 360)
    say(event="ready", name=a.name, channels=x.shape[1], fs=fs, samples=int(n_total),
        file_samples=int(x.shape[0]), pylsl=pylsl.__version__, liblsl=pylsl.library_version())

    t_wait = time.monotonic() + a.wait_consumer_s
    while not outlet.have_consumers():
        if stop["now"]:
            return 0
        if time.monotonic() > t_wait:
            say(event="no-consumer", waited_s=a.wait_consumer_s)
            return 2
        outlet.wait_for_consumers(0.1)
    say(event="streaming")

    period = 0.0 if a.speed == 0 else a.chunk / (fs * a.speed)
    t0 = time.monotonic()
    sent = 0
    k = 0
    while sent < n_total and not stop["now"]:
        i = sent % x.shape[0]
        m = min(a.chunk, n_total - sent, x.shape[0] - i)
        outlet.push_chunk(x[i:i + m])
        sent += m
        k += 1
        if period > 0:
            delay = t0 + k * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
    say(event="done", samples=sent)
    t_end = time.monotonic() + a.linger_s
    while not stop["now"] and time.monotonic() < t_end:
        time.sleep(0.05)
    del outlet
    return 0


if __name__ == "__main__":
    sys.exit(main())
