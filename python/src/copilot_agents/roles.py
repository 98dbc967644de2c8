"""One base class per role. Subclass one, write its one method, call ``main()``:

- :class:`Human` — ``decide(state) -> Command`` (answers every state);
- :class:`OnlineHuman` — ``decode(window, trial) -> posterior(s)`` (answers EEG blocks);
- :class:`Td3` — ``act(observation) -> move`` (or ``(move, proto)``);
- :class:`Blocker` — ``risk(observation, move) -> p``.

The SDK does the rest of docs/PROTOCOL.md: it opens the run's services with the right QoS in the
user's iceoryx2 namespace, sleeps on events (no busy polling), checks every input and drops a
malformed one, answers each new input once with the input's step and timestamps, never sends an
answer that fails the orchestrator's checks, hands a restarted orchestrator its last answer,
exits when the orchestrator that it has seen is gone, and on SIGTERM/SIGINT releases its ports
and leaves with ``os._exit`` (an interpreter with SciPy or PyTorch loaded otherwise takes
0.5-1.2 s to tear down, against the protocol's 50 ms).

An answer must depend on the seed, the step and the input alone (docs/PROTOCOL.md, "Faults"):
draw randomness from ``self.rng_at(step)``, never from a stream shared across steps.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import random
import signal
import struct
import sys
from dataclasses import dataclass
from typing import Any, List, Optional, Sequence, Tuple, Union

import numpy as np

from . import checks
from . import frames as f
from .ipc import REFRESH_S, Input, OrchestratorWatch, Output, Qos, Run, SdkError, f32_view, now_ns

Cell = Tuple[int, int]


@dataclass(frozen=True)
class Observation:
    """What the machine sees at ``step`` (no invisible target)."""

    step: int
    player: Cell
    target: Cell
    size: int
    reward: float
    events: int
    episode: int


@dataclass(frozen=True)
class State(Observation):
    """The full state the human sees: the observation and the invisible target, if any."""

    invisible: Optional[Cell] = None


@dataclass(frozen=True)
class Command:
    """The human role's answer: two decoders' moves and posteriors (docs/PROTOCOL.md,
    HumanFrame). A single-model decoder puts its posterior in both slots
    (:meth:`from_posterior`); the copilot trees then always see agreement."""

    a_fc: int
    a_bp: int
    p_fc: Sequence[float]
    p_bp: Sequence[float]
    gives_input: bool
    intent: int

    @staticmethod
    def from_posterior(p_fc: Sequence[float], p_bp: Optional[Sequence[float]] = None, *,
                       gives_input: bool, intent: Optional[int] = None) -> "Command":
        """Moves as the argmax of each posterior (the first on ties, as Rust's
        ``Move::argmax``); ``intent`` None (unknown) becomes the fused move ``a_pp``, as the
        Rust online human sends it. Values are rounded to f32, as the frame carries them."""
        pf = [_f32(v) for v in p_fc]
        pb = pf if p_bp is None else [_f32(v) for v in p_bp]
        fused = [_f32(0.5 * (a + b)) for a, b in zip(pf, pb)]
        a_pp = _argmax(fused)
        return Command(_argmax(pf), _argmax(pb), pf, pb, gives_input,
                       a_pp if intent is None else intent)


_F32 = struct.Struct("<f")


def _f32(v: float) -> float:
    """``v`` rounded to the nearest f32 (what a HumanFrame carries)."""
    return _F32.unpack(_F32.pack(float(v)))[0]


def _argmax(v: Sequence[float]) -> int:
    """The first index of the largest value (a NaN loses, as in Rust's ``Move::argmax``)."""
    best = 0
    for i in range(1, len(v)):
        if v[i] > v[best] or v[best] != v[best]:
            best = i
    return best


def _log(role: str, msg: str) -> None:
    print(f"copilot_agents[{role}]: {msg}", file=sys.stderr, flush=True)


class Agent:
    """What every role shares: the command line, the serve loop, the exit."""

    ROLE = ""
    INPUT: Tuple[str, Any] = ("", None)
    OUTPUT: Tuple[str, Any] = ("", None)

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.seed: int = args.seed
        self.answered = 0
        self.rejected = 0

    # -- for subclasses ------------------------------------------------------------------
    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        """Add your own options (``--run`` and ``--seed`` are there already)."""

    def setup(self) -> None:
        """Load models here: called once before the services are opened."""

    def rng_at(self, step: int) -> random.Random:
        """A random stream of this seed and step alone (a restarted agent draws the same)."""
        return random.Random((self.seed * 1_000_003 + step) & 0xFFFFFFFFFFFFFFFF)

    # -- the loop ------------------------------------------------------------------------
    def log(self, msg: str) -> None:
        """One line on stderr (the orchestrator keeps each role's stderr in its log)."""
        _log(self.ROLE, msg)

    def _open(self, run: Run) -> Tuple[Input, Output]:
        path, t = self.INPUT
        inp = run.input(path, t)
        out = run.output(*self.OUTPUT)
        return inp, out

    def _drain(self, run: Run, inp: Input, out: Output) -> None:
        raise NotImplementedError

    def serve(self) -> int:
        """Serve the run until SIGTERM/SIGINT or the orchestrator's exit; returns the exit code."""
        stop = {"flag": False}

        def on_signal(_sig: int, _frame: Any) -> None:
            stop["flag"] = True

        signal.signal(signal.SIGTERM, on_signal)
        signal.signal(signal.SIGINT, on_signal)
        run = Run(self.args.run, self.ROLE)
        try:
            inp, out = self._open(run)
            watch = OrchestratorWatch(run)
            while not stop["flag"]:
                self._drain(run, inp, out)
                if stop["flag"]:
                    break
                if not inp.wait(REFRESH_S) and not stop["flag"]:
                    out.refresh()
                    if watch.orphaned():
                        self.log("the orchestrator is gone: shutting down")
                        break
        finally:
            run.close()
        self.log(f"shutting down after {self.answered} answers, {self.rejected} rejected inputs")
        return 0

    @classmethod
    def main(cls, argv: Optional[List[str]] = None) -> None:
        """Parse ``--run RUN --seed S`` (and :meth:`add_arguments`), set up, serve, and leave
        at once with ``os._exit`` (no interpreter teardown)."""
        ap = argparse.ArgumentParser(description=(cls.__doc__ or cls.__name__).splitlines()[0])
        ap.add_argument("--run", required=True, help="run name: services live under copilot/<run>/")
        ap.add_argument("--seed", type=int, default=1, help="the role's seed")
        cls.add_arguments(ap)
        args = ap.parse_args(argv)
        code = 1
        try:
            agent = cls(args)
            agent.setup()
            code = agent.serve()
        except SdkError as e:
            _log(cls.ROLE, f"error: {e}")
            code = 2
        except BaseException as e:  # report and still leave fast
            _log(cls.ROLE, f"error: {type(e).__name__}: {e}")
            code = 1
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


class _FrameAgent(Agent):
    """A role that answers fixed-size frames: the newest new input, once."""

    _last: Optional[Tuple[int, int]] = None

    def _check(self, frame: Any, rid: int) -> Optional[str]:
        raise NotImplementedError

    def _answer(self, frame: Any, rid: int) -> ctypes.Structure:
        raise NotImplementedError

    def _check_out(self, frame: Any, rid: int) -> Optional[str]:
        raise NotImplementedError

    def _drain(self, run: Run, inp: Input, out: Output) -> None:
        t = self.INPUT[1]
        newest = None
        while True:
            sample = inp.receive()
            if sample is None:
                break
            frame = t.from_buffer_copy(ctypes.string_at(sample.payload_ptr, ctypes.sizeof(t)))
            sample.delete()
            key = (frame.header.step, frame.header.sent_ns)
            if key != self._last:
                newest = (frame, now_ns())
        if newest is None:
            return
        frame, t_recv = newest
        self._last = (frame.header.step, frame.header.sent_ns)
        why = self._check(frame, run.id)
        if why:
            self.rejected += 1
            self.log(f"step {frame.header.step}: input rejected ({why})")
            return
        reply = self._answer(frame, run.id)
        h = reply.header
        h.step, h.answers_ns, h.received_ns = frame.header.step, frame.header.sent_ns, t_recv
        why = self._check_out(reply, run.id)
        if why:
            self.log(f"step {frame.header.step}: not sending an answer that fails `{why}`")
            return
        h.sent_ns = now_ns()
        out.send(reply)
        self.answered += 1


def _observation(o: Any) -> Observation:
    return Observation(o.header.step, (o.player_x, o.player_y), (o.target_x, o.target_y), o.size,
                       o.reward, o.events, o.episode)


def _human_frame(rid: int, step: int, c: Command) -> f.HumanFrame:
    out = f.HumanFrame()
    out.header = f.header(f.Role.HUMAN, f.Kind.HUMAN, rid, step)
    out.a_fc, out.a_bp = c.a_fc, c.a_bp
    out.gives_input, out.intent = int(bool(c.gives_input)), c.intent
    for i in range(4):
        out.p_fc[i], out.p_bp[i] = float(c.p_fc[i]), float(c.p_bp[i])
    return out


class Human(_FrameAgent):
    """The human role on states: write ``decide(state) -> Command``."""

    ROLE = "human"
    INPUT = ("env/state", f.StateFrame)
    OUTPUT = ("human/command", f.HumanFrame)

    def decide(self, state: State) -> Command:
        """The human's answer to one state."""
        raise NotImplementedError("subclass Human and write decide(state)")

    def _check(self, frame: Any, rid: int) -> Optional[str]:
        return checks.check_state(frame, rid)

    def _check_out(self, frame: Any, rid: int) -> Optional[str]:
        return checks.check_human(frame, rid)

    def _answer(self, s: Any, rid: int) -> ctypes.Structure:
        o = _observation(s)
        inv = (s.invisible_x, s.invisible_y) if s.has_invisible else None
        state = State(o.step, o.player, o.target, o.size, o.reward, o.events, o.episode, inv)
        return _human_frame(rid, s.header.step, self.decide(state))


class Td3(_FrameAgent):
    """The TD3 role: write ``act(observation) -> move`` (or ``(move, proto)``)."""

    ROLE = "td3"
    INPUT = ("env/observation", f.ObservationFrame)
    OUTPUT = ("td3/action", f.Td3Frame)

    def act(self, observation: Observation) -> Union[int, Tuple[int, Sequence[float]]]:
        """The move (0 left, 1 right, 2 up, 3 down), optionally with the 4 proto-action values
        it came from (default: one-hot of the move)."""
        raise NotImplementedError("subclass Td3 and write act(observation)")

    def _check(self, frame: Any, rid: int) -> Optional[str]:
        return checks.check_observation(frame, rid)

    def _check_out(self, frame: Any, rid: int) -> Optional[str]:
        return checks.check_td3(frame, rid)

    def _answer(self, o: Any, rid: int) -> ctypes.Structure:
        a = self.act(_observation(o))
        move, proto = (a if isinstance(a, tuple) else (a, None))
        out = f.Td3Frame()
        out.header = f.header(f.Role.TD3, f.Kind.TD3, rid, o.header.step)
        out.action = int(move) if 0 <= int(move) <= 255 else 255
        for i in range(4):
            out.proto[i] = float(proto[i]) if proto is not None else float(i == int(move))
        return out


class Blocker(_FrameAgent):
    """The blocker role: write ``risk(observation, move) -> p`` (a failure probability)."""

    ROLE = "blocker"
    INPUT = ("env/observation", f.ObservationFrame)
    OUTPUT = ("blocker/risk", f.BlockerFrame)
    THRESHOLD = 0.5
    """A move whose risk is at or above this is vetoed."""

    def risk(self, observation: Observation, move: int) -> float:
        """The probability that ``move`` fails (hits a wall) in ``observation``."""
        raise NotImplementedError("subclass Blocker and write risk(observation, move)")

    def _check(self, frame: Any, rid: int) -> Optional[str]:
        return checks.check_observation(frame, rid)

    def _check_out(self, frame: Any, rid: int) -> Optional[str]:
        return checks.check_blocker(frame, rid)

    def _answer(self, o: Any, rid: int) -> ctypes.Structure:
        obs = _observation(o)
        out = f.BlockerFrame()
        out.header = f.header(f.Role.BLOCKER, f.Kind.BLOCKER, rid, o.header.step)
        for m in f.MOVES:
            p = float(self.risk(obs, m))
            out.risk[m] = p
            out.risky[m] = int(p >= self.THRESHOLD)
        return out



