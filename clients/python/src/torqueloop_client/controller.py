"""An external controller: a control law written in Python that drives torqueloop's plant.

    from torqueloop_client import Controller

    def law(sample, t):            # t = seq · Ts, the plant's time base
        return [0.0] * sample.dof  # u (N·m) a joint; or an Output(u, error, theta_hat)

    with Controller("lab1") as c:  # instance; source id 1, variant "external"
        c.run(law)                 # until the plant stops

It speaks the hard path the Rust controller speaks, the blackboards: it reads the
``sensor`` board and writes its own ``command/<source>`` board (the plant reads the boards of
``ipc.sources``, 1…4 by default; iceoryx2 admits one writer per board, so a second controller
for the same source is refused). :meth:`Controller.open` opens them as the Rust controller
does and in the order that matters: the ``status`` publisher, then the ``sensor`` reader, then
the command board's writer LAST — a plant starts its loop as soon as a watched command board
has a writer and the sensor board a reader, and a lockstep plant ends the run when sample 0 is
not answered within ``ipc.lockstep_timeout_s`` (5 s), so nothing slow may come after that
writer. :meth:`Controller.run` answers each sample once: a lockstep plant writes the same
sample again every 50 ms while it waits, and those repeats (same seq and publish_ns) are
ignored.

A plant started by ``torqueloop run`` applies only the controllers it started itself;
``torqueloop run --controller external`` starts one that waits for this one.
"""

import os
import sys
import time
from dataclasses import dataclass

from . import ipc
from .constants import (
    COMMAND_BOARD,
    DEFAULT_INSTANCE,
    DEFAULT_PERIOD_S,
    DEFAULT_SOURCE_ID,
    EXTERNAL_VARIANT,
    LAYOUT_VERSION,
    MAX_PARAMS,
    SENSOR_BOARD,
    STATUS,
    CommandFlags,
    command_board,
    service_name,
)
from .wire import ControllerStatus, SensorSample, TorqueCommand


@dataclass
class Output:
    """What a law may return instead of a bare u: u, and optionally q̄ and θ̂ (reported in the
    command and the status; the recording keeps θ̂ from the status, or with the cycle when the
    controller publishes no status)."""

    u: list
    error: list = None
    theta_hat: list = None


@dataclass
class RunStats:
    """What :meth:`Controller.run` did."""

    #: Samples answered (commands sent).
    answered: int = 0
    #: Repeats of an already answered sample that were ignored (lockstep re-sends).
    resends_ignored: int = 0
    #: Samples of another layout version, never answered.
    version_refused: int = 0
    #: The first and the last seq answered (None: none).
    first_seq: int = None
    last_seq: int = None
    #: Samples whose active_source was not this controller's (commands the plant does not
    #: apply unless it is a standby that gets the loop).
    not_active: int = 0
    #: Why it returned: "cycles", "plant gone", "stopped".
    ended: str = ""
    #: Wall time of the loop (s).
    wall_s: float = 0.0


def _vector(values, n, what):
    v = [float(x) for x in values]
    if len(v) != n:
        raise ValueError(f"{what} must have {n} values (the sample's dof), got {len(v)}")
    return v


def _estimate(values):
    v = [float(x) for x in values]
    if len(v) > MAX_PARAMS:
        raise ValueError(f"theta_hat holds at most {MAX_PARAMS} values, got {len(v)}")
    return v


