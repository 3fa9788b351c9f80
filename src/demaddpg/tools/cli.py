"""`demaddpg` command line: one subcommand per entry of the dict in `main()`."""

from __future__ import annotations

import contextlib
import functools
import io
import os
import re
import sys
from typing import Annotated, Literal, Union

import tyro

from demaddpg.tools.bench.env import EnvBench
from demaddpg.tools.compilation_cache import use_compilation_cache
from demaddpg.tools.bench.train import TrainBench
from demaddpg.tools.bench.updates import ReplayBench, UpdatesBench
from demaddpg.tools.experiments.options import SweepOptions
from demaddpg.tools.params import Params
from demaddpg.tools.report.config import ReportConfig
from demaddpg.tools.research.probe import Probe
from demaddpg.training.config import OPTIONS, PRESETS, RECORDABLE_OPTIONS, TrainConfig


def _preset_from_args(args: list[str]) -> TrainConfig:
    """Default TrainConfig of `train`: the preset named by `--preset NAME` (or `--preset=NAME`); two are refused."""
    named = [a for a in args if a == "--preset" or a.startswith("--preset=")]
    if len(named) > 1:
        raise SystemExit("error: --preset given more than once; a run starts from one preset (options given on the "
                         "command line override it)")
    for i, arg in enumerate(args):
        name = None
        if arg == "--preset" and i + 1 < len(args):
            name = args[i + 1]
        elif arg.startswith("--preset="):
            name = arg.split("=", 1)[1]
        if name is not None:
            if name not in PRESETS:
                raise SystemExit(f"error: unknown preset {name!r}; valid presets: {', '.join(PRESETS)}")
            return PRESETS[name]
    return PRESETS["default"]


RESUME_OVERRIDABLE = ("progress",) + RECORDABLE_OPTIONS
"""Options a resumed run may change: they do not affect what it computes before its final evaluation (a new
final-evaluation size or checkpoint interval is recorded in config.json, so it says what ran)."""


def _given_fields(args: list[str]) -> set[str]:
    """TrainConfig fields named on the command line (`--num-envs 4`, `--num_envs=4`, `--no-td3`)."""
    names = set(OPTIONS)
    given = set()
    for arg in args:
        if not arg.startswith("--"):
            continue
        name = arg[2:].split("=", 1)[0].replace("-", "_")
        if name not in names and name.startswith("no_") and name[3:] in names:
            name = name[3:]
        if name in names:
            given.add(name)
    return given


def _check_resume_options(run_dir: str, asked: TrainConfig, given: set[str]) -> None:
    """SystemExit if the command line asks a resumed run for anything other than what it was trained with."""
    from demaddpg.training.rundir import read_config

    saved = read_config(run_dir)
    clashes = [f"--{name.replace('_', '-')}: the run has {saved.option(name)!r}, the command line asks for "
               f"{asked.option(name)!r}"
               for name in sorted(given - set(RESUME_OVERRIDABLE)) if asked.option(name) != saved.option(name)]
    if clashes:
        raise SystemExit(f"error: cannot resume {run_dir} with different options (start a new run instead):\n  "
                         + "\n  ".join(clashes))


def _record_resume_options(run_dir: str, asked: TrainConfig, given: set[str]) -> None:
    """Record in the run's config.json the resume-overridable options the command line changes."""
    from demaddpg.training.rundir import read_config, set_run_options

    saved = read_config(run_dir)
    changed = {name: asked.option(name) for name in RECORDABLE_OPTIONS
               if name in given and asked.option(name) != saved.option(name)}
    if changed:
        set_run_options(run_dir, **changed)
        print(f"note: {run_dir} now runs with " + ", ".join(
            f"{name} {value} instead of {saved.option(name)}" for name, value in changed.items())
            + " (recorded in its config.json)")


TRAIN_OPTIONS = Annotated[tyro.conf.OmitArgPrefixes[TrainConfig], tyro.conf.arg(name="")]
"""`train`'s options: TrainConfig's groups, each option a flag without its group's prefix (`--actor-lr`)."""


