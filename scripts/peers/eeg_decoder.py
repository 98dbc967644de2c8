#!/usr/bin/env python3
"""Reference EEG decoder of the project, in NumPy/SciPy/scikit-learn (what a Python user would write).

The Rust decoder (agents/human) is compared against this script for numbers (cross-check tests)
and for speed (scripts/bench_eeg.sh), on the same trials and the same folds.

What it computes (Phang & Hirata, Section 2.2), per trial x of shape (channels, samples), in float64:
  FC  Pearson correlation of every channel pair i < j, row-major upper triangle, no diagonal:
      C(C-1)/2 features (the same definition as agents/human/decoder/src/features.rs).
  BP  scipy.signal.periodogram(window='boxcar', detrend='constant', scaling='density', one-sided),
      band power = sum of the PSD bins with lo <= f <= hi (both edges inclusive) times the bin
      width, bands delta 1-4, theta 4-7, alpha 8-13, beta 14-30, gamma 30-100 Hz (hi capped at
      Nyquist): 5C features, band-major [delta ch0..chC-1, theta ch0.., ...].
  LDA sklearn.discriminant_analysis.LinearDiscriminantAnalysis: default (solver='svd'), or with
      --lda lsqr-auto solver='lsqr', shrinkage='auto' (Ledoit-Wolf).
  CV  out-of-fold predict_proba, for FC and for BP separately, over the folds of fold.i32 when the
      input has one, otherwise StratifiedKFold(n_splits=10, shuffle=True, random_state=0);
      fused posterior = (P_fc + P_bp) / 2.

Exchange folder (--input DIR), raw little-endian arrays in C order:
  meta.json  {"fs": 200.0, "n_trials": T, "n_channels": C, "n_times": S}
  X.f32      float32 (T, C, S)
  y.i32      int32 labels 0..K-1 (T,)
  fold.i32   optional int32 fold index per trial (T,)
or --random T C S: standard-normal trials (numpy default_rng(--seed)) with labels 0,1,2,3,0,...
(for timing; the accuracies are at chance).

--out DIR writes Pfc.f64, Pbp.f64, Pfused.f64 (T x K float64), fold.i32 and result.json.
The last line printed is always one JSON object: shape, fs, lda, accuracy {fc, bp, fused} and
seconds {fc_features, bp_features, cv_fc, cv_bp, total}.

Run single-threaded for a fair timing: OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1.
Pinned versions: scripts/requirements.txt (scikit-learn 1.9.1; its svd solver's within-class
scaling differs between releases, so compare posteriors against 1.9.1 only).
"""
import argparse
import json
import os
import time

import numpy as np
from scipy.signal import periodogram
from sklearn.discriminant_analysis import LinearDiscriminantAnalysis
from sklearn.model_selection import StratifiedKFold

# (name, low edge, high edge) in Hz; both edges inclusive, the high one capped at Nyquist.
BANDS = (
    ("delta", 1.0, 4.0),
    ("theta", 4.0, 7.0),
    ("alpha", 8.0, 13.0),
    ("beta", 14.0, 30.0),
    ("gamma", 30.0, 100.0),
)
N_FOLDS = 10
FOLD_SEED = 0


# --------------------------------------------------------------------------- features
def fc_features(X):
    """Functional connectivity: (T, C, S) -> (T, C(C-1)/2) Pearson r for the pairs i < j."""
    X = np.asarray(X, dtype=np.float64)
    n_ch = X.shape[1]
    centred = X - X.mean(axis=2, keepdims=True)
    # Cross products of the centred channels, one C x C matrix per trial.
    gram = np.matmul(centred, centred.transpose(0, 2, 1))
    norm = np.sqrt(np.square(centred).sum(axis=2))  # (T, C): sqrt of each channel's sum of squares
    rows, cols = np.triu_indices(n_ch, k=1)
    return gram[:, rows, cols] / (norm[:, rows] * norm[:, cols])


def band_bins(freqs, fs):
    """Per band, the boolean mask of the periodogram bins it sums."""
    nyquist = fs / 2.0
    return [(freqs >= lo) & (freqs <= min(hi, nyquist)) for _, lo, hi in BANDS]


def bp_features(X, fs):
    """Band power: (T, C, S) -> (T, 5C), band-major."""
    X = np.asarray(X, dtype=np.float64)
    freqs, psd = periodogram(X, fs=fs, window="boxcar", detrend="constant",
                             return_onesided=True, scaling="density", axis=-1)
    width = freqs[1] - freqs[0]
    per_band = [psd[:, :, mask].sum(axis=-1) * width for mask in band_bins(freqs, fs)]
    return np.concatenate(per_band, axis=1)


# --------------------------------------------------------------------------- classifier
def new_lda(kind):
    """The LDA of the paper; `kind` is 'svd' (scikit-learn's default) or 'lsqr-auto'."""
    if kind == "lsqr-auto":
        return LinearDiscriminantAnalysis(solver="lsqr", shrinkage="auto")
    if kind == "svd":
        return LinearDiscriminantAnalysis(solver="svd")
    raise ValueError(f"unknown LDA kind {kind!r}")


