"""Unit tests of torqueloop_client that need no iceoryx2 and no plant (fakes stand in for the
ports): python3 -m unittest discover -s clients/python/tests (with clients/python/src on the
path; tests/tests/python_client.rs runs them)."""

import ctypes
import unittest

import torqueloop_client as tl
from torqueloop_client import controller as ctl
from torqueloop_client import layout_check


class FakeSample:
    """What a subscriber's receive() returns: a payload address and delete()."""

    def __init__(self, value):
        self.value = value
        self.payload_ptr = ctypes.addressof(value)
        self.deleted = False

    def delete(self):
        self.deleted = True


class FakeSubscriber:
    """``queue``: what is queued now; ``later``: what comes in after each drain, one list of
    samples per poll."""

    def __init__(self):
        self.queue = []
        self.later = []

    def receive(self):
        if self.queue:
            return self.queue.pop(0)
        if self.later:
            self.queue = self.later.pop(0)
        return None


class FakePublisher:
    def __init__(self):
        self.sent = []

    def send_copy(self, value):
        self.sent.append(type(value).copy_from(ctypes.addressof(value)))


def sample(seq, publish_ns, active_source=1):
    return tl.SensorSample(seq=seq, publish_ns=publish_ns, active_source=active_source)


class ControllerLogic(unittest.TestCase):
    def controller(self, **kw):
        c = tl.Controller("unit", **kw)
        c._subscriber = FakeSubscriber()
        c._publisher = FakePublisher()
        c._status = FakePublisher()
        return c

    def test_each_sample_is_answered_once_and_resends_are_ignored(self):
        c = self.controller()
        stats = ctl.RunStats()
        s0 = sample(0, 100)
        c._subscriber.queue = [FakeSample(s0)]
        got = c.poll(stats)
        self.assertEqual((got.seq, got.publish_ns), (0, 100))
        # The lockstep plant re-sends sample 0 (same seq, same publish_ns): not answered again.
        c._subscriber.queue = [FakeSample(sample(0, 100)), FakeSample(sample(0, 100))]
        self.assertIsNone(c.poll(stats))
        self.assertEqual(stats.resends_ignored, 1)
        # A restarted plant's seq 0 has another publish_ns: a new sample.
        c._subscriber.queue = [FakeSample(sample(0, 200))]
        self.assertIsNotNone(c.poll(stats))

    def test_the_newest_queued_sample_is_answered_and_every_sample_given_back(self):
        c = self.controller()
        queued = [FakeSample(sample(k, 10 + k)) for k in range(3)]
        c._subscriber.queue = list(queued)
        self.assertEqual(c.poll().seq, 2)
        self.assertTrue(all(s.deleted for s in queued))

    def test_samples_of_another_layout_version_are_refused(self):
        c = self.controller()
        stats = ctl.RunStats()
        old = sample(0, 1)
        old.layout_version = tl.LAYOUT_VERSION - 1
        c._subscriber.queue = [FakeSample(old)]
        self.assertIsNone(c.poll(stats))
        self.assertEqual(stats.version_refused, 1)

    def test_the_command_answers_the_seq_as_the_external_law_of_its_source(self):
        c = self.controller(source_id=3, standby=True)
        cmd = c.answer(sample(41, 5), [1.5, -0.5], error=[0.1, 0.2], receive_ns=7)
        sent = c._publisher.sent[0]
        for value in (cmd, sent):
            self.assertEqual(value.seq, 41)
            self.assertEqual(value.source_id, 3)
            self.assertEqual(value.variant, tl.EXTERNAL_VARIANT)
            self.assertEqual(value.flags, tl.CommandFlags.STANDBY)
            self.assertEqual(value.layout_version, tl.LAYOUT_VERSION)
            self.assertEqual(list(value.u), [1.5, -0.5])
            self.assertEqual(value.receive_ns, 7)
            self.assertGreaterEqual(value.send_ns, 7)
        status = c._status.sent[0]
        self.assertEqual((status.seq, status.source_id, status.gap), (41, 3, 0))
        self.assertEqual(list(status.error), [0.1, 0.2])
        c.answer(sample(43, 6), [0.0, 0.0])
        self.assertEqual(c._status.sent[1].gap, 2)
        with self.assertRaises(ValueError):
            c.answer(sample(44, 7), [1.0])

    def test_run_uses_t_equal_seq_times_ts_and_stops_after_the_cycles_asked(self):
        c = self.controller(period_s=0.01)
        c._subscriber.later = [[FakeSample(sample(k, 1 + k))] for k in range(5)]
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
        self.assertEqual([cmd.seq for cmd in c._publisher.sent], [0, 1, 2])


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
        self.assertEqual(list(c.theta_hat), [1.0] + [0.0] * 6)
        c.theta_hat = [2.0] * 7
        c.theta_hat = [3.0]
        self.assertEqual(list(c.theta_hat), [3.0] + [0.0] * 6)
        with self.assertRaises(AttributeError):
            c.sequence = 1
        with self.assertRaises(ValueError):
            c.u = [1.0, 2.0, 3.0]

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
            ["SensorSample.reserved: Python has this field, Rust does not"],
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
