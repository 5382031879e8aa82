"""Monitors: iterate over what a running loop publishes, without touching it.

    for record in watch_cycles("default"):
        print(record.seq, list(record.error[: record.dof]))

Each iterator opens its own node and a subscriber with the protocol's limits, yields copies
(safe to keep), and ends when its publishers leave (the plant stopped: ``until_gone``), after
``idle_timeout_s`` without a sample, after ``limit`` samples, or when the loop breaks. A
monitor never slows the loop down: the services drop a slow subscriber's oldest samples
(safe overflow; 16384 cycles of buffer for records and statuses).
"""

import os
import time

from . import ipc
from .constants import CYCLE, DEFAULT_INSTANCE, STATUS, SWAP_EVENTS
from .wire import ControllerStatus, CycleRecord, SwapNotice


def _watch(instance, qos, payload, *, until_gone, idle_timeout_s, limit, poll_s, node_name):
    node = ipc.node(instance, node_name or f"torqueloop-client-monitor-{qos.leaf}-{os.getpid()}")
    service = ipc.open_pubsub(node, instance, qos, payload)
    subscriber = service.subscriber_builder().create()
    seen_publisher = False
    yielded = 0
    last_sample = time.monotonic()
    try:
        while limit is None or yielded < limit:
            sample = subscriber.receive()
            if sample is not None:
                yield ipc.take(sample, payload)
                yielded += 1
                last_sample = time.monotonic()
                continue
            publishers = service.dynamic_config.number_of_publishers
            if publishers > 0:
                seen_publisher = True
            elif until_gone and seen_publisher and not subscriber.has_samples():
                return
            if idle_timeout_s is not None and time.monotonic() - last_sample > idle_timeout_s:
                return
            time.sleep(poll_s)
    finally:
        subscriber.delete()


def watch_cycles(
    instance=DEFAULT_INSTANCE,
    *,
    until_gone=True,
    idle_timeout_s=None,
    limit=None,
    poll_s=0.001,
    node_name=None,
):
    """The plant's CycleRecords of ``instance`` as they come (``torqueloop/<instance>/cycle``).

    Ends when the plant's record publisher has left (``until_gone``, once it was seen), after
    ``idle_timeout_s`` seconds without a record, or after ``limit`` records.
    """
    return _watch(
        instance,
        CYCLE,
        CycleRecord,
        until_gone=until_gone,
        idle_timeout_s=idle_timeout_s,
        limit=limit,
        poll_s=poll_s,
        node_name=node_name,
    )


def watch_status(
    instance=DEFAULT_INSTANCE,
    *,
    until_gone=True,
    idle_timeout_s=None,
    limit=None,
    poll_s=0.001,
    node_name=None,
):
    """The controllers' ControllerStatus samples of ``instance`` (``…/status``; one per cycle
    and controller, ``source_id`` says whose). Ends like :func:`watch_cycles`, when every
    status publisher has left."""
    return _watch(
        instance,
        STATUS,
        ControllerStatus,
        until_gone=until_gone,
        idle_timeout_s=idle_timeout_s,
        limit=limit,
        poll_s=poll_s,
        node_name=node_name,
    )


def watch_notices(
    instance=DEFAULT_INSTANCE,
    *,
    until_gone=True,
    idle_timeout_s=None,
    limit=None,
    poll_s=0.01,
    node_name=None,
):
    """Swap, handover and fallback notices (``…/swap-events``; each publisher keeps its last
    16 for a late subscriber). Ends like :func:`watch_cycles`."""
    return _watch(
        instance,
        SWAP_EVENTS,
        SwapNotice,
        until_gone=until_gone,
        idle_timeout_s=idle_timeout_s,
        limit=limit,
        poll_s=poll_s,
        node_name=node_name,
    )
