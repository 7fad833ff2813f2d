"""Train DDPG in the twin like on the rig: one continuous run, updates at every control step.

    python -m twin.train --model long_rod

One run without resets, of T_t = 20 simulated minutes (60,000 steps at 50 Hz) with the default
recipe (``validated_tracking``, twin.recipes, which keeps the actor that does best in the x_ref
step trial; ``--config fast``: 3 minutes; ``--config report``: the report's 30): the
safeguards keep the cart on the rail. If the hard limit |x| > x_max is hit anyway, the twin
resets and the run counts it. Writes into ``logs/<run>/``: ``config.json``, ``metrics.jsonl``
(one line per simulated minute), periodic checkpoints (``checkpoints/step-NNNNNNN/``, the replay
memory included, for ``--resume``), the final ``actor.safetensors`` and ``agent.safetensors``,
and rerun recordings ``train.rrd`` (per-step series, per-minute figures) and ``trials.rrd`` (the
noise-free trials; ``twin.training_log``). ``--link can`` trains through the rig's CAN protocol
instead (twin/can/README.md); its runs resume as exactly. ``--randomize BOX`` redraws the rig
from an uncertainty box (``twin.boxes``) at every restart (domain randomisation); ``--init-from
ACTOR_OR_RUN`` fine-tunes from a prior (``initial_agent``); ``--control FIELD=VALUE`` changes
the control framework (``twin.ControlConfig``: a reward option of ``twin.reward.REWARDS``,
``safeguards=false``, a threshold). ``--config RECIPE`` takes the run's defaults from a named
recipe or a recipe file (twin.recipes). ``--demonstrations OPTIMAL_JSON`` plays eval.optimal's
time-optimal swing-up in place of the agent after a share of the restarts from hanging rest,
for the agent to learn from (twin.demonstration). ``--keep-actor validated`` ends the run with
the actor, of those at its evaluations, that swings up fastest on validation rigs drawn from its
box, the last one beside it (twin.validation).

Departure from the rig, on by default (``--bring-down-after 0`` turns it off): once the pole
has been upright for 20 s, the twin is reset to hanging rest, as a teacher would bring the
pendulum down by hand. Without it the memory comes to hold only balancing data and the agent
forgets the swing-up (recipe-findings §3).
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

import twin
from agents import checkpoint
from agents.config import DDPGConfig
from agents.ddpg import DDPG
from twin import boxes, demonstration, overrides, recipes, validation
from twin.actors import actor_or_run_file, check_fits_the_twin
from twin.can import protocol
from twin.can.dsp import DSPConfig
from twin.can.ecd import ECDConfig
from twin.can.faults import Faults
from twin.can.link import CanSource, LinkConfig
from twin.cli import (
    STOPPED_STATUS,
    InputError,
    command_line,
    number,
    positive,
    user_errors_reported,
)
from twin.config import ControlConfig
from twin.files import timestamped_output
from twin.recipes import AGENT_SET_BY, CONTROL_SET_BY
from twin.trainer import (
    DirectSource,
    StepSource,
    TrainConfig,
    Trainer,
    last_checkpoint,
    read_config,
)

#: A fine-tuning run (--init-from) starts from a policy that already swings up: exploration a
#: quarter of the report's σ^init, lest it knock the pole off what the prior holds, and
#: learning rates a tenth of the report's (the critic's only if it was loaded: a fresh critic
#: learns from scratch). A fresh critic first learns alone for FINE_TUNING_CRITIC_WARMUP_S
#: (DDPGConfig.critic_warmup_steps) while the prior acts. Defaults beneath --agent, which
#: overrides them.
FINE_TUNING_SIGMA_INIT = DDPGConfig().ou_sigma_init / 4
FINE_TUNING_LR_SCALE = 0.1
FINE_TUNING_CRITIC_WARMUP_S = 20.0
#: The networks' shape, taken from the checkpoint a fine-tuning run starts from.
ARCHITECTURE = ("actor_hidden", "critic_hidden", "leaky_alpha", "actor_output_bound")
#: The checkpoints --init-from reads.
START_KINDS = (checkpoint.ACTOR, checkpoint.AGENT, checkpoint.TRAINING_STATE)
#: The option of each TrainConfig field (the destination in the parsed arguments), by which a
#: recipe file (--config) sets its default.
TRAIN_OPTIONS = {
    "model": "model",
    "minutes": "minutes",
    "seed": "seed",
    "eval_every_minutes": "eval_every",
    "eval_seconds": "eval_seconds",
    "checkpoint_every_minutes": "checkpoint_every",
    "bring_down_after_upright_s": "bring_down_after",
    "randomize": "randomize",
    "x_ref_practice_m": "x_ref_practice",
    "x_ref_practice_hold_s": "x_ref_hold",
    "restart_anywhere_share": "restart_anywhere",
    "init_from": "init_from",
    "mirror": "mirror",
    "demonstrations": "demonstrations",
    "demonstration_share": "demonstration_share",
    "demonstrations_first": "demonstrations_first",
    "keep_actor": "keep_actor",
    "validation_rigs": "validation_rigs",
    "validation_box": "validation_box",
    "validation_trial": "validation_trial",
}
DSP_SET_BY = {"bring_down_after_upright_s": "--bring-down-after", "noise_seed": "--seed"}
EPILOG = f"""exit status:
  0  the run is done
  2  a mistake in the command or in a file it names (one line "error: ...")
  {STOPPED_STATUS}  the run stopped from outside: with --link can, the link stalled (no training
     step for --ecd stall_timeout_s, 60 s by default: the DSP silent, no actor accepted, the
     frames unusable). One line "error: ..." says what the learner saw; the run's state is
     saved, and --resume RUN_DIR continues it once the link is back."""


def build_parser(error: Callable[[str], NoReturn] | None = None) -> argparse.ArgumentParser:
    """twin.train's parser; ``error`` takes its errors instead of exiting, for a tool that
    checks the options of runs it starts (eval.study, eval.tune) and reports in its own name."""
    parser = argparse.ArgumentParser(
        prog="python -m twin.train",
        description=__doc__,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    if error is not None:
        parser.error = error
    defaults = TrainConfig()
    parser.add_argument(
        "--model",
        default=defaults.model,
        help="model name (long_rod, short_rod, or one in models/) or MJCF path",
    )
    parser.add_argument(
        "--minutes", type=float, default=defaults.minutes, help="simulated training time T_t"
    )
    parser.add_argument("--seed", type=int, default=defaults.seed, help="seed of the whole run")
    parser.add_argument(
        "--out", type=Path, help="run directory (default logs/<model>-seed<seed>-<time>)"
    )
    parser.add_argument(
        "--config",
        default=recipes.DEFAULT,
        metavar="RECIPE",
        help=f"the recipe (twin/recipes.py): a named one ({', '.join(recipes.NAMED)}; default "
        f"{recipes.DEFAULT}) or a file: JSON with sections train (TrainConfig fields), agent "
        "(DDPGConfig fields) and control (ControlConfig fields) holding the fields they set, "
        'e.g. {"agent": {"updates_per_step": 4}}; its values are defaults beneath these '
        "options, and replace the defaults their help names, which are a run's without a "
        "recipe's fields (eval.tune writes one)",
    )
    parser.add_argument(
        "--resume",
        type=Path,
        metavar="RUN_DIR",
        help="continue the run in RUN_DIR exactly from its last checkpoint, direct or CAN "
        "(its saved configuration is used; of the other options only --realtime and "
        "--no-progress apply)",
    )
    parser.add_argument(
        "--eval-every",
        type=float,
        default=defaults.eval_every_minutes,
        help="simulated minutes between noise-free trials",
    )
    parser.add_argument(
        "--eval-seconds", type=float, default=defaults.eval_seconds, help="length of a trial"
    )
    parser.add_argument(
        "--checkpoint-every",
        type=float,
        default=defaults.checkpoint_every_minutes,
        help="simulated minutes between checkpoints",
    )
    parser.add_argument(
        "--bring-down-after",
        type=float,
        default=defaults.bring_down_after_upright_s,
        help="reset to hanging rest after the pole was upright this long [s]; 0: never",
    )
    parser.add_argument(
        "--randomize",
        metavar="BOX",
        help="domain randomisation: draw the rig from BOX (twin.boxes: default, wide, any_rod, "
        "fitted:REPORT) at the start and anew at every bring-down and hard-limit reset, "
        "seeded by --seed; the draws go into metrics.jsonl and train.rrd (/rig); the "
        "noise-free trials stay on --model itself. With --link can the DSP emulator's twin "
        "is redrawn",
    )
    parser.add_argument(
        "--x-ref-practice",
        type=number(float, at_least=0),
        default=defaults.x_ref_practice_m,
        metavar="M",
        help="train at x_ref stepped at random within ±M [m] (at most x_safe), a new one every "
        "--x-ref-hold seconds after the first (0 while the pole swings up from rest), drawn "
        "by the run's seed; 0: x_ref = 0 throughout, as the report (the trials stay at 0)",
    )
    parser.add_argument(
        "--x-ref-hold",
        type=positive(float),
        default=defaults.x_ref_practice_hold_s,
        metavar="S",
        help="seconds each practice x_ref holds",
    )
    parser.add_argument(
        "--restart-anywhere",
        type=number(float, at_least=0),
        default=defaults.restart_anywhere_share,
        metavar="SHARE",
        help="the share (0 to 1) of the twin's restarts that put the pole at a random angle "
        "and speed rather than hanging at rest, so that the agent meets every energy of a "
        "swing-up early (twin.task); 0: hanging rest always, as the rig. Direct link only",
    )
    parser.add_argument(
        "--mirror",
        action=argparse.BooleanOptionalAction,
        default=defaults.mirror,
        help="mirrored replay: each drawn experience is replaced by its mirror image (x, θ, "
        "speeds, commands and x_ref negated) with probability 1/2, so that every swing teaches "
        "both sides; the rig and the reward are symmetric so (agents/README.md)",
    )
    parser.add_argument(
        "--demonstrations",
        metavar="OPTIMAL_JSON",
        help="learn from a demonstration: the time-optimal swing-up of the model "
        "(optimal.json of python -m eval.optimal --model MODEL, or optimal: the one shipped "
        "in models/demonstrations/) played open loop in place of the agent's actions after a "
        "share of the restarts from hanging rest, its transitions stored as the agent's or, "
        "with --agent demonstration_rows=D, in a memory of their own (twin.demonstration). "
        "Direct link only",
    )
    parser.add_argument(
        "--demonstration-share",
        type=number(float, at_least=0),
        default=defaults.demonstration_share,
        metavar="SHARE",
        help="the share (0 to 1) of the restarts from hanging rest (the start, bring-downs, "
        "hard-limit resets) that play --demonstrations (default: half)",
    )
    parser.add_argument(
        "--demonstrations-first",
        type=number(int, at_least=0),
        default=defaults.demonstrations_first,
        metavar="N",
        help="begin the run with N of --demonstrations in a row, the twin restarted from "
        "hanging rest after each (on a rig drawn anew with --randomize); their steps are the "
        "run's",
    )
    parser.add_argument(
        "--keep-actor",
        choices=validation.KEEP_ACTORS,
        default=defaults.keep_actor,
        help="the actor.safetensors the run ends with: the last actor (default), or, of the "
        "actors at the evaluations (--eval-every), the one that swings up fastest on "
        "--validation-rigs rigs drawn from --validation-box (a trial fails if it does not "
        "hold or a safeguard acts), the last then actor-last.safetensors (twin.validation)",
    )
    parser.add_argument(
        "--validation-rigs",
        type=number(int, at_least=1),
        default=defaults.validation_rigs,
        metavar="N",
        help="rigs of --keep-actor validated (default: %(default)s)",
    )
    parser.add_argument(
        "--validation-box",
        metavar="BOX",
        help="the box --keep-actor validated draws its rigs from (twin.boxes: default, wide, "
        f"any_rod, fitted:REPORT), or {validation.MODEL}: the model itself, each trial from "
        "its own start near hanging rest (default: --randomize's box, else default)",
    )
    parser.add_argument(
        "--validation-trial",
        choices=validation.VALIDATION_TRIALS,
        default=defaults.validation_trial,
        help="what a trial of --keep-actor validated judges: the swing-up (default), or "
        "tracking: the study's x_ref step trial, failing too if the cart is not within ±1 cm "
        "of x_ref 4 s after the swing-up or the 0.1 m step does not settle within 3 s",
    )
    parser.add_argument(
        "--init-from",
        metavar="ACTOR_OR_RUN",
        help="fine-tune: start from a shipped policy (long_rod, short_rod: its actor and the "
        "critic shipped with it), an actor or agent .safetensors file, or a run folder (its "
        "agent.safetensors: actor and critic); targets "
        f"start equal to them, σ^init is {FINE_TUNING_SIGMA_INIT:g} and the learning rates "
        f"×{FINE_TUNING_LR_SCALE:g} (the critic's if it was loaded; a fresh critic learns "
        f"alone for the first {FINE_TUNING_CRITIC_WARMUP_S:g} s) unless --agent sets them",
    )
    overrides.add_option(parser, "--agent", DDPGConfig, AGENT_SET_BY, "actor_output_bound=none")
    overrides.add_option(
        parser,
        "--control",
        ControlConfig,
        CONTROL_SET_BY,
        "reward=guarded (twin.reward.REWARDS) or safeguards=false",
    )
    parser.add_argument(
        "--link",
        choices=("direct", "can"),
        default="direct",
        help="direct: agent and twin in one loop; can: through the CAN protocol, a DSP "
        "emulator and the learner on a simulated 1 Mbit/s bus (twin/can/README.md)",
    )
    parser.add_argument(
        "--realtime", action="store_true", help="with --link can: pace to the wall clock (50 Hz)"
    )
    with_can = "; with --link can"
    overrides.add_option(parser, "--ecd", ECDConfig, {}, "training_format=float16", with_can)
    overrides.add_option(parser, "--dsp", DSPConfig, DSP_SET_BY, "on_heartbeat_loss=stop", with_can)
    overrides.add_option(parser, "--faults", Faults, {}, "drop=0.01 (both nodes)", with_can)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def control_config(parser: argparse.ArgumentParser, args: argparse.Namespace) -> ControlConfig:
    """A new run's ControlConfig: the report's, with the recipe's fields, ``--control``
    overrides and the agent's γ; a field out of range (an unknown reward) is ``parser``'s
    error."""
    fields = recipes.control_fields(
        args.recipe_control | dict(args.control), args.recipe_agent | dict(args.agent)
    )
    try:
        return ControlConfig(**fields)
    except ValueError as error:
        parser.error(f"argument --control: {error}")


def parse_args(parser: argparse.ArgumentParser, argv: list[str] | None) -> argparse.Namespace:
    """The options of a run, with the recipe's (``--config``) values as defaults beneath the
    command line's; its agent fields in ``recipe_agent``, beneath ``--agent``'s and a prior's
    (``fine_tuning_defaults``), its control fields in ``recipe_control``, beneath
    ``--control``'s. InputError for a bad file."""
    args = parser.parse_args(argv)
    if args.resume is not None:
        return args
    recipe = recipes.named_or_read(args.config)
    defaults = {TRAIN_OPTIONS[name]: value for name, value in recipe["train"].items()}
    # argparse keeps what a namespace holds unless the command line sets it; setting them as
    # the parser's defaults instead would carry them into its next parse of another recipe.
    args = parser.parse_args(argv, namespace=argparse.Namespace(**defaults))
    args.recipe_agent = recipe["agent"]
    args.recipe_control = recipe["control"]
    return args


