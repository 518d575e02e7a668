"""``isli train``: train the prober with PPO.

    isli train --backend pointmass|mjx --preset paper|fast|smoke --n 6 --steps S --seed K --out DIR
               [--sizes SPEC (instead of --n)]
               [--resume DIR | --init CKPT] [--overwrite] [--ff] [--set KEY=VALUE ...] [--ppo KEY=VALUE ...]
               [--max-minutes M [--fit-schedule]]
               [--distributed [--coordinator HOST:PORT --num-processes H --process-id I]
                              [--heartbeat-timeout S]]

A fresh run takes the scenario ``default_config(n_agents=N)`` and the PPO preset, with ``--steps``
overriding the preset's total env steps and ``--ff`` swapping the S5 encoder for the feed-forward one;
``--set`` overrides a scenario field (``--set mjx.floor_friction=0.5``) and ``--ppo`` a PPO field
(``--ppo update_epochs=2``, ``--ppo network.d_model=128``), both validated with the field's name.
``--resume DIR`` continues the newest checkpoint in DIR with the configuration stored in it; flags that
would change that configuration are refused (ValueError naming the field). ``--out`` may equal DIR.
A fresh run refuses an ``--out`` that holds a run unless ``--overwrite`` (which replaces it); a resumed
one refuses an ``--out`` holding another run or newer checkpoints of its own (ppo/folder.py,
``prepare_run_folder``).
``--init CKPT`` starts a fresh run from the network parameters of a checkpoint (fine-tuning: e.g. the
point-mass prober on the MJX backend), with a fresh optimiser; the swarm size and spaces must match.
Its ``--out`` is a new folder, neither CKPT's nor inside or around it (``check_new_folder``): a fine-tune
never overwrites its source, and the ``init_from`` it records names a folder that still holds that source.
``--sizes SPEC`` trains one set of parameters (one optimiser, one learning-rate schedule) over several
swarm sizes instead of one ``--n``: ``6,10,20,30`` a mix (on point masses one padded env whose episodes
each draw their size, compiled once: ppo/sizes.py; on MJX host calls alternating among envs of each N,
each size equally often), ``6:0.2,10:0.2,20:0.3,30:0.3`` stages (the fraction of the run at
each size, in order); it needs ``--ppo network.pooling=attention`` (or relational), and the checkpoints
record the spec and, as their ``n_agents``, its last size (ppo/sizes.py).
``--max-minutes M`` stops (with a checkpoint) before a host call would pass M minutes; the learning rate
then falls over --steps and is not at its end yet unless ``--fit-schedule`` fits the schedule to M.

"""

from __future__ import annotations

import argparse
import os
from typing import TYPE_CHECKING, Any

from mjx_isli.cli.args import (
    BACKEND_NAMES,
    PRESET_NAMES,
    add_distributed_args,
    add_progress_arg,
    parse_overrides,
    start_distributed,
)
from mjx_isli.config import from_dict
from mjx_isli.records.provenance import portable_argv

