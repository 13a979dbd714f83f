"""Blocking, zero-copy subscriptions to teleopd streams via iceoryx2 0.10.0."""

from __future__ import annotations

import ctypes
import os
import time
from typing import Generic, Iterator, Optional, Type, TypeVar

import iceoryx2 as iox2

from . import messages, service
from .views import copy_message

#: Environment variable naming the iceoryx2 prefix (as `teleopd_bus::PREFIX_ENV`).
PREFIX_ENV = "TELEOPD_IPC_PREFIX"


class Qos:
    """Quality of service of every teleopd stream (`teleopd_bus::QOS`); must match to open."""

    HISTORY = 0
    BUFFER = 32
    MAX_PUBLISHERS = 4
    MAX_SUBSCRIBERS = 16
    MAX_NODES = 32


T = TypeVar("T", bound=ctypes.Structure)


def config(prefix: Optional[str] = None):
    """iceoryx2 config with teleopd's prefix (`prefix`, else $TELEOPD_IPC_PREFIX)."""
    cfg = iox2.config.default()
    p = prefix if prefix is not None else os.environ.get(PREFIX_ENV)
    if p:
        cfg.global_cfg.prefix = iox2.FileName.new(p)
    return cfg


def make_node(name: str = "teleopd-py-client", prefix: Optional[str] = None):
    """An iceoryx2 node on teleopd's bus; share one among several `Subscriber`s."""
    return (
        iox2.NodeBuilder.new()
        .name(iox2.NodeName.new(name))
        .config(config(prefix))
        .create(iox2.ServiceType.Ipc)
    )


class Received(Generic[T]):
    """One received sample. `msg` is a ctypes view into shared memory (no copy);
    it is valid until `release()` (or until the iterator that produced it
    advances). `copy()` returns a private copy."""

    __slots__ = ("_sample", "msg")

    def __init__(self, sample, message_type: Type[T]):
        self._sample = sample
        self.msg: T = sample.payload().contents

    def copy(self) -> T:
        return copy_message(self.msg)

    def release(self) -> None:
        if self._sample is not None:
            self._sample.delete()
            self._sample = None
            self.msg = None  # type: ignore[assignment]

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()


