"""The ``spikemap`` command line (also ``python -m spikemap``).

Subcommands live in :data:`COMMANDS`; to add one, write a function that runs
it (returning the exit status) and one that adds its arguments to a parser,
and register them with :func:`command`::

    def _run_fidelity(args) -> int: ...

    @command("fidelity", "Compare the spiking mapper with exact VSA-OGM.", _run_fidelity)
    def _fidelity_args(parser): ...

Example:
    >>> from spikemap.cli import build_parser
    >>> args = build_parser().parse_args(["train", "--mapper", "none", "--steps", "64"])
    >>> args.command, args.mapper, args.steps
    ('train', 'none', 64)
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional, Sequence

from spikemap.checkpoints import CHECKPOINT_EVERY_S


@dataclass(frozen=True)
class Command:
    """One subcommand: its help line, argument setup and runner."""

    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    #: Python keywords of the called API that an option sets under another
    #: name (keyword -> the option's ``dest``), so errors name the flag.
    keywords: tuple[tuple[str, str], ...] = ()


#: Subcommands by name, in the order ``--help`` lists them.
COMMANDS: dict[str, Command] = {}


def command(name: str, help: str, run: Callable[[argparse.Namespace], int],
            keywords: Optional[dict[str, str]] = None):
    """Decorator registering ``add_arguments`` as subcommand ``name``."""

    def register(add_arguments: Callable[[argparse.ArgumentParser], None]):
        COMMANDS[name] = Command(help, add_arguments, run, tuple((keywords or {}).items()))
        return add_arguments

    return register


# -- train ------------------------------------------------------------------


def _run_train(args: argparse.Namespace) -> int:
    from spikemap._extras import require

    require("rl", "spikemap train")
    from spikemap.rl import TrainConfig, check_outputs, train

    config = TrainConfig(
        env=args.env,
        level=None if args.size is not None else args.level,
        size=args.size,
        mapper=args.mapper,
        gamma=args.gamma,
        lr=args.lr,
        steps=args.steps,
        seed=args.seed,
        out=args.out,
        n_steps=args.n_steps,
        n_envs=args.n_envs,
        batch_size=args.batch_size,
        n_epochs=args.n_epochs,
        torch_threads=args.torch_threads,
        mapper_threads=args.mapper_threads,
        progress_bar=not args.no_progress,
        track=args.track,
        tracks_dir=args.tracks_dir,
        ogm_shape=_shape(args.ogm_shape),
    )
    from spikemap.checkpoints import check_checkpoint_every
    from spikemap.experiments.runner import run_lock

    # Bad settings are refused before the lock makes the checkpoint folder.
    config.validate()
    check_checkpoint_every(args.checkpoint_every)
    ckpt = Path(args.checkpoint_dir) if args.checkpoint_dir is not None else None
    check_outputs(config, ckpt)
    # A second command on the same checkpoint folder is refused, not
    # interleaved with this one's checkpoints.
    with run_lock(ckpt, wait=False):
        summary = train(config, checkpoint_dir=ckpt, checkpoint_every_s=args.checkpoint_every)
        if ckpt is not None:
            from spikemap.checkpoints import discard_checkpoint

            # The run folder is written: rerunning the command trains anew.
            discard_checkpoint(ckpt)
    latency = summary["ogm_mean_latency_s"]
    print(
        f"trained {summary['timesteps']} steps in {summary['train_seconds']:.1f} s "
        f"({summary['steps_per_second']:.0f} steps/s), {summary['episodes']} episodes, "
        f"mean episode reward {summary['mean_episode_reward']}, mean OGM latency "
        + (f"{latency * 1e3:.3f} ms" if latency is not None else "n/a")
        + f"; run in {config.out}"
    )
    return 0


def _shape(text: Optional[str]) -> Optional[tuple[int, int]]:
    if text is None:
        return None
    from spikemap import InvalidParameterError

    try:
        nx, ny = (int(v) for v in text.split(","))
    except ValueError:
        raise InvalidParameterError(f"--ogm-shape must be NX,NY, got {text!r}") from None
    return nx, ny


@command("train", "Train PPO on an environment, optionally through a mapper.", _run_train)
def _train_args(p: argparse.ArgumentParser) -> None:
    # (not from spikemap.rl: importing torch would make `--help` take seconds)
    from spikemap.wrappers import MAPPER_NAMES

    p.add_argument("--env", choices=("mars", "racecar"), default="mars", help="environment")
    p.add_argument("--level", type=int, default=1, help="paper level: 1, 5 or 10")
    p.add_argument("--size", type=int, default=None, help="map side (overrides --level)")
    p.add_argument("--track", default=None,
                   help="racecar: track name or map YAML (default: the procedural track); "
                        "comma-separated names train on each in turn (multi-map)")
    p.add_argument("--tracks-dir", default=None,
                   help="racecar: folder of <name>.yaml maps (else $SPIKEMAP_TRACKS_DIR)")
    p.add_argument("--mapper", choices=("none", *MAPPER_NAMES), default="vsa",
                   help="occupancy-grid mapper between env and policy ('none': plain observation)")
    p.add_argument("--ogm-shape", default=None, metavar="NX,NY",
                   help="grid shape the policy sees (padded/cropped; for runs over several tracks)")
    p.add_argument("--gamma", type=float, default=0.99, help="PPO discount factor")
    p.add_argument("--lr", type=float, default=3e-4, help="PPO learning rate")
    p.add_argument("--steps", type=int, default=100_000, help="training steps (per track)")
    p.add_argument("--seed", type=int, default=0, help="PPO and env seed")
    p.add_argument("--out", default="runs/default",
                   help="run folder (created once the arguments are valid; one that holds a "
                        "finished run is refused)")
    p.add_argument("--n-envs", type=int, default=1,
                   help="envs stepped together, each with its own mapper")
    p.add_argument("--n-steps", type=int, default=None,
                   help="PPO rollout steps per env (default: 2048 / n-envs)")
    p.add_argument("--batch-size", type=int, default=64, help="PPO minibatch size")
    p.add_argument("--n-epochs", type=int, default=10, help="PPO epochs per update")
    p.add_argument("--torch-threads", type=int, default=1, help="torch threads")
    p.add_argument("--mapper-threads", type=int, default=1,
                   help="mapper (rayon) threads, via RAYON_NUM_THREADS unless set")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--checkpoint-dir", default=None,
                   help="save training checkpoints here and go on from one found here "
                        "(the same command continues a killed run; its checkpoint files are removed once "
                        "the run is written, other files are left; "
                        "refused while another process trains into it)")
    p.add_argument("--checkpoint-every", type=float, default=CHECKPOINT_EVERY_S,
                   metavar="SECONDS", help="seconds between checkpoints")


# -- evaluate ----------------------------------------------------------------


def _run_evaluate(args: argparse.Namespace) -> int:
    from spikemap._extras import require

    require("rl", "spikemap evaluate")
    if args.render:
        require("plots", "spikemap evaluate --render")
    from spikemap import InvalidParameterError
    from spikemap.evaluation import evaluate, evaluate_random
    from spikemap.rl import load_run_config

    log = None if args.quiet else print
    config = load_run_config(args.run)
    if args.stall_seconds is not None and config.env != "racecar":
        raise InvalidParameterError("--stall-seconds applies to race-car runs only")
    stall = {} if args.stall_seconds is None else {"stall_timeout_s": args.stall_seconds}
    if args.random_policy:
        if args.mapper is not None:
            raise InvalidParameterError("--mapper applies to trained policies only")
        result = evaluate_random(config, args.run, args.episodes, args.seed, track=args.track,
                                 log=log, **stall)
    else:
        result = evaluate(args.run, args.episodes, args.seed, track=args.track,
                          deterministic=not args.stochastic, render=args.render, log=log,
                          mapper=args.mapper, **stall)
    seeds = result["seeds"]
    print(
        f"mean reward {result['mean_reward']:.2f} +- {result['std_reward']:.2f} "
        f"over {len(seeds)} {result['unit']} of {result['target']} (seeds {seeds[0]}..{seeds[-1]}); "
        f"written to {args.run}/{result['file']}"
        + (f" and {result['trajectory'].replace('.npz', '.png')}" if "trajectory" in result else "")
    )
    if args.json:
        print(json.dumps(result))
    return 0


@command("evaluate", "Evaluate a trained run on unseen layouts (MarsExplorer) or starts (race car).",
         _run_evaluate, keywords={"stall_timeout_s": "stall_seconds"})
def _evaluate_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--run", required=True, help="run folder written by `spikemap train`")
    p.add_argument("--layouts", "--starts", dest="episodes", type=int, default=None,
                   help="unseen layouts (MarsExplorer, default 25) or random starts "
                        "(race car, default 5)")
    p.add_argument("--seed", type=int, default=1000, help="first reset seed")
    p.add_argument("--track", default=None,
                   help="racecar: evaluate on this track (default: the last training track)")
    p.add_argument("--stall-seconds", type=float, default=None,
                   help="racecar: end an episode after this many simulated seconds "
                        "without progress (default: spikemap.evaluation.STALL_TIMEOUT_S, 10)")
    p.add_argument("--stochastic", action="store_true", help="sample actions")
    p.add_argument("--mapper", default=None,
                   help="observe through this mapper instead of the run's own, at its defaults "
                        "(e.g. spiking for a policy trained with vsa; the observation space "
                        "must match)")
    p.add_argument("--random-policy", action="store_true",
                   help="evaluate uniformly random actions instead (the baseline)")
    p.add_argument("--render", action="store_true",
                   help="also draw the first episode: path over the true map and the mapper's grid")
    p.add_argument("--quiet", action="store_true", help="no line per episode")
    p.add_argument("--json", action="store_true", help="also print the result as JSON")


# -- sweep -----------------------------------------------------------------------


def _run_sweep(args: argparse.Namespace) -> int:
    from spikemap._extras import require

    require("rl", "spikemap sweep")
    require("experiments", "spikemap sweep")
    if args.ray:
        require("distributed", "spikemap sweep --ray")
    from spikemap.experiments.executors import LocalExecutor, RayExecutor
    from spikemap.experiments.protocol import load_protocol
    from spikemap.experiments.sweep import sweep

    if args.shared_checkpoints and not args.ray:
        print("spikemap sweep: error: --shared-checkpoints applies to --ray "
              "(local runs write checkpoints unless --no-checkpoints)", file=sys.stderr)
        return 2
    protocol = load_protocol(args.protocol, tracks_dir=args.tracks_dir)
    try:
        executor = (RayExecutor(args.ray, checkpoints=args.shared_checkpoints) if args.ray
                    else LocalExecutor(args.jobs))
    except ImportError as exc:
        print(f"spikemap sweep: error: {exc}", file=sys.stderr)
        return 2
    counts = sweep(protocol, args.out, executor, retry_failed=args.retry_failed,
                   progress=not args.no_progress, log=lambda line: print(line, flush=True),
                   checkpoint_every_s=None if args.no_checkpoints else args.checkpoint_every)
    return 1 if counts["failed"] else 0


@command("sweep", "Run an experiment protocol (TOML) into a resumable sweep folder.", _run_sweep)
def _sweep_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("protocol", help="protocol file, e.g. protocols/quick.toml")
    p.add_argument("--out", required=True, help="sweep folder (created; resumed when it exists)")
    p.add_argument("--jobs", type=int, default=None,
                   help="local runs at once (default: the number of cores)")
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run on Ray instead: 'auto' (the running cluster) or an address")
    p.add_argument("--tracks-dir", default=None,
                   help="race-car tracks folder (default: the protocol's, else $SPIKEMAP_TRACKS_DIR)")
    p.add_argument("--retry-failed", action="store_true", help="rerun runs that failed")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--checkpoint-every", type=float, default=CHECKPOINT_EVERY_S,
                   metavar="SECONDS",
                   help="seconds between a run's training checkpoints in OUT/.checkpoints; "
                        "an unfinished run goes on from its last")
    p.add_argument("--no-checkpoints", action="store_true",
                   help="no training checkpoints (an unfinished run starts again)")
    p.add_argument("--shared-checkpoints", action="store_true",
                   help="with --ray: the nodes share OUT's file system, so Ray runs write "
                        "checkpoints too (without it they do not)")


# -- report ----------------------------------------------------------------------


def _run_report(args: argparse.Namespace) -> int:
    from spikemap._extras import require

    require("experiments", "spikemap report")
    from spikemap.experiments.report import report

    path = report(args.runs, args.out)
    print(f"report written to {path}")
    return 0


@command("report", "Tables, statistics and figures of a sweep folder.", _run_report)
def _report_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("runs", help="sweep folder written by `spikemap sweep`")
    p.add_argument("--out", required=True, help="report folder (report.md and PNGs)")


# -- entry point ---------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    """The parser with every registered subcommand; each ``--help`` shows
    the defaults."""
    from spikemap import __version__

    parser = argparse.ArgumentParser(
        prog="spikemap", description="Spiking occupancy grid mapping: experiments.",
        formatter_class=_HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"spikemap {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, cmd in COMMANDS.items():
        p = sub.add_parser(name, help=cmd.help, description=cmd.help,
                           formatter_class=_HelpFormatter)
        cmd.add_arguments(p)
        # An option with several long names is named by all of them.
        flags = {a.dest: "/".join(s for s in a.option_strings if s.startswith("--"))
                 for a in p._actions if a.option_strings and a.dest != "help"}
        flags.update({kw: flags[dest] for kw, dest in cmd.keywords})
        p.set_defaults(_handler=cmd.run, _flags=flags)
    return parser


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows each option's default, except where its help already says
    what the default is or there is none (``None``)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "(default" in text or action.default is None:
            return text
        return super()._get_help_string(action) or text


def with_flags(message: str, flags: dict[str, str]) -> str:
    """``message`` with the Python names of options (``tracks_dir=``,
    ``n_envs must ...``) replaced by their command-line flags.

    Example:
        >>> with_flags("n_envs must be >= 1, got 0", {"n_envs": "--n-envs"})
        '--n-envs must be >= 1, got 0'
        >>> with_flags("pass tracks_dir=, or track='procedural'",
        ...            {"tracks_dir": "--tracks-dir", "track": "--track"})
        "pass --tracks-dir, or --track 'procedural'"
        >>> with_flags("seed=-1: evaluation seeds -1..23 include the training seeds [0]",
        ...            {"seed": "--seed"})
        '--seed -1: evaluation seeds -1..23 include the training seeds [0]'
    """
    for dest, flag in sorted(flags.items(), key=lambda kv: -len(kv[0])):
        name = rf"(?<![\w.-]){re.escape(dest)}"
        message = re.sub(name + r"=(?=[^\s,;)])", flag + " ", message)
        message = re.sub(name + "=", flag, message)
        message = re.sub(name + r"(?= (must|applies|may) )", flag, message)
    return message


def _run_fidelity(args: argparse.Namespace) -> int:
    from spikemap.fidelity import main as fidelity_main

    return int(fidelity_main([]) or 0)


@command("fidelity", "Fidelity study: spiking vs exact VSA-OGM vs BHM (see `spikemap fidelity --help`).",
         _run_fidelity)
def _fidelity_args(p: argparse.ArgumentParser) -> None:
    # Listed for --help; main() hands `spikemap fidelity ...` to spikemap.fidelity,
    # which parses its own options.
    pass


#: Exit status of a command stopped by Ctrl-C (SIGINT): 128 + the signal's
#: number, as shells report it.
INTERRUPTED = 130


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Runs the command line; returns the exit status. Invalid input ends
    with a one-line message and status 2; Ctrl-C with one line and status
    :data:`INTERRUPTED`."""
    from spikemap import InvalidInputError
    from spikemap._extras import MissingExtraError

    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["fidelity"]:
        # The study parses its own options; argparse cannot forward them.
        from spikemap.fidelity import main as fidelity_main

        return int(fidelity_main(argv[1:]) or 0)
    args = build_parser().parse_args(argv)
    try:
        return int(args._handler(args))
    except (InvalidInputError, FileNotFoundError, MissingExtraError) as exc:
        message = with_flags(str(exc), args._flags)
        print(f"spikemap {args.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # Ctrl-C is a request, not a failure: no traceback; what was
        # finished is already stored by the command itself.
        print(f"spikemap {args.command}: interrupted", file=sys.stderr)
        return INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
