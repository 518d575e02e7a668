"""Domain randomisation centred on a system-identification fit (``isli train --fitted fit.json``).

The sim-to-real step after ``isli fit``: train (or fine-tune) on the reduced model at the parameters the
robots showed, randomised over what the fit could not pin down. Each fitted continuous parameter X
becomes the range ``randomise.X = [v - h, v + h]`` around its fitted value v, with the half-width

    h = max(sigmas x standard error, MIN_RELATIVE_HALF_WIDTH x |v|)

A parameter the log did not excite (``not_excited``, an infinite standard error) is drawn over its whole
search bounds: the fit says nothing of it. A fitted deadband D (whole duty units) becomes the range [D - 1,
D]: every value in it switches off the same whole-number duties (evaluation/sysid.py). A fit of each robot's
gain (``per_robot``) also gives ``randomise.motor_gain_spread = [0, s]``, s the largest relative distance of a
robot's gain from their mean. The latency, fitted in whole control steps, becomes the loop's actuation delay
``loop.act_latency`` (the fit's latency is the delay between a logged command and the motion it causes, which
is what ``loop.act_latency`` adds in the env). The fit's robot model (``mjx.robot``) comes along, so that a
wheels fit trains the wheels robot. Nothing else of the fit's scenario is carried: its ``--set`` overrides
describe how the log was simulated (arena, solver), not the task to train.

Why a floor on the half-width: a fit's standard error is the formal error of the reduced model's
parameters given the log, and it shrinks with the log's length; the reduced model differs from the
robot in structure (docs/REFERENCE_ROBOT.md), so its best parameters are uncertain by more than the
formal error. 5% of the value is chosen here, the size of the wheels model's residual mismatch in the
reference robot's validation table (docs/MECANUM.md: speed fractions within a few per cent).
"""

from __future__ import annotations

import json
import math
from typing import Any

from mjx_isli.evaluation import sysid

SIGMAS = 2.0  # standard errors on each side of the fitted value; chosen here (a Gaussian's 95% interval)
MIN_RELATIVE_HALF_WIDTH = 0.05  # of the fitted value; chosen here (module docstring)
RANDOMISED = (*sysid.CONTINUOUS, "deadband")  # the fit's parameters that become ranges, each a field of
# config.RandomiseConfig


def load_fit(path: str) -> dict[str, Any]:
    """The fit result at ``path`` (``isli fit --out``); ValueError naming the file and what is wrong."""
    try:
        with open(path, encoding="utf-8") as f:
            fit = json.load(f)
    except OSError as e:
        raise ValueError(f"--fitted {path}: cannot be read ({e.strerror or e})") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"--fitted {path}: not a JSON fit result ({e})") from None
    missing = [k for k in ("parameters", "fitted", "standard_error", "bounds", "robot")
               if not isinstance(fit, dict) or k not in fit]
    if missing:
        raise ValueError(f"--fitted {path}: missing field(s) {missing}: not written by isli fit --out")
    unknown = [n for n in fit["parameters"] if n not in (*RANDOMISED, "latency")]
    if unknown:
        raise ValueError(f"--fitted {path}: unknown parameter(s) {unknown}")
    for n in fit["parameters"]:
        v = fit["fitted"].get(n)
        if not isinstance(v, int | float) or not math.isfinite(v):
            raise ValueError(f"--fitted {path}: fitted.{n}={v!r} is not a finite number")
    return fit


def half_width(fit: dict[str, Any], name: str, sigmas: float = SIGMAS) -> float | None:
    """The randomisation half-width of continuous parameter ``name``; None where the log did not excite
    it (its range is then the fit's search bounds)."""
    se = fit["standard_error"].get(name)
    if name in fit.get("not_excited", []) or se is None:
        return None
    return max(sigmas * float(se), MIN_RELATIVE_HALF_WIDTH * abs(float(fit["fitted"][name])))


def overrides(fit: dict[str, Any], sigmas: float = SIGMAS) -> dict[str, Any]:
    """Scenario overrides (dotted keys, as ``--set``) that centre training on ``fit``: a range per
    continuous parameter (never below 0), the latency as ``loop.act_latency``, and the robot model."""
    if not (math.isfinite(sigmas) and sigmas > 0):
        raise ValueError(f"--fitted-sigmas={sigmas}: must be a finite number > 0")
    out: dict[str, Any] = {"mjx.robot": fit["robot"]}
    for name in fit["parameters"]:
        value = fit["fitted"][name]
        if name == "latency":
            out["loop.act_latency"] = int(value)
            continue
        if name == "deadband":
            out["randomise.deadband"] = [float(max(value - 1, 0)), float(value)]
            continue
        if name == "motor_gain" and "per_robot" in fit:  # the robots' own gains: their spread as well
            gains = fit["per_robot"]["motor_gain"]
            out["randomise.motor_gain_spread"] = [0.0, max(abs(g / value - 1) for g in gains)]
        h = half_width(fit, name, sigmas)
        lo, hi = fit["bounds"][name] if h is None else (max(value - h, 0.0), value + h)
        out[f"randomise.{name}"] = [float(lo), float(hi)]
    return out
