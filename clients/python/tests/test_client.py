"""Unit tests of torqueloop_client that need no iceoryx2 and no plant (fakes stand in for the
ports): python3 -m unittest discover -s clients/python/tests (with clients/python/src on the
path; tests/tests/python_client.rs runs them)."""

import ctypes
import unittest

import torqueloop_client as tl
from torqueloop_client import controller as ctl
from torqueloop_client import ipc
from torqueloop_client import layout_check


class FakeSamples:
    """What ``ipc.BoardFollower`` hands out: ``queue`` holds what each poll returns next."""

    def __init__(self):
        self.queue = []

    def poll(self):
        return self.queue.pop(0) if self.queue else None


class FakeWriter:
    """A board writer: keeps every value written."""

    def __init__(self):
        self.sent = []

    def write(self, value):
        self.sent.append(type(value).copy_from(ctypes.addressof(value)))


class FakePublisher:
    def __init__(self):
        self.sent = []

    def send_copy(self, value):
        self.sent.append(type(value).copy_from(ctypes.addressof(value)))


class FakeValue:
    """iceoryx2's BlackboardValue: the bytes and the generation they were read at."""

    def __init__(self, value, generation):
        self.data = bytes(value)
        self.generation = generation

    def decode_as(self, ct_type):
        return ct_type.from_buffer_copy(self.data)


class FakeEntry:
    """One board entry: ``write`` moves its generation counter, as iceoryx2's does."""

    def __init__(self, value):
        self.value = value
        self.generation = 0

    def write(self, value):
        self.value = value
        self.generation += 1

    def get(self):
        return FakeValue(self.value, self.generation)

    def is_up_to_date(self, v):
        return v.generation == self.generation


class FakeBoard:
    """A port factory whose reader's entries are ``entries`` (by key)."""

    def __init__(self, entries):
        self.entries = entries

    def reader_builder(self):
        return self

    def create(self):
        return self

    def entry(self, key, _value):
        return self.entries[key.value]


def sample(seq, publish_ns, active_source=1, dof=2):
    return tl.SensorSample(seq=seq, publish_ns=publish_ns, active_source=active_source, dof=dof)


class ControllerLogic(unittest.TestCase):
    def controller(self, **kw):
        c = tl.Controller("unit", **kw)
        c._samples = FakeSamples()
        c._command = FakeWriter()
        c._status = FakePublisher()
        return c

    def test_each_sample_is_answered_once_and_resends_are_ignored(self):
        c = self.controller()
        stats = ctl.RunStats()
        c._samples.queue = [sample(0, 100)]
        got = c.poll(stats)
        self.assertEqual((got.seq, got.publish_ns), (0, 100))
        # The lockstep plant writes sample 0 again (same seq, same publish_ns): not answered.
        c._samples.queue = [sample(0, 100)]
        self.assertIsNone(c.poll(stats))
        self.assertEqual(stats.resends_ignored, 1)
        # A restarted plant's seq 0 has another publish_ns: a new sample.
        c._samples.queue = [sample(0, 200)]
        self.assertIsNotNone(c.poll(stats))

    def test_the_board_follower_skips_what_dead_plants_left_and_hands_out_each_write(self):
        sb = tl.SENSOR_BOARD
        entries = [FakeEntry(tl.SensorSample()) for _ in range(sb.keys)]
        # Generation 2: a plant killed long ago; generation 5: the live one, waiting on seq 7.
        entries[2].write(sample(90, 1_000))
        entries[5].write(sample(7, 5_000))
        follow = ipc.BoardFollower(
            FakeBoard(entries), sb, tl.SensorSample, lambda s: (s.seq, s.publish_ns), True
        )
        got = follow.poll()
        self.assertEqual((got.seq, got.publish_ns), (7, 5_000), "the live plant's sample")
        self.assertIsNone(follow.poll(), "nothing written since")
        entries[5].write(sample(7, 5_000))
        self.assertEqual(follow.poll().seq, 7, "a rewrite is handed out; the caller drops it")
        entries[5].write(sample(8, 5_002))
        self.assertEqual(follow.poll().seq, 8)
        # A new plant takes a free generation; its first sample is new.
        entries[0].write(sample(0, 9_000))
        self.assertEqual(follow.poll().publish_ns, 9_000)
        # With no plant yet the initial values are never handed out.
        empty = [FakeEntry(tl.SensorSample()) for _ in range(sb.keys)]
        follow = ipc.BoardFollower(
            FakeBoard(empty), sb, tl.SensorSample, lambda s: (s.seq, s.publish_ns), True
        )
        self.assertIsNone(follow.poll())

    def test_samples_of_another_layout_version_are_refused(self):
        c = self.controller()
        stats = ctl.RunStats()
        old = sample(0, 1)
        old.layout_version = tl.LAYOUT_VERSION - 1
        c._samples.queue = [old]
        self.assertIsNone(c.poll(stats))
        self.assertEqual(stats.version_refused, 1)

    def test_the_command_answers_the_seq_as_the_external_law_of_its_source(self):
        c = self.controller(source_id=3, standby=True)
        cmd = c.answer(sample(41, 5), [1.5, -0.5], error=[0.1, 0.2], receive_ns=7)
        sent = c._command.sent[0]
        for value in (cmd, sent):
            self.assertEqual(value.seq, 41)
            self.assertEqual(value.source_id, 3)
            self.assertEqual(value.variant, tl.EXTERNAL_VARIANT)
            self.assertEqual(value.flags, tl.CommandFlags.STANDBY)
            self.assertEqual(value.layout_version, tl.LAYOUT_VERSION)
            self.assertEqual(list(value.u[: value.dof]), [1.5, -0.5])
            self.assertEqual((value.dof, value.params), (2, 0), "no estimate")
            self.assertEqual(list(value.u[2:]), [0.0] * (tl.MAX_JOINTS - 2))
            self.assertEqual(value.receive_ns, 7)
            self.assertGreaterEqual(value.send_ns, 7)
        status = c._status.sent[0]
        self.assertEqual((status.seq, status.source_id, status.gap), (41, 3, 0))
        self.assertEqual(list(status.error[: status.dof]), [0.1, 0.2])
        c.answer(sample(43, 6), [0.0, 0.0])
        self.assertEqual(c._status.sent[1].gap, 2)
        with self.assertRaises(ValueError):
            c.answer(sample(44, 7), [1.0])
        # A six-joint arm's sample is answered with six torques.
        six = c.answer(sample(45, 8, dof=6), [1.0] * 6, theta_hat=[0.5] * 66)
        self.assertEqual((six.dof, six.params), (6, 66))

    def test_run_uses_t_equal_seq_times_ts_and_stops_after_the_cycles_asked(self):
        c = self.controller(period_s=0.01)
        c._samples.queue = [sample(k, 1 + k) for k in range(5)]
        c.open = lambda: c  # the fakes are the ports
        c.plant_present = lambda: True
        times = []

        def law(s, t):
            times.append(t)
            return tl.Output(u=[0.0, 0.0])

        stats = c.run(law, cycles=3)
        self.assertEqual(stats.answered, 3)
        self.assertEqual(stats.ended, "cycles")
        self.assertEqual(times, [0.0, 0.01, 0.02])
        self.assertEqual([cmd.seq for cmd in c._command.sent], [0, 1, 2])