class Controller:
    """A controller process's ports on one instance, and the loop that answers the samples.

    ``source_id`` is the command source it speaks for (the plant applies
    ``ipc.active_source``, 1 by default); ``variant`` the number its commands carry
    (``EXTERNAL_VARIANT``, 255, shown as "external"); ``period_s`` the plant's
    ``loop.period_s`` (t = seq · period_s); ``standby`` flags its commands ``STANDBY`` (counted,
    not applied, while another source is active); ``publish_status`` publishes a
    ControllerStatus per answered sample on ``…/status`` for monitors. The node is named like
    the Rust controller's, ``torqueloop-controller/source-<id>``, so that the supervisor watches
    it and a second controller for the same source is refused.
    """

    def __init__(
        self,
        instance=DEFAULT_INSTANCE,
        *,
        source_id=DEFAULT_SOURCE_ID,
        variant=EXTERNAL_VARIANT,
        period_s=DEFAULT_PERIOD_S,
        standby=False,
        publish_status=True,
        node_name=None,
    ):
        self.instance = instance
        self.source_id = int(source_id)
        self.variant = int(variant)
        self.period_s = float(period_s)
        self.flags = int(CommandFlags.STANDBY) if standby else 0
        self.publish_status = publish_status
        self.node_name = node_name or f"torqueloop-controller/source-{self.source_id}"
        #: θ̂ sent with every command unless the law returns one (empty: no estimate).
        self.theta_hat = []
        self._node = None
        self._sensor = None
        self._samples = None
        self._command = None
        self._status = None
        self._last_key = None
        self._last_seq = None
        self._warned_version = False

    # -- ports ---------------------------------------------------------------------------

    def _refuse_a_second_controller(self):
        i = ipc.iox2()
        for state in i.Node.list(i.ServiceType.Ipc, ipc.config(self.instance)):
            if not isinstance(state, i.NodeState.Alive):
                continue
            details = state._0.details
            if details is not None and details.name.as_str() == self.node_name:
                raise RuntimeError(
                    f"a controller for source {self.source_id} already runs on instance "
                    f"`{self.instance}` ({self.node_name}, pid {details.process_id}): stop it, "
                    "or use another source id"
                )

    def open(self):
        """Opens the ports in the start-up order (idempotent); returns self."""
        if self._command is not None:
            return self
        self._refuse_a_second_controller()
        self._node = ipc.node(self.instance, self.node_name)
        # Monitors first: nothing the plant waits for.
        if self.publish_status:
            status = ipc.open_pubsub(self._node, self.instance, STATUS, ControllerStatus)
            self._status = status.publisher_builder().create()
        # The samples: the plant counts this reader.
        self._sensor = ipc.open_board(self._node, self.instance, SENSOR_BOARD, SensorSample)
        self._samples = ipc.BoardFollower(
            self._sensor,
            SENSOR_BOARD,
            SensorSample,
            lambda s: (s.seq, s.publish_ns),
            newest_is_new=True,
        )
        # LAST: with this writer the plant may start its loop at once.
        leaf = command_board(self.source_id)
        board = ipc.open_board(self._node, self.instance, COMMAND_BOARD, TorqueCommand, leaf)
        self._command = ipc.BoardWriter(
            board, COMMAND_BOARD, TorqueCommand, service_name(self.instance, leaf)
        )
        self._command_board = board
        return self

    def close(self):
        """Gives the ports back (the plant then sees no controller)."""
        for port in (self._command, self._samples, self._status):
            if port is not None:
                port.delete()
        self._command = self._samples = self._status = self._sensor = None
        self._command_board = None
        self._node = None

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()
        return False

    def plant_present(self):
        """Whether a plant writes the sensor board now."""
        return self._sensor is not None and self._sensor.dynamic_config.number_of_writers > 0

    # -- one sample ----------------------------------------------------------------------

    def poll(self, stats=None):
        """The newest sample not answered yet, or None. A repeat of the last one (a lockstep
        plant re-sends a sample every 50 ms while it waits) and a sample of another layout
        version return None."""
        sample = self._samples.poll()
        if sample is None:
            return None
        if sample.layout_version != LAYOUT_VERSION:
            if stats is not None:
                stats.version_refused += 1
            if not self._warned_version:
                self._warned_version = True
                print(
                    f"torqueloop_client: refusing samples of layout version "
                    f"{sample.layout_version} (this client speaks {LAYOUT_VERSION})",
                    file=sys.stderr,
                )
            return None
        key = (sample.seq, sample.publish_ns)
        if key == self._last_key:
            if stats is not None:
                stats.resends_ignored += 1
            return None
        self._last_key = key
        return sample

    def answer(self, sample, u, *, error=None, theta_hat=None, receive_ns=None):
        """Sends the command answering ``sample`` (its seq, this source, this variant), and
        the status if asked; returns the command."""
        receive_ns = ipc.monotonic_ns() if receive_ns is None else receive_ns
        theta = _estimate(self.theta_hat if theta_hat is None else theta_hat)
        dof = sample.dof
        cmd = TorqueCommand(
            source_id=self.source_id,
            seq=sample.seq,
            variant=self.variant,
            flags=self.flags,
            dof=dof,
            params=len(theta),
            u=_vector(u, dof, "u"),
            theta_hat=theta,
            receive_ns=receive_ns,
        )
        cmd.send_ns = ipc.monotonic_ns()
        self._command.write(cmd)
        if self._status is not None:
            gap = 0 if self._last_seq is None else max(0, sample.seq - self._last_seq)
            status = ControllerStatus(
                variant=self.variant,
                seq=sample.seq,
                source_id=self.source_id,
                gap=min(gap, 0xFFFFFFFF),
                compute_ns=cmd.send_ns - receive_ns,
                dof=dof,
                params=cmd.params,
                error=[0.0] * dof if error is None else _vector(error, dof, "error"),
                u=cmd.u,
                theta_hat=cmd.theta_hat,
            )
            ipc.send(self._status, status)
        self._last_seq = sample.seq
        return cmd

    # -- the loop ------------------------------------------------------------------------

    def run(self, law, *, cycles=None, startup_timeout_s=10.0, stop=None):
        """Answers every sample with ``law(sample, t)`` (t = seq · period_s) until ``cycles``
        samples were answered, the plant has gone (its sensor publisher left), or ``stop()``
        returns true. Raises TimeoutError when no plant appears within ``startup_timeout_s``.

        ``law`` returns u (two values, N·m) or an :class:`Output`. It runs on this thread: in
        realtime it has ``plant.deadline_fraction`` · Ts (1.25 ms by default) from the tick.
        """
        self.open()
        stats = RunStats()
        started = time.monotonic()
        plant_seen = False
        idle = 0
        idle_since = None
        next_look = 0.0
        while cycles is None or stats.answered < cycles:
            sample = self.poll(stats)
            if sample is None:
                idle += 1
                now = time.monotonic()
                if idle_since is None:
                    idle_since = now
                if now >= next_look:
                    next_look = now + 0.05
                    if stop is not None and stop():
                        stats.ended = "stopped"
                        break
                    if self.plant_present():
                        plant_seen = True
                    elif plant_seen:
                        stats.ended = "plant gone"
                        break
                    elif now - started > startup_timeout_s:
                        raise TimeoutError(
                            f"no plant wrote {service_name(self.instance, 'sensor')} "
                            f"within {startup_timeout_s} s: start torqueloop-plant with "
                            f"ipc.instance={self.instance} (or torqueloop run --controller "
                            "external)"
                        )
                # Spin while an answer may be due at once (lockstep), then give the core away.
                if idle % 64 == 0:
                    os.sched_yield()
                if now - idle_since > 0.002:
                    time.sleep(0.0001)
                continue
            idle = 0
            idle_since = None
            plant_seen = True
            receive_ns = ipc.monotonic_ns()
            if sample.active_source != self.source_id:
                stats.not_active += 1
            out = law(sample, sample.seq * self.period_s)
            if isinstance(out, Output):
                self.answer(
                    sample, out.u, error=out.error, theta_hat=out.theta_hat, receive_ns=receive_ns
                )
            else:
                self.answer(sample, out, receive_ns=receive_ns)
            if stats.first_seq is None:
                stats.first_seq = sample.seq
            stats.last_seq = sample.seq
            stats.answered += 1
            if stop is not None and stats.answered % 64 == 0 and stop():
                stats.ended = "stopped"
                break
        else:
            stats.ended = "cycles"
        stats.wall_s = time.monotonic() - started
        return stats
