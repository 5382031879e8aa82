"""The numbers of torqueloop's wire protocol (docs/protocol.md), as the Rust side defines them.

Everything here mirrors ``crates/core/wire`` (``wire.rs``, ``flags.rs``), ``crates/io/proto``
(``services.rs``) and ``crates/core/control/src/law.rs``; ``python3 -m torqueloop_client.layout_check FILE`` compares it
with what the Rust code exports (``tests/tests/python_client.rs`` runs it), so it cannot drift
silently.
"""

from dataclasses import dataclass
from enum import IntEnum, IntFlag

__all__ = [
    "LAYOUT_VERSION", "MAX_JOINTS", "MAX_PARAMS", "SWITCH_TEXT", "SWITCH_MESSAGE", "NOTICE_MESSAGE",
    "U64_MAX", "NEXT_CYCLE", "NO_VARIANT", "EXTERNAL_VARIANT", "EXTERNAL_VARIANT_NAME",
    "VARIANTS", "DEFAULT_SOURCE_ID", "DEFAULT_ACTIVE_SOURCE", "DEFAULT_PERIOD_S",
    "DEFAULT_INSTANCE", "LOCKSTEP_RESEND_S", "DEFAULT_LOCKSTEP_TIMEOUT_S", "variant_name",
    "SensorStatus", "CommandFlags", "CycleFlags", "RejectReason", "NoticeKind",
    "sensor_status", "command_flags", "cycle_flags", "reject_reason", "notice_kind",
    "PubSubQos", "BoardQos", "RequestResponseQos", "CYCLE", "STATUS", "SWAP_EVENTS", "PUBSUB",
    "SENSOR_BOARD", "COMMAND_BOARD", "STATUS_BOARD", "BOARDS", "SWITCH", "HANDOVER",
    "REQUEST_RESPONSE", "service_name", "command_board", "status_board", "prefix",
    "named_constants",
]

#: Bumped on the Rust side whenever any layout changes; a peer of another version is refused.
LAYOUT_VERSION = 4
#: Joints a payload has room for: every joint vector holds 8, and ``dof`` says how many are
#: the arm's (the paper's has 2).
MAX_JOINTS = 8
#: Parameters a payload has room for (θ̂; ``params`` says how many are in use).
MAX_PARAMS = 88
#: Bytes of ``--set`` text a SwitchRequest carries.
SWITCH_TEXT = 2048
#: Bytes of message a SwitchResponse / HandoverResponse carries.
SWITCH_MESSAGE = 1024
#: Bytes of message a SwapNotice carries.
NOTICE_MESSAGE = 256

#: ``u64::MAX``: "at the next cycle" (``at_seq``), "refused" (``effective_seq``).
U64_MAX = (1 << 64) - 1
NEXT_CYCLE = U64_MAX
#: ``CycleRecord.variant`` of a cycle without an applied command.
NO_VARIANT = (1 << 32) - 1

#: The variant number reserved for a law outside torqueloop (``Variant::EXTERNAL_WIRE_ID``):
#: what an external controller puts in ``TorqueCommand.variant``; shown as "external".
EXTERNAL_VARIANT = 255
#: The name live lines and reports give it (``Variant::EXTERNAL_NAME``).
EXTERNAL_VARIANT_NAME = "external"
#: torqueloop's own laws by wire id (``Variant::ALL``; the index is the wire id).
VARIANTS = ("spsd", "spd", "spdhc", "spsd-exact", "spd-exact", "spdhc-exact", "de99")

#: Defaults a client needs (``crates/core/config``): this controller's source id and the source
#: the plant applies at start (``ipc.source_id``, ``ipc.active_source``), the period
#: (``loop.period_s``), the instance (``ipc.instance``).
DEFAULT_SOURCE_ID = 1
DEFAULT_ACTIVE_SOURCE = 1
DEFAULT_PERIOD_S = 0.0025
DEFAULT_INSTANCE = "default"
#: A lockstep plant publishes the sample again after this long without an answer
#: (``LOCKSTEP_RESEND_NS``): answer each (seq, publish_ns) once.
LOCKSTEP_RESEND_S = 0.05
#: A lockstep plant ends the run after this long without a valid command
#: (``ipc.lockstep_timeout_s``).
DEFAULT_LOCKSTEP_TIMEOUT_S = 5.0


def variant_name(wire_id):
    """The name to show for a variant number: a law's id, "external", or None."""
    if wire_id == EXTERNAL_VARIANT:
        return EXTERNAL_VARIANT_NAME
    if 0 <= wire_id < len(VARIANTS):
        return VARIANTS[wire_id]
    return None