def _train_command(default: TrainConfig, args: list[str]):
    def train(
        config: TRAIN_OPTIONS = default,
        resume: str | None = None,
        restart: bool = False,
        max_chunks: int | None = None,
    ) -> None:
        """Train an algorithm on a scenario, or on an own PettingZoo env (--env), and write its run directory.

        A checkpoint of the complete training state is written after every chunk (eval_every
        episodes; every --checkpoint-every chunks); `demaddpg train --resume RUN_DIR` continues an
        interrupted run from it with the run's own config.json, and the result equals an uninterrupted run's.

        Args:
            resume: Continue the interrupted run in this run directory from its last checkpoint, with the config saved there; other options may be given only if they agree with it (except --progress/--no-progress, --final-eval-episodes and --checkpoint-every, which are recorded in its config.json). A finished run (final_eval.json present) is left as it is; one with metrics but no loadable checkpoint is refused (see --restart).
            restart: With --resume: train the run again from episode 0 with its config, moving its earlier files (metrics, checkpoint, TensorBoard) into RUN/set_aside/<time>/.
            max_chunks: Stop after this many chunks (of eval_every episodes) in this invocation, leaving a checkpoint to continue with --resume.
        """
        from demaddpg.training.loop import resume_run, train_run
        from demaddpg.training.policy import is_policy_directory
        from demaddpg.training.rundir import is_finished

        try:
            if resume is None:
                if restart:
                    raise ValueError("--restart applies to a run given with --resume RUN_DIR")
                print(train_run(config, max_chunks=max_chunks))
                return
            given = _given_fields(args)
            _check_resume_options(resume, config, given)
            if is_finished(resume) and not restart and not is_policy_directory(resume):
                print(f"{resume} is already finished (final_eval.json exists); nothing to resume")
                return
            progress = config.run.progress if "progress" in given else None
            if not is_finished(resume) and not is_policy_directory(resume):
                _record_resume_options(resume, config, given)
            print(resume_run(resume, max_chunks=max_chunks, progress_bar=progress, restart=restart))
        except ValueError as error:
            raise SystemExit(f"error: {error}")

    return train


def evaluate(run_dirs: tyro.conf.Positional[tuple[str, ...]], episodes: int = 1000, scenario: str | None = None,
             seed: int = 0, baselines: bool = False, json: bool = False) -> None:
    """Evaluate a run's deterministic policies on held-out keys (mean ± 95% CI over seeds); given several runs of one
    experiment (the same config, other run seeds), each is evaluated and written as alone, then pooled over all
    their seeds.

    Args:
        run_dirs: Run directory written by `demaddpg train`, or a policy directory (`demaddpg export`); several: runs of the same experiment, pooled.
        episodes: Episodes per seed.
        scenario: Evaluate on this scenario instead of the one trained on.
        seed: Selects the held-out evaluation keys.
        baselines: Also play noop, random and greedy on the same episode keys, with paired differences (learned − baseline) and their 95% CI.
        json: Print one JSON object instead of the table (the pooled one for several runs).
    """
    from demaddpg.training.evaluation import evaluate_run, format_result, pool_results

    _pooled_over_runs("evaluate", run_dirs, lambda run_dir: evaluate_run(
        run_dir, episodes=episodes, scenario=scenario, seed=seed, baselines=baselines), pool_results, format_result, json)


def _pooled_over_runs(verb: str, run_dirs: tuple[str, ...], one_run, pool, table, json: bool) -> None:
    """`one_run` on each run directory (several: runs of one experiment, each printed, then `pool`ed); prints the
    `table` of the result, or its JSON."""
    import json as json_module

    from demaddpg.training.evaluation import check_same_experiment

    if not run_dirs:
        raise SystemExit(f"error: give a run directory (or several runs of one experiment) to {verb}")
    try:
        if len(run_dirs) > 1:
            check_same_experiment(list(run_dirs))
        results = [one_run(run_dir) for run_dir in run_dirs]
        if len(results) > 1 and not json:
            for result in results:
                print(f"{result['run_dir']}:\n{table(result)}\n")
        result = results[0] if len(results) == 1 else pool(results)
    except ValueError as error:
        raise SystemExit(f"error: {error}")
    print(json_module.dumps(result) if json else table(result))


def export(run_dir: tyro.conf.Positional[str], out: tyro.conf.Positional[str],
           seed_indices: tuple[int, ...] | None = None, force: bool = False) -> None:
    """Write a run's actors (no critics, optimisers or replay: a few hundred kB per seed) with its config to a
    policy directory that `evaluate`, `render --run` and `report` read as they read the run itself; with
    every seed exported, its metrics and evaluations are copied too.

    Args:
        run_dir: A finished run directory (or another policy directory).
        out: The policy directory to write.
        seed_indices: Which of the run's seeds (0-based); default: all of them.
        force: Replace OUT whole even when it is not empty and not an earlier export of this run (a run directory, say).
    """
    from demaddpg.training.policy import export_policy

    try:
        print(f"wrote {export_policy(run_dir, out, seed_indices, force=force)}")
    except ValueError as error:
        raise SystemExit(f"error: {error}")


