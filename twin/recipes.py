"""A training recipe, by name or in a file: ``python -m twin.train --config NAME_OR_FILE``.

The named recipes are ``NAMED``; ``DEFAULT`` is the one a run takes when it names none. A
FILE is a JSON object with up to three sections named as in a run's ``config.json``: ``train``
(fields of twin.trainer.TrainConfig), ``agent`` (fields of agents.DDPGConfig) and ``control``
(fields of twin.ControlConfig: the reward, the observation), each holding only the fields it
sets, e.g. ``{"agent": {"updates_per_step": 4}, "train": {"minutes": 5}}``.
Its values are the run's defaults, beneath the command line's options. Values have the
field's type, as ``--agent FIELD=VALUE`` checks them (twin.overrides); the agent's fields that
the trainer sets (total_steps, seed, dt_s) and the reward's γ (the agent's) are refused.
eval.tune writes its best configuration as such a file.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from agents.config import DDPGConfig
from twin import overrides
from twin.cli import InputError
from twin.config import ControlConfig
from twin.files import write_text_atomically
from twin.trainer import TrainConfig

#: The sections of a recipe and the configuration each sets fields of.
SECTIONS = {"train": TrainConfig, "agent": DDPGConfig, "control": ControlConfig}
#: Fields of the agent that the trainer sets itself, and what sets them: an override of one
#: (a recipe's, twin.train's --agent) would be silently replaced.
AGENT_SET_BY = {
    "total_steps": "--minutes",
    "seed": "--seed",
    "dt_s": "the control period (ControlConfig.dt_s)",
    "obs_dim": "--control observation (ControlConfig.obs_dim)",
    "mirror_signs": "--mirror (the observation's, ControlConfig.mirror_signs)",
}
#: The reward's γ (its scale 1 - γ) is the agent's discount.
CONTROL_SET_BY = {"gamma": "--agent gamma=VALUE (the reward's γ is the agent's)"}
SET_BY = {"agent": AGENT_SET_BY, "control": CONTROL_SET_BY}
Recipe = dict[str, dict[str, object]]

#: Recipes by name. ``report``: the report's Tab. symbollist as DDPGConfig and TrainConfig hold
#: it (30 simulated minutes, one update per control step), with the twin's two departures that
#: are their defaults (agents/README.md). ``robust``: the report's, with the rig redrawn from
#: the default uncertainty box at every restart (domain randomisation, twin.boxes) and
#: γ = 0.98 (the agent's and the reward's): the recipe of the shipped long-rod policy, which
#: holds on rigs that are not the model. γ = 0.95's horizon (0.4 s) does not see a swing-up
#: through; with 0.98 (1 s) the randomised agents swing up faster (README, "Robustness").
#: ``tracking``: the robust one for the report's outlook on control quality (issue 13): the
#: ``guarded_tracking`` reward (a steep position term near x_ref, a cost on every step a
#: safeguard acts), the ``integral`` observation (∫ (x_ref − x) dt while upright) and x_ref
#: practised at random steps within ±0.1 m (README, "Reward options, safeguards and x_ref").
#: ``fast``: the robust one learnt in 3 simulated minutes (issue 11): 4 updates per control
#: step, 3-step returns and mirrored replay (agents/README.md, "Short runs"), a checkpoint
#: every minute (a run stopped on the rig loses at most one; the checkpoints change nothing).
#: ``fast_tracking``: the fast one with the tracking one's reward, observation and practice,
#: learnt in 10 simulated minutes (README, "Reward options, safeguards and x_ref").
#: ``validated_tracking``: the fast tracking one for 20 simulated minutes, keeping of its actors
#: at evaluations every half minute the one that does best in issue 13's x_ref step trial on
#: the model, from eight starts near hanging rest (twin.validation): the recipe that meets
#: issue 13's targets on both rods (README, "Keeping the validated actor").
FAST: Recipe = {
    "train": {
        "randomize": "default",
        "mirror": True,
        "minutes": 3.0,
        "checkpoint_every_minutes": 1.0,
    },
    "agent": {"gamma": 0.98, "updates_per_step": 4, "n_step": 3},
    "control": {},
}
TRACKING: Recipe = {
    "train": {"randomize": "default", "x_ref_practice_m": 0.1},
    "agent": {"gamma": 0.98},
    "control": {"reward": "guarded_tracking", "observation": "integral"},
}
FAST_TRACKING: Recipe = {
    "train": FAST["train"] | TRACKING["train"] | {"minutes": 10.0},
    "agent": FAST["agent"] | TRACKING["agent"],
    "control": FAST["control"] | TRACKING["control"],
}
VALIDATED_TRACKING: Recipe = FAST_TRACKING | {
    "train": FAST_TRACKING["train"]
    | {
        "minutes": 20.0,
        "eval_every_minutes": 0.5,
        "keep_actor": "validated",
        "validation_box": "model",
        "validation_trial": "tracking",
    }
}
NAMED: dict[str, Recipe] = {
    "report": {"train": {}, "agent": {}, "control": {}},
    "robust": {"train": {"randomize": "default"}, "agent": {"gamma": 0.98}, "control": {}},
    "tracking": TRACKING,
    "fast": FAST,
    "fast_tracking": FAST_TRACKING,
    "validated_tracking": VALIDATED_TRACKING,
}
#: The recipe of a run that names none: the one that meets issue 13's targets over the study's
#: ten seeds per rod. It costs 20 simulated minutes and the validation trials, about 12 minutes
#: of wall time on one core, against ``fast``'s 3 simulated minutes (under 2 minutes of wall time).
DEFAULT = "validated_tracking"


def control_fields(control: dict, agent: dict) -> dict:
    """The ControlConfig fields of a run whose control and agent fields (a recipe's, beneath
    its options') are ``control`` and ``agent``: the reward's γ is the agent's
    (``CONTROL_SET_BY``)."""
    return control | ({"gamma": agent["gamma"]} if "gamma" in agent else {})


def read(path: str | os.PathLike) -> Recipe:
    """The recipe in ``path``, each section's values as its fields' types (every section
    present, maybe empty); InputError naming what is wrong."""
    path = Path(path)
    try:
        found = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise InputError(f"{path} is not a recipe (JSON): {error}") from None
    return checked(found, f"{path}")


def named_or_read(name_or_path: str | os.PathLike) -> Recipe:
    """The named recipe ``name_or_path`` (``NAMED``), else the recipe in that file; InputError
    naming both kinds if it is neither."""
    if isinstance(name_or_path, str) and name_or_path in NAMED:
        return {section: dict(values) for section, values in NAMED[name_or_path].items()}
    path = Path(name_or_path)
    if not path.is_file():
        raise InputError(
            f"{name_or_path}: neither a named recipe ({', '.join(NAMED)}) nor a recipe file"
        )
    return read(path)


def checked(found: object, source: str) -> Recipe:
    """``found`` (parsed JSON) as a recipe from ``source``; InputError if it is not one (a
    field of ``SET_BY`` included)."""
    allowed = ", ".join(SECTIONS)
    if not isinstance(found, dict):
        raise InputError(f"{source}: a recipe is a JSON object with sections {allowed}")
    unknown = sorted(set(found) - set(SECTIONS))
    if unknown:
        raise InputError(f"{source}: unknown section {unknown[0]!r}; allowed: {allowed}")
    recipe = {}
    for section, config in SECTIONS.items():
        values = found.get(section, {})
        if not isinstance(values, dict):
            raise InputError(f"{source}: section {section!r} must be an object of fields")
        try:
            recipe[section] = {
                name: overrides.checked(config, source, SET_BY.get(section, {}), name, value)
                for name, value in values.items()
            }
        except ValueError as error:
            raise InputError(f"{source}: {section}: {error}") from None
    return recipe


def write(path: str | os.PathLike, recipe: Recipe) -> None:
    """``recipe`` into ``path`` as a recipe file, written whole or not at all."""
    checked(recipe, "a recipe to write")
    text = json.dumps({section: values for section, values in recipe.items() if values}, indent=2)
    write_text_atomically(path, text + "\n")
