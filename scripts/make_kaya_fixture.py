#!/usr/bin/env python3
"""Write a MAT file in the exact layout of Kaya et al. 2018 (HaLT) recordings, plus the trials
an independent (numpy) epoching of it yields, for the Rust reader's tests.

Layout (as in the published files): a 1x1 struct `o` with fields id, tag, nS, sampFreq,
marker (nS x 1 uint8), data (nS x 22 double, microvolts), chnames (22 x 1 cell of strings),
binsuV (an extra field readers must ignore). Written by scipy.io.savemat (MAT level 5).

Outputs in --out: kaya.mat, expected_X.f32 (trials x 19 x samples, little-endian float32,
trial-major then channel then sample), expected.json (labels, fs, channels, n_samples).

Usage: make_kaya_fixture.py --out DIR [--seed N] [--compress] [--seconds S]
"""
import argparse
import json
import os

import numpy as np
import scipy.io

CHNAMES = ["Fp1", "Fp2", "F3", "F4", "C3", "C4", "P3", "P4", "O1", "O2", "A1", "A2",
           "F7", "F8", "T3", "T4", "T5", "T6", "Fz", "Cz", "Pz", "X5"]
PAPER = ["Fp1", "Fp2", "F3", "F4", "C3", "C4", "P3", "P4", "O1", "O2", "F7", "F8",
         "T3", "T4", "T5", "T6", "Fz", "Cz", "Pz"]
CLASS = {1: 0, 2: 1, 4: 2, 6: 3}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--compress", action="store_true")
    ap.add_argument("--seconds", type=int, default=120)
    a = ap.parse_args()
    rng = np.random.default_rng(a.seed)
    fs = 200
    ns = fs * a.seconds
    marker = np.zeros(ns, dtype=np.uint8)
    t = int(fs * 1.5)
    codes = [1, 2, 3, 4, 5, 6, 91, 92, 99]
    while t < ns:
        code = int(rng.choice(codes))
        marker[t:t + fs] = code
        t += fs
        # Sometimes the next stimulus follows at once (a change between two codes starts a
        # trial too), usually after a blank pause.
        if rng.random() < 0.8:
            t += int(rng.integers(fs // 2, 2 * fs))
    # A class code in the last half second: its 1-s trial does not fit and must be dropped.
    marker[ns - fs // 2:] = 2
    data = rng.normal(0.0, 20.0, size=(ns, len(CHNAMES)))
    data += np.arange(len(CHNAMES))[None, :] * 100.0  # make every column distinguishable
    chn = np.empty((len(CHNAMES), 1), dtype=object)
    for i, c in enumerate(CHNAMES):
        chn[i, 0] = c
    o = {
        "id": "fixture",
        "tag": "HaLT synthetic fixture",
        "nS": float(ns),
        "sampFreq": float(fs),
        "marker": marker.reshape(ns, 1),
        "data": data,
        "chnames": chn,
        "binsuV": 1.0,
    }
    os.makedirs(a.out, exist_ok=True)
    scipy.io.savemat(os.path.join(a.out, "kaya.mat"), {"o": o}, do_compression=a.compress)

    # Independent epoching: onsets where the marker changes to a class code.
    prev = np.concatenate([[255], marker[:-1]])
    onsets = [i for i in range(ns) if marker[i] in CLASS and marker[i] != prev[i] and i + fs <= ns]
    cols = [CHNAMES.index(c) for c in PAPER]
    X = np.stack([data[i:i + fs, cols].T for i in onsets]).astype("<f4")
    X.tofile(os.path.join(a.out, "expected_X.f32"))
    meta = {
        "labels": [CLASS[int(marker[i])] for i in onsets],
        "onsets": onsets,
        "fs": fs,
        "channels": PAPER,
        "n_samples": fs,
    }
    with open(os.path.join(a.out, "expected.json"), "w") as f:
        json.dump(meta, f)


if __name__ == "__main__":
    main()