def bench(
    what: Annotated[
        Union[
            Annotated[EnvBench, tyro.conf.subcommand("env")],
            Annotated[UpdatesBench, tyro.conf.subcommand("updates")],
            Annotated[ReplayBench, tyro.conf.subcommand("replay")],
            Annotated[TrainBench, tyro.conf.subcommand("train")],
        ],
        tyro.conf.OmitSubcommandPrefixes,
    ],
) -> None:
    """Throughput benchmarks."""
    from demaddpg.tools.bench.command import run_bench

    try:
        run_bench(what)
    except ValueError as error:
        raise SystemExit(f"error: {error}")


def demo(
    out_dir: str = "demo", episodes: int = 256, seed: int = 0, gifs: bool = True, train_episodes: int = 600,
    learned: str = "results/learned",
) -> None:
    """The scripted policies on every scenario (one greedy GIF each), a live DE-MADDPG run, and the
    committed learned guards beside noop and greedy (with a GIF).

    Args:
        out_dir: Where demo_table.md, the runs and the GIFs go.
        episodes: Episodes per scenario and policy (the same keys for every policy).
        seed: Seed of the episode keys.
        gifs: Write the GIFs.
        train_episodes: Episodes of the live DE-MADDPG training run (0: skip it).
        learned: Directory of the committed learned policy (actors.msgpack, config.json).
    """
    from pathlib import Path

    from demaddpg.tools.demo import demo as run_demo

    run_demo(out_dir=Path(out_dir), episodes=episodes, seed=seed, gifs=gifs, train_episodes=train_episodes,
             learned=Path(learned))


def render(
    scenario: str = "random_landmarks",
    policy: str = "greedy",
    run: str | None = None,
    seed_index: int = 0,
    episodes: int = 1,
    out: str = "demo/episode.gif",
    seed: int = 0,
    size: int = 400,
    fps: int = 10,
    occlusion: str = "center",
) -> None:
    """Animate episodes of a trained run's policy (--run) or of a scripted one (--policy) to a GIF (or MP4).

    Args:
        scenario: random_landmarks, shopping_mall, street or pie_in_the_face (ignored with --run: the run's own env).
        policy: Scripted policy: noop, random or greedy (ignored with --run).
        run: Run directory of `demaddpg train`, or a policy directory (`demaddpg export`), whose learned policy is animated.
        seed_index: Which of the run's seeds (0-based).
        episodes: Consecutive episodes in the animation (max_steps + 1 frames each).
        out: Output file, .gif or .mp4.
        seed: Seed of the episode keys.
        size: Frame width and height in pixels.
        fps: Frames per second.
        occlusion: Line-of-sight rule: center or body (ignored with --run).
    """
    from demaddpg.envs.render import render as run_render

    try:
        if run is None:
            run_render(scenario=scenario, policy=policy, episodes=episodes, out=out, seed=seed, size=size, fps=fps,
                       occlusion=occlusion)
            return
        env, policy_function, label = learned_policy_of_run(run, seed_index)
        run_render(policy=label, episodes=episodes, out=out, seed=seed, size=size, fps=fps, env=env,
                   policy_function=policy_function)
    except ValueError as error:
        raise SystemExit(f"error: {error}")


def learned_policy_of_run(run_dir: str, seed_index: int = 0):
    """(env, Policy, label) of seed `seed_index` of a finished run or an exported policy: on the built-in scenes, or
    on an own JAX env that draws itself (`envs.own_render`)."""
    from demaddpg.training.collectors import learned_policy
    from demaddpg.training.config import make_env
    from demaddpg.training.policy import load_run_actors

    run = load_run_actors(run_dir)
    trainer, actors = run.trainer, run.seed(seed_index)
    config = trainer.config
    if config.task.env:
        from demaddpg.envs.own_render import cannot_draw
        from demaddpg.training.host_env import own_jax_env

        env = own_jax_env(config)
        problem = "it is a PettingZoo env, stepped from Python" if env is None else cannot_draw(env)
        if problem:
            raise ValueError(f"{run_dir} trained on the own env {config.task.env}, which demaddpg cannot draw: "
                             f"{problem}")
    return make_env(config), learned_policy(trainer.spec, actors), f"{config.algo_label} seed {seed_index}"


