"""iceoryx2 plumbing of docs/PROTOCOL.md ("Services", "The iceoryx2 namespace"): the user's
namespace, node and service names, the QoS every process must ask for, the orchestrator watch.
"""

from __future__ import annotations

import ctypes
import os
import re
import time
from typing import Any, List, Optional

import iceoryx2 as iox2

from . import frames as f
from .checks import valid_run_name

NAMESPACE_ENV = "COPILOT_IPC_NAMESPACE"


class Qos:
    """What every process opens a run's services with (the creator fixes the limits)."""

    HISTORY = 1
    SUBSCRIBER_BUFFER = 4
    EEG_SUBSCRIBER_BUFFER = 16
    MAX_PUBLISHERS = 2
    MAX_SUBSCRIBERS = 8
    MAX_NODES = 16
    MAX_NOTIFIERS = 4
    MAX_LISTENERS = 8
    EVENT_ID_MAX_VALUE = 1


REFRESH_S = 0.010
"""How long an idle role sleeps before it hands late subscribers its last answer (10 ms)."""
WATCH_SCAN_S = 0.200
"""How often an idle role looks for the orchestrator's node until it has seen it."""


def now_ns() -> int:
    """``CLOCK_MONOTONIC`` in ns: the clock of every header timestamp."""
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


class SdkError(Exception):
    """A role cannot start: bad run name, bad namespace token, a service that cannot open."""


def iceoryx2_config() -> Any:
    """iceoryx2's config with the user's namespace: root ``/tmp/copilot-iox2-<ns>/`` and
    iceoryx2's prefix followed by ``<ns>_``, ``<ns>`` = ``u<euid>[-$COPILOT_IPC_NAMESPACE]``."""
    token = os.environ.get(NAMESPACE_ENV, "")
    if token and not re.fullmatch(r"[A-Za-z0-9_-]{1,32}", token):
        raise SdkError(f"${NAMESPACE_ENV}='{token}' is not a namespace token: use 1-32 "
                       "characters from A-Z a-z 0-9 - _ (or unset it)")
    namespace = f"u{os.geteuid()}" + (f"-{token}" if token else "")
    cfg = iox2.config.global_config()
    g = cfg.global_cfg  # a handle: setting its fields changes cfg
    g.root_path = iox2.Path.new(f"/tmp/copilot-iox2-{namespace}/")
    g.prefix = iox2.FileName.new(g.prefix.to_string() + namespace + "_")
    return cfg


class Run:
    """A run's name, id and iceoryx2 node (``copilot/<run>/<role>``)."""

    def __init__(self, name: str, role: str) -> None:
        if not valid_run_name(name):
            raise SdkError(f"run name '{name}' is invalid: use 1-64 characters from "
                           "A-Z a-z 0-9 - _ . that start with a letter or a digit")
        from .checks import run_id
        iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
        self.name = name
        self.id = run_id(name)
        self.prefix = f"copilot/{name}/"
        self.config = iceoryx2_config()
        self.node: Any = (iox2.NodeBuilder.new().config(self.config)
                          .name(iox2.NodeName.new(self.prefix + role))
                          .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
                          .create(iox2.ServiceType.Ipc))
        # Every port and service handle, so that close() can release them in order.
        self._handles: List[Any] = []
        self._ends: List[Any] = []

    def _pubsub(self, path: str, payload: Any, user_header: Any = None,
                buffer: int = Qos.SUBSCRIBER_BUFFER) -> Any:
        b = self.node.service_builder(iox2.ServiceName.new(self.prefix + path))
        b = b.publish_subscribe(payload)
        if user_header is not None:
            b = b.user_header(user_header)
        svc = (b.history_size(Qos.HISTORY).subscriber_max_buffer_size(buffer)
               .max_publishers(Qos.MAX_PUBLISHERS).max_subscribers(Qos.MAX_SUBSCRIBERS)
               .max_nodes(Qos.MAX_NODES).enable_safe_overflow(True).open_or_create())
        self._handles.append(svc)
        return svc

    def _event(self, path: str) -> Any:
        svc = (self.node.service_builder(iox2.ServiceName.new(self.prefix + path)).event()
               .max_notifiers(Qos.MAX_NOTIFIERS).max_listeners(Qos.MAX_LISTENERS)
               .event_id_max_value(Qos.EVENT_ID_MAX_VALUE).max_nodes(Qos.MAX_NODES)
               .open_or_create())
        self._handles.append(svc)
        return svc

    def input(self, path: str, payload: Any, user_header: Any = None,
              buffer: int = Qos.SUBSCRIBER_BUFFER) -> "Input":
        """A subscriber and its listener (the listener first: no notification is missed)."""
        listener = self._event(path).listener_builder().create()
        svc = self._pubsub(path, payload, user_header, buffer)
        sub = svc.subscriber_builder().buffer_size(buffer).create()
        self._handles += [listener, sub]
        port = Input(listener, sub)
        self._ends.append(port)
        return port

    def output(self, path: str, payload: Any) -> "Output":
        """A publisher and its notifier."""
        svc = self._pubsub(path, payload)
        pub = svc.publisher_builder().create()
        notifier = self._event(path).notifier_builder().create()
        self._handles += [pub, notifier]
        port = Output(svc, pub, notifier)
        self._ends.append(port)
        return port

    def close(self) -> None:
        """Release every port, then every service handle, then the node (a node left to the
        interpreter's teardown looks like a dead process to the others)."""
        ports = [h for h in self._handles if hasattr(h, "delete")]
        for p in reversed(ports):
            try:
                p.delete()
            except Exception:  # already released: nothing left to do
                pass
        # The node is released (and leaves the registry) only once nothing holds a service.
        for end in self._ends:
            end.__dict__.clear()
        self._ends.clear()
        self._handles.clear()
        self.node = None


