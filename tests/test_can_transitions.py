"""Pairing step frames into transitions: consecutive steps of one boot, nothing across a gap."""

import math

import numpy as np
import pytest

from twin.can import protocol
from twin.can.protocol import Mode
from twin.can.transitions import TransitionAssembler
from twin.config import ControlConfig

STATE_FRAMES, STEP_FRAMES = protocol.state_frames("report"), protocol.step_frames("report")
INTEGRAL = ControlConfig(observation="integral")


def frames(k, boot=0, kinds=STEP_FRAMES, x_m=None):
    """Decoded frames of step k, with values that encode k (x = k·1e-4 m, a = k / 1000,
    I = k·1e-4 m·s)."""
    values = {
        "DspMeasured": {"X": x_m if x_m is not None else (k % 1000) * 1e-4, "Theta": 0.5},
        "DspEstimated": {"VHat": 0.1, "OmegaHat": -2.0},
        "DspSetpoints": {"VApplied": 0.25, "XRef": 0.0},
        "DspIntegral": {"I": (k % 1000) * 1e-4},
        "DspAction": {"A": k / 1000, "Mode": Mode.TRAIN, "Safeguard": 0},
        "DspReward": {"R": -k / 1000, "Region": 2},
    }
    header = {"Step": k % protocol.STEP_MODULO, "Boot": boot}
    return [protocol.decode(protocol.encode(n, header | values[n])) for n in kinds]


def feed(assembler, decoded):
    return [t for name, signals in decoded for t in assembler.add(name, signals)]


def test_consecutive_steps_make_transitions_with_the_task_observation():
    assembler = TransitionAssembler()
    transitions = feed(assembler, [f for k in range(10, 15) for f in frames(k)])
    assert [t.step for t in transitions] == [10, 11, 12, 13]
    t = transitions[0]
    c = ControlConfig()
    assert t.action == pytest.approx(0.010) and t.reward == pytest.approx(-0.010)
    assert t.mode is Mode.TRAIN
    expected = [
        10e-4 / c.x_max_m,
        0.1 / c.v_max_m_s,
        math.cos(0.5),
        math.sin(0.5),
        -2.0 / c.omega_safe_plus_rad_s,
        0.25 / c.v_max_m_s,
        0.0,
        -10e-4 / (2 * c.x_max_m),
    ]
    assert t.observation == pytest.approx(expected)
    assert t.next_observation[0] == pytest.approx(11e-4 / c.x_max_m)


@pytest.mark.parametrize("missing", STEP_FRAMES)
def test_a_missing_frame_costs_only_its_transitions(missing):
    assembler = TransitionAssembler()
    decoded = [f for k in range(5) for f in frames(k)]
    decoded.remove(frames(2, kinds=(missing,))[0])
    built = [t.step for t in feed(assembler, decoded)]
    lost = {1, 2} if missing in STATE_FRAMES else {2}
    assert built == [k for k in range(4) if k not in lost]


def test_with_the_integral_observation_the_ninth_feature_is_dsp_integrals_i():
    assembler = TransitionAssembler(INTEGRAL)
    decoded = [f for k in range(10, 13) for f in frames(k, kinds=protocol.step_frames("integral"))]
    transitions = feed(assembler, decoded)
    assert [t.step for t in transitions] == [10, 11]
    limit_m_s = INTEGRAL.integral_limit_m_s
    sent = [float(np.float32(k * 1e-4)) for k in (10, 11)]  # I travels as a float32
    assert transitions[0].observation[8] == sent[0] / limit_m_s
    assert transitions[0].next_observation[8] == sent[1] / limit_m_s
    report = TransitionAssembler()  # the same frames, the report's 8-vector
    assert feed(report, decoded)[0].observation == pytest.approx(transitions[0].observation[:8])


@pytest.mark.parametrize("missing", protocol.step_frames("integral"))
def test_with_the_integral_observation_a_missing_dsp_integral_costs_its_transitions(missing):
    assembler = TransitionAssembler(INTEGRAL)
    kinds = protocol.step_frames("integral")
    decoded = [f for k in range(5) for f in frames(k, kinds=kinds)]
    decoded.remove(frames(2, kinds=(missing,))[0])
    lost = {1, 2} if missing in protocol.state_frames("integral") else {2}
    assert [t.step for t in feed(assembler, decoded)] == [k for k in range(4) if k not in lost]


def test_the_report_observation_needs_no_dsp_integral_and_ignores_one():
    decoded = [f for k in range(4) for f in frames(k)]
    assert [t.step for t in feed(TransitionAssembler(), decoded)] == [0, 1, 2]
    with_integral = frames(0, kinds=protocol.step_frames("integral")) + decoded[5:]
    assert [t.step for t in feed(TransitionAssembler(), with_integral)] == [0, 1, 2]
    assert feed(TransitionAssembler(INTEGRAL), decoded) == []  # there it is needed


def test_an_observation_the_frames_do_not_carry_is_refused():
    with pytest.raises(ValueError, match="not 'rod'"):
        TransitionAssembler(ControlConfig(observation="rod"))


def test_frames_out_of_order_still_pair_and_duplicates_are_ignored():
    assembler = TransitionAssembler()
    decoded = frames(1) + frames(0)[::-1] + frames(1)[:2] + frames(2, kinds=STATE_FRAMES)
    assert [t.step for t in feed(assembler, decoded)] == [0, 1]
    assert assembler.counts["duplicates"] == 2


def test_a_conflicting_frame_spoils_its_step():
    assembler = TransitionAssembler()
    decoded = frames(0) + frames(1, kinds=STATE_FRAMES[:1], x_m=0.05) + frames(1)
    assert feed(assembler, decoded + frames(2)) == []  # step 1's state is spoiled: 0 and 1 lost
    assert assembler.counts["conflicts"] == 1


def test_frames_older_than_the_window_are_late():
    assembler = TransitionAssembler(window_steps=4)
    built = feed(assembler, frames(0, kinds=STATE_FRAMES) + frames(10) + frames(0)[3:] + frames(1))
    assert built == [] and assembler.counts["late"] == 7


def test_a_new_boot_never_pairs_with_the_old_one():
    assembler = TransitionAssembler()
    decoded = frames(7, boot=0) + frames(8, boot=1) + frames(9, boot=1)
    assert [t.step for t in feed(assembler, decoded + frames(8, boot=0))] == [8]
    assert assembler.counts["boots"] == 3


def test_the_step_counter_wraps():
    assembler = TransitionAssembler()
    decoded = [f for k in (65534, 65535, 65536, 65537) for f in frames(k)]
    assert [t.step for t in feed(assembler, decoded)] == [65534, 65535, 65536]


def test_a_terminal_state_has_no_command_so_nothing_pairs_across_a_restart():
    assembler = TransitionAssembler()
    decoded = frames(0) + frames(1, kinds=STATE_FRAMES) + frames(2) + frames(3)
    assert [t.step for t in feed(assembler, decoded)] == [0, 2]


def test_an_undefined_mode_is_a_frame_error():
    name, signals = frames(0, kinds=("DspAction",))[0]
    with pytest.raises(protocol.FrameError, match="mode"):
        TransitionAssembler().add(name, signals | {"Mode": 4})
