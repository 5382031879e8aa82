"""iceoryx2 set-up as the Rust processes do it (``crates/io/proto/src/ipc.rs``): the instance's
configuration (file prefix ``tl_<instance>_``), nodes, and publish-subscribe services opened
or created with exactly the Rust side's limits."""

import time

from .constants import PubSubQos, prefix, service_name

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


def receive_latest(subscriber, payload):
    """Drains ``subscriber``; the newest payload (a copy), or None if nothing was queued."""
    latest = None
    sample = subscriber.receive()
    while sample is not None:
        latest = take(sample, payload)
        sample = subscriber.receive()
    return latest


def send(publisher, value):
    """Sends a copy of ``value`` (a loan, the bytes copied in, the send)."""
    publisher.send_copy(value)
