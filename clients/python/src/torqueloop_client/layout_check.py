"""Checks this package's ctypes declarations against the layouts the Rust compiler reports.

    python3 -m torqueloop_client.layout_check FILE

FILE is the JSON of ``torqueloop_proto::layouts::to_json()`` (``tests/tests/python_client.rs``
writes it): every wire type's iceoryx2 type name, size, alignment and every field's name, type,
offset and size, and the protocol's constants. Each difference is printed on its own line,
naming the type and field (or constant); the exit status is 0 when everything matches, 1 when
something does not, 2 when FILE cannot be read.

Needs only the standard library (ctypes, json): no iceoryx2.
"""

import argparse
import ctypes
import json
import sys

from . import constants as _constants
from .wire import TYPES

_SIMPLE = {
    ctypes.c_uint8: "u8",
    ctypes.c_uint16: "u16",
    ctypes.c_uint32: "u32",
    ctypes.c_uint64: "u64",
    ctypes.c_int8: "i8",
    ctypes.c_int16: "i16",
    ctypes.c_int32: "i32",
    ctypes.c_int64: "i64",
    ctypes.c_float: "f32",
    ctypes.c_double: "f64",
    ctypes.c_bool: "bool",
}


def rust_type(ctype):
    """How Rust's ``core::any::type_name`` spells the type a ctypes type declares."""
    if isinstance(ctype, type) and issubclass(ctype, ctypes.Array):
        return f"[{rust_type(ctype._type_)}; {ctype._length_}]"
    for c, name in _SIMPLE.items():
        if ctype is c:
            return name
    # c_ulong and friends are aliases of the fixed-width types on a given platform.
    for c, name in _SIMPLE.items():
        if ctypes.sizeof(ctype) == ctypes.sizeof(c) and ctype._type_ == c._type_:
            return name
    return getattr(ctype, "__name__", repr(ctype))


def python_layout(cls):
    """A ctypes structure's layout in the JSON's terms."""
    return {
        "name": cls.__name__,
        "type_name": cls.type_name(),
        "size": ctypes.sizeof(cls),
        "align": ctypes.alignment(cls),
        "fields": [
            {
                "name": name,
                "type": rust_type(ctype),
                "offset": getattr(cls, name).offset,
                "size": getattr(cls, name).size,
            }
            for name, ctype in cls._fields_
        ],
    }


def compare(rust, types=None, python_constants=None):
    """The differences between the Rust description ``rust`` (the parsed JSON) and this
    package's declarations, one message each ("TorqueCommand.seq: offset: Rust 8, Python 16")."""
    types = TYPES if types is None else types
    if python_constants is None:
        python_constants = _constants.named_constants()
    problems = []
    version = rust.get("layout_version")
    if version is not None and version != _constants.LAYOUT_VERSION:
        problems.append(f"LAYOUT_VERSION: Rust {version}, Python {_constants.LAYOUT_VERSION}")
    seen = set()
    for rt in rust.get("types", []):
        name = rt["name"]
        seen.add(name)
        cls = types.get(name)
        if cls is None:
            problems.append(f"{name}: Rust has this wire type, Python declares none")
            continue
        pt = python_layout(cls)
        for key in ("type_name", "size", "align"):
            if rt[key] != pt[key]:
                problems.append(f"{name}: {key}: Rust {rt[key]!r}, Python {pt[key]!r}")
        python_fields = {f["name"]: f for f in pt["fields"]}
        rust_fields = [f["name"] for f in rt["fields"]]
        for rf in rt["fields"]:
            pf = python_fields.get(rf["name"])
            if pf is None:
                problems.append(f"{name}.{rf['name']}: Rust has this field, Python does not")
                continue
            for key in ("offset", "size", "type"):
                if rf[key] != pf[key]:
                    problems.append(
                        f"{name}.{rf['name']}: {key}: Rust {rf[key]!r}, Python {pf[key]!r}"
                    )
        for pf in pt["fields"]:
            if pf["name"] not in rust_fields:
                problems.append(f"{name}.{pf['name']}: Python has this field, Rust does not")
        order = [f for f in (f["name"] for f in pt["fields"]) if f in rust_fields]
        if order != [f for f in rust_fields if f in python_fields]:
            problems.append(f"{name}: fields in another order: Rust {rust_fields}, Python {order}")
    for name in types:
        if name not in seen and rust.get("types") is not None:
            problems.append(f"{name}: Python declares this wire type, Rust has none")
    for key, value in rust.get("constants", {}).items():
        if key not in python_constants:
            problems.append(f"constant {key}: Rust {value}, Python lacks it")
        elif python_constants[key] != value:
            problems.append(f"constant {key}: Rust {value}, Python {python_constants[key]}")
    if "constants" in rust:
        for key, value in python_constants.items():
            if key not in rust["constants"]:
                problems.append(f"constant {key}: Python {value}, Rust has none")
    return problems


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="python3 -m torqueloop_client.layout_check",
        description="Compare torqueloop_client's ctypes layouts and constants with the Rust ones.",
    )
    parser.add_argument("file", help="JSON of torqueloop_proto::layouts::to_json()")
    args = parser.parse_args(argv)
    try:
        with open(args.file, encoding="utf-8") as f:
            rust = json.load(f)
    except (OSError, ValueError) as e:
        print(f"layout_check: cannot read {args.file}: {e}", file=sys.stderr)
        return 2
    problems = compare(rust)
    if problems:
        for p in problems:
            print(f"MISMATCH {p}")
        print(
            f"layout_check: {len(problems)} mismatch(es) between the Rust wire types and "
            "torqueloop_client (fix src/torqueloop_client/wire.py or constants.py)",
            file=sys.stderr,
        )
        return 1
    fields = sum(len(t["fields"]) for t in rust.get("types", []))
    print(
        f"layout_check: {len(rust.get('types', []))} types, {fields} fields and "
        f"{len(rust.get('constants', {}))} constants match the Rust side"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
