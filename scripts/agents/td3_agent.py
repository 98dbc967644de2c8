#!/usr/bin/env python3
"""A TD3-role agent in Python, written from docs/PROTOCOL.md alone.

It joins a copilot run over iceoryx2 (the PyPI package `iceoryx2==0.10.0`, the same version as
the Rust crate), subscribes to the observation service, and answers every observation with a
move: the shortest-path "oracle" policy towards the visible target (or a seeded random move).

    python3 scripts/agents/td3_agent.py --run RUN [--policy oracle|random] [--seed S]

It never sees the invisible target (the observation has no field for it), waits on events (no
busy polling), rejects malformed frames (they are logged and not answered), and exits with
code 0 on SIGTERM/SIGINT, releasing its node.
"""

import argparse
import ctypes
import os
import random
import re
import signal
import sys
import time

import iceoryx2 as iox2

MAGIC = int.from_bytes(b"CPLT", "little")
PROTOCOL_VERSION = 1
ROLE_ENV, ROLE_TD3 = 1, 3
KIND_OBSERVATION, KIND_TD3 = 2, 4
LEFT, RIGHT, UP, DOWN = 0, 1, 2, 3
# QoS every process of a run opens the services with (the creator fixes the limits).
HISTORY, SUBSCRIBER_BUFFER, MAX_PUBLISHERS, MAX_SUBSCRIBERS, MAX_NODES = 1, 4, 2, 8, 16
MAX_NOTIFIERS, MAX_LISTENERS, EVENT_ID_MAX_VALUE = 4, 8, 1
OBSERVATION_EVENTS = 0b10111  # closer, away, visible hit, fail


class FrameHeader(ctypes.Structure):
    _fields_ = [
        ("magic", ctypes.c_uint32),
        ("version", ctypes.c_uint16),
        ("role", ctypes.c_uint8),
        ("kind", ctypes.c_uint8),
        ("run_id", ctypes.c_uint64),
        ("step", ctypes.c_uint64),
        ("sent_ns", ctypes.c_uint64),
        ("answers_ns", ctypes.c_uint64),
        ("received_ns", ctypes.c_uint64),
    ]


