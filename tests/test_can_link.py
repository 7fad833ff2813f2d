"""DSP emulator and ECD over the simulated bus, with and without faults.

Every transition the ECD learns from is checked against what the DSP did in those two
consecutive steps; every actor the DSP switches to against a set the ECD sent.
"""

import dataclasses
import hashlib
import logging
import math
import re
import threading
import time

import can
import numpy as np
import pytest

import twin
from agents.config import DDPGConfig
from agents.ddpg import DDPG
from twin.can import protocol
from twin.can.bus import frame_bits
from twin.can.dsp import DSP, DSPConfig
from twin.can.ecd import ECD, ECDConfig, LinkStalled
from twin.can.events import EventLog
from twin.can.faults import Faults
from twin.can.link import CanSource, Link, LinkConfig
from twin.can.protocol import Format, Mode
from twin.can.transitions import Transition
from twin.can.weights import image_params, weight_image
from twin.config import ControlConfig
from twin.trainer import TrainConfig

SMALL = DDPGConfig(
    actor_hidden=(16, 16), critic_hidden=(32, 32), batch_size=16, memory_size=4000, seed=1
)
FAST = LinkConfig(
    dsp=DSPConfig(bring_down_after_upright_s=0.0),
    ecd=ECDConfig(weight_period_s=0.5),
)
#: float32 sets: the small actor's 289 chunks take three control periods (int8's 78, one).
FLOAT32 = dataclasses.replace(FAST, ecd=dataclasses.replace(FAST.ecd, training_format="float32"))
QUANTUM = 3e-4  # the step frames' resolution, in observation units


class Harness:
    """A link plus what the DSP did each step, the sets the ECD sent, what the ECD learnt."""

    def __init__(self, config=FAST, agent_config=SMALL, control=ControlConfig(), **env_options):
        env_options = {"seed": 0} | env_options
        self.env = twin.make_env(
            "short_rod", config=control, time_limit_s=float("inf"), **env_options
        )
        self.link = Link(self.env, DDPG(agent_config), control, config)
        self.truth = {}  # (boot, k) -> (o_k, a_k, r_{k+1})
        self.sent = {}  # version -> parameters as the DSP should receive them
        self.formats = {}  # version -> Format it was sent in
        self.learnt = []
        self.frames = can.BufferedReader()
        self.link.bus.listeners.append(self.frames)
        self.switches = []
        ecd = self.link.ecd
        start, learn = ecd.sender.start, ecd._learn

        def record_start(version, params, fmt, now_s):
            self.sent[version] = image_params(weight_image(params, fmt), fmt)
            self.formats[version] = fmt
            start(version, params, fmt, now_s)

        def record_learn(transition):
            self.learnt.append(transition)
            learn(transition)

        ecd.sender.start, ecd._learn = record_start, record_learn

    def run(self, seconds, poll_ecd=True):
        ticks = []
        for _ in range(round(seconds / 0.02)):
            dsp = self.link.dsp
            key = (dsp.config.boot, dsp.step)
            observation = dsp.observation["features"].copy()
            tick = self.link.step(poll_ecd)
            self.truth[key] = (observation, tick.a, tick.time_step.reward)
            ticks.append(tick)
            self.check_actor()
        assert self.link.dsp.counters["hard_limit_hits"] == 0  # no restarts in the truth
        return ticks

    def run_into_a_transfer(self, chunks_left: int = 50):
        """After a second, until a weight transfer has begun and is far from done."""
        self.run(1.0)
        sender = self.link.ecd.sender
        for _ in range(100):
            if sender.transfer is not None and len(sender.transfer.queue) >= chunks_left:
                return
            self.run(0.02)
        raise AssertionError(f"no transfer with {chunks_left} chunks left in 2 s")

    def check_actor(self):
        dsp = self.link.dsp
        if dsp.actor is None:
            return
        if not self.switches or self.switches[-1] != (dsp.config.boot, dsp.active_version):
            self.switches.append((dsp.config.boot, dsp.active_version))
        pairs = zip(dsp.actor.weights, dsp.actor.biases, strict=True)
        flat = np.concatenate([p.ravel() for pair in pairs for p in pair])
        np.testing.assert_array_equal(flat, self.sent[dsp.active_version])

    def check_transitions(self):
        for t in self.learnt:
            o, a, r = self.truth[(t.boot, t.step)]
            o_next = self.truth[(t.boot, t.step + 1)][0]
            np.testing.assert_allclose(t.observation, o, atol=QUANTUM)
            np.testing.assert_allclose(t.next_observation, o_next, atol=QUANTUM)
            assert t.action == pytest.approx(a, rel=1e-6, abs=1e-7)
            assert t.reward == pytest.approx(r, rel=1e-6, abs=1e-9)

    def drain_frames(self):
        return list(iter(lambda: self.frames.get_message(0.0), None))

    def close(self):
        self.link.close()


