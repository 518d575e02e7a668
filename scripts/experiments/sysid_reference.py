"""System identification scored against a hidden truth: the reference robot's recorded drive, fitted with
the wheels model, each fitted value beside the value the fit did not see.

    python scripts/experiments/sysid_reference.py [--seeds 0,1,2] [--steps 1200] [--robots 4]
        [--params floor_friction,motor_gain,roller_friction,deadband,latency] [--per-robot-gain]
        [--popsize 8] [--maxiter 40] [--out DIR]

For each hidden seed: mjx_isli/evaluation/sysid_run.py drives ``--robots`` reference robots (hidden
parameters from the seed, a transport delay drawn from it) through its velocity program for ``--steps``
control steps (1,200: 60 s) and writes the bag (one PoseArray, a TwistStamped per robot); the bag is read
back as ``isli fit --log BAG --command-topic '/robot{i}/cmd_vel'`` reads it, and ``sysid.fit`` fits
``--params`` of the wheels model (``mjx.robot=wheels``), with ``mjx.wheels.windup_margin`` lifted: the
lab's drive goes through the SDK chain without the task's anti-windup (the reference robot's chain has
none), so the fitted model must not bound it either. The record, results/sysid-reference/<run-id>/
sysid_reference.json (mjx_isli/records/layout.py), holds per seed the truth, the fit and each parameter's
error (``sysid_run.score``), with the command, code identity and device.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from mjx_isli import xla_cpu  # noqa: E402

xla_cpu.configure()

from mjx_isli.config import default_config  # noqa: E402
from mjx_isli.evaluation import sysid, sysid_run  # noqa: E402
from mjx_isli.records import layout  # noqa: E402
from mjx_isli.records.atomic import write_json  # noqa: E402
from mjx_isli.records.provenance import code_identity, cpu_device, device_info  # noqa: E402

NAME = "sysid-reference"  # results/<name>/ of every run
FIT_OVERRIDES = {"mjx.robot": "wheels", "mjx.wheels.windup_margin": 10.0}  # m/s: a bound no setpoint
# step of the program reaches (module docstring)


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", default="0,1,2", help="hidden seeds (reference.hidden_seed), comma-separated")
    p.add_argument("--steps", type=int, default=1200, help="control steps of each drive (1,200: 60 s)")
    p.add_argument("--robots", type=int, default=4, help="robots driven at once (at least 3)")
    p.add_argument("--params", default="floor_friction,motor_gain,roller_friction,deadband,latency",
                   help="the fit's parameters")
    p.add_argument("--per-robot-gain", action="store_true",
                   help="fit each robot's motor gain (isli fit's flag)")
    p.add_argument("--popsize", type=int, default=8, help="differential evolution's population factor")
    p.add_argument("--maxiter", type=int, default=40, help="differential evolution's generations at most")
    p.add_argument("--out", default=None,
                   help="folder of the record (default: results/sysid-reference/<run-id>)")
    args = p.parse_args(argv)
    code = code_identity()
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
        rc = sysid_run.RunConfig(robots=args.robots, steps=args.steps)
        cfg = default_config()
        fit_cfg = cfg.with_overrides(FIT_OVERRIDES)
        names = sysid.check_names(args.params.split(","), "wheels")
        sysid_run.run_config(cfg, rc, seeds[0])
    except ValueError as err:
        print(err, file=sys.stderr)
        return 2
    runs = []
    for seed in seeds:
        started = time.perf_counter()
        run = sysid_run.record(cfg, rc, seed)
        recorded = time.perf_counter() - started
        with tempfile.TemporaryDirectory() as tmp:
            bag = os.path.join(tmp, "bag")
            sysid_run.write(bag, run)
            log = sysid.read_log(bag, cfg.episode.ctrl_dt, cfg.arena, command_topic=sysid_run.COMMAND_TOPIC)
        fit = sysid.fit(fit_cfg, log, names, None, 0, args.popsize, args.maxiter, args.per_robot_gain,
                        lambda g, rms, seed=seed: print(f"seed {seed}, generation {g}/{args.maxiter}: "
                                                        f"rms {1000 * rms:.2f} mm", flush=True))
        hidden = sysid_run.truth(cfg, rc, seed)
        runs.append({"hidden_seed": seed, "truth": hidden, "fit": fit, "score": sysid_run.score(fit, hidden),
                     "record_s": recorded, "fit_s": time.perf_counter() - started - recorded})
        print(f"seed {seed}: " + ", ".join(
            f"{n} {s['fitted']:.4g} (truth {s['truth']:.4g})" for n, s in runs[-1]["score"].items()
            if not isinstance(s["fitted"], list)))
    record = {"argv": ["python", "scripts/experiments/sysid_reference.py", *argv], "code": code,
              "device": {**cpu_device(), "jax": device_info()}, "run": vars(rc), "params": names,
              "fit_overrides": FIT_OVERRIDES, "popsize": args.popsize, "maxiter": args.maxiter,
              "per_robot_gain": args.per_robot_gain, "runs": runs}
    folder = Path(args.out) if args.out else Path(layout.new_run_folder(".", NAME, record))
    folder.mkdir(parents=True, exist_ok=True)
    write_json(folder / "sysid_reference.json", record)
    print(f"wrote {folder / 'sysid_reference.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
