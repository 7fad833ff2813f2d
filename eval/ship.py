"""Ship a trained actor: copy it into models/policies/ with how it was made and how it does.

    python -m eval.ship RUN_DIR --name long_rod

Writes ``models/policies/<name>.safetensors`` (the run's actor), ``<name>.json``: the exact
``python -m twin.train`` command that reproduces the run (same seed, same result), the
metrics of a 20 s noise-free rollout from hanging rest on the run's model (and on each model
of ``--also-on``), of eval.study's final trials (without the safeguards; the 0.1 m x_ref step)
and the run's control framework (whose observation the actor is then given); and
``models/policies/agents/<name>.safetensors``, the run's actor and critic, which
``twin.train --init-from <name>`` fine-tunes (a prior's critic that knows its actor holds a
failing rig within a minute or two, where a fresh one first has to learn). Of a run that kept
its validated actor (``--keep-actor validated``) the shipped agent is that actor with the
run's last critic, so that fine-tuning the name starts from the actor shipped under it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import shutil
from pathlib import Path

from agents import checkpoint
from agents.config import DDPGConfig
from eval.reference import REFERENCE_CONTROLLERS
from eval.rollout import rollout
from eval.study import final_trials
from twin import recipes
from twin.actors import AGENTS_SUBDIR, POLICIES_DIR
from twin.cli import InputError, user_errors_reported
from twin.config import ControlConfig
from twin.files import write_text_atomically, written_atomically
from twin.train import TRAIN_OPTIONS, TrainConfig

#: TrainConfig fields and the twin.train options that set them.
_OPTIONS = {field: "--" + dest.replace("_", "-") for field, dest in TRAIN_OPTIONS.items()}
#: What a finished run folder holds that shipping needs (``python -m twin.train`` writes them).
RUN_FILES = ("config.json", "actor.safetensors", "agent.safetensors")


def train_command(config: dict) -> str:
    """The twin.train command line that reproduces a run's config.json: the named recipe
    (twin.recipes.NAMED) that sets most of its fields, and the fields that differ from it."""
    recipe = max(
        (name for name in recipes.NAMED if _follows(config, recipes.NAMED[name])),
        key=lambda name: sum(len(values) for values in recipes.NAMED[name].values()),
    )
    words = ["python", "-m", "twin.train", "--config", recipe, "--model", config["train"]["model"]]
    words += ["--seed", str(config["train"]["seed"])]
    train_defaults = dataclasses.asdict(TrainConfig()) | recipes.NAMED[recipe]["train"]
    for field, option in _OPTIONS.items():
        value = config["train"].get(field, train_defaults[field])  # older runs lack new fields
        if field not in ("model", "seed") and value != train_defaults[field]:
            words += [option, str(value)]
    agent_defaults = json.loads(DDPGConfig().to_json()) | recipes.NAMED[recipe]["agent"]
    for field, value in sorted(config["agent"].items()):
        if field not in recipes.AGENT_SET_BY and value != agent_defaults[field]:
            words += ["--agent", f"{field}={json.dumps(value)}"]
    control_defaults = dataclasses.asdict(ControlConfig()) | recipes.NAMED[recipe]["control"]
    for field, value in sorted(config.get("control", {}).items()):
        if field != "gamma" and value != control_defaults[field]:  # γ follows the agent's
            words += ["--control", f"{field}={value}"]
    return " ".join(words)


def _follows(config: dict, recipe: recipes.Recipe) -> bool:
    """Whether the run of ``config`` has every value ``recipe`` sets."""
    return all(
        config[section][field] == value
        for section, values in recipe.items()
        for field, value in values.items()
    )


def run_config(run: Path) -> dict:
    """The config.json of a finished twin.train run; a folder that is not one is an error
    naming what it lacks."""
    if not run.is_dir():
        raise InputError(f"{run}: no such run folder")
    missing = [name for name in RUN_FILES if not (run / name).is_file()]
    if missing:
        raise InputError(
            f"{run} is not a finished twin.train run: it has no {' and no '.join(missing)} "
            f"(a run folder holds {', '.join(RUN_FILES)})"
        )
    try:
        config = json.loads((run / "config.json").read_text())
        TrainConfig(**config["train"])
        DDPGConfig(**config["agent"])
    except (KeyError, TypeError, ValueError) as error:
        raise InputError(
            f"{run / 'config.json'} is not a twin.train run's config ({type(error).__name__}: "
            f"{error})"
        ) from None
    return config


def policy_name(text: str) -> str:
    """An argparse ``type=`` for a shipped policy's name: a file name in models/policies/ that
    no reference controller shadows."""
    if not re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9_.-]*", text) or text in REFERENCE_CONTROLLERS:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a policy name: letters, digits, '_', '-' and '.', not a path, "
            f"and none of the reference controllers ({', '.join(REFERENCE_CONTROLLERS)})"
        )
    return text


def ship(run: Path, name: str, seconds: float = 20.0, also_on: tuple[str, ...] = ()) -> dict:
    """Ship the run's actor and agent as ``name``, with a card: how it was made, and its
    rollouts on the run's model with the run's control framework, with and without the
    safeguards and with an x_ref step (eval.study's final trials, of ``seconds``), and on each
    of ``also_on`` (a policy for several rigs)."""
    config = run_config(run)
    # The rollouts first: an actor that does not load or run is not shipped.
    trials = final_trials(run, seconds)
    also = {
        model: rollout(run / "actor.safetensors", model, seconds=seconds)[1] for model in also_on
    }
    agent = checkpoint.read(run / "agent.safetensors", (checkpoint.AGENT,))  # nor an agent
    agents_dir = POLICIES_DIR / AGENTS_SUBDIR
    agents_dir.mkdir(parents=True, exist_ok=True)
    shipped_agent = agents_dir / f"{name}.safetensors"
    kept = config["train"].get("keep_actor") == "validated"
    copies = [(run / "actor.safetensors", POLICIES_DIR / f"{name}.safetensors")]
    if kept:  # the kept actor with the last critic
        actor = checkpoint.read(run / "actor.safetensors", (checkpoint.ACTOR,)).tensors
        checkpoint.write(shipped_agent, checkpoint.AGENT, agent.config, agent.tensors | actor)
    else:
        copies.append((run / "agent.safetensors", shipped_agent))
    for source, target in copies:
        with written_atomically(target) as partial:
            shutil.copyfile(source, partial)
    card = {
        "command": train_command(config),
        "seed": config["train"]["seed"],
        "model": config["train"]["model"],
        "evaluation": f"python -m eval.rollout --policy {name} --model "
        f"{config['train']['model']} --seconds {seconds:g}",
        "metrics": trials["final_trial"],
        "metrics_without_safeguards": trials["final_trial_without_safeguards"],
        "x_ref_step": trials["x_ref_step"],
        **({"metrics_also_on": also} if also else {}),
        "control": config["control"],
        "agent": f"models/policies/{AGENTS_SUBDIR}/{name}.safetensors",
        **({"agent_actor": "the validated actor, with the run's last critic"} if kept else {}),
    }
    write_text_atomically(POLICIES_DIR / f"{name}.json", json.dumps(card, indent=1) + "\n")
    return card


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m eval.ship", description=__doc__)
    parser.add_argument("run", type=Path, help="a finished twin.train run directory")
    parser.add_argument("--name", required=True, type=policy_name, help="name of the policy")
    parser.add_argument(
        "--also-on",
        nargs="+",
        default=(),
        metavar="MODEL",
        help="models to roll the policy out on besides the run's (e.g. short_rod for any_rod)",
    )
    args = parser.parse_args(argv)
    with user_errors_reported(parser):
        card = ship(args.run, args.name, also_on=tuple(args.also_on))
    print(json.dumps({k: card[k] for k in ("command", "evaluation")}, indent=1))
    return card


if __name__ == "__main__":
    main()
