"""The checks of docs/PROTOCOL.md ("What the orchestrator rejects"): run ids, frame checks and
the timestamp rule, as the Rust side applies them (``copilot_protocol::validate``).

Every ``check_*`` function returns ``None`` for a valid frame, else the reason as the
orchestrator names it (``bad-magic``, ``wrong-run``, ...). An agent never answers an input
that fails its check, and the SDK never sends an answer that fails one.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

from . import frames as f

POSTERIOR_TOLERANCE = 1e-3
"""How far a posterior's sum may be from 1."""
PROTO_LIMIT = 1e9
"""Largest magnitude of a TD3 proto-action component."""
GRID_MIN, GRID_MAX = 2, 1024
MAX_CHANNELS, MAX_BLOCK_SAMPLES = 256, 8192

Reason = Optional[str]


def run_id(name: str) -> int:
    """FNV-1a 64 of the run name's bytes: the header's ``run_id``."""
    h = 0xCBF29CE484222325
    for b in name.encode():
        h ^= b
        h = (h * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def valid_run_name(name: str) -> bool:
    """1-64 characters of ``A-Z a-z 0-9 - _ .``, the first a letter or a digit."""
    ok = 1 <= len(name) <= 64 and name.isascii() and name[0].isalnum()
    return ok and all(c.isalnum() or c in "-_." for c in name)


def check_header(h: f.FrameHeader, rid: int, role: int, kind: int) -> Reason:
    """Magic, version, run and sender, in the orchestrator's order."""
    if h.magic != f.MAGIC:
        return "bad-magic"
    if h.version != f.PROTOCOL_VERSION:
        return "wrong-version"
    if h.run_id != rid:
        return "wrong-run"
    if h.role != role or h.kind != kind:
        return "wrong-sender"
    return None


def _finite(v: float) -> bool:
    return not (math.isnan(v) or math.isinf(v))


def check_geometry(size: int, cells: Sequence[tuple]) -> Reason:
    """A grid size in 2..=1024 and every cell inside that grid."""
    if not GRID_MIN <= size <= GRID_MAX:
        return "bad-geometry"
    if any(not (0 <= x < size and 0 <= y < size) for x, y in cells):
        return "bad-geometry"
    return None


def check_state(s: f.StateFrame, rid: int) -> Reason:
    """A state from the environment: header, grid, flag, reward, event bits."""
    why = check_header(s.header, rid, f.Role.ENV, f.Kind.STATE)
    if why:
        return why
    cells = [(s.player_x, s.player_y), (s.target_x, s.target_y)]
    if s.has_invisible == 1:
        cells.append((s.invisible_x, s.invisible_y))
    elif s.has_invisible != 0:
        return "bad-code"
    why = check_geometry(s.size, cells)
    if why:
        return why
    if not _finite(s.reward):
        return "not-finite"
    if s.events & ~f.Events.STATE_ALL:
        return "bad-code"
    return None


def check_observation(o: f.ObservationFrame, rid: int) -> Reason:
    """An observation from the environment: header, grid, reward."""
    why = check_header(o.header, rid, f.Role.ENV, f.Kind.OBSERVATION)
    if why:
        return why
    why = check_geometry(o.size, [(o.player_x, o.player_y), (o.target_x, o.target_y)])
    if why:
        return why
    return None if _finite(o.reward) else "not-finite"


def check_posterior(p: Sequence[float]) -> Reason:
    """Four finite probabilities in [0, 1] summing to 1 within 1e-3 (as f32)."""
    if len(p) != 4 or any(not _finite(v) for v in p):
        return "not-finite"
    if any(not 0.0 <= v <= 1.0 for v in p) or abs(sum(p) - 1.0) > POSTERIOR_TOLERANCE:
        return "bad-posterior"
    return None


def check_move(m: int) -> Reason:
    """A move code 0..=3."""
    return None if m in f.MOVES else "out-of-range"


def check_human(h: f.HumanFrame, rid: int) -> Reason:
    """An answer of the human role, as the orchestrator checks it."""
    why = check_header(h.header, rid, f.Role.HUMAN, f.Kind.HUMAN)
    for r in (why, check_posterior(list(h.p_fc)), check_posterior(list(h.p_bp))):
        if r:
            return r
    if h.gives_input not in (0, 1):
        return "bad-code"
    for m in (h.a_fc, h.a_bp, h.intent):
        if check_move(m):
            return "out-of-range"
    return None


def check_td3(t: f.Td3Frame, rid: int) -> Reason:
    """An answer of the TD3 role."""
    why = check_header(t.header, rid, f.Role.TD3, f.Kind.TD3)
    if why:
        return why
    if any(not _finite(v) for v in t.proto):
        return "not-finite"
    if any(abs(v) > PROTO_LIMIT for v in t.proto):
        return "out-of-range"
    return check_move(t.action)


def check_blocker(b: f.BlockerFrame, rid: int) -> Reason:
    """An answer of the blocker role."""
    why = check_header(b.header, rid, f.Role.BLOCKER, f.Kind.BLOCKER)
    if why:
        return why
    if any(not _finite(v) for v in b.risk):
        return "not-finite"
    if any(not 0.0 <= v <= 1.0 for v in b.risk) or any(v > 1 for v in b.risky):
        return "bad-risk"
    return None


def check_block(h: f.EegBlockHeader, rid: int, payload_len: int) -> Reason:
    """An EEG block's user header against the run and its payload's length (f32 values)."""
    why = check_header(h.header, rid, f.Role.EEG, f.Kind.EEG_BLOCK)
    if why:
        return why
    if not 1 <= h.channels <= MAX_CHANNELS or h.samples > MAX_BLOCK_SAMPLES:
        return "bad-block"
    if h.channels * h.samples != payload_len:
        return "bad-block"
    if not (_finite(h.fs) and 0.0 < h.fs <= 1e6) or h.flags & ~f.BlockFlags.ALL:
        return "bad-block"
    if h.intent != f.HOLD and check_move(h.intent):
        return "out-of-range"
    return None


def check_timing(h: f.FrameHeader, step: int, not_before_ns: int, now_ns: int) -> Reason:
    """The timestamp rule: an answer of ``step`` is current when
    ``not_before_ns <= answers_ns <= received_ns <= sent_ns <= now_ns``.

    Returns ``"late"`` for an answer of an earlier step (not malformed, ignored),
    ``"wrong-step"`` for a later one, ``"stale-timestamp"`` when the stamps break the rule.
    """
    if h.magic != f.MAGIC:
        return "bad-magic"
    if h.version != f.PROTOCOL_VERSION:
        return "wrong-version"
    if h.step < step:
        return "late"
    if h.step > step:
        return "wrong-step"
    ok = not_before_ns <= h.answers_ns <= h.received_ns <= h.sent_ns <= now_ns
    return None if ok else "stale-timestamp"