@pytest.fixture
def harness():
    made = []

    def make(**kwargs):
        made.append(Harness(**kwargs))
        return made[-1]

    yield make
    for h in made:
        h.close()


def test_a_clean_link_learns_from_every_step_and_runs_every_set_sent(harness):
    h = harness()
    ticks = h.run(6.0)
    h.check_transitions()
    trained = sum(t.mode is Mode.TRAIN for t in ticks)
    assert trained > 250 and len(h.learnt) >= trained - 2
    assert [v for _, v in h.switches] == list(range(1, len(h.switches) + 1))
    assert len(h.switches) >= 10
    assert h.link.ecd.agent.update_count == h.link.ecd.step - SMALL.batch_size + 1


#: The integral observation, and a start (short rod, seed 2, anywhere) near upright 9.5 cm
#: from x_ref: I_k moves for some 30 steps while the pole falls (0 before and after).
INTEGRAL = ControlConfig(observation="integral")
NEAR_UPRIGHT = {"seed": 2, "anywhere_share": 1.0}


def test_with_the_integral_observation_the_learner_sees_the_i_the_dsps_actor_saw(harness):
    h = harness(
        control=INTEGRAL, agent_config=dataclasses.replace(SMALL, obs_dim=9), **NEAR_UPRIGHT
    )
    ticks = h.run(2.0)
    h.check_transitions()  # all nine features within the frames' resolution
    trained = sum(t.mode is Mode.TRAIN for t in ticks)
    assert trained > 80 and len(h.learnt) >= trained - 2
    ninth = np.array([t.observation[8] for t in h.learnt])
    seen = np.array([h.truth[(t.boot, t.step)][0][8] for t in h.learnt])
    assert np.count_nonzero(seen) > 10  # I_k moved while the transitions were learnt
    np.testing.assert_allclose(ninth, seen, rtol=2**-24, atol=0)  # I_k as a float32


def dsp_frames(dsp, ecd_bus, ticks):
    """What ``dsp`` sends in ``ticks`` control steps (stop mode: no ECD), in the order sent,
    and the I_k of the state each step starts from."""
    frames, integrals = [], []
    for k in range(ticks):
        integrals.append(dsp.env.task.x_error_integral_m_s)
        dsp.tick(0.02 * k)
        frames.extend(iter(lambda: ecd_bus.recv(0.0), None))
    return frames, integrals


@pytest.fixture
def virtual_pair():
    """Two nodes on one python-can virtual channel, shut down afterwards."""
    channel = f"pair-{time.monotonic_ns()}"
    buses = [can.Bus(interface="virtual", channel=channel) for _ in range(2)]
    yield buses
    for bus in buses:
        bus.shutdown()


