"""iceoryx2 set-up as the Rust processes do it (``crates/io/proto/src/ipc.rs``,
``crates/io/transport/src/blackboard.rs``): the instance's configuration (file prefix
``tl_<instance>_``), nodes, the hard path's blackboards, and the fan-out's publish-subscribe
services, each opened or created with exactly the Rust side's limits."""

import ctypes
import time

from .constants import BoardQos, PubSubQos, prefix, service_name

INSTALL_HINT = (
    "torqueloop_client needs the iceoryx2 Python bindings of the Rust side's version: "
    "pip install iceoryx2==0.10.0"
)


def iox2():
    """The ``iceoryx2`` module, or ImportError saying how to install it."""
    try:
        import iceoryx2
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError(f"{INSTALL_HINT} ({e})") from e
    return iceoryx2


def monotonic_ns():
    """CLOCK_MONOTONIC in ns: the clock of every ``*_ns`` stamp on the wire."""
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def config(instance):
    """The iceoryx2 configuration of ``instance``: iceoryx2's defaults with the instance's file
    prefix, as ``torqueloop_proto::ipc::config`` makes it (so this process sees the instance's
    nodes and services, and no other instance's)."""
    i = iox2()
    cfg = i.config.default()
    cfg.global_cfg.prefix = i.FileName.new(prefix(instance))
    return cfg


def node(instance, name):
    """A node named ``name`` on ``instance``, with iceoryx2's signal handling off (Python's
    own SIGINT handling, KeyboardInterrupt, stays in charge)."""
    i = iox2()
    i.set_log_level(i.LogLevel.Error)
    return (
        i.NodeBuilder.new()
        .name(i.NodeName.new(name))
        .config(config(instance))
        .signal_handling_mode(i.SignalHandlingMode.Disabled)
        .create(i.ServiceType.Ipc)
    )


def open_pubsub(node_, instance, qos: PubSubQos, payload):
    """Opens, or creates, the publish-subscribe service ``torqueloop/<instance>/<qos.leaf>``
    carrying ``payload`` (a ``wire`` type), with every limit of ``qos``.

    The limits matter: whoever comes first creates the service, and a service created with
    iceoryx2's defaults makes the Rust processes' open fail (for ``command``:
    ``DoesNotSupportRequestedAmountOfPublishers``, the default allows 2 publishers, the
    protocol 4).
    """
    i = iox2()
    return (
        node_.service_builder(i.ServiceName.new(service_name(instance, qos.leaf)))
        .publish_subscribe(payload)
        .max_publishers(qos.max_publishers)
        .max_subscribers(qos.max_subscribers)
        .max_nodes(qos.max_nodes)
        .subscriber_max_buffer_size(qos.subscriber_buffer)
        .history_size(qos.history)
        .enable_safe_overflow(qos.safe_overflow)
        .open_or_create()
    )


def take(sample, payload):
    """A copy of ``sample``'s payload as ``payload``, and the sample given back to iceoryx2
    (a subscriber may hold only a few samples at once)."""
    try:
        return payload.copy_from(sample.payload_ptr)
    finally:
        sample.delete()


def send(publisher, value):
    """Sends a copy of ``value`` (a loan, the bytes copied in, the send)."""
    publisher.send_copy(value)


# -- blackboards: the hard path (``crates/io/transport/src/blackboard.rs``) -----------------

#: A board's keys are u64 (``blackboard::KEY`` and the writer generations after it).
BoardKey = ctypes.c_uint64

#: Tries of open-or-create while another process creates or tears the board down.
_OPEN_TRIES = 50
#: Open errors that pass while another process is creating or removing the board.
_TRANSIENT_OPEN = ("IsMarkedForDestruction", "HangsInCreation", "ServiceInCorruptedState",
                   "InternalFailure")
_TRANSIENT_CREATE = ("AlreadyExists", "IsBeingCreatedByAnotherInstance")


def _reason(error):
    return error.args[0] if error.args else str(error)


