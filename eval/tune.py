"""A hyperparameter search for the training recipe: Optuna's TPE over DDPGConfig and
TrainConfig fields, each trial on Ray.

    python -m eval.tune --trials 40 --seeds 3 --minutes 5 --models long_rod short_rod
    python -m eval.tune --config robust …   # search around a recipe (twin.recipes)
    python -m eval.tune --draw gamma kappa …  # draw only these; the base keeps the rest

A trial trains K seeds (``--first-seed`` S, S+1, …, S+K-1; 100 by default, so that the seeds a
recipe is tuned on are not those of eval.study, 0..N-1) of every model with the recipe it draws
(``SPACE``, ``suggest``) on top of the base recipe (``--config``: a named recipe or a recipe
file; ``fast`` by default, the recipe of learning in a few minutes (issue 11), not the default
recipe's 20 minutes with validation trials; a drawn field replaces the base's;
``--draw`` names the fields drawn, all of ``SPACE`` by default), side by side in one Ray actor
of one core, for M simulated minutes, with a noise-free trial from hanging rest every
``--eval-every`` simulated minutes; after each, the trial's score so far goes to Optuna, whose
median pruner stops a trial that falls behind the others at the same minute. The score
(``score``) is the share of the K × models noise-free trials that held, less a tie-break of
``TIE_BREAK`` × their mean swing-up time as a share of the trial's length (one that did not hold
counts the whole length), so that the held share decides and the swing-up time orders equal
shares (up to 100 runs a trial); the objective is the score of the final trials. A new
study's first trial is the base recipe itself (``base_params``; unless its values lie outside
``SPACE``), so that the search has it for reference on the same seeds; the searcher prints
its score beside the best.

Ray (eval.cluster) starts on this machine with one trial per core, or ``--address auto``
joins a cluster. The study lives in an Optuna RDB storage (``--storage``: a SQLite file by
default, any SQLAlchemy URL otherwise, e.g. ``postgresql://user@host/db``), and only this
searcher talks to it: a stopped search resumes with the same ``--storage`` and
``--study-name`` (``--trials`` more trials), and several searchers (each its own ``--seed``)
can share one. A study keeps the settings it was started with (base recipe, drawn fields,
models, seeds, minutes, trial schedule): its scores are only comparable under them.

Writes into ``<out>/<study-name>/``: ``best.json``, the best trial's recipe as a file
``python -m twin.train --config`` takes (the base recipe with the drawn fields, its
``minutes`` included: the schedules of σ and the learning rates depend on it); Optuna's plots
``history.png`` (objective per trial), ``importances.png`` (parameter importances) and
``parallel.png`` (parallel coordinates); and per trial ``trial-NNNN/`` with its ``recipe.json``
and its runs (``<model>-seed<k>/``, on the machine that ran them; a pruned trial's runs have no
final outputs).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import warnings
from pathlib import Path
from typing import NoReturn

import numpy as np

from eval import cluster
from twin import models, recipes, train
from twin.cli import InputError, number, positive, user_errors_reported
from twin.config import ControlConfig
from twin.figures import save_figure
from twin.files import LOGS_DIR
from twin.trainer import DirectSource, TrainConfig, Trainer, steps_in

DEFAULT_OUT = LOGS_DIR / "tune"
DEFAULT_STORAGE = f"sqlite:///{DEFAULT_OUT / 'tune.db'}"
#: Weight of the mean swing-up time (a share of the trial's length) against the held share.
TIE_BREAK = 0.01
#: Trials that complete before the pruner stops any.
PRUNER_STARTUP_TRIALS = 5
#: What the search draws: (section, field, low, high, log scale) of a number, or (section,
#: field, choices). The learning rates' final values stay a tenth of the initial, as in the
#: report's Tab. symbollist. TD3's clipped double-Q (``twin_critics``) is left out: it costs
#: 0.6 of the update rate, so above 5 updates per step the learner would fall below the
#: headroom of 1.5 the rig needs, and it slowed learning in 3-minute runs (agents/README.md).
#: The layer normalisation of the critics costs a quarter of the update rate, so updates per
#: step stop at 7 (≈ 540 of ≈ 720 updates/s available, 350 needed).
SPACE = (
    ("agent", "updates_per_step", 2, 7, False),
    ("agent", "n_step", 1, 5, False),
    ("agent", "gamma", 0.95, 0.99, False),
    ("agent", "target_noise_sigma", 0.0, 0.3, False),
    ("agent", "actor_lr_init", 3e-4, 1e-2, True),
    ("agent", "critic_lr_init", 1e-4, 3e-3, True),
    ("agent", "ou_sigma_init", 0.05, 0.5, False),
    ("agent", "kappa", 0.01, 0.3, True),
    ("agent", "batch_size", (32, 64, 128, 256)),
    ("agent", "huber_critic_loss", (False, True)),
    ("agent", "critic_layer_norm", (False, True)),
    ("agent", "actor_preactivation_penalty", (0.0, 1e-3, 1e-2)),
    ("train", "bring_down_after_upright_s", 5.0, 30.0, False),
    ("train", "mirror", (False, True)),
)
#: The drawn fields' names, in ``SPACE``'s order (``--draw``: a search draws these or some).
NAMES = tuple(name for _, name, *_ in SPACE)
LR_FINAL_SHARE = 0.1
#: The first seed of a trial's runs: the study's agents (eval.study, seeds 0..N-1) stay unseen.
FIRST_SEED = 100


def suggest(trial, base: recipes.Recipe, drawn: tuple[str, ...] = NAMES) -> recipes.Recipe:
    """The recipe an Optuna trial (or ``optuna.trial.FixedTrial`` of a trial's params) draws
    from the fields ``drawn`` of ``SPACE``: ``base`` with them in place of its own."""
    recipe = {section: dict(base.get(section, {})) for section in recipes.SECTIONS}
    for section, name, *bounds in SPACE:
        if name not in drawn:
            continue
        if len(bounds) == 1:
            value = trial.suggest_categorical(name, bounds[0])
        elif isinstance(bounds[0], int):
            value = trial.suggest_int(name, bounds[0], bounds[1], log=bounds[2])
        else:
            value = trial.suggest_float(name, bounds[0], bounds[1], log=bounds[2])
        recipe[section][name] = value
    agent = recipe["agent"]
    for net in ("actor", "critic"):
        if f"{net}_lr_init" in drawn:
            agent[f"{net}_lr_final"] = agent[f"{net}_lr_init"] * LR_FINAL_SHARE
    return recipe


def space_end(end: int, drawn: tuple[str, ...] = NAMES) -> dict:
    """The fields ``drawn`` of ``SPACE`` at their lowest (``end`` 0) or their highest (-1), a
    choice's first or last, as a trial's params."""
    return {
        name: bounds[0][end] if len(bounds) == 1 else bounds[-end]
        for _, name, *bounds in SPACE
        if name in drawn
    }


def base_params(base: recipes.Recipe, drawn: tuple[str, ...] = NAMES) -> dict | None:
    """The params of a trial that runs ``base`` itself: its values of the fields ``drawn``
    (its configurations' defaults where it sets none); None if no trial of ``SPACE`` can (a
    value outside the space, or learning-rate finals other than ``LR_FINAL_SHARE`` of the
    initial ones)."""
    import optuna

    params = {name: _set_in(base, section)[name] for section, name, *_ in SPACE if name in drawn}
    for _, name, *bounds in SPACE:
        if name in drawn and not _within(bounds, params[name]):
            return None
    ran = suggest(optuna.trial.FixedTrial(params), base, drawn)
    same = all(_set_in(ran, section) == _set_in(base, section) for section in recipes.SECTIONS)
    return params if same else None


def _set_in(recipe: recipes.Recipe, section: str) -> dict:
    """The fields of ``section`` as a run of ``recipe`` sets them: the recipe's over the
    configuration's defaults."""
    config = recipes.SECTIONS[section]
    defaults = {f.name: f.default for f in dataclasses.fields(config)}
    return {**defaults, **recipe.get(section, {})}


def _within(bounds: tuple, value) -> bool:
    """Whether a trial can draw ``value`` from a field's bounds in ``SPACE``."""
    if len(bounds) == 1:
        return any(value == choice and type(value) is type(choice) for choice in bounds[0])
    return bounds[0] <= value <= bounds[1]


def score(trials: list[dict], eval_seconds: float) -> float:
    """The held share of noise-free trials, less ``TIE_BREAK`` × their mean swing-up time
    over ``eval_seconds`` (a trial that did not hold counts all of it)."""
    held = np.mean([t["held"] for t in trials])
    times = [t["swing_up_time_s"] if t["held"] else eval_seconds for t in trials]
    return float(held - TIE_BREAK * np.mean(times) / eval_seconds)


@dataclasses.dataclass(frozen=True)
class Settings:
    """What a study's trials run, the same for all of them (kept in the study)."""

    models: tuple[str, ...]
    seeds: int
    first_seed: int
    minutes: float
    eval_every_minutes: float
    eval_seconds: float
    base: recipes.Recipe  # the recipe the drawn fields go on top of (--config)
    drawn: tuple[str, ...] = NAMES  # the fields of SPACE the trials draw (--draw)

    def train_options(self) -> list[str]:
        """twin.train's options of a trial's run, besides model and seed."""
        return [
            *("--minutes", str(self.minutes), "--eval-every", str(self.eval_every_minutes)),
            *("--eval-seconds", str(self.eval_seconds), "--checkpoint-every", str(self.minutes)),
            "--no-progress",
        ]


class TrialRuns:
    """One trial's runs, K seeds × models, trained side by side in one process (one core):
    ``next_trials`` advances each to its next noise-free trial."""

    def __init__(self, settings: Settings, recipe: recipes.Recipe, out: str):
        out_dir = Path(out)
        out_dir.mkdir(parents=True, exist_ok=True)
        recipes.write(out_dir / "recipe.json", recipe)
        trainers, folders = [], []
        for model in settings.models:
            for seed in range(settings.first_seed, settings.first_seed + settings.seeds):
                control, config, agent = run_configs(settings, out_dir / "recipe.json", model, seed)
                source = DirectSource(config, train.initial_agent(config, agent), control)
                trainers.append(Trainer(source))
                folders.append(out_dir / f"{Path(model).stem}-seed{seed}")
        runs = [t.run_by_trials(f, progress=False) for t, f in zip(trainers, folders, strict=True)]
        self._rounds = zip(*runs, strict=True)

    def next_trials(self) -> list[dict] | None:
        """Each run's next noise-free trial (swing-up time, held), or None once the runs
        are done (their outputs written)."""
        trials = next(self._rounds, None)
        if trials is None:
            return None
        return [{k: t[k] for k in ("minute", "swing_up_time_s", "held")} for t in trials]


def _refused(message: str) -> NoReturn:
    """twin.train's parser would exit; the searcher reports it (or Ray, from a trial)."""
    raise InputError(message)


def run_configs(settings: Settings, recipe_file: Path, model: str, seed: int):
    """twin.train's (ControlConfig, TrainConfig, DDPGConfig) of a trial's run of ``model`` and
    ``seed`` with the recipe in ``recipe_file``; InputError with what twin.train would refuse."""
    parser = train.build_parser(error=_refused)
    options = ["--config", str(recipe_file), "--model", model, "--seed", str(seed)]
    control, config, agent, _ = train.new_run(
        parser, train.parse_args(parser, [*options, *settings.train_options()])
    )
    return control, config, agent


def check_base(settings: Settings) -> None:
    """InputError if twin.train would refuse a trial's run of any model with the base recipe
    and every drawn field at its lowest, or at its highest (its first or last choice): a
    recipe is refused here, not in the trials on Ray."""
    import optuna

    for end in (0, -1):
        params = space_end(end, settings.drawn)
        recipe = suggest(optuna.trial.FixedTrial(params), settings.base, settings.drawn)
        with tempfile.TemporaryDirectory() as folder:
            recipes.write(Path(folder) / "recipe.json", recipe)
            for model in settings.models:
                try:
                    run_configs(settings, Path(folder) / "recipe.json", model, settings.first_seed)
                except InputError as error:
                    raise InputError(f"--config: {error}") from None


def pruner():
    """Optuna's median pruner: a trial whose score at a noise-free trial is below the median
    of the completed trials' at the same minute stops (after ``PRUNER_STARTUP_TRIALS``)."""
    import optuna

    return optuna.pruners.MedianPruner(n_startup_trials=PRUNER_STARTUP_TRIALS)


def open_study(args: argparse.Namespace, settings: Settings):
    """The study in ``--storage`` under ``--study-name`` (made if new, the base recipe queued
    as its first trial when a trial can run it: ``base_params``), its sampler seeded
    afresh for this searcher; InputError for a storage that cannot be opened or a study
    started with other settings."""
    import optuna
    import sqlalchemy.exc

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    if args.storage.startswith("sqlite:///"):
        Path(args.storage.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
    try:
        study = optuna.create_study(
            storage=args.storage,
            study_name=args.study_name,
            direction="maximize",
            load_if_exists=True,
            pruner=pruner(),
        )
    except (ValueError, ImportError, sqlalchemy.exc.SQLAlchemyError) as error:
        raise InputError(f"--storage {args.storage}: {error}") from None
    wanted = json.loads(json.dumps(dataclasses.asdict(settings)))
    kept = study.user_attrs.get("settings")
    if kept is None:
        study.set_user_attr("settings", wanted)
        params = base_params(settings.base, settings.drawn)
        if params is not None:  # the base itself first: a reference on the trials' seeds
            study.enqueue_trial(params, user_attrs={"base": True})
    elif kept != wanted:
        raise InputError(
            f"study {args.study_name!r} in {args.storage} runs {kept}, not {wanted}: give "
            "its settings, or another --study-name"
        )
    # A fresh stream per searcher and start: a resumed search does not redraw its trials.
    study.sampler = optuna.samplers.TPESampler(seed=args.seed + len(study.trials))
    return study


def search(study, settings: Settings, trials: int, out: Path, ray) -> None:
    """``trials`` trials of ``study`` on Ray, one per core at a time, each reported after
    every noise-free trial and pruned or told its objective; a trial that fails, or that
    the search leaves unfinished (stopped), is told failed."""
    import optuna

    runs_actor = ray.remote(num_cpus=1)(cluster.importable(TrialRuns))
    running = {}  # the pending next_trials -> (trial, actor, its last trials)
    dt_s = ControlConfig().dt_s
    final_step = steps_in(settings.minutes, dt_s)  # of a run's last noise-free trial
    started = 0

    def start() -> None:
        nonlocal started
        trial = study.ask()
        recipe = suggest(trial, settings.base, settings.drawn)
        folder = out / f"trial-{trial.number:04d}"
        actor = runs_actor.remote(settings, recipe, str(folder))
        running[actor.next_trials.remote()] = (trial, actor, None)
        started += 1

    def end(trial, actor, **told) -> None:
        ray.kill(actor)
        study.tell(trial, **told)
        if started < trials:
            start()

    try:
        for _ in range(min(trials, cluster.cores(ray))):
            start()
        while running:
            (ready,), _ = ray.wait(list(running), num_returns=1)
            trial, actor, last = running[ready]
            found = ray.get(ready)  # a trial that raised stays running: told failed below
            del running[ready]
            if found is None:
                trial.set_user_attr("held", int(sum(t["held"] for t in last)))
                end(trial, actor, values=score(last, settings.eval_seconds))
                continue
            step = steps_in(found[0]["minute"], dt_s)
            trial.report(score(found, settings.eval_seconds), step)
            if step < final_step and trial.should_prune():  # a finished trial keeps its value
                end(trial, actor, state=optuna.trial.TrialState.PRUNED)
            else:
                running[actor.next_trials.remote()] = (trial, actor, found)
    finally:
        for trial, actor, _ in running.values():
            ray.kill(actor)
            study.tell(trial, state=optuna.trial.TrialState.FAIL)


def write_outputs(study, settings: Settings, out: Path) -> Path | None:
    """best.json (the best trial's recipe, with the study's minutes) and Optuna's plots; the
    best recipe's path, or None while no trial has completed."""
    import optuna
    from optuna.visualization import matplotlib as plots

    complete = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    if not complete:
        return None
    best = suggest(optuna.trial.FixedTrial(study.best_trial.params), settings.base, settings.drawn)
    best["train"]["minutes"] = settings.minutes
    recipes.write(out / "best.json", best)
    figures = {
        "history.png": plots.plot_optimization_history,
        "parallel.png": plots.plot_parallel_coordinate,
    }
    if len(complete) > 1:  # an importance needs trials that differ
        figures["importances.png"] = plots.plot_param_importances
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        warnings.simplefilter("ignore", UserWarning)  # of few trials: flat axes, equal shares
        for name, plot in figures.items():
            figure = plot(study).figure
            figure.set_size_inches(10, 6)
            figure.tight_layout()  # the parameters' names in full
            save_figure(figure, out / name)
    return out / "best.json"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m eval.tune",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--trials", type=positive(int), default=20, help="trials this search runs")
    parser.add_argument(
        "--seeds", type=positive(int), default=3, help="K: runs per model and trial"
    )
    parser.add_argument(
        "--first-seed",
        type=number(int, at_least=0),
        default=FIRST_SEED,
        help="S: a trial's runs have seeds S..S+K-1 (not eval.study's 0..N-1)",
    )
    parser.add_argument(
        "--minutes", type=positive(float), default=5.0, help="M: simulated minutes of a run"
    )
    parser.add_argument("--models", nargs="+", default=["long_rod", "short_rod"])
    parser.add_argument(
        "--config",
        default="fast",
        metavar="NAME_OR_FILE",
        help="the base recipe, whose fields the drawn ones replace: one of "
        f"{', '.join(recipes.NAMED)} or a recipe file (twin.train --config)",
    )
    parser.add_argument(
        "--draw",
        nargs="+",
        choices=NAMES,
        default=NAMES,
        metavar="FIELD",
        help="the fields the trials draw, the others staying the base recipe's (default: all "
        f"of them: {', '.join(NAMES)})",
    )
    parser.add_argument(
        "--eval-every",
        type=positive(float),
        default=1.0,
        help="simulated minutes between the noise-free trials the pruner sees",
    )
    parser.add_argument(
        "--eval-seconds",
        type=positive(float),
        default=TrainConfig.eval_seconds,
        help="length of a noise-free trial [s]",
    )
    parser.add_argument(
        "--storage",
        default=DEFAULT_STORAGE,
        help="the study's Optuna RDB storage: sqlite:///FILE or any SQLAlchemy URL, e.g. "
        "postgresql://user:password@host/db to share it between searchers",
    )
    parser.add_argument("--study-name", default="co3620", help="the study in the storage")
    parser.add_argument(
        "--address",
        help="the Ray cluster's address (auto: the one this machine joined with ray start; "
        "HOST:PORT: its head); default: Ray on this machine, one trial per core",
    )
    parser.add_argument(
        "--seed",
        type=number(int, at_least=0),
        default=0,
        help="of the sampler (with the study's trial count): one per searcher",
    )
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="where the studies go")
    return parser


