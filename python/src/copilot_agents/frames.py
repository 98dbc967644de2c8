"""The wire frames of docs/PROTOCOL.md as ctypes structures.

Every structure mirrors a Rust ``#[repr(C)]`` frame of ``shared/protocol/src/frames.rs`` field
by field, padding included, and names the iceoryx2 type name the Rust side registers
(``type_name()``). iceoryx2 checks the type name and size when a service is opened but not the
field offsets: :func:`layout` reports every field's offset and size, and the test
``python_sdk::sdk_frame_layout_is_the_rust_layout`` compares it with Rust's ``offset_of!``.
"""

from __future__ import annotations

import ctypes
from typing import Dict, List, Tuple

MAGIC = int.from_bytes(b"CPLT", "little")
"""``0x544C5043``: the first four bytes of every frame."""
PROTOCOL_VERSION = 1

LEFT, RIGHT, UP, DOWN = 0, 1, 2, 3
"""Move codes; a decoder's class index is the move code (docs/PROTOCOL.md, "Conventions")."""
MOVES = (LEFT, RIGHT, UP, DOWN)
HOLD = 255
"""An action frame's "hold still", and an EEG block's unknown intent."""
NO_TRIAL = 0xFFFFFFFF
"""An EEG block's ``trial`` when it replays no calibration trial (a live stream)."""


class Role:
    """Sender codes of the header's ``role`` byte."""

    ENV, HUMAN, TD3, BLOCKER, ORCHESTRATOR, EEG = 1, 2, 3, 4, 5, 6
    NAMES = {1: "env", 2: "human", 3: "td3", 4: "blocker", 5: "orchestrator", 6: "eeg"}


class Kind:
    """Frame kinds of the header's ``kind`` byte."""

    STATE, OBSERVATION, HUMAN, TD3, BLOCKER, ACTION, TELEMETRY, SNAPSHOT, EEG_BLOCK = range(1, 10)


class BlockFlags:
    """Bits of ``EegBlockHeader.flags``."""

    WINDOW_END = 1 << 0
    GIVES_INPUT = 1 << 1
    ALL = WINDOW_END | GIVES_INPUT


class Events:
    """Bits of a state's ``events``."""

    CLOSER, AWAY, VISIBLE_HIT, INVISIBLE_HIT, FAIL, INVISIBLE_APPEARED = (1 << i for i in range(6))
    STATE_ALL = 0b111111
    OBSERVATION_ALL = 0b10111


u8, u16, u32, u64 = ctypes.c_uint8, ctypes.c_uint16, ctypes.c_uint32, ctypes.c_uint64
i32, f32, f64 = ctypes.c_int32, ctypes.c_float, ctypes.c_double


class _Frame(ctypes.Structure):
    """A frame: a ctypes structure with an iceoryx2 type name."""

    TYPE_NAME = ""

    @classmethod
    def type_name(cls) -> str:
        """The iceoryx2 payload type name (must equal the Rust ``#[type_name]``)."""
        return cls.TYPE_NAME


class FrameHeader(_Frame):
    """The 48-byte header every frame starts with."""

    TYPE_NAME = "CopilotFrameHeaderV1"
    _fields_ = [
        ("magic", u32), ("version", u16), ("role", u8), ("kind", u8), ("run_id", u64),
        ("step", u64), ("sent_ns", u64), ("answers_ns", u64), ("received_ns", u64),
    ]


class StateFrame(_Frame):
    """env -> human, orchestrator, EEG source: the full state of ``header.step``."""

    TYPE_NAME = "CopilotStateFrameV1"
    _fields_ = [
        ("header", FrameHeader), ("player_x", i32), ("player_y", i32), ("target_x", i32),
        ("target_y", i32), ("size", i32), ("has_invisible", u8), ("pad0", u8 * 3),
        ("invisible_x", i32), ("invisible_y", i32), ("reward", f32), ("events", u32),
        ("episode", u64),
    ]


class ObservationFrame(_Frame):
    """env -> TD3, blocker: what the machine may see (no invisible target)."""

    TYPE_NAME = "CopilotObservationFrameV1"
    _fields_ = [
        ("header", FrameHeader), ("player_x", i32), ("player_y", i32), ("target_x", i32),
        ("target_y", i32), ("size", i32), ("pad0", u32), ("reward", f32), ("events", u32),
        ("episode", u64),
    ]