def diagnose(run_dir: tyro.conf.Positional[str], episodes: int = 200, seed_index: int = 0) -> None:
    """Why a run's guards do (not) protect: critic calibration against Monte-Carlo returns, whether the
    team critic Q_g ranks greedy's blocking above noop, actor-gradient sizes, and how controllable the
    threat is under each occlusion rule. Writes diagnosis.json into the run directory.

    Args:
        run_dir: Run directory written by `demaddpg train`.
        episodes: Evaluation episodes the diagnosis is computed on.
        seed_index: Which of the run's seeds (0-based).
    """
    from demaddpg.tools.research.diagnose import diagnose_run, format_diagnosis

    try:
        print(format_diagnosis(diagnose_run(run_dir, episodes=episodes, seed_index=seed_index)))
    except ValueError as error:
        raise SystemExit(f"error: {error}")


def ablate(run_dirs: tyro.conf.Positional[tuple[str, ...]], agent: tuple[int, ...], features: str, episodes: int = 1000, seed: int = 0,
           modes: tuple[Literal["zero", "donor"], ...] = ("zero", "donor"), json: bool = False) -> None:
    """Does a learned policy use part of its agents' observations? Its return intact and with those features
    zeroed, or taken from another episode played in lockstep (donor), on the held-out episodes of `evaluate`,
    paired; e.g. speaker-listener's message: --agent 1 --features 8:11. Writes ablation__*.json into the run.

    Args:
        run_dirs: Run directory written by `demaddpg train`, or a policy directory (`demaddpg export`); several: runs of the same experiment, pooled over their seeds.
        agent: The agents whose observations are ablated (0-based, in the env's agent order), e.g. 1, or 0 1 2 3.
        features: START:STOP, the features START to STOP - 1 of each one's observation.
        episodes: Episodes per seed.
        seed: Selects the held-out evaluation keys (those of `demaddpg evaluate --seed`).
        modes: The ablations: zero, donor (another episode's features at the same step).
        json: Print one JSON object instead of the table.
    """
    from demaddpg.tools.research.ablate import ablate_run, format_ablation, parse_features, pool_ablations

    try:
        span = parse_features(features)
    except ValueError as error:
        raise SystemExit(f"error: {error}")
    _pooled_over_runs("ablate", run_dirs, lambda run_dir: ablate_run(
        run_dir, agent, span, episodes=episodes, seed=seed, modes=modes), pool_ablations, format_ablation, json)


def probe(config: Annotated[Probe, tyro.conf.arg(name="")] = Probe()) -> None:
    """Can a network of the global critic's shape learn how much the guards block? Supervised regression of
    T0 − T from the joint observation on states of random goal actions, scored on held-out states."""
    from demaddpg.tools.research.probe import format_probe, run_probe

    try:
        print(format_probe(run_probe(config)))
    except ValueError as error:
        raise SystemExit(f"error: {error}")


def report(config: Annotated[ReportConfig, tyro.conf.arg(name="")]) -> None:
    """The paper's Tables I–V (Markdown, LaTeX with --format md,tex), learning curves with CI bands, the
    single-seed stability plot and rliable's IQM / probability of improvement, from the run directories
    found under RUNS; where runs were evaluated with `evaluate --baselines`, the paired differences
    with noop and greedy and between experiments that played the same episodes. Writes report.md,
    report.json, tables.tex and PNG/SVG figures into --out."""
    from demaddpg.tools.report import write_report

    try:
        result = write_report(config)
    except ValueError as error:
        raise SystemExit(f"error: {error}")
    for note in result.get("notes", []):
        if note.startswith(("skipped", "unfinished")):
            print(f"note: {note}", file=sys.stderr)
    print(f"wrote {result['out']}/report.md")


def params(config: Annotated[Params, tyro.conf.arg(name="")]) -> None:
    """Trainable parameters of the main Q-networks of MADDPG, DE-MADDPG (TD3) and their UVFA versions
    against the number of agents (the paper's O(n²) vs O(n) figure): a table, params.csv and a plot."""
    from demaddpg.tools.params import run_params

    try:
        print(run_params(config)[1])
    except ValueError as error:
        raise SystemExit(f"error: {error}")


def sweep(options: Annotated[SweepOptions, tyro.conf.arg(name="")] = SweepOptions()) -> None:
    """Train a preset's grid (algorithms x scenarios x seeds) restart-safe on local worker processes or a Ray
    cluster (--backend ray), list the presets (--list), show a sweep's progress (--status DIR), or write the
    fidelity summary of a grid evaluated against the baselines (--summary DIR).

    Every unit is an ordinary run directory under DIR/cells/<scenario>/<variant>/; a rerun skips the
    finished ones and resumes the interrupted ones; the exit status is 1 if a unit failed.
    """
    from demaddpg.tools.experiments.driver import sweep_main

    try:
        code = sweep_main(options)
    except ValueError as error:
        raise SystemExit(f"error: {error}")
    if code:
        raise SystemExit(code)


