#!/usr/bin/env python3
"""Read a GDF file with MNE-Python (the independent reference) and dump what it sees, so the
Rust GDF reader's tests can compare samples, events and channel names.

Outputs in --out: meta.json (ch_names, sfreq, n_times, annotations [{onset, duration,
description}]) and data.f64 (channels x samples, little-endian float64, in microvolts).

Usage: gdf_mne_check.py --gdf FILE --out DIR
"""
import argparse
import json
import os

import mne
import numpy as np


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--gdf", required=True)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    raw = mne.io.read_raw_gdf(a.gdf, preload=True, verbose="error")
    data = raw.get_data() * 1e6  # MNE returns volts for uV channels
    os.makedirs(a.out, exist_ok=True)
    data.astype("<f8").tofile(os.path.join(a.out, "data.f64"))
    ann = [
        {"onset": float(x["onset"]), "duration": float(x["duration"]), "description": str(x["description"])}
        for x in raw.annotations
    ]
    meta = {
        "mne_version": mne.__version__,
        "ch_names": list(raw.ch_names),
        "sfreq": float(raw.info["sfreq"]),
        "n_times": int(raw.n_times),
        "annotations": ann,
    }
    with open(os.path.join(a.out, "meta.json"), "w") as f:
        json.dump(meta, f)


if __name__ == "__main__":
    main()