class Subscriber(Generic[T]):
    """Subscribe to `service_name` carrying `message_type` (a `messages` class).

    Iterating blocks in a WaitSet on the paired event service and yields
    `Received` views, releasing each when the next is requested; it ends on
    SIGINT/SIGTERM or after `timeout` seconds without a message (`end_reason`
    says which). `copies()` yields private copies instead.
    """

    def __init__(
        self,
        service_name: str,
        message_type: Type[T],
        *,
        node=None,
        node_name: str = "teleopd-py-client",
        prefix: Optional[str] = None,
        timeout: Optional[float] = None,
    ):
        self.service_name = service_name
        self.message_type = message_type
        self.timeout = timeout
        self.end_reason: Optional[str] = None
        self._own_node = node is None
        self.node = node if node is not None else make_node(node_name, prefix)
        name = iox2.ServiceName.new(service_name)
        ps = (
            self.node.service_builder(name)
            .publish_subscribe(message_type)
            .history_size(Qos.HISTORY)
            .subscriber_max_buffer_size(Qos.BUFFER)
            .max_publishers(Qos.MAX_PUBLISHERS)
            .max_subscribers(Qos.MAX_SUBSCRIBERS)
            .max_nodes(Qos.MAX_NODES)
            .open_or_create()
        )
        ev = self.node.service_builder(name).event().max_nodes(Qos.MAX_NODES).open_or_create()
        self._ps, self._ev = ps, ev
        self.subscriber = ps.subscriber_builder().create()
        self.listener = ev.listener_builder().create()
        self.waitset = iox2.WaitSetBuilder.new().create(iox2.ServiceType.Ipc)
        self._guard = self.waitset.attach_notification(self.listener)
        self._current: Optional[Received[T]] = None

    # -- non-blocking ---------------------------------------------------------
    def try_next(self) -> Optional[Received[T]]:
        """The next buffered sample as a zero-copy `Received`, or None."""
        s = self.subscriber.receive()
        return None if s is None else Received(s, self.message_type)

    def try_next_copy(self) -> Optional[T]:
        """The next buffered message copied out of shared memory, or None."""
        r = self.try_next()
        if r is None:
            return None
        with r:
            return r.copy()

    # -- blocking -------------------------------------------------------------
    def next(self, timeout: Optional[float] = None) -> Optional[Received[T]]:
        """Block until a sample (or `timeout` s, or a signal: None; see `end_reason`)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            r = self.try_next()
            if r is not None:
                return r
            wait = 1.0
            if deadline is not None:
                left = deadline - time.monotonic()
                if left <= 0:
                    self.end_reason = "timeout"
                    return None
                wait = min(wait, left)
            _, res = self.waitset.wait_and_process_with_timeout(iox2.Duration.from_secs_f64(wait))
            if res in (iox2.WaitSetRunResult.TerminationRequest, iox2.WaitSetRunResult.Interrupt):
                self.end_reason = "signal"
                return None
            self.listener.try_wait()  # consume the wake-ups

    def __iter__(self) -> Iterator[Received[T]]:
        self.end_reason = None
        try:
            while True:
                self._release_current()
                r = self.next(self.timeout)
                if r is None:
                    return
                self._current = r
                yield r
        finally:
            self._release_current()

    def messages(self) -> Iterator[T]:
        """Blocking iteration over zero-copy message views (`Received.msg`)."""
        for r in self:
            yield r.msg

    def copies(self) -> Iterator[T]:
        """Blocking iteration over private copies (safe to keep)."""
        for r in self:
            yield r.copy()

    def run(self, callback) -> Optional[str]:
        """Call `callback(msg)` with each zero-copy message until a signal, the
        timeout, or the callback returning False; returns the end reason."""
        for r in self:
            if callback(r.msg) is False:
                self.end_reason = "stopped"
                break
        return self.end_reason

    def _release_current(self) -> None:
        if self._current is not None:
            self._current.release()
            self._current = None

    def close(self) -> None:
        """Release the ports (and the node when this subscriber created it)."""
        self._release_current()
        for attr in ("_guard", "waitset", "listener", "subscriber"):
            obj = getattr(self, attr, None)
            if obj is not None and hasattr(obj, "delete"):
                obj.delete()
            setattr(self, attr, None)
        if self._own_node and self.node is not None and hasattr(self.node, "delete"):
            self.node.delete()
        self.node = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def subscribe_state(side: str, robot: str, **kw) -> Subscriber[messages.HandState]:
    return Subscriber(service.state(side, robot), messages.HandState, **kw)


def subscribe_command(side: str, robot: str, **kw) -> Subscriber[messages.HandCommand]:
    return Subscriber(service.command(side, robot), messages.HandCommand, **kw)


def subscribe_targets(side: str, robot: str, **kw) -> Subscriber[messages.JointTargets]:
    return Subscriber(service.targets(side, robot), messages.JointTargets, **kw)


def subscribe_landmarks(side: str, **kw) -> Subscriber[messages.HandLandmarks]:
    return Subscriber(service.landmarks(side), messages.HandLandmarks, **kw)


def subscribe_wrist_pose(side: str, **kw) -> Subscriber[messages.WristPose]:
    return Subscriber(service.wrist_pose(side), messages.WristPose, **kw)


def subscribe_stage_status(stage: str, **kw) -> Subscriber[messages.StageStatus]:
    return Subscriber(service.stage_status(stage), messages.StageStatus, **kw)


def monotonic_ns() -> int:
    """CLOCK_MONOTONIC ns: the time base of every header."""
    return time.monotonic_ns()