class HumanFrame(_Frame):
    """human -> orchestrator: the two decoders' moves and posteriors."""

    TYPE_NAME = "CopilotHumanFrameV1"
    _fields_ = [
        ("header", FrameHeader), ("a_fc", u8), ("a_bp", u8), ("gives_input", u8),
        ("intent", u8), ("p_fc", f32 * 4), ("p_bp", f32 * 4), ("source_ns", u32),
    ]


class Td3Frame(_Frame):
    """td3 -> orchestrator: the executed move and its proto-action."""

    TYPE_NAME = "CopilotTd3FrameV1"
    _fields_ = [
        ("header", FrameHeader), ("action", u8), ("pad0", u8 * 3), ("proto", f32 * 4),
        ("pad1", u32),
    ]


class BlockerFrame(_Frame):
    """blocker -> orchestrator: failure risk per move and the vetoes."""

    TYPE_NAME = "CopilotBlockerFrameV1"
    _fields_ = [("header", FrameHeader), ("risk", f32 * 4), ("risky", u8 * 4), ("pad0", u32)]


class ActionFrame(_Frame):
    """orchestrator -> env: the decided move."""

    TYPE_NAME = "CopilotActionFrameV1"
    _fields_ = [
        ("header", FrameHeader), ("executed", u8), ("layer", u8), ("authority", u8),
        ("vetoed", u8), ("unguarded", u8), ("scheme", u8), ("missing", u8), ("pad0", u8),
        ("release_at_ns", u64),
    ]


class SnapshotFrame(_Frame):
    """env -> orchestrator: the environment's whole state (for a restart)."""

    TYPE_NAME = "CopilotEnvSnapshotFrameV1"
    _fields_ = [
        ("header", FrameHeader), ("rng_word_pos_lo", u64), ("rng_word_pos_hi", u64),
        ("episode", u64), ("player_x", i32), ("player_y", i32), ("target_x", i32),
        ("target_y", i32), ("size", i32), ("has_invisible", u8), ("pad0", u8 * 3),
        ("invisible_x", i32), ("invisible_y", i32), ("reward", f32), ("events", u32),
    ]


class TelemetryFrame(_Frame):
    """orchestrator -> monitors: running totals and this step's latency per stage."""

    TYPE_NAME = "CopilotTelemetryFrameV2"
    _fields_ = [
        ("header", FrameHeader), ("visible", u64), ("invisible", u64), ("fails", u64),
        ("blocks", u64), ("closer", u64), ("halts", u64), ("reward", f64), ("e2e_ns", u64),
        ("misses", u32 * 3), ("pad0", u32), ("steps_requested", u64), ("degraded", u64),
        ("scheme", u8), ("role_state", u8 * 5), ("pad1", u8 * 2), ("restarts", u32 * 5),
        ("malformed", u32 * 5), ("stage_ns", u32 * 15), ("pad2", u32),
    ]


class EegBlockHeader(_Frame):
    """The user header of an ``eeg/block`` slice sample (its payload: sample-major f32)."""

    TYPE_NAME = "CopilotEegBlockHeaderV1"
    _fields_ = [
        ("header", FrameHeader), ("first_sample", u64), ("fs", f64), ("channels", u16),
        ("flags", u8), ("intent", u8), ("trial", u32), ("samples", u32), ("pad0", u32),
    ]


ALL_FRAMES = (
    FrameHeader, StateFrame, ObservationFrame, HumanFrame, Td3Frame, BlockerFrame, ActionFrame,
    SnapshotFrame, TelemetryFrame, EegBlockHeader,
)

Layout = Dict[str, Tuple[List[Tuple[str, int, int]], int, str]]


def layout() -> Layout:
    """Every frame's ``(fields as (name, offset, size), total size, type name)``, by class name."""
    out: Layout = {}
    for cls in ALL_FRAMES:
        fields = [(name, getattr(cls, name).offset, getattr(cls, name).size)
                  for name, _ in cls._fields_]
        out[cls.__name__] = (fields, ctypes.sizeof(cls), cls.type_name())
    return out


def header(role: int, kind: int, run_id: int, step: int) -> FrameHeader:
    """A header of this protocol version with all timestamps 0."""
    return FrameHeader(MAGIC, PROTOCOL_VERSION, role, kind, run_id, step, 0, 0, 0)
