#!/usr/bin/env python3
"""Feature-level cross-check helper: computes the reference FC and BP features of an exchange
folder with the reference decoder's own functions (`fc_features(X)`, `bp_features(X, fs)`,
imported from scripts/peers/eeg_decoder.py by default) and writes them as float64
little-endian matrices Ffc.f64 (T x C(C-1)/2) and Fbp.f64 (T x 5C).

usage: eeg_crosscheck.py [--peer PATH/eeg_decoder.py] --input DIR --out DIR
"""
import argparse
import importlib.util
import json
import os

import numpy as np

DEFAULT_PEER = os.path.join(os.path.dirname(os.path.abspath(__file__)), "peers", "eeg_decoder.py")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--peer", default=DEFAULT_PEER,
                    help="reference decoder module (default: scripts/peers/eeg_decoder.py)")
    ap.add_argument("--input", required=True)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    spec = importlib.util.spec_from_file_location("eeg_reference", a.peer)
    peer = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(peer)
    with open(os.path.join(a.input, "meta.json")) as fh:
        meta = json.load(fh)
    T, C, S = meta["n_trials"], meta["n_channels"], meta["n_times"]
    X = np.fromfile(os.path.join(a.input, "X.f32"), dtype="<f4").reshape(T, C, S)
    X = X.astype(np.float64)
    os.makedirs(a.out, exist_ok=True)
    np.ascontiguousarray(peer.fc_features(X), dtype="<f8").tofile(os.path.join(a.out, "Ffc.f64"))
    np.ascontiguousarray(peer.bp_features(X, float(meta["fs"])), dtype="<f8").tofile(
        os.path.join(a.out, "Fbp.f64"))


if __name__ == "__main__":
    main()