if TYPE_CHECKING:
    from mjx_isli.ppo.sizes import SizeSchedule


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser("train", help="train the prober with PPO (S5 policy)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--backend", choices=BACKEND_NAMES, default=None,
                   help="physics backend (default pointmass)")
    p.add_argument("--preset", choices=PRESET_NAMES, default=None, help="PPO preset (default paper)")
    p.add_argument("--n", type=int, default=None, help="swarm size N (default 6)")
    p.add_argument("--sizes", default=None, metavar="SPEC",
                   help="train over several swarm sizes in one run instead of --n: 6,10,20,30 (a mix) or "
                        "6:0.2,10:0.2,20:0.3,30:0.3 (stages, fractions of the run); needs "
                        "--ppo network.pooling=attention or relational")
    p.add_argument("--steps", type=int, default=None, help="total env steps (default: the preset's)")
    p.add_argument("--seed", type=int, default=None,
                   help="PRNG seed of the run: its initial parameters, episodes and minibatches (default: 0, "
                        "or the resumed run's)")
    p.add_argument("--out", required=True, help="output folder: checkpoints and TensorBoard logs")
    p.add_argument("--resume", default=None, help="run folder (or checkpoint folder) to continue")
    p.add_argument("--overwrite", action="store_true",
                   help="a fresh run replaces the run that --out holds (its checkpoints and logs)")
    p.add_argument("--init", default=None, metavar="CKPT",
                   help="start from this checkpoint's network parameters (fine-tune; e.g. point mass -> MJX)")
    p.add_argument("--ff", action="store_true", default=None,
                   help="feed-forward encoder instead of S5 (the memory ablation)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a scenario field of a fresh run, e.g. --set mjx.floor_friction=0.5")
    p.add_argument("--ppo", action="append", metavar="KEY=VALUE",
                   help="override a PPO field of a fresh run, e.g. --ppo update_epochs=2")
    p.add_argument("--fitted", default=None, metavar="FIT_JSON",
                   help="a fresh run's domain randomisation centred on an isli fit result: each fitted "
                        "parameter a randomise.* range of +-K standard errors (at least +-5%%), the latency "
                        "as loop.act_latency, the fit's mjx.robot (evaluation/fitted.py); --set wins")
    p.add_argument("--fitted-sigmas", type=float, default=None, metavar="K",
                   help="with --fitted: the ranges' half-width in standard errors (default: 2)")
    p.add_argument("--max-minutes", type=float, default=None,
                   help="wall-clock budget of this invocation; checkpoints and stops before passing it")
    p.add_argument("--fit-schedule", action="store_true",
                   help="with --max-minutes: the learning rate reaches lr_end when the budget ends (as "
                        "estimated from the host calls' wall clock), not at --steps, if it ends first")
    add_progress_arg(p)
    add_distributed_args(p, "the envs")
    p.set_defaults(func=run)
    return p


def _check_flag(flag: str, given: Any, stored: Any) -> None:
    if given is not None and given != stored:
        raise ValueError(f"--{flag}={given!r} conflicts with the resumed checkpoint's {flag}={stored!r}; "
                         f"drop the flag to continue that run")


def _ppo_without_run_flags(ppo: Any) -> dict[str, Any]:
    """The PPO config less what --steps and --ff set."""
    d = ppo.to_dict()
    d.pop("total_steps")
    d["network"].pop("memory")
    return d


def resolve_configs(args: argparse.Namespace) -> tuple[Any, Any, str, int]:
    """(ScenarioConfig, PPOConfig, backend, seed) of a fresh or resumed run; ValueError on conflicts."""
    from mjx_isli.ppo import checkpoint
    from mjx_isli.ppo.config import ppo_from_dict, preset

    scenario_overrides = parse_overrides(getattr(args, "set", None))
    ppo_overrides = parse_overrides(getattr(args, "ppo", None))
    if args.fitted_sigmas is not None and args.fitted is None:
        raise ValueError("--fitted-sigmas needs --fitted")
    if args.resume is not None:
        if scenario_overrides or ppo_overrides or args.fitted is not None:
            raise ValueError("--set, --ppo and --fitted apply to a fresh run; a resumed run keeps its stored "
                             "configs")
        meta = checkpoint.load_meta(args.resume)
        ppo = ppo_from_dict(meta["ppo"])
        scenario = from_dict(meta["scenario"])
        _check_flag("backend", args.backend, meta["backend"])
        _check_flag("n", args.n, meta["n_agents"])
        _check_flag("steps", args.steps, ppo.total_steps)
        _check_flag("seed", args.seed, meta["seed"])
        _check_flag("ff", args.ff, not ppo.network.memory)
        given = preset(args.preset) if args.preset is not None else None
        if given is not None and _ppo_without_run_flags(given) != _ppo_without_run_flags(ppo):
            raise ValueError(f"--preset={args.preset!r} conflicts with the resumed checkpoint's ppo config")
        return scenario, ppo, meta["backend"], meta["seed"]
    ppo = preset(args.preset or "paper")
    overrides: dict[str, Any] = dict(ppo_overrides)
    if args.steps is not None:
        overrides["total_steps"] = args.steps
    if args.ff:
        overrides["network.memory"] = False
    ppo = ppo.with_overrides(overrides)
    centred = {}
    if args.fitted is not None:
        from mjx_isli.evaluation import fitted

        fit = fitted.load_fit(args.fitted)
        centred = fitted.overrides(fit, fitted.SIGMAS if args.fitted_sigmas is None else args.fitted_sigmas)
        if (args.backend or "pointmass") != "mjx":
            raise ValueError(f"--fitted {args.fitted}: a fit of the MJX {fit['robot']} robot trains on "
                             "--backend mjx")
    scenario = from_dict({"swarm.n_agents": args.n if args.n is not None else 6, **centred,
                          **scenario_overrides})
    return scenario, ppo, args.backend or "pointmass", args.seed if args.seed is not None else 0


