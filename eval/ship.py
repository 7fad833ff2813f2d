"""Ship a trained actor: copy it into models/policies/ with how it was made and how it does.

    python -m eval.ship RUN_DIR --name long_rod

Writes ``models/policies/<name>.safetensors`` (the run's actor) and ``<name>.json``: the exact
``python -m twin.train`` command that reproduces the run (same seed, same result), and the
metrics of a 20 s noise-free rollout from hanging rest on the run's model.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
from pathlib import Path

from agents.config import DDPGConfig
from eval.policies import POLICIES_DIR
from eval.rollout import rollout
from twin.files import write_text_atomically, written_atomically
from twin.train import TrainConfig

#: TrainConfig fields and the twin.train options that set them.
_OPTIONS = {
    "model": "--model",
    "minutes": "--minutes",
    "seed": "--seed",
    "eval_every_minutes": "--eval-every",
    "eval_seconds": "--eval-seconds",
    "checkpoint_every_minutes": "--checkpoint-every",
    "bring_down_after_upright_s": "--bring-down-after",
}


def train_command(config: dict) -> str:
    """The twin.train command line that reproduces a run's config.json."""
    words = ["python", "-m", "twin.train", "--model", config["train"]["model"]]
    words += ["--seed", str(config["train"]["seed"])]
    defaults = dataclasses.asdict(TrainConfig())
    for field, option in _OPTIONS.items():
        if field not in ("model", "seed") and config["train"][field] != defaults[field]:
            words += [option, str(config["train"][field])]
    agent_defaults = json.loads(DDPGConfig().to_json())
    for field, value in sorted(config["agent"].items()):
        if field not in ("total_steps", "seed", "dt_s") and value != agent_defaults[field]:
            words += ["--agent", f"{field}={json.dumps(value)}"]
    return " ".join(words)


def ship(run: Path, name: str, seconds: float = 20.0) -> dict:
    config = json.loads((run / "config.json").read_text())
    POLICIES_DIR.mkdir(parents=True, exist_ok=True)
    target = POLICIES_DIR / f"{name}.safetensors"
    with written_atomically(target) as partial:
        shutil.copyfile(run / "actor.safetensors", partial)
    _, metrics = rollout(target, config["train"]["model"], seconds=seconds)
    card = {
        "command": train_command(config),
        "seed": config["train"]["seed"],
        "model": config["train"]["model"],
        "evaluation": f"python -m eval.rollout --policy {name} --model "
        f"{config['train']['model']} --seconds {seconds:g}",
        "metrics": metrics,
    }
    write_text_atomically(POLICIES_DIR / f"{name}.json", json.dumps(card, indent=1) + "\n")
    return card


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m eval.ship", description=__doc__)
    parser.add_argument("run", type=Path, help="a finished twin.train run directory")
    parser.add_argument("--name", required=True, help="name of the shipped policy")
    args = parser.parse_args(argv)
    card = ship(args.run, args.name)
    print(json.dumps({k: card[k] for k in ("command", "evaluation")}, indent=1))
    return card


if __name__ == "__main__":
    main()
