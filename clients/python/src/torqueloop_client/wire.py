"""The wire types of ``crates/core/wire/src/wire.rs`` as ctypes structures.

Each is ``#[repr(C)]`` little-endian on the Rust side, 8-byte aligned and without padding;
iceoryx2 matches a service's payload by ``type_name()``, size and alignment, so these
declarations must match the Rust ones byte for byte. They are checked, not trusted:
``python3 -m torqueloop_client.layout_check FILE`` compares them with the layouts the Rust
compiler reports (``torqueloop_proto::layouts::to_json``).

The structures need only ctypes; iceoryx2 is imported by the modules that open services.
"""

import ctypes

from .constants import (
    LAYOUT_VERSION,
    MAX_JOINTS,
    MAX_PARAMS,
    NOTICE_MESSAGE,
    SWITCH_MESSAGE,
    SWITCH_TEXT,
    U64_MAX,
)

u32 = ctypes.c_uint32
u64 = ctypes.c_uint64
f64 = ctypes.c_double
#: A joint vector: room for MAX_JOINTS, the payload's ``dof`` in use.
Joints = f64 * MAX_JOINTS
#: A parameter vector: room for MAX_PARAMS, the payload's ``params`` in use.
Params = f64 * MAX_PARAMS


class WireStruct(ctypes.LittleEndianStructure):
    """A torqueloop payload: ``type_name()`` is the iceoryx2 type name of the Rust type.

    Keyword arguments set fields (an array from any sequence, zero-filled past its end);
    ``layout_version`` defaults to ``LAYOUT_VERSION``. Setting a name that is no field raises
    AttributeError (a typo would otherwise go unnoticed).
    """

    _type_name_ = ""

    def __init__(self, **fields):
        super().__init__()
        self.layout_version = LAYOUT_VERSION
        for name, value in fields.items():
            setattr(self, name, value)

    def __setattr__(self, name, value):
        current = getattr(type(self), name, None)
        if isinstance(current, property) or not hasattr(self, name):
            raise AttributeError(f"{type(self).__name__} has no field {name!r}")
        field = getattr(self, name)
        if isinstance(field, ctypes.Array) and not isinstance(value, ctypes.Array):
            values = list(value)
            if len(values) > len(field):
                raise ValueError(
                    f"{type(self).__name__}.{name} holds {len(field)} values, got {len(values)}"
                )
            values += [0] * (len(field) - len(values))
            for i, v in enumerate(values):
                field[i] = v
            return
        super().__setattr__(name, value)

    @classmethod
    def type_name(cls):
        """The iceoryx2 type name (``#[type_name(...)]`` of the Rust type)."""
        return cls._type_name_

    @classmethod
    def copy_from(cls, address):
        """A copy of the value at ``address`` (a sample's ``payload_ptr``): safe to keep after
        the sample is released."""
        return cls.from_buffer_copy(ctypes.string_at(address, ctypes.sizeof(cls)))

    def to_dict(self):
        """The fields as plain Python values (arrays as lists)."""
        out = {}
        for name, _ in self._fields_:
            v = getattr(self, name)
            out[name] = list(v) if isinstance(v, ctypes.Array) else v
        return out

    def __repr__(self):
        # Byte arrays (texts) are left out: get_text reads them.
        shown = (
            f"{k}={v!r}"
            for k, v in self.to_dict().items()
            if not isinstance(v, list) or len(v) <= MAX_PARAMS
        )
        fields = ", ".join(shown)
        return f"{type(self).__name__}({fields})"


class SensorSample(WireStruct):
    """Sample k from the board, plant → controller (168 bytes). ``q[:dof]``, ``dq[:dof]``."""

    _type_name_ = "torqueloop::SensorSample"
    _fields_ = [
        ("layout_version", u32),
        ("status", u32),
        ("seq", u64),
        ("sample_time_ns", u64),
        ("publish_ns", u64),
        ("active_source", u32),
        ("dof", u32),
        ("q", Joints),
        ("dq", Joints),
    ]


class TorqueCommand(WireStruct):
    """The torque command for one sample, controller → plant (816 bytes). Its ``dof`` must be
    the sample's (the plant refuses another as SHAPE)."""

    _type_name_ = "torqueloop::TorqueCommand"
    _fields_ = [
        ("layout_version", u32),
        ("source_id", u32),
        ("seq", u64),
        ("variant", u32),
        ("flags", u32),
        ("receive_ns", u64),
        ("send_ns", u64),
        ("dof", u32),
        ("params", u32),
        ("u", Joints),
        ("theta_hat", Params),
    ]


class CycleRecord(WireStruct):
    """What the plant did in cycle k, plant → supervisor and monitors (1056 bytes)."""

    _type_name_ = "torqueloop::CycleRecord"
    _fields_ = [
        ("layout_version", u32),
        ("flags", u32),
        ("seq", u64),
        ("ideal_tick_ns", u64),
        ("actual_tick_ns", u64),
        ("sample_publish_ns", u64),
        ("command_arrival_ns", u64),
        ("controller_receive_ns", u64),
        ("controller_send_ns", u64),
        ("active_source", u32),
        ("variant", u32),
        ("rejected", u32),
        ("rejected_count", u32),
        ("saturated", u32),
        ("standby_commands", u32),
        ("dof", u32),
        ("params", u32),
        ("q", Joints),
        ("error", Joints),
        ("u", Joints),
        ("tau", Joints),
        ("theta_hat", Params),
    ]


