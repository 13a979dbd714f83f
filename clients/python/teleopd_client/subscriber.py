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
#: Environment variable naming iceoryx2's root path (as `teleopd_bus::ROOT_ENV`);
#: the systemd service's is /run/teleopd/iceoryx2 (docs/SERVICE.md).
ROOT_ENV = "TELEOPD_IPC_ROOT"
#: iceoryx2 0.10's own root path on Linux, used when TELEOPD_IPC_ROOT is unset.
DEFAULT_ROOT = "/tmp/iceoryx2"
#: Where iceoryx2 keeps shared memory (not configurable).
SHM_DIR = "/dev/shm"

_ROOT_HINT = "set TELEOPD_IPC_ROOT or see docs/SERVICE.md"


class BusError(RuntimeError):
    """The bus cannot be opened here; the message names the node, the path and the reason."""


class Qos:
    """Quality of service of every teleopd stream (`teleopd_bus::QOS`); must match to open."""

    HISTORY = 0
    BUFFER = 32  # this client's buffer
    MAX_BUFFER = 128  # the service's (what the recorder takes)
    MAX_PUBLISHERS = 4
    MAX_SUBSCRIBERS = 16
    MAX_NODES = 32


T = TypeVar("T", bound=ctypes.Structure)


#: Longest unix socket path (sun_path, NUL included), and the longest event
#: socket name iceoryx2 0.10 puts under the root beyond the prefix: `/`, a u128
#: id in decimal (at most 39 digits) and `.event` (as `teleopd_bus`).
_SUN_PATH_MAX = 108
_EVENT_SOCKET_NAME_MAX = 1 + 39 + len(".event")


def ipc_root(root: Optional[str] = None, prefix: Optional[str] = None) -> str:
    """The iceoryx2 root path: `root`, else $TELEOPD_IPC_ROOT, else iceoryx2's default."""
    r = root if root is not None else os.environ.get(ROOT_ENV)
    if not r:
        return DEFAULT_ROOT
    if not os.path.isabs(r):
        raise BusError(f"{ROOT_ENV}={r!r}: must be an absolute path")
    p = prefix if prefix is not None else os.environ.get(PREFIX_ENV) or "iox2_"
    most = _SUN_PATH_MAX - 1 - _EVENT_SOCKET_NAME_MAX - len(p.encode())
    if len(r.encode()) > most:
        raise BusError(
            f"{ROOT_ENV}={r!r}: {len(r.encode())} bytes is too long: iceoryx2 puts unix sockets "
            f"there, and with prefix `{p}` their paths fit the 108-byte socket address only for "
            f"a root of at most {most} bytes"
        )
    return r


def config(prefix: Optional[str] = None, root: Optional[str] = None):
    """iceoryx2 config of teleopd's bus: the prefix (`prefix`, else
    $TELEOPD_IPC_PREFIX) and the root path (`root`, else $TELEOPD_IPC_ROOT)."""
    cfg = iox2.config.default()
    p = prefix if prefix is not None else os.environ.get(PREFIX_ENV)
    if p:
        cfg.global_cfg.prefix = iox2.FileName.new(p)
    cfg.global_cfg.root_path = iox2.Path.new(ipc_root(root, p))
    return cfg


def _why_not_writable(path: str) -> Optional[str]:
    """None when this process may create entries in directory `path`, else why not."""
    try:
        if os.statvfs(path).f_flag & os.ST_RDONLY:
            return "Read-only file system"
    except OSError as e:
        return e.strerror
    if os.access(path, os.W_OK | os.X_OK, effective_ids=os.access in os.supports_effective_ids):
        return None
    return "Permission denied"