@pytest.mark.parametrize("observation", ["report", "integral"])
def test_the_dsp_sends_dsp_integral_with_its_i_only_with_the_integral_observation(
    virtual_pair, observation
):
    dsp_bus, ecd_bus = virtual_pair
    control = ControlConfig(observation=observation)
    env = twin.make_env("short_rod", config=control, time_limit_s=float("inf"), **NEAR_UPRIGHT)
    dsp = DSP(dsp_bus, env, dataclasses.replace(SMALL, obs_dim=control.obs_dim), control)
    frames, integrals = dsp_frames(dsp, ecd_bus, 50)
    state, command = protocol.state_frames(observation), protocol.COMMAND_FRAMES
    copies = DSPConfig().step_frame_copies
    decoded = [protocol.decode(frame) for frame in frames]
    step = [(name, signals) for name, signals in decoded if name in protocol.STEP_FRAMES]
    per_step = (len(state) + len(command)) * copies
    assert len(step) == 50 * per_step
    for k in range(50):
        sent = step[k * per_step : (k + 1) * per_step]
        assert [name for name, _ in sent] == [*state * copies, *command * copies]
        assert {signals["Step"] for _, signals in sent} == {k}
        carried = [signals["I"] for name, signals in sent if name == "DspIntegral"]
        sends_integral = "DspIntegral" in state
        assert carried == ([float(np.float32(integrals[k]))] * copies if sends_integral else [])
    assert sends_integral == (observation == "integral")
    assert np.count_nonzero(integrals) > 10 or observation == "report"  # I_k moved


def test_a_report_runs_step_frames_are_as_before_dsp_integral_bit_for_bit(virtual_pair):
    """The DSP's step frames of 100 steps in excite mode (the command a sine), against the
    digest of those it sent before DspIntegral existed."""
    ecd_bus, dsp_bus = virtual_pair
    env = twin.make_env("long_rod", seed=0, time_limit_s=float("inf"))
    dsp = DSP(dsp_bus, env, DDPGConfig())
    ids = {protocol.DATABASE.get_message_by_name(name).frame_id for name in protocol.STEP_FRAMES}
    digest, sent = hashlib.sha256(), []
    for k in range(100):
        for name, signals in (
            ("EcdHeartbeat", {"Updates": 0}),
            ("EcdMode", {"Mode": Mode.EXCITE}),
            ("EcdCommand", {"VStar": 0.3 * math.sin(k / 7)}),
        ):
            ecd_bus.send(protocol.encode(name, {"Counter": k % 16} | signals))
        dsp.tick(0.02 * k)
        for frame in iter(lambda: ecd_bus.recv(0.0), None):
            if frame.arbitration_id in ids:
                sent.append(frame.arbitration_id)
                digest.update(frame.arbitration_id.to_bytes(2, "little") + bytes(frame.data))
    assert sent == ([0x100, 0x101, 0x102] * 2 + [0x103, 0x104] * 2) * 100
    assert digest.hexdigest() == (
        "6796f5b3454bcab1febe4161998631a99dd13c75caf2552bfe11934d249c5584"
    )


def test_the_learner_makes_the_agents_updates_per_step_for_each_transition(harness):
    h = harness(agent_config=dataclasses.replace(SMALL, updates_per_step=3))
    h.run(2.0)
    assert h.link.ecd.agent.update_count == 3 * (h.link.ecd.step - SMALL.batch_size + 1) > 0


def test_training_sets_go_as_int8_and_the_final_one_as_float32(harness):
    h = harness(config=LinkConfig(dsp=FAST.dsp))  # the default ECD: int8 every half second
    h.run(3.0)
    assert len(h.formats) >= 5 and set(h.formats.values()) == {Format.INT8}
    ecd = h.link.ecd
    ecd.finish()
    for _ in range(25):  # a float32 set takes 1.89 s
        if ecd.deployed:
            break
        h.run(0.2)
    assert ecd.deployed and h.formats[ecd.final_version] is Format.FLOAT32
    # The DSP runs bit for bit the learner's actor (check_actor compares it at every step).
    np.testing.assert_array_equal(h.sent[ecd.final_version], ecd.agent.actor.params.numpy())


def test_the_final_set_is_the_last_one_sent_even_if_it_outlasts_the_weight_period(harness):
    # A float32 set of the small actor takes three control periods: longer than 40 ms (as the
    # full actor's 1.89 s are longer than the default period of 1 s).
    h = harness(config=LinkConfig(dsp=FAST.dsp, ecd=ECDConfig(weight_period_s=0.04)))
    h.run(1.0)
    ecd = h.link.ecd
    ecd.finish()
    h.run(0.5)
    assert ecd.deployed and h.link.dsp.active_version == ecd.final_version == max(h.sent)
    assert ecd.sender.transfer is None