class ControllerStatus(WireStruct):
    """A controller's view of cycle k, controller → supervisor and monitors (872 bytes)."""

    _type_name_ = "torqueloop::ControllerStatus"
    _fields_ = [
        ("layout_version", u32),
        ("variant", u32),
        ("seq", u64),
        ("source_id", u32),
        # Seqs since the previous sample this controller stepped on (1: none missed; 0 first).
        ("gap", u32),
        ("compute_ns", u64),
        ("dof", u32),
        ("params", u32),
        ("error", Joints),
        ("u", Joints),
        ("theta_hat", Params),
    ]


class SwitchRequest(WireStruct):
    """A request to swap the controller's law (2072 bytes)."""

    _type_name_ = "torqueloop::SwitchRequest"
    _fields_ = [
        ("layout_version", u32),
        ("variant", u32),
        ("at_seq", u64),
        ("blend_cycles", u32),
        ("overrides_len", u32),
        ("overrides", ctypes.c_uint8 * SWITCH_TEXT),
    ]

    def __init__(self, **fields):
        fields.setdefault("at_seq", U64_MAX)
        super().__init__(**fields)


class SwitchResponse(WireStruct):
    """The controller's answer to a SwitchRequest (1128 bytes)."""

    _type_name_ = "torqueloop::SwitchResponse"
    _fields_ = [
        ("layout_version", u32),
        ("accepted", u32),
        ("requested_seq", u64),
        ("effective_seq", u64),
        ("latency_ns", u64),
        ("bump", Joints),
        ("message_len", u32),
        ("dof", u32),
        ("message", ctypes.c_uint8 * SWITCH_MESSAGE),
    ]


class HandoverRequest(WireStruct):
    """A request to hand the loop to another controller process (40 bytes).

    A plant bound to a run key (``torqueloop run``) needs ``standby_pid`` (the process to hand
    over to) and ``owner_token`` (the first 16 bytes of SHA-256 of
    ``"torqueloop-owner:" + key_hex``, see docs/protocol.md).
    """

    _type_name_ = "torqueloop::HandoverRequest"
    _fields_ = [
        ("layout_version", u32),
        ("to_source", u32),
        ("at_seq", u64),
        ("window_cycles", u32),
        ("standby_pid", u32),
        ("owner_token", ctypes.c_uint8 * 16),
    ]

    def __init__(self, **fields):
        fields.setdefault("at_seq", U64_MAX)
        fields.setdefault("window_cycles", 400)
        super().__init__(**fields)


class HandoverResponse(WireStruct):
    """The plant's answer to a HandoverRequest (1136 bytes)."""

    _type_name_ = "torqueloop::HandoverResponse"
    _fields_ = [
        ("layout_version", u32),
        ("accepted", u32),
        ("requested_seq", u64),
        ("effective_seq", u64),
        ("from_source", u32),
        ("to_source", u32),
        ("latency_ns", u64),
        ("bump", Joints),
        ("message_len", u32),
        ("dof", u32),
        ("message", ctypes.c_uint8 * SWITCH_MESSAGE),
    ]


class SwapNotice(WireStruct):
    """One swap, handover or fallback as it happened (384 bytes)."""

    _type_name_ = "torqueloop::SwapNotice"
    _fields_ = [
        ("layout_version", u32),
        ("kind", u32),
        ("requested_seq", u64),
        ("effective_seq", u64),
        ("latency_ns", u64),
        ("variant", u32),
        ("accepted", u32),
        ("from_source", u32),
        ("to_source", u32),
        ("dof", u32),
        ("reserved", u32),
        ("bump", Joints),
        ("message_len", u32),
        # A swap's blend length in cycles (0 otherwise).
        ("blend_cycles", u32),
        ("message", ctypes.c_uint8 * NOTICE_MESSAGE),
    ]


#: Every wire type by its Rust name.
TYPES = {
    t.__name__: t
    for t in (
        SensorSample,
        TorqueCommand,
        CycleRecord,
        ControllerStatus,
        SwitchRequest,
        SwitchResponse,
        HandoverRequest,
        HandoverResponse,
        SwapNotice,
    )
}


def put_text(buf, text):
    """Copies ``text`` (UTF-8, cut at a character boundary if too long) into the byte array
    ``buf``; returns the bytes used (for the ``*_len`` field)."""
    data = text.encode("utf-8")
    n = min(len(data), len(buf))
    while n > 0 and n < len(data) and (data[n] & 0xC0) == 0x80:
        n -= 1
    ctypes.memmove(buf, data, n)
    return n


def get_text(buf, length):
    """The text of ``buf[:length]`` (invalid UTF-8 replaced)."""
    n = max(0, min(int(length), len(buf)))
    return bytes(buf[:n]).decode("utf-8", errors="replace")
