"""The noise fit's time on the 24-hour 6-channel log, against a named revision's fit.

``imucal allan`` fits the noise model (``imucal.noise.model.fit_noise``) to each axis'
Allan curve. This script simulates the log of ``benchmarks/allan.py`` (adxl335 preset,
24 h at 100 Hz, seed 0), computes the six octave curves once, then times the six fits
with this tree's ``model.py`` and with the one of ``--before REV`` (loaded from git into
a module of its own) in alternation, in one run, and prints the CPU times (median of
``--repeat`` rounds), their ratio, the load average, and the largest relative change of
any fitted parameter between the two (the terms chosen must be the same)::

    .venv/bin/python benchmarks/noise_fit.py --before 9722ea8 --repeat 5

The machine is shared: compare the ratio, not the absolute times.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from imucal.noise import model as current  # noqa: E402
from imucal.noise.adev import allan_deviation  # noqa: E402
from imucal.simulate.static import preset_unit, simulate_static  # noqa: E402

#: The modules the fit was split into (issue #13), in the order they import each other;
#: a revision before the split has only ``model.py``.
FIT_MODULES = ("terms", "results", "solvers", "problem", "adequacy", "selection", "model")


def _source_at(rev: str, path: str) -> str | None:
    """Text of ``path`` at git revision ``rev``, or ``None`` when it has no such file."""
    shown = subprocess.run(
        ["git", "show", f"{rev}:{path}"], cwd=ROOT, capture_output=True, text=True
    )
    return shown.stdout if shown.returncode == 0 else None


def _module_at(rev: str) -> ModuleType:
    """``imucal/noise/model.py`` of git revision ``rev`` as a module of its own, with the
    fit's other modules of that revision (``FIT_MODULES``) loaded the same way, so that a
    revision after the split is compared as a whole, not its ``model.py`` on top of this
    tree's modules."""
    package = f"noise_at_{rev}"
    sys.modules[package] = ModuleType(package)
    pattern = re.compile(r"\bimucal\.noise\.(" + "|".join(FIT_MODULES) + r")\b")
    module = None
    for name in FIT_MODULES:
        source = _source_at(rev, f"imucal/noise/{name}.py")
        if source is None:
            continue
        source = pattern.sub(lambda m: f"{package}.{m.group(1)}", source)
        spec = importlib.util.spec_from_loader(f"{package}.{name}", loader=None)
        assert spec is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module  # dataclasses look their module up
        exec(compile(source, f"{rev}:imucal/noise/{name}.py", "exec"), module.__dict__)
    if module is None or module.__name__ != f"{package}.model":
        raise SystemExit(f"{rev} has no imucal/noise/model.py")
    return module


def _fits(module: Any, curves: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> list[Any]:
    return [module.fit_noise(t, a, e, dt_s=0.01) for t, a, e in curves]


def _values(fit: Any) -> dict[str, float]:
    out = {k: t.value for k, t in fit.terms.items() if t.value is not None}
    for i, g in enumerate(fit.all_gauss_markov):
        out[f"gm{i}.sigma"], out[f"gm{i}.tau_c"] = g.sigma, g.tau_c
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--before", default="9722ea8", help="git revision to compare with")
    parser.add_argument("--repeat", type=int, default=5, help="timed rounds of each")
    parser.add_argument("--hours", type=float, default=24.0)
    args = parser.parse_args()
    rate = 100.0
    print(f"simulating {args.hours:g} h at {rate:g} Hz, 6 channels ...", file=sys.stderr)
    sim = simulate_static(
        preset_unit("bench", "adxl335"), duration_s=args.hours * 3600.0, rate_hz=rate, seed=0
    )
    assert sim.gyro is not None
    curves = []
    for data in (sim.gyro, sim.accel):
        allan = allan_deviation(data, rate, "octave")
        curves += [(allan.tau_s, allan.avar[:, c], allan.edf[:, c]) for c in range(3)]
    before = _module_at(args.before)
    times: dict[str, list[float]] = {"now": [], args.before: []}
    results: dict[str, list[Any]] = {}
    for _ in range(args.repeat + 1):  # the first round warms up both (not counted)
        for name, module in (("now", current), (args.before, before)):
            started = time.process_time()
            results[name] = _fits(module, curves)
            times[name].append(time.process_time() - started)
    now = float(np.median(times["now"][1:]))
    old = float(np.median(times[args.before][1:]))
    print(f"cpus: {os.cpu_count()}; load average: {os.getloadavg()[0]:.2f}")
    print(f"noise fit, 6 axes of {args.hours:g} h (CPU, median of {args.repeat}):")
    print(f"  {args.before:>10}  {old:.3f} s")
    print(f"  {'now':>10}  {now:.3f} s   {old / now:.1f}x less")
    worst, same = 0.0, True
    for a, b in zip(results[args.before], results["now"], strict=True):
        va, vb = _values(a), _values(b)
        if va.keys() != vb.keys():
            same = False
            continue
        worst = max([worst, *(abs(vb[k] / va[k] - 1.0) for k in va if va[k])])
    print(
        f"  terms chosen: {'the same on every axis' if same else 'DIFFERENT'}; largest "
        f"relative parameter change {worst:.2e}" + ("" if math.isfinite(worst) else " (not finite)")
    )


if __name__ == "__main__":
    main()
