"""Speed against command at the speeds the task drives: the reference robot and the wheels model, from rest.

    python scripts/experiments/slow_speeds.py [--set KEY=VALUE ...] [--out DIR]

Nine robots, one command each: 0.05, 0.1 and 0.2 m/s (the swarm's clip), forward, on the diagonal and
sideways (world frame, heading held), for 1.5 s from rest. For each the mean velocity along the command
over the last 1 s as a fraction of the command, for the reference robot (physics/reference.py, MuJoCo C,
nominal parameters: gearbox stiction 0.002 N m, deadband 5 duty points) and for the wheels model
(physics/wheels.py's backend, MJX on this machine's JAX device) with ``--set`` over the scenario, e.g.
``--set mjx.wheels.static_friction=0.002 --set mjx.wheels.deadband=5``, the reference's values. A Coulomb
load such as stiction costs a constant speed, a growing share of a slower command; a gain costs the same
share of every command: the table tells them apart, which one speed (validate_wheels.py's 0.3 m/s) does
not. Both robots take the setpoint through the SDK chain as a lab's drive does: the wheels model's
anti-windup bound is lifted (``mjx.wheels.windup_margin``), as for a fit (sysid_reference.py).

Writes results/slow_speeds/<run-id>/slow_speeds.json (mjx_isli/records/layout.py) with the command, code
identity and device, and prints the markdown table that docs/MECANUM.md quotes.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from mjx_isli import xla_cpu  # noqa: E402

xla_cpu.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from mjx_isli.cli.args import parse_overrides  # noqa: E402
from mjx_isli.config import default_config  # noqa: E402
from mjx_isli.evaluation import sysid  # noqa: E402
from mjx_isli.physics.reference_backend import ReferenceBackend  # noqa: E402
from mjx_isli.records import layout  # noqa: E402
from mjx_isli.records.atomic import write_json  # noqa: E402
from mjx_isli.records.provenance import code_identity, cpu_device, device_info  # noqa: E402

NAME = "slow_speeds"
SPEEDS = (0.05, 0.1, 0.2)  # m/s: from the program's slowest setpoint (sysid_run: 0.3 x 0.2) to the clip
DIRECTIONS = (0, 45, 90)  # degrees: forward, diagonal, sideways (left)
STEPS, LAST = 30, 20  # control steps driven (1.5 s) and averaged (the last 1 s); chosen here: both robots
# settle within 0.3 s of a step (validate_wheels.py's speeds)
PITCH = 0.4  # m between the robots' starts, on a line; chosen here (they move 0.3 m at most)
SCENARIO = {"mjx.robot": "wheels", "mjx.wheels.windup_margin": 10.0, "swarm.n_agents": 8,
            "swarm.max_speed": 0.3, "prober.max_speed": 0.3}  # room above the 0.2 m/s commands


def commands() -> np.ndarray:
    """(9, 2) world-frame velocity commands, m/s, speed-major."""
    return np.array([[s * np.cos(np.radians(d)), s * np.sin(np.radians(d))] for s in SPEEDS
                     for d in DIRECTIONS])


def fractions(velocity: np.ndarray, cmd: np.ndarray) -> list[float]:
    """Mean velocity (T, R, 2) along each command (R, 2) over its norm."""
    speed = np.linalg.norm(cmd, axis=-1)
    return (np.einsum("trd,rd->r", velocity, cmd / speed[:, None]) / len(velocity) / speed).tolist()


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="a scenario field of the wheels model")
    p.add_argument("--out", help="folder of the record (default: results/slow_speeds/<run-id>)")
    args = p.parse_args(argv)
    code = code_identity()
    try:
        cfg = default_config().with_overrides({**SCENARIO, **parse_overrides(args.set)})
    except ValueError as err:
        print(err, file=sys.stderr)
        return 2
    cmd = commands()
    starts = np.stack([np.arange(len(cmd)) * PITCH - PITCH * (len(cmd) - 1) / 2, np.zeros(len(cmd))], -1)
    dt = cfg.episode.ctrl_dt
    ref = ReferenceBackend(default_config().with_overrides({k: v for k, v in SCENARIO.items()
                                                            if not k.startswith("mjx.")}))
    state = ref.init(jnp.asarray(starts, jnp.float32), {}, jax.random.PRNGKey(0))
    ref_vel = []
    try:
        for _ in range(STEPS):
            before = np.asarray(state.pose)[:, :2]
            state = ref.step(state, jnp.asarray((cmd - np.asarray(state.velocity_command)) / dt, jnp.float32),
                             {})
            ref_vel.append((np.asarray(state.pose)[:, :2] - before) / dt)
    finally:
        ref.close()
    sim = sysid.Simulator(cfg, len(cmd), STEPS + 1)
    accel = np.zeros((STEPS + 1, len(cmd), 2))
    accel[0] = cmd / dt  # the setpoint steps onto the command at the first control step
    track = np.asarray(jax.jit(sim.run)(jnp.asarray(starts, jnp.float32), jnp.asarray(accel, jnp.float32),
                                        {}, jnp.int32(0)))
    wheels_vel = np.diff(track, axis=0) / dt
    out = {"argv": ["python", "scripts/experiments/slow_speeds.py", *argv], "code": code,
           "device": {**cpu_device(), "jax": device_info()}, "overrides": list(args.set or []),
           "commands_m_s": cmd.tolist(), "speeds_m_s": list(SPEEDS), "directions_deg": list(DIRECTIONS),
           "reference": fractions(np.array(ref_vel)[-LAST:], cmd),
           "wheels": fractions(wheels_vel[-LAST:], cmd)}
    folder = Path(args.out) if args.out else Path(layout.new_run_folder(".", NAME, out))
    folder.mkdir(parents=True, exist_ok=True)
    write_json(folder / "slow_speeds.json", out)
    names = {0: "forward", 45: "diagonal", 90: "sideways"}
    print("| command | reference | wheels |\n| --- | ---: | ---: |")
    for i, (s, d) in enumerate((s, d) for s in SPEEDS for d in DIRECTIONS):
        print(f"| {s:g} m/s {names[d]} | {out['reference'][i]:.3f} | {out['wheels'][i]:.3f} |")
    print(f"wrote {folder / 'slow_speeds.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
