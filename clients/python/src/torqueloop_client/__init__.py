"""torqueloop_client: talk to torqueloop's plant, controllers and supervisor from Python.

* :mod:`torqueloop_client.wire`: every wire type as a ctypes structure with its iceoryx2
  type name (``SensorSample``, ``TorqueCommand``, ``CycleRecord``, …);
* :mod:`torqueloop_client.constants`: LAYOUT_VERSION, flag bits, reject reasons, notice
  kinds, the services' QoS, ``service_name(instance, leaf)``, ``EXTERNAL_VARIANT``;
* :func:`watch_cycles`, :func:`watch_status`, :func:`watch_notices`: monitors;
* :class:`Controller`: an external controller's ports and loop (pub/sub hard path);
* ``python3 -m torqueloop_client.layout_check FILE``: checks the structures against the
  layouts the Rust compiler reports.

The wire types and constants need only ctypes; the monitors and the controller need the
iceoryx2 bindings of the Rust side's version (``pip install iceoryx2==0.10.0``), imported on
first use.
"""

from .constants import *  # noqa: F401,F403
from .wire import (  # noqa: F401
    TYPES,
    ControllerStatus,
    CycleRecord,
    HandoverRequest,
    HandoverResponse,
    SensorSample,
    SwapNotice,
    SwitchRequest,
    SwitchResponse,
    TorqueCommand,
    get_text,
    put_text,
)

__version__ = "0.1.0"

_LAZY = {
    "Controller": "controller",
    "Output": "controller",
    "RunStats": "controller",
    "watch_cycles": "watch",
    "watch_status": "watch",
    "watch_notices": "watch",
}


def __getattr__(name):
    # The iceoryx2-backed parts load on first use, so that the layouts and the layout check
    # work without the bindings installed.
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'torqueloop_client' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value
