"""The online human: EEG blocks in, one decoded answer per window out (docs/PROTOCOL.md,
"EegBlockHeader" and "The online human"; the Rust one is ``agents/human/src/online_process.rs``).

Subclass :class:`OnlineHuman`, set ``channels``, ``fs`` and ``n_samples`` (the montage and
window your decoder was trained on) in ``setup()``, and write ``decode(window, trial)``.
``window`` is a ``float32`` array ``[channels, samples]`` in microvolts. In lockstep each block
is one whole window and ``window`` is a zero-copy view of the shared-memory block (a transposed,
strided view of the sample-major payload: copy it, or let your library do so, if you keep it
after returning); in a paced run blocks carry a few samples each and ``window`` is the SDK's
sliding window (also valid only during the call).
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from typing import Any, List, Optional, Sequence, Tuple, Union

import iceoryx2 as iox2
import numpy as np

from . import checks
from . import frames as f
from .ipc import Input, Output, Qos, Run, f32_view, now_ns
from .roles import Agent, Command, _human_frame

Posterior = Union[Sequence[float], np.ndarray]


@dataclass
class EegBlock:
    """One received block: its checked header and its samples as a zero-copy view."""

    step: int
    first_sample: int
    fs: float
    channel_names: Sequence[str]
    data: np.ndarray
    """``[channels, samples]`` float32, a view of the shared memory (valid during the call)."""
    window_end: bool
    gives_input: bool
    intent: Optional[int]
    """The simulated human's intended move, None when unknown (a live stream)."""
    trial: Optional[int]
    """The calibration trial the block replays (its index in the calibration's trial order),
    None for a live stream."""
    sent_ns: int
    state_sent_ns: int
    received_ns: int


def source_ns(block_sent_ns: int, state_sent_ns: int) -> int:
    """``HumanFrame.source_ns``: the source's time from the state to the block, at least 1,
    saturating at u32::MAX; 0 for a live block (it answers no state)."""
    if state_sent_ns == 0:
        return 0
    return max(1, min(0xFFFFFFFF, max(0, block_sent_ns - state_sent_ns)))


def posteriors(p: Any) -> Tuple[np.ndarray, Optional[np.ndarray]]:
    """``decode``'s result as (p_fc, p_bp): one posterior of 4 values (both slots), or a pair of
    them (a 2 x 4 array, or a tuple/list of two posteriors)."""
    a = np.asarray(p, dtype=np.float32)
    if a.shape == (4,):
        return a, None
    if a.shape == (2, 4):
        return a[0], a[1]
    raise ValueError(f"decode returned shape {a.shape}: return 4 probabilities (one per move) "
                     "or two such posteriors")