class SensorStatus(IntFlag):
    """Bits of ``SensorSample.status``."""

    #: The clock is simulated (``plant.mode = "lockstep"``): sample_time_ns is k·Ts.
    LOCKSTEP = 1 << 0
    #: The previous period applied the safe (zero) torque.
    SAFE_TORQUE = 1 << 1
    #: The previous period reused a held torque.
    HELD = 1 << 2


class _Flags(IntFlag):
    """An IntFlag that prints its names: ``str(CycleFlags(9))`` is ``DEADLINE_MISSED|APPLIED``
    (Python 3.11's IntFlag prints ``9``); bits no name covers print as hex, none as ``0``. It
    is still the number everywhere else (``int()``, ``==``, ``&``, ``f"{x:d}"``)."""

    def __str__(self):
        value = int(self)
        names = [m.name for m in type(self) if m.value and value & m.value == m.value]
        known = 0
        for m in type(self):
            known |= m.value
        rest = value & ~known
        if rest:
            names.append(hex(rest))
        return "|".join(names) if names else "0"

    def __format__(self, spec):
        return format(str(self), spec) if spec == "" or spec[-1:] in "<>^s" else format(int(self), spec)


class CommandFlags(_Flags):
    """Bits of ``TorqueCommand.flags``."""

    #: Sent by a standby: while its source is not active the plant counts, never applies it.
    STANDBY = 1 << 0


class CycleFlags(_Flags):
    """Bits of ``CycleRecord.flags``."""

    DEADLINE_MISSED = 1 << 0
    HELD = 1 << 1
    SAFE_TORQUE = 1 << 2
    APPLIED = 1 << 3
    LOCKSTEP = 1 << 4
    HANDOVER = 1 << 5
    FALLBACK = 1 << 6


class RejectReason(_Flags):
    """Bits of ``CycleRecord.rejected``: why the commands seen in a cycle were refused."""

    #: Answered a newer seq than the plant's cycle.
    AHEAD = 1 << 0
    #: Its source is not the active one (and it is no standby).
    FOREIGN = 1 << 1
    #: u held NaN or ∞.
    NON_FINITE = 1 << 2
    #: Answered an older seq: it came after its own cycle's deadline.
    LATE = 1 << 3
    #: Its layout_version is not LAYOUT_VERSION.
    VERSION = 1 << 4
    #: Its source id is bound to another publisher (or its publisher to another id).
    IMPOSTOR = 1 << 5
    #: Its board's writer is not a process the plant is bound to (run key, expected pid).
    UNBOUND = 1 << 6
    #: Its ``dof`` is not the plant's arm's (or its ``params`` exceeds MAX_PARAMS).
    SHAPE = 1 << 7


class NoticeKind(IntEnum):
    """``SwapNotice.kind``."""

    SWAP = 0
    HANDOVER = 1
    FALLBACK = 2


# The Rust modules' names, for code that reads like the Rust side.
sensor_status = SensorStatus
command_flags = CommandFlags
cycle_flags = CycleFlags
reject_reason = RejectReason
notice_kind = NoticeKind


@dataclass(frozen=True)
class PubSubQos:
    """The limits of one publish-subscribe service (``services::PubSubQos``).

    iceoryx2 refuses to open a service whose limits differ from the ones it was created with,
    and whoever comes first creates it: every process must use exactly these.
    """

    leaf: str
    max_publishers: int
    max_subscribers: int
    max_nodes: int
    subscriber_buffer: int
    history: int
    safe_overflow: bool


@dataclass(frozen=True)
class BoardQos:
    """The limits of one blackboard service of the hard path (``services::BoardQos``): u64 keys
    ``0 … generations · per_generation − 1``, every entry starting as the all-zero value.

    As for publish-subscribe, whoever comes first creates the board and every process must use
    exactly these limits. A writer killed with SIGKILL keeps its entry (iceoryx2 0.10), so a new
    writer takes the first free of ``generations`` sets of entries.
    """

    leaf: str
    max_readers: int
    max_nodes: int
    generations: int
    per_generation: int

    @property
    def keys(self):
        """Keys on the board."""
        return self.generations * self.per_generation


@dataclass(frozen=True)
class RequestResponseQos:
    """The limits of one request-response service."""

    leaf: str
    max_servers: int
    max_clients: int


LOG_BUFFER = 16384
MAX_CONTROLLERS = 4
MAX_SUBSCRIBERS = 8
MAX_NODES = 16
NOTICE_BUFFER = 64
NOTICE_HISTORY = 16
MAX_CLIENTS = 8
MAX_SWITCH_SERVERS = 4
MAX_HANDOVER_SERVERS = 1

