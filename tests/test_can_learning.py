"""Slow: training through the protocol with 1 % of the frames lost still swings up (-m slow)."""

import pytest

from agents.config import DDPGConfig
from agents.ddpg import DDPG
from twin.can.faults import Faults
from twin.can.link import CanSource, LinkConfig
from twin.config import ControlConfig
from twin.trainer import TrainConfig, Trainer


@pytest.mark.slow
def test_one_percent_frame_loss_still_learns_to_swing_the_short_rod_up(tmp_path):
    # The rig's whole 30 minutes: a shorter run compresses the schedules (σ, learning rates),
    # and at 15 minutes seed 0 swung up only after 17 s of the trial.
    config = TrainConfig(model="short_rod", seed=0, minutes=30, eval_every_minutes=30)
    control = ControlConfig()
    agent_config = DDPGConfig(
        total_steps=config.steps(control.dt_s), seed=config.seed, dt_s=control.dt_s
    )
    link = LinkConfig(faults=Faults(drop=0.01))
    trainer = Trainer(CanSource(config, DDPG(agent_config), control, link))
    trainer.run(tmp_path, progress=False)
    final = trainer.trials[-1]
    assert final["held"], final
    bus = trainer.minutes[-1]["bus"]
    assert bus["dropped_frames"] > 0 and bus["lost_transitions"] > 0
    assert bus["actor_switches"] > 100  # weights kept coming