class Wire(unittest.TestCase):
    def test_text_fields_round_trip_and_cut_at_a_character_boundary(self):
        n = tl.SwapNotice()
        n.message_len = tl.put_text(n.message, "é" * 200)
        self.assertEqual(n.message_len, 256)
        self.assertEqual(tl.get_text(n.message, n.message_len), "é" * 128)
        two = (ctypes.c_uint8 * 2)()
        self.assertEqual(tl.put_text(two, "aé"), 1, "é takes 2 bytes: it does not fit")

    def test_arrays_take_sequences_and_unknown_fields_are_refused(self):
        c = tl.TorqueCommand(u=[1.0, 2.0], theta_hat=[1.0])
        self.assertEqual(list(c.theta_hat), [1.0] + [0.0] * (tl.MAX_PARAMS - 1))
        c.theta_hat = [2.0] * tl.MAX_PARAMS
        c.theta_hat = [3.0]
        self.assertEqual(list(c.theta_hat), [3.0] + [0.0] * (tl.MAX_PARAMS - 1))
        with self.assertRaises(AttributeError):
            c.sequence = 1
        with self.assertRaises(ValueError):
            c.u = [1.0] * (tl.MAX_JOINTS + 1)

    def test_defaults_follow_the_rust_ones(self):
        self.assertEqual(tl.SwitchRequest().at_seq, tl.NEXT_CYCLE)
        self.assertEqual(tl.HandoverRequest().window_cycles, 400)
        self.assertEqual(tl.CycleRecord().layout_version, tl.LAYOUT_VERSION)
        self.assertEqual(tl.variant_name(255), "external")
        self.assertEqual(tl.variant_name(1), "spd")
        self.assertIsNone(tl.variant_name(7))

    def test_the_checker_reads_its_own_layouts_as_matching(self):
        own = {
            "layout_version": tl.LAYOUT_VERSION,
            "types": [layout_check.python_layout(t) for t in tl.TYPES.values()],
            "constants": tl.named_constants(),
        }
        self.assertEqual(layout_check.compare(own), [])
        own["types"][0]["fields"].pop()
        self.assertEqual(
            layout_check.compare(own),
            ["SensorSample.dq: Python has this field, Rust does not"],
        )


if __name__ == "__main__":
    unittest.main()


class FlagNames(unittest.TestCase):
    """A record's flags print as names, as the Rust side's text does."""

    def test_flags_print_their_names_and_stay_numbers(self):
        self.assertEqual(str(tl.CycleFlags(8)), "APPLIED")
        self.assertEqual(str(tl.CycleFlags(9)), "DEADLINE_MISSED|APPLIED")
        self.assertEqual(f"{tl.CycleFlags(1 << 3 | 1 << 4)}", "APPLIED|LOCKSTEP")
        self.assertEqual(str(tl.CycleFlags(0)), "0")
        self.assertEqual(str(tl.CycleFlags(1 << 3 | 1 << 12)), "APPLIED|0x1000")
        self.assertEqual(str(tl.RejectReason(1 << 3 | 1 << 5)), "LATE|IMPOSTOR")
        self.assertEqual(str(tl.CommandFlags.STANDBY), "STANDBY")
        self.assertEqual(int(tl.CycleFlags(9)), 9)
        self.assertEqual(f"{tl.CycleFlags(9):d}", "9")
        self.assertEqual(f"{tl.CycleFlags(9):04x}", "0009")
        self.assertTrue(tl.CycleFlags(9) & tl.CycleFlags.APPLIED)