def configs(parser: argparse.ArgumentParser, args: argparse.Namespace, control: ControlConfig):
    """(TrainConfig, DDPGConfig, LinkConfig or None for --link direct) from a new run's options;
    every configuration error (the model is loaded to check it) is ``parser``'s error, before
    anything is written."""
    for name in ("ecd", "dsp", "faults"):
        if getattr(args, name) and args.link != "can":
            parser.error(f"--{name} needs --link can")
    if args.realtime and args.link != "can":
        parser.error("--realtime needs --link can")
    try:
        return _configs(args, control)
    except (ValueError, FileNotFoundError) as error:
        parser.error(str(error))


def new_run(parser: argparse.ArgumentParser, args: argparse.Namespace):
    """A new run's (ControlConfig, TrainConfig, DDPGConfig, LinkConfig or None): the control
    framework of ``control_config`` (the reward's γ the agent's), then ``configs`` under it."""
    control = control_config(parser, args)
    return control, *configs(parser, args, control)


def _configs(args: argparse.Namespace, control: ControlConfig):
    options = {name: getattr(args, dest) for name, dest in TRAIN_OPTIONS.items()}
    config = TrainConfig(**options | {"model": str(args.model), "init_from": None})
    twin.models.load(config.model)
    if config.demonstrations is not None:  # checked now; the run reads it where it starts
        if config.demonstrations != demonstration.SHIPPED:
            shown = str(Path(config.demonstrations).resolve())
            config = dataclasses.replace(config, demonstrations=shown)
        shown = demonstration.demonstration_file(config.demonstrations, config.model)
        demonstration.read_commands(shown, config.model, control.v_max_m_s)
    if config.x_ref_practice_m > control.x_safe_m:
        raise InputError(
            f"--x-ref-practice {config.x_ref_practice_m:g} m is beyond x_safe = "
            f"{control.x_safe_m:g} m, where the position safeguard takes over"
        )
    if config.randomize:
        boxes.box(config.randomize)
    if config.validation_box not in (None, validation.MODEL):
        try:
            boxes.box(config.validation_box)
        except InputError as error:
            raise InputError(f"--validation-box: {error}; or {validation.MODEL}") from None
    prior = {}
    if args.init_from is not None:
        start = actor_or_run_file(args.init_from)
        config = dataclasses.replace(config, init_from=str(start))
        prior_checkpoint = checkpoint.read(start, START_KINDS)
        check_fits_the_twin(
            start,
            prior_checkpoint.config.obs_dim,
            control.observation,
            remedy="fine-tune it with --control observation={}",
        )
        prior = fine_tuning_defaults(prior_checkpoint, args.recipe_agent, control.dt_s)
    agent = DDPGConfig(
        **args.recipe_agent | prior | dict(args.agent),
        obs_dim=control.obs_dim,
        mirror_signs=control.mirror_signs if config.mirror else (),
        total_steps=config.steps(control.dt_s),
        seed=config.seed,
        dt_s=control.dt_s,
    )
    if agent.demonstration_rows and config.demonstrations is None:
        raise InputError(
            "--agent demonstration_rows draws from the demonstrations' memory: it needs "
            "--demonstrations OPTIMAL_JSON to fill it"
        )
    if args.link != "can":
        return config, agent, None
    if config.restart_anywhere_share:
        raise InputError(
            "--restart-anywhere is the twin's alone: over --link can the DSP restarts the rig "
            "from hanging rest, as a rig does"
        )
    if config.demonstrations is not None:
        raise InputError(
            "--demonstrations is the twin's alone: over --link can the DSP acts on the "
            "learner's actors, not on a list of commands"
        )
    try:
        protocol.state_frames(control.observation)
    except ValueError as error:
        raise InputError(f"--link can: {error}") from None
    link = LinkConfig(
        dsp=DSPConfig(**dict(args.dsp)),
        ecd=ECDConfig(**dict(args.ecd)),
        faults=Faults(**dict(args.faults)),
    )
    return config, agent, link