@pytest.mark.parametrize(
    "faults",
    [
        Faults(drop=0.03),
        Faults(duplicate=0.05),
        Faults(reorder=0.05),
        Faults(delay=0.05, delay_s=0.03),
        Faults(corrupt=0.002),
        Faults(drop=0.01, duplicate=0.01, reorder=0.01, delay=0.01, corrupt=0.001, seed=4),
    ],
    ids=["drop", "duplicate", "reorder", "delay", "corrupt", "all"],
)
def test_faults_never_pair_across_a_gap_nor_switch_to_a_partial_actor(harness, faults):
    h = harness(config=LinkConfig(dsp=FAST.dsp, ecd=FAST.ecd, faults=faults))
    ticks = h.run(8.0)
    h.check_transitions()
    assert len(h.switches) >= 3  # sets still get through
    trained = sum(t.mode is Mode.TRAIN for t in ticks)
    assert len(h.learnt) > 0.7 * trained
    link = h.link
    if faults.corrupt:
        rejected = link.dsp.counters["rejected_frames"] + link.dsp.counters["rejected_sets"]
        assert rejected + link.ecd.counters["rejected_frames"] > 0


@pytest.mark.parametrize(
    "copies, learnt_share", [(1, (0.55, 0.8)), (2, (0.94, 1.0))], ids=["once", "twice"]
)
def test_the_learner_makes_the_updates_of_the_steps_whose_transitions_were_lost(
    harness, copies, learnt_share
):
    """At 5 % loss a transition, eight frames, is lost with 1 - 0.95^8 = 34 % when each frame
    goes once, and with 1 - (1 - 0.05^2)^8 = 2 % when it goes twice."""
    dsp = dataclasses.replace(FAST.dsp, step_frame_copies=copies)
    h = harness(config=LinkConfig(dsp=dsp, ecd=FAST.ecd, faults=Faults(drop=0.05)))
    ticks = h.run(6.0)
    h.check_transitions()
    trained = sum(t.mode is Mode.TRAIN for t in ticks)
    low, high = learnt_share
    assert low * trained < len(h.learnt) <= high * trained
    assert trained - 3 <= h.link.ecd.step <= trained  # the schedules run on every step


def test_a_transition_stands_for_the_steps_since_the_newest_before_it(harness):
    ecd = harness().link.ecd
    o = np.zeros(8)

    def steps(boot, step):
        return ecd._steps_completed(Transition(boot, step, o, 0.0, 0.0, o, Mode.TRAIN))

    assert [steps(0, k) for k in (5, 6, 9, 8, 10)] == [1, 1, 3, 0, 1]  # 7, 8 lost; 8 late
    window = ecd.config.window_steps
    assert steps(0, 10 + 5 * window) == window  # an outage, not lost frames
    assert steps(1, 0) == 1  # a new boot starts afresh
    assert ecd.newest == (1, 0)


def test_corrupted_weight_frames_cost_their_blocks_and_every_set_gets_through(harness):
    config = LinkConfig(dsp=FAST.dsp, ecd=FAST.ecd, faults=Faults(corrupt=0.01, seed=2))
    h = harness(config=config)
    h.run(8.0)
    receiver, sender = h.link.dsp.receiver, h.link.ecd.sender
    assert receiver.counts["bad_blocks"] > 0 and sender.counts["blocks_resent"] > 0
    assert h.link.dsp.counters["rejected_sets"] == 0  # no set failed as a whole
    assert [v for _, v in h.switches] == list(range(1, len(h.switches) + 1))
    assert len(h.switches) >= 12  # every 0.5 s, as on a clean link


