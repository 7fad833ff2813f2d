"""The bus model: frame lengths, arbitration by id, delivery times, load."""

import can
import pytest

from twin.can.bus import SimulatedBus, frame_bits


def frame(arbitration_id, n=8):
    return can.Message(arbitration_id=arbitration_id, data=bytes(n), is_extended_id=False)


@pytest.fixture
def bus():
    bus = SimulatedBus()
    nodes = [bus.attach(), bus.attach()]
    monitor = can.BufferedReader()
    bus.listeners.append(monitor)
    yield bus, nodes, monitor
    for node in nodes:
        node.shutdown()


def drain(node):
    """What a node (or the listener) has received so far."""
    receive = node.get_message if isinstance(node, can.BufferedReader) else node.recv
    return list(iter(lambda: receive(0.0), None))


def test_worst_case_frame_lengths():
    assert [frame_bits(n) for n in (0, 1, 4, 6, 8)] == [55, 65, 95, 115, 135]
    with pytest.raises(ValueError):
        frame_bits(9)


def test_frames_arrive_back_to_back_when_their_last_bit_is_out(bus):
    bus, (a, b), monitor = bus
    for _ in range(3):
        a.send(frame(0x201))
    bus.advance(0.000134)
    assert drain(b) == []
    bus.advance(0.001)
    received = drain(b)
    assert [m.timestamp for m in received] == pytest.approx([135e-6, 270e-6, 405e-6])
    assert drain(a) == []  # a node does not receive its own frames
    assert len(drain(monitor)) == 3
    assert bus.stats.frames == 3 and bus.stats.busy_s == pytest.approx(405e-6)


def test_the_lowest_id_wins_arbitration_without_preempting_the_frame_on_the_wire(bus):
    bus, (a, b), monitor = bus
    a.send(frame(0x201))
    bus.advance(0.0001)  # 0x201 is on the wire
    for _ in range(2):
        a.send(frame(0x201))
    b.send(frame(0x100))
    b.send(frame(0x020, 4))
    bus.advance(0.01)
    received = drain(monitor)
    assert [m.arbitration_id for m in received] == [0x201, 0x020, 0x100, 0x201, 0x201]
    ends = [135e-6, 135e-6 + 95e-6, 135e-6 + 95e-6 + 135e-6]
    assert [m.timestamp for m in received[:3]] == pytest.approx(ends)
    assert bus.stats.max_wait_s[0x201] == pytest.approx(ends[2] + 135e-6 - 0.0001)


def test_a_frame_queued_later_does_not_take_an_earlier_slot(bus):
    bus, (a, b), monitor = bus
    for _ in range(2):
        a.send(frame(0x201))
    bus.advance(0.0002)
    b.send(frame(0x100))  # at 200 µs: the second 0x201 already won at 135 µs
    bus.advance(0.01)
    assert [m.arbitration_id for m in drain(monitor)] == [0x201, 0x201, 0x100]


def test_load_is_busy_time_over_elapsed_time_per_window(bus):
    bus, (a, _), _ = bus
    for _ in range(100):
        a.send(frame(0x100))
    bus.advance(2.5)
    assert bus.stats.load(2.5) == pytest.approx(100 * 135e-6 / 2.5)
    assert bus.stats.window_loads() == pytest.approx([100 * 135e-6])  # 1 s windows
    with pytest.raises(ValueError, match="forward"):
        bus.advance(1.0)


def test_only_classic_frames_are_accepted(bus):
    _, (a, _), _ = bus
    with pytest.raises(ValueError, match="classic"):
        a.send(can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=True))