def root_problem(root: str) -> Optional[str]:
    """Why iceoryx2 cannot create a node under `root` (or use /dev/shm), or None.
    iceoryx2 itself says only `InternalError`; the texts match `teleopd_bus`."""

    def not_writable(path: str, why: str) -> str:
        where = (
            f"iceoryx2 root {root}"
            if path == root
            else f"iceoryx2 directory {path} (under root {root})"
        )
        owner = os.stat(path).st_uid
        if why == "Permission denied" and owner != os.geteuid():
            try:
                import pwd

                who = f"user {pwd.getpwuid(owner).pw_name} (uid {owner})"
            except KeyError:
                who = f"uid {owner}"
            return (
                f"{where} is not writable ({why}; it belongs to {who}, this process is uid "
                f"{os.geteuid()}); iceoryx2 0.10 shares a bus only among processes of one user: "
                f"run as {who}, see docs/SERVICE.md"
            )
        return f"{where} is not writable ({why}); {_ROOT_HINT}"

    if os.path.exists(root):
        if not os.path.isdir(root):
            return f"iceoryx2 root {root} is not a directory; {_ROOT_HINT}"
        for path in (root, os.path.join(root, "services"), os.path.join(root, "nodes")):
            if os.path.isdir(path):
                why = _why_not_writable(path)
                if why:
                    return not_writable(path, why)
    else:
        # iceoryx2 creates the missing directories in the nearest existing one.
        ancestor = os.path.dirname(root.rstrip("/")) or "/"
        while not os.path.exists(ancestor):
            ancestor = os.path.dirname(ancestor) or "/"
        if not os.path.isdir(ancestor):
            return f"iceoryx2 root {root} cannot be created: {ancestor} is not a directory; {_ROOT_HINT}"
        why = _why_not_writable(ancestor)
        if why:
            return (
                f"iceoryx2 root {root} cannot be created: {ancestor} is not writable ({why}); "
                f"{_ROOT_HINT}"
            )
    why = _why_not_writable(SHM_DIR)
    if why:
        return (
            f"shared memory directory {SHM_DIR} is not writable ({why}); iceoryx2 keeps every "
            "stream's samples there (see docs/SERVICE.md)"
        )
    return None


def make_node(
    name: str = "teleopd-py-client", prefix: Optional[str] = None, root: Optional[str] = None
):
    """An iceoryx2 node on teleopd's bus; share one among several `Subscriber`s.
    Raises `BusError` naming the path and the reason when the bus is unusable here."""
    cfg = config(prefix, root)
    r = ipc_root(root, prefix)
    problem = root_problem(r)
    if problem:
        raise BusError(f"iceoryx2 node `{name}`: {problem}")
    try:
        return iox2.NodeBuilder.new().name(iox2.NodeName.new(name)).config(cfg).create(iox2.ServiceType.Ipc)
    except Exception as e:  # iceoryx2's exceptions carry only the variant name
        raise BusError(f"iceoryx2 node `{name}` (root {r}): {e!r}") from e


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
        root: Optional[str] = None,
        timeout: Optional[float] = None,
    ):
        self.service_name = service_name
        self.message_type = message_type
        self.timeout = timeout
        self.end_reason: Optional[str] = None
        self._own_node = node is None
        self.node = node if node is not None else make_node(node_name, prefix, root)
        name = iox2.ServiceName.new(service_name)
        try:
            ps = (
                self.node.service_builder(name)
                .publish_subscribe(message_type)
                .history_size(Qos.HISTORY)
                .subscriber_max_buffer_size(Qos.MAX_BUFFER)
                .max_publishers(Qos.MAX_PUBLISHERS)
                .max_subscribers(Qos.MAX_SUBSCRIBERS)
                .max_nodes(Qos.MAX_NODES)
                .open_or_create()
            )
            ev = self.node.service_builder(name).event().max_nodes(Qos.MAX_NODES).open_or_create()
            self._ps, self._ev = ps, ev
            self.subscriber = ps.subscriber_builder().buffer_size(Qos.BUFFER).create()
            self.listener = ev.listener_builder().create()
        except Exception as e:  # iceoryx2's exceptions carry only the variant name
            where = ipc_root(root)
            raise BusError(
                f"service `{service_name}` (iceoryx2 root {where}): {e!r}"
                + (f"; {root_problem(where)}" if root_problem(where) else "")
            ) from e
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


def subscribe_predicted(side: str, robot: str, **kw) -> Subscriber[messages.JointPrediction]:
    return Subscriber(service.predicted(side, robot), messages.JointPrediction, **kw)


def subscribe_landmarks(side: str, **kw) -> Subscriber[messages.HandLandmarks]:
    return Subscriber(service.landmarks(side), messages.HandLandmarks, **kw)


def subscribe_wrist_pose(side: str, **kw) -> Subscriber[messages.WristPose]:
    return Subscriber(service.wrist_pose(side), messages.WristPose, **kw)


def subscribe_stage_status(stage: str, **kw) -> Subscriber[messages.StageStatus]:
    return Subscriber(service.stage_status(stage), messages.StageStatus, **kw)


def monotonic_ns() -> int:
    """CLOCK_MONOTONIC ns: the time base of every header."""
    return time.monotonic_ns()