@pytest.mark.parametrize("on_loss", ["hold", "stop"])
def test_an_ecd_that_stops_mid_transfer(harness, on_loss):
    dsp_config = DSPConfig(bring_down_after_upright_s=0.0, on_heartbeat_loss=on_loss)
    h = harness(config=dataclasses.replace(FLOAT32, dsp=dsp_config))
    h.run_into_a_transfer()
    version, actor = h.link.dsp.active_version, h.link.dsp.actor
    h.drain_frames()
    ticks = h.run(2.0, poll_ecd=False)
    assert h.link.dsp.active_version == version and h.link.dsp.actor is actor
    measured = protocol.DATABASE.get_message_by_name("DspMeasured").frame_id
    copies = h.link.dsp.config.step_frame_copies
    assert sum(m.arbitration_id == measured for m in h.drain_frames()) == copies * len(ticks)
    late = ticks[30:]  # the 0.5 s heartbeat timeout has passed
    expected = Mode.RUN if on_loss == "hold" else Mode.STOP
    assert all(t.mode is expected for t in late) and h.link.dsp.heartbeat_lost
    if on_loss == "stop":
        assert all(t.a == 0.0 for t in late)
    else:
        assert any(t.a != 0.0 for t in late)
    h.run(1.5)  # the ECD is back
    assert h.link.dsp.mode is Mode.TRAIN and h.link.dsp.active_version != version
    h.check_transitions()


def test_a_dsp_restart_mid_transfer(harness):
    h = harness(config=FLOAT32)
    h.run_into_a_transfer()
    ecd = h.link.ecd
    h.link.restart_dsp()
    assert h.link.dsp.actor is None and h.link.dsp.config.boot == 1
    h.drain_frames()
    ticks = h.run(2.0)
    assert ecd.counters["dsp_restarts"] == 1
    measured = protocol.DATABASE.get_message_by_name("DspMeasured").frame_id
    copies = h.link.dsp.config.step_frame_copies
    assert sum(m.arbitration_id == measured for m in h.drain_frames()) == copies * len(ticks)
    assert h.link.dsp.actor is not None and ticks[-1].mode is Mode.TRAIN
    assert {b for b, _ in h.switches} == {0, 1}
    h.check_transitions()  # keyed by boot: a transition across the restart would not be found
    assert {t.boot for t in h.learnt} == {0, 1}


def test_transfer_times_and_idle_bus_load_of_the_full_actor(harness):
    durations = {}
    for fmt in Format:
        ecd = ECDConfig(weight_period_s=100.0, training_format=fmt.name.lower())
        h = harness(config=LinkConfig(dsp=FAST.dsp, ecd=ecd), agent_config=DDPGConfig())
        h.run(4.0)
        ((_, begun_s, switched_s),) = h.link.dsp.accepted
        durations[fmt] = switched_s - begun_s
        idle = h.link.bus.stats.window_loads()[2:4]
    # chunks, block checks, begin and commit, paced to 90 % of the bitrate
    frames = {Format.FLOAT32: 11_862 + 742, Format.FLOAT16: 5_931 + 371, Format.INT8: 3_152 + 197}
    for fmt, count in frames.items():
        paced_s = (count + 2) * frame_bits(8) / (0.9 * 1e6)
        assert paced_s - 0.02 < durations[fmt] < paced_s + 0.04, fmt  # + the DSP's tick
    step_frames = 50 * 5 * DSPConfig().step_frame_copies * 135
    expected = (step_frames + 10 * 135 + 10 * 95 + 5 * 95) / 1e6  # and heartbeats, mode
    assert idle == pytest.approx([expected] * 2, rel=1e-3)


def test_realtime_paces_to_the_wall_clock():
    env = twin.make_env("short_rod", seed=0, time_limit_s=float("inf"))
    link = Link(env, DDPG(SMALL), config=FAST, realtime=True)
    started = time.monotonic()
    for _ in range(25):
        link.step()
    link.close()
    assert time.monotonic() - started >= 0.48


def test_the_nodes_run_on_plain_python_can_buses_in_two_threads_on_the_wall_clock(virtual_pair):
    """As against the rig: no bus model, no common loop; each node on its own python-can bus."""
    dsp_bus, ecd_bus = virtual_pair
    env = twin.make_env("short_rod", seed=0, time_limit_s=float("inf"))
    dsp = DSP(dsp_bus, env, SMALL, config=FAST.dsp)
    ecd = ECD(ecd_bus, DDPG(SMALL), config=FAST.ecd)
    stop = threading.Event()

    def every(period_s, work):
        next_s = time.monotonic()
        while not stop.is_set():
            work(time.monotonic())
            next_s += period_s
            time.sleep(max(0.0, next_s - time.monotonic()))

    threads = [
        threading.Thread(target=every, args=(0.02, dsp.tick)),
        threading.Thread(target=every, args=(0.005, ecd.poll)),
    ]
    for thread in threads:
        thread.start()
    time.sleep(2.0)
    stop.set()
    for thread in threads:
        thread.join()
    assert dsp.active_version >= 2 and dsp.mode is Mode.TRAIN
    assert ecd.step > 50 and len(ecd.transfers) >= 1  # the DSP reported a set it got