class Input:
    """One input service: wait for its events, drain its samples."""

    def __init__(self, listener: Any, subscriber: Any) -> None:
        self.listener = listener
        self.subscriber = subscriber

    def wait(self, timeout_s: float) -> bool:
        """Sleep until a notification or the timeout; True when woken by a notification.
        A signal ends the wait early (the caller then sees its stop flag)."""
        try:
            got = self.listener.timed_wait(iox2.Duration.from_nanos(int(timeout_s * 1e9)))
        except iox2.ListenerWaitError:
            return False
        return bool(got)

    def receive(self) -> Optional[Any]:
        """The next sample, or None when the subscriber is empty."""
        return self.subscriber.receive()


class Output:
    """One output service: send a frame and notify; hand late subscribers the history."""

    def __init__(self, service: Any, publisher: Any, notifier: Any) -> None:
        self.service = service
        self.publisher = publisher
        self.notifier = notifier
        self._subscribers = service.dynamic_config.number_of_subscribers

    def send(self, frame: ctypes.Structure) -> None:
        """Publish one frame (copied once into the loaned sample) and notify its listeners."""
        self.publisher.send_copy(frame)
        self.notifier.notify()

    def refresh(self) -> None:
        """iceoryx2 hands the history (our last answer) to a subscriber that joined late (a
        restarted orchestrator) only when we publish or update the connections."""
        n = self.service.dynamic_config.number_of_subscribers
        if n != self._subscribers:
            self.publisher.update_connections()
            if n > self._subscribers:
                self.notifier.notify()
            self._subscribers = n


def _alive(pid: int) -> bool:
    """A process that exists and has not exited (a zombie has)."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as st:
            state = st.read().rsplit(b")", 1)[1].split()[0]
        return state not in (b"Z", b"X")
    except (OSError, IndexError):
        return False


class OrchestratorWatch:
    """Whether the orchestrator this role has seen is gone (``copilot_ipc::OrchestratorWatch``):
    once its node ``copilot/<run>/orchestrator`` was seen alive, its process is checked."""

    def __init__(self, run: Run) -> None:
        self.run = run
        self.pid: Optional[int] = None
        self._next_scan = 0.0

    def orphaned(self) -> bool:
        """True when the watched orchestrator's process is gone."""
        if self.pid is not None:
            return not _alive(self.pid)
        now = time.monotonic()
        if now >= self._next_scan:
            self._next_scan = now + WATCH_SCAN_S
            name = self.run.prefix + "orchestrator"
            alive = []
            for state in iox2.Node.list(iox2.ServiceType.Ipc, self.run.config):
                view = getattr(state, "_0", None)
                if type(state).__name__ != "Alive" or view is None:
                    continue
                d = view.details
                if d is not None and d.name.as_str() == name:
                    alive.append(d.process_id)
            parent = os.getppid()
            if parent in alive:
                self.pid = parent
            elif len(alive) == 1:
                self.pid = alive[0]
        return False


def f32_view(ptr: int, n: int) -> Any:
    """``n`` f32 at ``ptr`` as a ctypes array, zero-copy."""
    return (ctypes.c_float * n).from_address(ptr)


__all__ = ["Qos", "Run", "Input", "Output", "OrchestratorWatch", "SdkError", "iceoryx2_config",
           "now_ns", "f32_view", "f"]