def main(argv: list[str] | None = None):
    """Run the search; returns the study."""
    parser = build_parser()
    args = parser.parse_args(argv)
    with user_errors_reported(parser):
        for model in args.models:
            models.load(model)
        settings = Settings(
            models=tuple(args.models),
            seeds=args.seeds,
            first_seed=args.first_seed,
            minutes=args.minutes,
            eval_every_minutes=args.eval_every,
            eval_seconds=args.eval_seconds,
            base=recipes.named_or_read(args.config),
            drawn=tuple(name for name in NAMES if name in args.draw),
        )
        cluster.ray_module()
        check_base(settings)
        study = open_study(args, settings)
        out = args.out / args.study_name
        with cluster.connected(args.address) as ray:
            search(study, settings, args.trials, out, ray)
        best = write_outputs(study, settings, out)
    states = [trial.state.name.lower() for trial in study.trials]
    counts = ", ".join(f"{states.count(s)} {s}" for s in dict.fromkeys(states))
    print(f"study {args.study_name!r} in {args.storage}: {len(states)} trials ({counts})")
    if best is not None:
        trial = study.best_trial
        print(f"best: trial {trial.number}, score {trial.value:.4f}, {trial.params}")
        print(f"its recipe: {best} (python -m twin.train --config {best})")
    for trial in study.trials:
        if trial.user_attrs.get("base") and trial.state.is_finished():
            found = "no score" if trial.value is None else f"score {trial.value:.4f}"
            state = trial.state.name.lower()
            print(f"the base recipe ({args.config}): trial {trial.number}, {state}, {found}")
    return study


if __name__ == "__main__":
    main()