def _interrupted(first: int) -> str:
    """One line for Ctrl-C: where each run this command wrote (`rundir.WRITTEN[first:]`) stands, and how to continue it."""
    from demaddpg.tools.experiments.units import episodes_done
    from demaddpg.training import rundir

    runs = [d for d in dict.fromkeys(rundir.WRITTEN[first:]) if os.path.isfile(os.path.join(d, rundir.CHECKPOINT))
            and not rundir.is_finished(d)]
    if not runs:
        return "interrupted (nothing was checkpointed yet, so nothing is left to resume)"
    return "; ".join(f"interrupted at episode {episodes_done(d)} of {d}: continue it with "
                     f"`demaddpg train --resume {d}`" for d in runs)


def main(args: list[str] | None = None) -> None:
    from demaddpg.training import rundir

    from_shell = args is None  # the console script; a caller's `main([...])` gets SystemExit instead
    args = list(sys.argv[1:] if args is None else args)
    first = len(rundir.WRITTEN)
    try:
        _dispatch(args)
    except BrokenPipeError:
        # The reader of our stdout left (`demaddpg train --help | head`): stop quietly, as `cat` does.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        raise SystemExit(0) from None
    except KeyboardInterrupt:
        print(f"error: {_interrupted(first)}", file=sys.stderr)
        if from_shell:
            # XLA's threads may still be compiling or running what Ctrl-C interrupted, and the interpreter's
            # teardown races them into a segmentation fault (4 of 5 interrupts of `train --preset smoke` after
            # 25-110 s did). The with/finally blocks have closed every file by now: leave without the teardown.
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(130)
        raise SystemExit(130) from None
    except OSError as error:  # a full disk, a missing or read-only filesystem, a file in the way
        where = f": {error.filename}" if error.filename else ""
        raise SystemExit(f"error: {error.strerror or error}{where}") from None


def _parse_only(command):
    """`command`'s signature (tyro reads it through `__wrapped__`), returning the call instead of making it:
    parsing and running become two steps, so that tyro's output can be captured while it parses only."""
    @functools.wraps(command)
    def parsed(*args, **kwargs):
        return functools.partial(command, *args, **kwargs)

    return parsed


_BOX_FRAME = re.compile(r"\x1b\[[0-9;]*m|[╭╮╰╯│]")


def usage_error_line(box: str) -> str:
    """tyro's boxed usage error as one line: its title and message sections, wrapped lines rejoined, the option's
    helptext left out, and the help command it points to in parentheses. tyro draws the box in UTF-8 or, where
    stdout is not UTF-8, as a title over rules of "-"; both read the same."""
    lines = [_BOX_FRAME.sub("", line).strip() for line in box.strip().splitlines()]
    title = lines[0].strip("─ ") if lines else ""
    sections, current = [], []
    for line in lines[1:]:
        if line and set(line) <= {"─", "-"}:
            sections.append(current)
            current = []
        elif line:
            current.append(line)
    sections.append(current)
    parts, help_hint = [], ""
    for section in filter(None, sections):
        text = " ".join(section)
        if text.startswith("For full helptext"):
            help_hint = text.split(",", 1)[-1].replace(":", "").strip().removeprefix("run ").removeprefix("see ")
        elif not text.startswith("Argument helptext"):
            parts.append(re.sub(r"\s+", " ", text))
    message = "; ".join(parts)
    line = message if message.startswith(title) else f"{title}: {message}" if message else title
    return line + (f" (see `{help_hint}`)" if help_hint else "")


def _dispatch(args: list[str]) -> None:
    commands = {
        "train": _train_command(_preset_from_args(args if args[:1] == ["train"] else []), args),
        "evaluate": evaluate,
        "export": export,
        "bench": bench,
        "demo": demo,
        "render": render,
        "diagnose": diagnose,
        "probe": probe,
        "ablate": ablate,
        "sweep": sweep,
        "report": report,
        "params": params,
    }
    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured):
            call = tyro.extras.subcommand_cli_from_dict(
                {name: _parse_only(command) for name, command in commands.items()}, args=args)
    except SystemExit as stop:
        if stop.code == 2 and captured.getvalue().strip():  # tyro's usage error, the only exit 2 of parsing
            print(f"error: {usage_error_line(captured.getvalue())}", file=sys.stderr)
            raise SystemExit(2) from None
        sys.stderr.write(captured.getvalue())
        raise
    sys.stderr.write(captured.getvalue())
    if args[:1] != ["bench"]:  # a benchmark measures compilation as it is, never a cache hit
        use_compilation_cache()
    call()


if __name__ == "__main__":
    main()