def fine_tuning_defaults(prior: checkpoint.Checkpoint, recipe_agent: dict, dt_s: float) -> dict:
    """The agent's fields a run that starts from ``prior`` takes by default: its networks'
    shape, and the exploration and learning rates of a short run (``FINE_TUNING_*``: the
    recipe's learning rates scaled), with a critic warm-up if ``prior`` holds no critic."""
    defaults, scale = DDPGConfig(**recipe_agent), FINE_TUNING_LR_SCALE
    fields = {name: getattr(prior.config, name) for name in ARCHITECTURE}
    fields |= {"ou_sigma_init": FINE_TUNING_SIGMA_INIT}
    networks = ("actor", "critic") if prior.kind != checkpoint.ACTOR else ("actor",)
    for net in networks:
        for end in ("init", "final"):
            fields[f"{net}_lr_{end}"] = getattr(defaults, f"{net}_lr_{end}") * scale
    if prior.kind == checkpoint.ACTOR:
        fields["critic_warmup_steps"] = round(FINE_TUNING_CRITIC_WARMUP_S / dt_s)
    return fields


def initial_agent(config: TrainConfig, agent_config: DDPGConfig) -> DDPG:
    """A new run's agent: fresh, or started from ``config.init_from``."""
    agent = DDPG(agent_config)
    if config.init_from is not None:
        agent.start_from(config.init_from)
    return agent