class OnlineHuman(Agent):
    """The online human role: write ``decode(window, trial) -> posterior`` (or a pair)."""

    ROLE = "human"
    INPUT = ("eeg/block", None)
    OUTPUT = ("human/command", f.HumanFrame)

    channels: Sequence[str] = ()
    """The channel names, in the order the blocks carry them (the calibration's montage)."""
    fs: float = 0.0
    """The sampling rate blocks must have, Hz."""
    n_samples: int = 0
    """Samples per channel of the window ``decode`` gets."""

    def decode(self, window: np.ndarray, trial: Optional[int]) -> Union[Posterior,
                                                                        Tuple[Posterior, Posterior]]:
        """Posterior over the four moves of one window ``[channels, n_samples]`` (4 values, a
        tuple too); or two of them (a 2 x 4 array or a pair: the FC and BP slots of the
        HumanFrame) from two models. ``trial``: the calibration
        trial the window replays (hold it out of the model you apply to decode out of
        sample), None for a live stream."""
        raise NotImplementedError("subclass OnlineHuman and write decode(window, trial)")

    def on_block(self, block: EegBlock) -> None:
        """Called for every accepted block before it is decoded (default: nothing)."""

    # -- the loop --------------------------------------------------------------------------
    def _open(self, run: Run) -> Tuple[Input, Output]:
        if not self.channels or self.fs <= 0 or self.n_samples <= 0:
            raise ValueError("set channels, fs and n_samples in setup() before serving")
        self._buf = np.zeros((len(self.channels), self.n_samples), dtype=np.float32)
        self._filled = 0
        self._last: Optional[Tuple[int, int]] = None
        self._cached: Optional[Tuple[int, Optional[int], Command]] = None
        self._written = 0
        self._pending_push: Optional[np.ndarray] = None
        inp = run.input("eeg/block", iox2.Slice[ctypes.c_float], f.EegBlockHeader,
                        Qos.EEG_SUBSCRIBER_BUFFER)
        return inp, run.output("human/command", f.HumanFrame)

    def _push(self, data: np.ndarray) -> None:
        """Append ``[channels, k]`` samples to the sliding window."""
        k = data.shape[1]
        n = self.n_samples
        if k >= n:
            self._buf[:, :] = data[:, k - n:]
        elif k > 0:
            self._buf[:, : n - k] = self._buf[:, k:]
            self._buf[:, n - k:] = data
        self._filled = min(n, self._filled + k)
        self._written += k

    def _accept(self, run: Run, sample: Any, t_recv: int) -> Optional[EegBlock]:
        h = f.EegBlockHeader.from_buffer_copy(
            ctypes.string_at(sample.user_header_ptr, ctypes.sizeof(f.EegBlockHeader)))
        # The slice's length from the header's element count: iceoryx2-python 0.10.0's
        # Slice.len() is in bytes, 4x too long for f32.
        n = sample.header.number_of_elements
        why = checks.check_block(h, run.id, n)
        if why is None and (h.channels != len(self.channels) or h.fs != self.fs):
            why = (f"a block of {h.channels} channels at {h.fs} Hz (the decoder needs "
                   f"{len(self.channels)} at {self.fs} Hz)")
        if why:
            self.rejected += 1
            self.log(f"step {h.header.step}: EEG block rejected ({why})")
            return None
        key = (h.header.step, h.header.sent_ns)
        if key == self._last:
            return None  # the history sample already used
        self._last = key
        view = np.ctypeslib.as_array(f32_view(sample.payload_ptr, n)) if n else \
            np.zeros(0, dtype=np.float32)
        if not np.isfinite(view).all():
            self.rejected += 1
            self.log(f"step {h.header.step}: EEG block rejected (non-finite sample)")
            return None
        data = view.reshape(h.samples, h.channels).T
        return EegBlock(h.header.step, h.first_sample, h.fs, self.channels, data,
                        bool(h.flags & f.BlockFlags.WINDOW_END),
                        bool(h.flags & f.BlockFlags.GIVES_INPUT),
                        None if h.intent == f.HOLD else h.intent,
                        None if h.trial == f.NO_TRIAL else h.trial,
                        h.header.sent_ns, h.header.answers_ns, t_recv)

    def _drain(self, run: Run, inp: Input, out: Output) -> None:
        got: List[Tuple[Any, EegBlock]] = []
        while True:
            sample = inp.receive()
            if sample is None:
                break
            b = self._accept(run, sample, now_ns())
            if b is None:
                sample.delete()
            else:
                got.append((sample, b))
        if not got:
            return
        # The newest block that ends a window is answered; the others only feed the window.
        answer_at = max((i for i, (_, b) in enumerate(got) if b.window_end), default=-1)
        try:
            for i, (_, b) in enumerate(got):
                self.on_block(b)
                if i != answer_at:
                    self._push(b.data)
                    continue
                self._answer_block(run, out, b)
                self._catch_up()
        finally:
            self._catch_up()
            for s, _ in got:
                s.delete()

    def _answer_block(self, run: Run, out: Output, b: EegBlock) -> None:
        k, n = b.data.shape[1], self.n_samples
        cached = self._cached
        if k == 0 and cached is not None and cached[0] == self._written and cached[1] == b.trial:
            cmd = cached[2]  # no new sample: the window's previous decode
        else:
            if k >= n:
                window = b.data[:, k - n:]  # zero-copy: the window is in the block
            else:
                self._push(b.data)
                if self._filled < n:
                    return  # less than a window streamed so far
                window = self._buf
            try:
                p_fc, p_bp = posteriors(self.decode(window, b.trial))
                cmd = Command.from_posterior(p_fc, p_bp, gives_input=b.gives_input,
                                             intent=b.intent)
            except Exception as e:
                self.log(f"step {b.step}: decode failed: {type(e).__name__}: {e}")
                if k >= n:
                    self._push(b.data)
                return
            if k >= n:
                # The window came from the block itself: the sliding window catches up after
                # the answer is sent (it is needed only if later blocks are partial).
                self._pending_push = b.data
            # The window's identity once the block is in: written counts it already or will.
            self._cached = (self._written + (k if k >= n else 0), b.trial, cmd)
        cmd = Command(cmd.a_fc, cmd.a_bp, cmd.p_fc, cmd.p_bp, b.gives_input,
                      cmd.intent if b.intent is None else b.intent)
        frame = _human_frame(run.id, b.step, cmd)
        frame.header.answers_ns, frame.header.received_ns = b.sent_ns, b.received_ns
        frame.source_ns = source_ns(b.sent_ns, b.state_sent_ns)
        why = checks.check_human(frame, run.id)
        if why:
            self.log(f"step {b.step}: not sending an answer that fails `{why}`")
            return
        frame.header.sent_ns = now_ns()
        out.send(frame)
        self.answered += 1

    def _catch_up(self) -> None:
        """Copy a decoded whole-window block into the sliding window (after its answer)."""
        if self._pending_push is not None:
            data, self._pending_push = self._pending_push, None
            self._push(data)
