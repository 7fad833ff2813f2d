"""The fault-injecting bus: each fault does what it says, and the same seed injects the same."""

import can
import pytest

from twin.can.faults import Faults, FaultyBus


class Clock:
    now_s = 0.0

    def __call__(self):
        return self.now_s


@pytest.fixture
def wire():
    """A faulty sender and a receiver on one python-can virtual channel."""
    channel = f"faults-{id(object())}"
    inner, receiver = (can.Bus(interface="virtual", channel=channel) for _ in range(2))
    clock = Clock()
    made = []

    def make(**faults):
        made.append(FaultyBus(inner, Faults(**faults), clock))
        return made[-1]

    yield make, receiver, clock
    for bus in (*made, inner, receiver):
        bus.shutdown()


def send(bus, ids):
    for arbitration_id in ids:
        bus.send(can.Message(arbitration_id=arbitration_id, data=bytes(8), is_extended_id=False))


def received_ids(receiver):
    return [m.arbitration_id for m in iter(lambda: receiver.recv(0.0), None)]


def test_no_faults_pass_everything_in_order(wire):
    make, receiver, _ = wire
    send(make(), range(1, 50))
    assert received_ids(receiver) == list(range(1, 50))


def test_drop_and_duplicate(wire):
    make, receiver, _ = wire
    dropping = make(drop=1.0)
    send(dropping, [1, 2, 3])
    assert received_ids(receiver) == [] and dropping.counts["drop"] == 3
    assert all(type(n) is int for n in dropping.counts.values())  # for metrics.jsonl
    send(make(duplicate=1.0), [1, 2])
    assert received_ids(receiver) == [1, 1, 2, 2]


def test_reorder_swaps_a_frame_with_the_next(wire):
    make, receiver, _ = wire
    bus = make(reorder=0.5, seed=3)
    send(bus, range(1, 200))
    ids = received_ids(receiver)
    assert ids != sorted(ids)
    assert sorted(ids) == list(range(1, 200)) or sorted(ids) == list(range(1, 199))
    assert all(abs(i - k) <= 1 for k, i in enumerate(ids, start=1))


def test_delay_holds_a_frame_for_delay_s(wire):
    make, receiver, clock = wire
    bus = make(delay=1.0, delay_s=0.05)
    send(bus, [1])
    clock.now_s = 0.049
    assert bus.recv(0.0) is None and received_ids(receiver) == []
    clock.now_s = 0.05
    bus.recv(0.0)  # any send or receive releases what is due
    assert received_ids(receiver) == [1]


def test_corrupt_flips_exactly_one_data_bit(wire):
    make, receiver, _ = wire
    send(make(corrupt=1.0), [1] * 20)
    for message in iter(lambda: receiver.recv(0.0), None):
        assert sum(bin(byte).count("1") for byte in message.data) == 1


def test_the_same_seed_injects_the_same_faults(wire):
    make, receiver, _ = wire
    faults = {"drop": 0.1, "duplicate": 0.1, "reorder": 0.1, "seed": 7}
    runs = []
    for _ in range(2):
        send(make(**faults), range(1, 300))
        runs.append(received_ids(receiver))
    assert runs[0] == runs[1] and runs[0] != list(range(1, 300))


def test_probabilities_are_checked():
    with pytest.raises(ValueError, match="drop"):
        Faults(drop=1.5)
    with pytest.raises(ValueError, match="delay_s"):
        Faults(delay_s=-1)