def _source(
    config: TrainConfig,
    agent: DDPG,
    control: ControlConfig,
    link: LinkConfig | None,
    *,
    realtime: bool,
    made_by: str,
) -> StepSource:
    """The run's step source: the twin directly (``link`` None), or the CAN link."""
    if link is None:
        return DirectSource(config, agent, control)
    return CanSource(config, agent, control, link, realtime=realtime, made_by=made_by)


def _resumed(run_dir: Path, *, realtime: bool, made_by: str) -> Trainer:
    """The trainer of the run in ``run_dir`` as its last checkpoint left it (of a finished
    run: to write its outputs again); InputError if there is no such run, no checkpoint, or
    one that does not fit."""
    saved = read_config(run_dir)
    link = None
    if "link" in saved:
        try:
            link = LinkConfig.from_dict(saved["link"])
        except (TypeError, ValueError) as error:
            raise InputError(f"{run_dir / 'config.json'}: invalid link section: {error}") from None
    if realtime and link is None:
        raise InputError(f"--realtime needs --link can; the run in {run_dir} is a direct one")
    checkpoint = last_checkpoint(run_dir)
    agent = DDPG.load_training_state(checkpoint / "agent.safetensors")
    if agent.config != saved["agent"]:
        raise InputError(f"{checkpoint}: its agent is not configured as the run's config.json")
    source = _source(
        saved["train"], agent, saved["control"], link, realtime=realtime, made_by=made_by
    )
    trainer = Trainer(source)
    trainer.restore(checkpoint)
    return trainer