def stall(link, seconds):
    """Run the link until the ECD's check says it stalled (within ``seconds``); its message."""
    for _ in range(round(seconds / 0.02)):
        link.step()
        try:
            link.ecd.check_link(link.now_s)
        except LinkStalled as stalled:
            return str(stalled)
    raise AssertionError(f"no stall in {seconds} s")


def test_a_dsp_off_the_bus_stalls_the_link_and_it_trains_again_when_back(harness):
    ecd = dataclasses.replace(FAST.ecd, stall_timeout_s=1.0)
    h = harness(config=dataclasses.replace(FAST, ecd=ecd))
    h.run(2.0)
    link = h.link
    link.connect_dsp(False)
    unplugged_s = link.now_s
    message = stall(link, 3.0)
    assert link.now_s - unplugged_s == pytest.approx(1.0, abs=0.1)  # the last steps learnt
    assert message.startswith("the CAN link stalled: no training step for 1.0 s; ")
    heard = re.search(r"; no DSP heartbeat for ([\d.]+) s \(since t = ([\d.]+) s\); ", message)
    assert unplugged_s - 0.15 < float(heard[2]) < unplugged_s  # heartbeats every 100 ms
    assert float(heard[1]) == pytest.approx(link.now_s - float(heard[2]), abs=0.06)
    assert "it last ran actor v" in message and "; 0 frames failed their checks" in message
    assert link.dsp.heartbeat_lost and link.dsp.mode is Mode.RUN  # holds with its last actor
    link.connect_dsp(True)
    steps = link.ecd.step
    h.run(1.0)
    assert link.dsp.mode is Mode.TRAIN and link.ecd.step > steps + 30
    link.ecd.check_link(link.now_s)  # no stall any more
    h.check_transitions()


def test_a_dsp_that_refuses_every_set_stalls_the_link_saying_so(harness):
    ecd = dataclasses.replace(FAST.ecd, stall_timeout_s=2.0)
    h = harness(config=dataclasses.replace(FAST, ecd=ecd))
    h.link.dsp.receiver.n_params += 1  # as if the DSP were built for another actor
    message = stall(h.link, 3.0)
    assert "the DSP is in mode STOP; no actor accepted (1 weight sets sent, 1 rejected" in message
    assert h.link.ecd.status(h.link.now_s) in message


def test_repeated_events_are_logged_once_a_minute_with_their_count(caplog):
    events = EventLog(logging.getLogger("test"), "DSP")
    with caplog.at_level(logging.WARNING):
        for t_s in np.arange(0, 100, 0.5):
            events.note("rejected_frame", f"frame dropped at {t_s}", t_s)
    assert caplog.messages == [
        "DSP: frame dropped at 0.0",
        "DSP: frame dropped at 60.0 (120 times rejected_frame in the last 60 s)",
    ]


def test_the_can_source_says_what_it_waits_for_and_stops_when_the_link_stalls():
    config = TrainConfig(model="short_rod", minutes=1.0, bring_down_after_upright_s=0.0)
    link = dataclasses.replace(FAST, ecd=dataclasses.replace(FAST.ecd, stall_timeout_s=2.0))
    source = CanSource(config, DDPG(SMALL), ControlConfig(), link)
    waits = []
    source.show_wait = waits.append
    for k in range(40):
        source.step(k)
    assert waits == []  # the first actor came within a second
    source.link.connect_dsp(False)
    with pytest.raises(LinkStalled, match="no training step for 2.0 s; no DSP heartbeat for"):
        for k in range(40, 200):
            source.step(k)
    assert waits and all(w.startswith("waiting for the DSP: no DSP heartbeat for") for w in waits)
    source.link.close()