def open_board(node_, instance, board: BoardQos, value, leaf=None):
    """Opens, or creates, the board ``torqueloop/<instance>/<leaf>`` (``board.leaf`` unless
    given) holding ``value`` (a ``wire`` type) under every key of ``board``, with exactly the
    Rust side's limits (whoever comes first creates it; other limits make the other side's
    open fail)."""
    i = iox2()
    name = i.ServiceName.new(service_name(instance, leaf or board.leaf))
    last = ""
    for _ in range(_OPEN_TRIES):
        try:
            return (
                node_.service_builder(name)
                .blackboard_opener(BoardKey)
                .max_readers(board.max_readers)
                .max_nodes(board.max_nodes)
                .open()
            )
        except i.BlackboardOpenError as e:
            last = _reason(e)
            if last in _TRANSIENT_OPEN:
                time.sleep(0.002)
                continue
            if last != "DoesNotExist":
                raise RuntimeError(
                    f"cannot open {service_name(instance, leaf or board.leaf)}: {last} "
                    "(another process created it with other limits, types or iceoryx2 "
                    "version; stop it or use another instance)"
                ) from e
        creator = (
            node_.service_builder(name)
            .blackboard_creator(BoardKey)
            .max_readers(board.max_readers)
            .max_nodes(board.max_nodes)
        )
        for key in range(board.keys):
            creator = creator.add(BoardKey(key), value())
        try:
            return creator.create()
        except i.BlackboardCreateError as e:
            last = _reason(e)
            if last not in _TRANSIENT_CREATE:
                raise
            time.sleep(0.001)
    raise RuntimeError(
        f"cannot open {service_name(instance, leaf or board.leaf)}: still racing with another "
        f"process after {_OPEN_TRIES} tries: {last}"
    )


class BoardWriter:
    """The one writer of a board and its entry of the first free writer generation (as
    ``blackboard::writer``: a writer killed with SIGKILL keeps its entry, so each board has
    ``board.generations`` of them). Refused with RuntimeError while another live process
    writes the board."""

    def __init__(self, port_factory, board: BoardQos, value, what):
        i = iox2()
        self._writer = None
        for attempt in range(20):
            try:
                self._writer = port_factory.writer_builder().create()
                break
            except i.WriterCreateError as e:
                if _reason(e) != "ExceedsMaxSupportedWriters":
                    raise
                if attempt == 19:
                    raise RuntimeError(
                        f"the writer slot of {what} is held by a live process: only one process "
                        "may write it; stop that process, or use another source id"
                    ) from e
                port_factory.try_cleanup_dead_nodes()
                time.sleep(0.01)
        self.entries = None
        for g in range(board.generations):
            try:
                self.entries = [
                    self._writer.entry(BoardKey(g * board.per_generation + k), value)
                    for k in range(board.per_generation)
                ]
                break
            except i.EntryHandleMutError:
                continue
        if self.entries is None:
            raise RuntimeError(
                f"all {board.generations} writer generations of {what} are held by writers "
                "that were killed (iceoryx2 0.10 keeps a killed writer's entry); stop the "
                "processes that read it so the board is made anew"
            )

    def write(self, value, entry=0):
        """Copies ``value`` into the entry (lock-free; readers see it at once)."""
        self.entries[entry].update_with_copy(value)

    def delete(self):
        for e in self.entries or ():
            e.delete()
        if self._writer is not None:
            self._writer.delete()
        self.entries = self._writer = None


class BoardFollower:
    """Every entry of a board read, as ``blackboard::Follower`` reads them: one
    generation-counter check per entry when nothing moved, and a copy when it did.

    :meth:`poll` hands out the newest value written since the last poll (a value written
    again, as a lockstep plant rewrites a sample it waits on, is handed out again: the caller
    tells repeats by their identity). What is on the board when it is opened counts as read,
    except, with ``newest_is_new``, the entry whose ``identity(value)[1]`` (a stamp) is the
    newest: a lockstep plant waits on that sample; what dead writers left on the other
    generations is old. A value whose identity is ``(0, 0)`` is an entry's initial value and
    is never handed out."""

    def __init__(self, port_factory, board: BoardQos, value, identity, newest_is_new):
        self._reader = port_factory.reader_builder().create()
        self._value = value
        self._identity = identity
        self._entries = [self._reader.entry(BoardKey(k), value) for k in range(board.keys)]
        now = [e.get() for e in self._entries]
        newest = None
        if newest_is_new:
            stamps = [identity(v.decode_as(value))[1] for v in now]
            newest = max(range(len(stamps)), key=stamps.__getitem__)
        self._last = [None if k == newest else v for k, v in enumerate(now)]

    def poll(self):
        """The newest value written since the last poll, or None."""
        newest = None
        for k, entry in enumerate(self._entries):
            last = self._last[k]
            if last is not None and entry.is_up_to_date(last):
                continue
            got = entry.get()
            self._last[k] = got
            v = got.decode_as(self._value)
            if self._identity(v) != (0, 0):
                newest = v
        return newest

    def delete(self):
        self._entries = []
        if self._reader is not None:
            self._reader.delete()
        self._reader = None