class ObservationFrame(ctypes.Structure):
    _fields_ = [
        ("header", FrameHeader),
        ("player_x", ctypes.c_int32),
        ("player_y", ctypes.c_int32),
        ("target_x", ctypes.c_int32),
        ("target_y", ctypes.c_int32),
        ("size", ctypes.c_int32),
        ("pad0", ctypes.c_uint32),
        ("reward", ctypes.c_float),
        ("events", ctypes.c_uint32),
        ("episode", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "CopilotObservationFrameV1"


class Td3Frame(ctypes.Structure):
    _fields_ = [
        ("header", FrameHeader),
        ("action", ctypes.c_uint8),
        ("pad0", ctypes.c_uint8 * 3),
        ("proto", ctypes.c_float * 4),
        ("pad1", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "CopilotTd3FrameV1"


def layout() -> dict:
    """Byte offsets as docs/PROTOCOL.md gives them (checked by the test suite)."""
    return {
        "ObservationFrame": (ctypes.sizeof(ObservationFrame),
                             ObservationFrame.reward.offset, ObservationFrame.episode.offset),
        "Td3Frame": (ctypes.sizeof(Td3Frame), Td3Frame.action.offset, Td3Frame.proto.offset),
    }


def run_id(name: str) -> int:
    """FNV-1a 64 of the run name."""
    h = 0xCBF29CE484222325
    for b in name.encode():
        h ^= b
        h = (h * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def now_ns() -> int:
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def check(obs: ObservationFrame, rid: int) -> str | None:
    """Why an observation must not be answered, or None."""
    h = obs.header
    if h.magic != MAGIC:
        return "bad magic"
    if h.version != PROTOCOL_VERSION:
        return "unknown protocol version"
    if h.run_id != rid:
        return "frame of another run"
    if h.role != ROLE_ENV or h.kind != KIND_OBSERVATION:
        return "wrong sender or kind"
    if not 2 <= obs.size <= 1024:
        return "grid size out of range"
    for v in (obs.player_x, obs.player_y, obs.target_x, obs.target_y):
        if not 0 <= v < obs.size:
            return "cell out of range"
    if obs.reward != obs.reward or obs.reward in (float("inf"), float("-inf")):
        return "NaN or infinite reward"
    return None


def oracle(obs: ObservationFrame) -> int:
    dx, dy = obs.target_x - obs.player_x, obs.target_y - obs.player_y
    if dx == 0 and dy == 0:
        return LEFT
    if abs(dx) >= abs(dy):
        return RIGHT if dx > 0 else LEFT
    return DOWN if dy > 0 else UP


def iceoryx2_config():
    """iceoryx2's config with the user's namespace (docs/PROTOCOL.md, "The iceoryx2 namespace"):
    namespace u<euid>, or u<euid>-<token> with $COPILOT_IPC_NAMESPACE; root
    /tmp/copilot-iox2-<namespace>/; prefix iceoryx2's own followed by <namespace>_."""
    token = os.environ.get("COPILOT_IPC_NAMESPACE", "")
    if token and not re.fullmatch(r"[A-Za-z0-9_-]{1,32}", token):
        raise SystemExit(f"$COPILOT_IPC_NAMESPACE='{token}' is not a namespace token: use 1-32 "
                         "characters from A-Z a-z 0-9 - _ (or unset it)")
    namespace = f"u{os.geteuid()}" + (f"-{token}" if token else "")
    cfg = iox2.config.global_config()
    g = cfg.global_cfg  # a handle on cfg's global settings: setting its fields changes cfg
    g.root_path = iox2.Path.new(f"/tmp/copilot-iox2-{namespace}/")
    g.prefix = iox2.FileName.new(g.prefix.to_string() + namespace + "_")
    return cfg


def open_pubsub(node, name: str, t):
    return (node.service_builder(iox2.ServiceName.new(name))
            .publish_subscribe(t)
            .history_size(HISTORY)
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .enable_safe_overflow(True)
            .open_or_create())


def open_event(node, name: str):
    return (node.service_builder(iox2.ServiceName.new(name))
            .event()
            .max_notifiers(MAX_NOTIFIERS)
            .max_listeners(MAX_LISTENERS)
            .event_id_max_value(EVENT_ID_MAX_VALUE)
            .max_nodes(MAX_NODES)
            .open_or_create())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True, help="run name: services live under copilot/<run>/")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--policy", choices=["oracle", "random"], default="oracle")
    a = ap.parse_args()
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)

    stop = {"flag": False}

    def on_signal(_sig, _frame):
        stop["flag"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)

    rid = run_id(a.run)
    prefix = f"copilot/{a.run}/"
    node = (iox2.NodeBuilder.new()
            .config(iceoryx2_config())
            .name(iox2.NodeName.new(prefix + "td3"))
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc))
    obs_name, out_name = prefix + "env/observation", prefix + "td3/action"
    # Listener before subscriber, subscriber before publisher (docs/PROTOCOL.md).
    obs_event = open_event(node, obs_name)
    listener = obs_event.listener_builder().create()
    obs_service = open_pubsub(node, obs_name, ObservationFrame)
    subscriber = obs_service.subscriber_builder().buffer_size(SUBSCRIBER_BUFFER).create()
    out_service = open_pubsub(node, out_name, Td3Frame)
    publisher = out_service.publisher_builder().create()
    out_event = open_event(node, out_name)
    notifier = out_event.notifier_builder().create()

    last = None
    answered = rejected = 0
    known_subscribers = out_service.dynamic_config.number_of_subscribers
    while not stop["flag"]:
        newest = None
        while True:
            sample = subscriber.receive()
            if sample is None:
                break
            f = ObservationFrame.from_buffer_copy(bytes(sample.payload().contents))
            if (f.header.step, f.header.sent_ns) != last:
                newest = (f, now_ns())
        if newest is None:
            try:
                listener.timed_wait(iox2.Duration.from_millis(10))
            except iox2.ListenerWaitError:
                # SIGTERM/SIGINT interrupt the wait; the loop condition sees the flag.
                pass
            # iceoryx2 hands the history (our last answer) to a subscriber that joined late
            # (a restarted orchestrator) only when we publish or update the connections.
            n = out_service.dynamic_config.number_of_subscribers
            if n != known_subscribers:
                publisher.update_connections()
                if n > known_subscribers:
                    notifier.notify()
                known_subscribers = n
            continue
        obs, t_recv = newest
        last = (obs.header.step, obs.header.sent_ns)
        why = check(obs, rid)
        if why is not None:
            rejected += 1
            print(f"td3_agent: step {obs.header.step}: rejected ({why})", file=sys.stderr)
            continue
        # A step's random move depends on the seed and the step alone (docs/PROTOCOL.md, "Faults"):
        # a restarted agent answers as the first one would have.
        move = oracle(obs) if a.policy == "oracle" else random.Random(a.seed * 1_000_003 + obs.header.step).randrange(4)
        out = Td3Frame()
        out.header = FrameHeader(MAGIC, PROTOCOL_VERSION, ROLE_TD3, KIND_TD3, rid,
                                 obs.header.step, 0, obs.header.sent_ns, t_recv)
        out.action = move
        for i in range(4):
            out.proto[i] = 1.0 if i == move else 0.0
        out.header.sent_ns = now_ns()
        publisher.send_copy(out)
        notifier.notify()
        answered += 1
    print(f"td3_agent: shutting down after {answered} answers, {rejected} rejected",
          file=sys.stderr)
    # Release the ports and the node explicitly: a node left to interpreter teardown looks
    # like a dead process to the others.
    for port in (notifier, publisher, subscriber, listener):
        port.delete()
    del node
    return 0


if __name__ == "__main__":
    sys.exit(main())