def resolve_sizes(args: argparse.Namespace) -> SizeSchedule | None:
    """The size schedule of ``--sizes``, or the resumed checkpoint's (None: a run at one N); ValueError
    naming the flag where it is malformed, given with --n or differs from the resumed run's (a network
    whose parameters do not fit every N is refused by ``make_multisize_train``, before any env is made)."""
    from mjx_isli.ppo import checkpoint
    from mjx_isli.ppo.sizes import parse_sizes

    given = parse_sizes(args.sizes) if args.sizes is not None else None
    if args.resume is not None:
        stored = checkpoint.load_meta(args.resume).get("sizes")
        _check_flag("sizes", None if given is None else given.spec, stored)
        given = parse_sizes(stored) if stored is not None else None
    elif given is not None and args.n is not None:
        raise ValueError("--sizes and --n exclude each other: --sizes names every N of the run")
    return given


def check_new_folder(init: str | None, out: str) -> None:
    """ValueError naming --init and --out where a fine-tune's run folder (``out``) is its source's folder
    (``init``), inside it or holds it: the run would overwrite the checkpoint it starts from (in place,
    or with --overwrite), and its ``init_from`` would name a folder that no longer holds that source."""
    if init is None:
        return
    source, target = os.path.realpath(init), os.path.realpath(out)
    if os.path.commonpath([source, target]) in (source, target):
        raise ValueError(f"--init {init} and --out {out}: a fine-tune writes a new folder, not its source's, "
                         "one inside it or one holding it (the source would be overwritten)")


def run(args: argparse.Namespace) -> int:
    import jax

    from mjx_isli.env.env import make_env
    from mjx_isli.env.wrappers import TrainingWrapper
    from mjx_isli.ppo.run import run_meta, run_training
    from mjx_isli.ppo.sizes import make_multisize_train
    from mjx_isli.ppo.train import env_spec, make_train

    check_new_folder(args.init, args.out)
    start_distributed(args)  # before any other JAX call
    scenario, ppo, backend, seed = resolve_configs(args)
    schedule = resolve_sizes(args)
    if schedule is None:
        env = make_env(scenario, backend=backend)
        trainer = make_train(TrainingWrapper(env, stagger=True), ppo, env_spec(env, scenario))
    else:  # the scenario recorded is that of the last size, as the checkpoints' n_agents
        scenario = from_dict({"swarm.n_agents": schedule.recorded}, base=scenario)
        trainer = make_multisize_train(scenario, ppo, backend, schedule)
    meta = dict(run_meta(trainer, backend, scenario.to_dict(), seed), argv=portable_argv(args.argv))
    max_seconds = None if args.max_minutes is None else 60.0 * args.max_minutes
    runner = run_training(trainer, args.out, meta, resume=args.resume, max_seconds=max_seconds,
                          progress=not args.no_progress, init_from=args.init, fit_schedule=args.fit_schedule,
                          overwrite=args.overwrite)
    if jax.process_index() == 0:  # under jax.distributed, process 0 alone prints
        print(f"updates {int(runner.update)} / {ppo.num_updates}, checkpoints in {args.out}")
    return 0