#: ``cycle``: the plant's recorder publishes a CycleRecord per cycle.
CYCLE = PubSubQos("cycle", 1, MAX_SUBSCRIBERS, MAX_NODES, LOG_BUFFER, 0, True)
#: ``status``: each controller publishes a ControllerStatus per cycle.
STATUS = PubSubQos(
    "status", MAX_CONTROLLERS, MAX_SUBSCRIBERS, MAX_NODES, LOG_BUFFER, 0, True
)
#: ``swap-events``: controllers and the plant publish SwapNotices (16 kept for late subscribers).
SWAP_EVENTS = PubSubQos(
    "swap-events",
    MAX_CONTROLLERS + 1,
    MAX_SUBSCRIBERS,
    MAX_NODES,
    NOTICE_BUFFER,
    NOTICE_HISTORY,
    True,
)
#: Every publish-subscribe service by leaf: the fan-out to monitors.
PUBSUB = {q.leaf: q for q in (CYCLE, STATUS, SWAP_EVENTS)}

#: Writer generations of every board.
BOARD_GENERATIONS = 8
#: ``sensor``: the plant writes (its one writer); controllers and monitors read.
SENSOR_BOARD = BoardQos("sensor", MAX_SUBSCRIBERS, MAX_NODES, BOARD_GENERATIONS, 1)
#: ``command/<source>``: that source's controller writes; the plant reads.
COMMAND_BOARD = BoardQos("command/<source>", 4, MAX_NODES, BOARD_GENERATIONS, 1)
#: ``status/<source>``: that source's controller writes its status by ``seq % 2``; standbys read.
STATUS_BOARD = BoardQos("status/<source>", MAX_SUBSCRIBERS, MAX_NODES, BOARD_GENERATIONS, 2)
#: Every board by the first part of its leaf (``sensor``, ``command``, ``status``).
BOARDS = {q.leaf.split("/")[0]: q for q in (SENSOR_BOARD, COMMAND_BOARD, STATUS_BOARD)}

#: ``switch``: SwitchRequest → SwitchResponse, served by the controllers.
SWITCH = RequestResponseQos("switch", MAX_SWITCH_SERVERS, MAX_CLIENTS)
#: ``handover``: HandoverRequest → HandoverResponse, served by the plant.
HANDOVER = RequestResponseQos("handover", MAX_HANDOVER_SERVERS, MAX_CLIENTS)
REQUEST_RESPONSE = {q.leaf: q for q in (SWITCH, HANDOVER)}


def service_name(instance, leaf):
    """``torqueloop/<instance>/<leaf>``."""
    return f"torqueloop/{instance}/{leaf}"


def command_board(source):
    """The leaf of source ``source``'s command board: ``command/<source>``."""
    return f"command/{int(source)}"


def status_board(source):
    """The leaf of source ``source``'s status board: ``status/<source>``."""
    return f"status/{int(source)}"


def prefix(instance):
    """The iceoryx2 ``global.prefix`` of an instance: every file of it starts with this."""
    return f"tl_{instance}_"


def named_constants():
    """Every number above under the names ``layouts::constants()`` gives them on the Rust side
    (and ``variants.<id>`` for the variant numbers)."""
    c = {
        "LAYOUT_VERSION": LAYOUT_VERSION,
        "MAX_JOINTS": MAX_JOINTS,
        "MAX_PARAMS": MAX_PARAMS,
        "SWITCH_TEXT": SWITCH_TEXT,
        "SWITCH_MESSAGE": SWITCH_MESSAGE,
        "NOTICE_MESSAGE": NOTICE_MESSAGE,
    }
    for group, flags in (
        ("sensor_status", SensorStatus),
        ("command_flags", CommandFlags),
        ("cycle_flags", CycleFlags),
        ("reject_reason", RejectReason),
        ("notice_kind", NoticeKind),
    ):
        for member in flags:
            c[f"{group}.{member.name}"] = int(member)
    for q in PUBSUB.values():
        for limit in (
            "max_publishers",
            "max_subscribers",
            "max_nodes",
            "subscriber_buffer",
            "history",
            "safe_overflow",
        ):
            c[f"services.{q.leaf}.{limit}"] = int(getattr(q, limit))
    for name, q in BOARDS.items():
        for limit in ("max_readers", "max_nodes", "generations", "per_generation"):
            c[f"boards.{name}.{limit}"] = int(getattr(q, limit))
    for q in REQUEST_RESPONSE.values():
        c[f"services.{q.leaf}.max_servers"] = q.max_servers
        c[f"services.{q.leaf}.max_clients"] = q.max_clients
    for wire_id, name in enumerate(VARIANTS):
        c[f"variants.{name}"] = wire_id
    c[f"variants.{EXTERNAL_VARIANT_NAME}"] = EXTERNAL_VARIANT
    return c