def default_folds(y):
    """Fold index per trial from a shuffled stratified 10-fold split (seed 0)."""
    fold = np.full(len(y), -1, dtype=np.int32)
    splitter = StratifiedKFold(n_splits=N_FOLDS, shuffle=True, random_state=FOLD_SEED)
    # Only the labels and the number of rows steer the split; the feature values do not.
    for k, (_, test) in enumerate(splitter.split(np.zeros((len(y), 1)), y)):
        fold[test] = k
    return fold


def out_of_fold(F, y, fold, kind):
    """(T, K) posteriors, each trial's row from the LDA fitted on the other folds."""
    n_classes = int(y.max()) + 1
    post = np.zeros((len(y), n_classes), dtype=np.float64)
    for k in np.unique(fold):
        test = fold == k
        lda = new_lda(kind).fit(F[~test], y[~test])
        # Columns by the classes this fit saw (all of them unless a class is absent in training).
        post[np.ix_(test, lda.classes_)] = lda.predict_proba(F[test])
    return post


# --------------------------------------------------------------------------- input / output
def read_exchange(folder):
    """(X float32 (T, C, S), y int32, fold int32 or None, fs) from an exchange folder."""
    with open(os.path.join(folder, "meta.json")) as fh:
        meta = json.load(fh)
    shape = (int(meta["n_trials"]), int(meta["n_channels"]), int(meta["n_times"]))
    X = np.fromfile(os.path.join(folder, "X.f32"), dtype="<f4")
    if X.size != shape[0] * shape[1] * shape[2]:
        raise SystemExit(f"{folder}/X.f32: {X.size} values, meta.json says {shape}")
    y = np.fromfile(os.path.join(folder, "y.i32"), dtype="<i4")
    if y.size != shape[0]:
        raise SystemExit(f"{folder}/y.i32: {y.size} labels for {shape[0]} trials")
    fold = None
    fold_file = os.path.join(folder, "fold.i32")
    if os.path.exists(fold_file):
        fold = np.fromfile(fold_file, dtype="<i4")
        if fold.size != shape[0]:
            raise SystemExit(f"{fold_file}: {fold.size} folds for {shape[0]} trials")
    return X.reshape(shape), y, fold, float(meta["fs"])


def synthetic(n_trials, n_channels, n_samples, seed):
    """Standard-normal float32 trials and cycling labels 0..3 (timing input)."""
    gen = np.random.default_rng(seed)
    X = gen.standard_normal((n_trials, n_channels, n_samples)).astype(np.float32)
    y = (np.arange(n_trials) % 4).astype(np.int32)
    return X, y


def write_outputs(folder, posts, fold, result):
    os.makedirs(folder, exist_ok=True)
    for name, P in posts.items():
        np.ascontiguousarray(P, dtype="<f8").tofile(os.path.join(folder, name + ".f64"))
    np.ascontiguousarray(fold, dtype="<i4").tofile(os.path.join(folder, "fold.i32"))
    with open(os.path.join(folder, "result.json"), "w") as fh:
        json.dump(result, fh, indent=1)


# --------------------------------------------------------------------------- main
def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--input", metavar="DIR", help="exchange folder: meta.json, X.f32, y.i32 [, fold.i32]")
    src.add_argument("--random", nargs=3, type=int, metavar=("TRIALS", "CHANNELS", "SAMPLES"),
                     help="time the pipeline on standard-normal trials")
    ap.add_argument("--fs", type=float, default=200.0, help="sampling rate (Hz) for --random")
    ap.add_argument("--seed", type=int, default=0, help="generator seed for --random")
    ap.add_argument("--lda", choices=("svd", "lsqr-auto"), default="svd")
    ap.add_argument("--out", metavar="DIR", help="write posteriors, folds and result.json here")
    args = ap.parse_args()

    if args.random:
        X, y = synthetic(*args.random, args.seed)
        fold, fs = None, args.fs
    else:
        X, y, fold, fs = read_exchange(args.input)
    X = X.astype(np.float64)

    clock = [time.perf_counter()]
    F_fc = fc_features(X)
    clock.append(time.perf_counter())
    F_bp = bp_features(X, fs)
    clock.append(time.perf_counter())
    if fold is None:
        fold = default_folds(y)
    P_fc = out_of_fold(F_fc, y, fold, args.lda)
    clock.append(time.perf_counter())
    P_bp = out_of_fold(F_bp, y, fold, args.lda)
    clock.append(time.perf_counter())
    P_fused = (P_fc + P_bp) * 0.5

    posts = {"Pfc": P_fc, "Pbp": P_bp, "Pfused": P_fused}
    accuracy = {key: float(np.mean(np.argmax(posts[name], axis=1) == y))
                for key, name in (("fc", "Pfc"), ("bp", "Pbp"), ("fused", "Pfused"))}
    stages = ("fc_features", "bp_features", "cv_fc", "cv_bp")
    seconds = {s: clock[i + 1] - clock[i] for i, s in enumerate(stages)}
    seconds["total"] = clock[-1] - clock[0]
    result = {"shape": list(X.shape), "fs": fs, "lda": args.lda, "accuracy": accuracy,
              "seconds": seconds}
    if args.out:
        write_outputs(args.out, posts, fold, result)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