def main(argv: list[str] | None = None) -> Path:
    parser = build_parser()
    made_by = command_line("twin.train", argv)
    with user_errors_reported(parser):
        args = parse_args(parser, argv)
        if args.resume is not None:
            out = args.resume
            trainer = _resumed(out, realtime=args.realtime, made_by=made_by)
        else:
            control, config, agent_config, link = new_run(parser, args)
            out = args.out or timestamped_output(Path(config.model).stem, f"seed{config.seed}")
            source = _source(
                config,
                initial_agent(config, agent_config),
                control,
                link,
                realtime=args.realtime,
                made_by=made_by,
            )
            trainer = Trainer(source)
        trainer.run(out, progress=not args.no_progress)
    final, last_minute = trainer.trials[-1], trainer.minutes[-1]
    print(
        f"{out}: swing-up {final['swing_up_time_s']} s, held {final['held']}, "
        f"hard-limit hits {last_minute['hard_limit_hits']}"
    )
    if "kept_minute" in final:
        kept = next(t for t in trainer.trials if t["minute"] == final["kept_minute"])
        score = kept["validation"]
        print(
            f"actor.safetensors: the actor of minute {kept['minute']:g} (on the validation "
            f"rigs: median swing-up {score['median_swing_up_time_s']} s, {score['failed']} of "
            f"{score['rigs']} failed; its noise-free trial {kept['swing_up_time_s']} s); the "
            "last is actor-last.safetensors"
        )
    return out


if __name__ == "__main__":
    main()
