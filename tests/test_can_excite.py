"""Excite mode: the ECD streams the speed command; the DSP applies it through its safeguards."""

import threading
import time

import can
import numpy as np
import pytest

import twin
from agents.config import DDPGConfig
from eval.make_recording import SyntheticRig, make_recording, true_parameters
from twin.can import excite, protocol
from twin.can.bus_log import read_recording
from twin.can.dsp import DSP, DSPConfig
from twin.can.protocol import Mode
from twin.excitation import Excitation
from twin.safeguard import Safeguard

DT_S = 0.02
SHORT = Excitation(
    rest_s=0.1, pulses_m_s=(0.25,), pulse_pause_s=0.3, chirp_s=1.0, chirp_taper_s=0.2, decay_s=0.2
)


class Node:
    """A bus to talk to a DSP emulator directly, and what it last sent."""

    def __init__(self, **dsp_config):
        channel = f"excite-{time.monotonic_ns()}"
        self.bus = can.Bus(interface="virtual", channel=channel)
        dsp_bus = can.Bus(interface="virtual", channel=channel)
        env = twin.make_env("long_rod", seed=0, time_limit_s=float("inf"))
        self.dsp = DSP(dsp_bus, env, DDPGConfig(), config=DSPConfig(**dsp_config))
        self.t_s = 0.0

    def send(self, name, **signals):
        self.bus.send(protocol.encode(name, {"Counter": 0} | signals))

    def tick(self):
        tick = self.dsp.tick(self.t_s)
        self.t_s += DT_S
        return tick

    def excite(self):
        self.send("EcdHeartbeat", Updates=0)
        self.send("EcdMode", Mode=Mode.EXCITE, Sigma=0.0)


@pytest.fixture
def node():
    made = []

    def make(**dsp_config):
        made.append(Node(**dsp_config))
        return made[-1]

    yield make
    for n in made:
        n.bus.shutdown()
        n.dsp.bus.shutdown()


def test_excite_mode_needs_no_actor_and_applies_the_fresh_command(node):
    n = node()
    assert n.dsp.actor is None
    n.excite()
    n.send("EcdCommand", VStar=0.3)
    tick = n.tick()
    assert tick.mode is Mode.EXCITE and tick.a == pytest.approx(0.3 / 0.5)
    assert tick.time_step.observation["command"][1] == pytest.approx(0.3)
    n.tick()  # 20 ms later the same command is still fresh (< 50 ms)...
    n.send("EcdHeartbeat", Updates=0)
    n.tick()  # ...at 40 ms too; at 60 ms it is stale: the cart is held
    stale = n.tick()
    assert stale.a == 0.0 and n.dsp.counters["stale_commands"] == 1


def test_without_an_ecd_heartbeat_excite_mode_stops(node):
    n = node(heartbeat_timeout_s=0.1)
    n.excite()
    assert n.tick().mode is Mode.EXCITE
    for _ in range(6):
        n.send("EcdCommand", VStar=0.2)
        tick = n.tick()
    assert tick.mode is Mode.STOP and tick.a == 0.0


def test_the_safeguards_act_on_the_ecds_command(node):
    n = node()
    for _ in range(40):  # 0.5 m/s towards +x: x_safe = 0.17 m is reached after ~0.35 s
        n.excite()
        n.send("EcdCommand", VStar=0.5)
        tick = n.tick()
        observation = tick.time_step.observation
        if observation["safeguard"] == Safeguard.POSITION:
            break
    assert observation["safeguard"] == Safeguard.POSITION
    assert observation["command"][1] < 0  # sent back towards the centre
    assert tick.mode is Mode.EXCITE


def test_the_emulated_rig_applies_the_script_one_step_after_it_was_sent(tmp_path):
    script = SHORT.commands(DT_S)
    path = tmp_path / "synthetic-excite.blf"
    rig = SyntheticRig(parameters=true_parameters("long_rod", nominal=True), seed=0)
    make_recording(rig, [path], seconds=len(script) * DT_S, excitation=SHORT, epoch_s=0.0)
    recording = read_recording(path)
    assert recording.mode[0] == Mode.STOP and (recording.mode[1:] == Mode.EXCITE).all()
    # Row k's applied command is what the ECD sent on DspMeasured k-1 (the DBC's 1e-4 m/s).
    np.testing.assert_allclose(recording.v_star_applied_m_s[:-1], np.r_[0, script[:-2]], atol=1e-4)


def test_the_cli_plays_the_excitation_against_a_dsp_on_a_real_time_bus(tmp_path):
    """As on the rig, with a DSP emulator thread on a python-can virtual bus in place of it."""
    channel = "vcan7"  # BLF stores the channel as a number: the digits of its name
    dsp_bus = can.Bus(interface="virtual", channel=channel)
    env = twin.make_env("long_rod", seed=0, time_limit_s=float("inf"))
    dsp = DSP(dsp_bus, env, DDPGConfig())
    stop = threading.Event()

    def control_loop():
        next_s = time.monotonic()
        while not stop.is_set():
            dsp.tick(time.monotonic())
            next_s += DT_S
            time.sleep(max(0.0, next_s - time.monotonic()))

    thread = threading.Thread(target=control_loop)
    thread.start()
    fields = ("rest_s=0.1", "pulses_m_s=[0.25]", "pulse_pause_s=0.3", "chirp_s=1")
    fields += ("chirp_taper_s=0.2", "decay_s=0.2")
    try:
        out = excite.main(
            ["--interface", "virtual", "--channel", channel, "--out", str(tmp_path / "x.blf")]
            + [f"--excitation={field}" for field in fields]
        )
    finally:
        stop.set()
        thread.join()
        dsp_bus.shutdown()
    recording = read_recording(out)
    script = SHORT.commands(DT_S)
    assert recording.info.metadata["commands_sent"] == len(script)
    assert recording.info.synthetic  # a virtual bus: the DSP was an emulator
    excited = recording.mode == Mode.EXCITE
    assert excited.sum() >= 0.9 * len(script)
    assert recording.mode[-1] == Mode.STOP  # stopped after the script
    # Every command applied in excite mode is one of the script's (or 0 when one came late).
    applied = recording.v_star_applied_m_s[excited]
    nearest = np.min(np.abs(applied[:, None] - np.r_[script, 0.0][None, :]), axis=1)
    assert np.nanmax(nearest) <= 1e-4
    assert np.nanmax(np.abs(applied)) == pytest.approx(0.25, abs=1e-4)


def test_the_cli_says_when_no_dsp_answers(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(excite, "SILENCE_TIMEOUT_S", 0.2)
    out = tmp_path / "x.blf"
    with pytest.raises(SystemExit) as stop:
        excite.main(["--interface", "virtual", "--channel", "nobody", "--out", str(out)])
    assert stop.value.code == 2 and "error: no DspMeasured" in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.iterdir())  # nothing half-written


def test_the_cli_names_a_bus_it_cannot_open(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        excite.main(["--interface", "no-such-interface", "--out", str(tmp_path / "x.blf")])
    assert stop.value.code == 2
    assert "cannot open the no-such-interface bus 'can0'" in capsys.readouterr().err
