#!/usr/bin/env python3
"""An online human from the SDK: log band power + shrinkage LDA (scikit-learn), trained on
EEGMMIDB S001 read with MNE, decoding each EEG block of the run out of sample.

    python python/examples/lda_online_human.py --run RUN [--data DIR] [--folds K]

Epochs are made as `copilot calibrate --dataset eegmmidb` makes them (docs/PROTOCOL.md,
"Trial order"): runs R04, R06, R08, R10, R12, R14, every T1/T2 cue in time order, 0..4 s from
the onset (640 samples at 160 Hz), all 64 channels, microvolts. So the block's ``trial`` is
this list's index, and a window replaying trial ``i`` is decoded by the model trained without
fold ``i % K``; a live window (no trial) by the model of all trials.
"""

from __future__ import annotations

import argparse
import os
from typing import List, Optional, Tuple

import numpy as np

from copilot_agents import OnlineHuman

RUNS = [(4, False), (6, True), (8, False), (10, True), (12, False), (14, True)]
WINDOW_S = 4.0
BAND_HZ = (8.0, 30.0)
HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_DATA = os.path.join(HERE, "..", "..", "tests", "data", "eegmmidb", "S001")


def class_of(description: str, fists_feet: bool) -> Optional[int]:
    """T1/T2 of a run -> move code (docs/PROTOCOL.md, "Conventions")."""
    d = description.strip()
    if d not in ("T1", "T2"):
        return None
    return (2 if fists_feet else 0) + (d == "T2")


def load_epochs(data_dir: str) -> Tuple[np.ndarray, np.ndarray, List[str], float]:
    """X [trials, channels, samples] (uV, float32), y (move codes), channel names, fs."""
    import mne  # imported here: only the training needs it

    xs, ys, names, fs = [], [], None, None
    for run, ff in RUNS:
        path = os.path.join(data_dir, f"{os.path.basename(os.path.normpath(data_dir))}R{run:02d}.edf")
        raw = mne.io.read_raw_edf(path, preload=True, verbose="error")
        fs = float(raw.info["sfreq"])
        names = [c.replace(".", "") for c in raw.ch_names]
        data = raw.get_data() * 1e6
        n = int(round(WINDOW_S * fs))
        for onset, desc in zip(raw.annotations.onset, raw.annotations.description):
            label = class_of(desc, ff)
            start = int(round(onset * fs))
            if label is None or start + n > data.shape[1]:
                continue
            xs.append(data[:, start:start + n].astype(np.float32))
            ys.append(label)
    if not xs or names is None or fs is None:
        raise SystemExit(f"no T1/T2 trials under {data_dir}")
    return np.stack(xs), np.asarray(ys), names, fs


class LdaOnlineHuman(OnlineHuman):
    """Log band power (8-30 Hz) per channel, shrinkage LDA; one model in both slots."""

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--data", default=DEFAULT_DATA,
                            help="the EEGMMIDB subject folder (default: the tree's S001)")
        parser.add_argument("--folds", type=int, default=5,
                            help="held-out folds: trial i is in fold i %% K")

    def setup(self) -> None:
        from scipy.signal import butter
        from sklearn.discriminant_analysis import LinearDiscriminantAnalysis

        x, y, names, fs = load_epochs(self.args.data)
        self.channels, self.fs, self.n_samples = names, fs, x.shape[2]
        self._sos = butter(4, BAND_HZ, btype="bandpass", fs=fs, output="sos")
        feats = self.features(x)
        k = self.args.folds

        def fit(mask: np.ndarray) -> LinearDiscriminantAnalysis:
            return LinearDiscriminantAnalysis(solver="lsqr", shrinkage="auto").fit(
                feats[mask], y[mask])

        self._n_trials = len(y)
        idx = np.arange(len(y))
        self._folds = [fit(idx % k != j) for j in range(k)]
        self._all = fit(np.ones(len(y), dtype=bool))
        self.log(f"trained on {len(y)} trials, {len(names)} channels at {fs} Hz, {k} folds")

    def features(self, x: np.ndarray) -> np.ndarray:
        """Log variance of each band-passed channel: [trials, channels]."""
        from scipy.signal import sosfiltfilt

        filtered = sosfiltfilt(self._sos, x, axis=-1)
        return np.log(np.var(filtered, axis=-1) + 1e-12)

    def decode(self, window: np.ndarray, trial: Optional[int]) -> np.ndarray:
        model = self._all
        if trial is not None and trial < self._n_trials:
            model = self._folds[trial % len(self._folds)]
        p = model.predict_proba(self.features(window[np.newaxis]))[0]
        # predict_proba's columns are model.classes_: place them at their move codes.
        out = np.zeros(4)
        out[model.classes_] = p
        return out


if __name__ == "__main__":
    LdaOnlineHuman.main()
