"""Speed of the joint-constrained EKF (``imucal estimate``'s filter core).

Times, in one run so that the ratios are meaningful on a shared machine:

1. the simulated pendulum of the paper (2 bodies, 4 units, 100 Hz, 6 minutes = 36 000
   steps) through :func:`imucal.estimation.run.run_filter`: steps per second and the
   real-time factor (target: at least 100x);
2. the same filter on planar chains of 2, 4, 8 and 16 bodies (2 units each): cost per
   step against the number of bodies, and against the same filter forced onto the small
   mechanisms' loop (``kernel.run_steps``, which every mechanism ran before the large
   loop ``kernel_large.run_steps_large``), interleaved with the baseline, medians of
   repetitions, since the machine is shared; ``--chain-phases B`` times the update of both
   loops and the prediction apart on the chain of B bodies;
3. the baseline, measured on the same models and steps: a straightforward dense EKF
   step (P = F P Fᵀ + Q with the dense F; K from ``numpy.linalg.solve``; the product
   Joseph form ``(I − KH) P (I − KH)ᵀ + K R Kᵀ``), with the same process and observation
   functions, so the ratio isolates the linear-algebra structure;
4. the numpy path (:func:`imucal.estimation.run.run_filter_reference`: the same filter,
   one numpy call per block and step instead of the compiled loop) on the first
   ``--numpy-steps`` steps of the pendulum, against the compiled loop on the same steps
   (the better of two runs);
5. the one-off cost of the compiled loop in a fresh process: importing numba and
   compiling the kernel (empty ``NUMBA_CACHE_DIR``), then importing numba and loading
   the kernel from that cache.

Usage::

    python benchmarks/estimate.py [--minutes 6] [--chains 2,4,8] [--repeats 3]
        [--numpy-steps 6000] [--no-jit] [--command [--before REV] [--warm-runs 5]]
        [--command-only] [--phases] [--chain-phases 4,8]
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from imucal.estimation.ekf import measurement_noise, single_threaded_blas
from imucal.estimation.observations import evaluate
from imucal.estimation.process import noise_matrix, step, transition_matrix
from imucal.estimation.run import (
    FilterModel,
    FilterSettings,
    SensorNoiseParams,
    UnitInput,
    build_model,
    jacobian_rates,
    run_filter,
    run_filter_reference,
)
from imucal.estimation.state import inject
from imucal.kinematics.mechanism import Mechanism, parse_mechanism
from imucal.simulate.pendulum import PendulumConfig, simulate_pendulum
from imucal.simulate.pendulum_inputs import filter_inputs

G = np.array([0.0, -9.80665, 0.0])
ROD_M = 0.8
UNIT_DISTANCES_M = (0.15, 0.65)


def chain_case(
    bodies: int, seconds: float, rate_hz: float = 100.0, seed: int = 0
) -> tuple[Mechanism, dict[str, UnitInput], np.ndarray, dict[str, np.ndarray]]:
    """A planar chain of revolute joints about z with prescribed smooth motion.

    Body i hangs from joint i (joint 0 at the origin); its units sit 0.15 m and 0.65 m
    below the joint. Absolute angles are sums of sinusoids after a 2 s rest; positions,
    accelerations and rates follow analytically; sensors get white noise only. Returns
    the mechanism, the inputs, the stamps and the true joint angles (joint -> (K,) rad).
    """
    spec, inputs, t_ns, angles = chain_spec(bodies, seconds, rate_hz, seed)
    return parse_mechanism(spec, base_dir=Path("/nonexistent")), inputs, t_ns, angles


def chain_files(bodies: int, seconds: float, folder: Path) -> Path:
    """:func:`chain_case`'s chain (seed 0) as files in ``folder``: one CSV log per unit
    and ``mechanism.yaml`` (without ``noise:``, so the command uses its default noise);
    returns the mechanism file."""
    from imucal.io.logs import ImuLog, write_log
    from imucal.io.yamlfile import write_yaml

    spec, inputs, t_ns, _ = chain_spec(bodies, seconds, 100.0, 0)
    for unit, data in inputs.items():
        log = ImuLog(unit=unit, t_ns=t_ns, accel=data.accel_m_s2, gyro=data.gyro_rad_s)
        write_log(folder / spec["logs"][unit], log)
    write_yaml(folder / "mechanism.yaml", spec)
    return folder / "mechanism.yaml"


def chain_spec(
    bodies: int, seconds: float, rate_hz: float, seed: int
) -> tuple[dict[str, Any], dict[str, UnitInput], np.ndarray, dict[str, np.ndarray]]:
    """:func:`chain_case` with the mechanism as its ``imucal.mechanism/1`` mapping."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * rate_hz)) / rate_hz
    ramp = np.clip((t - 2.0) / 3.0, 0.0, 1.0)
    ramp = ramp * ramp * (3 - 2 * ramp)
    phi = np.zeros((bodies, t.size))
    dphi = np.zeros_like(phi)
    ddphi = np.zeros_like(phi)
    for i in range(bodies):
        for amp, freq in ((0.4, 0.5 + 0.1 * i), (0.15, 1.3 + 0.2 * i)):
            w = 2 * math.pi * freq
            phase = rng.uniform(0, 2 * math.pi)
            # ramp times a sinusoid (derivatives of the product; the ramp's own
            # derivatives are small and included numerically below)
            phi[i] += amp * np.sin(w * t + phase) - amp * np.sin(phase)
    phi *= ramp
    dphi = np.gradient(phi, t, axis=1, edge_order=2)
    ddphi = np.gradient(dphi, t, axis=1, edge_order=2)
    ez = np.array([0.0, 0.0, 1.0])

    def rot(angle: np.ndarray) -> np.ndarray:
        c, s = np.cos(angle), np.sin(angle)
        out = np.zeros((angle.size, 3, 3))
        out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1] = c, -s, s, c
        out[:, 2, 2] = 1.0
        return out

    joint_acc = np.zeros((t.size, 3))
    mech: dict[str, Any] = {
        "schema": "imucal.mechanism/1",
        "gravity": G.tolist(),
        "bodies": {},
        "joints": {},
        "logs": {},
    }
    inputs: dict[str, UnitInput] = {}
    accel_noise = SensorNoiseParams(
        white_noise_density=np.full(3, 1.5e-3),
        gm_sigma=np.full(3, 0.02),
        gm_beta=np.full(3, 1 / 300),
        random_walk=np.full(3, 2e-5),
    )
    gyro_noise = SensorNoiseParams(
        white_noise_density=np.full(3, 3e-4),
        gm_sigma=np.full(3, 2e-4),
        gm_beta=np.full(3, 1 / 200),
        random_walk=np.full(3, 1e-5),
    )
    for i in range(bodies):
        r_i = rot(phi[i])
        units = [f"b{i}u0", f"b{i}u1"]
        mech["bodies"][f"body{i}"] = {
            "units": units,
            "offsets": {units[1]: [0.0, UNIT_DISTANCES_M[0] - UNIT_DISTANCES_M[1], 0.0]},
        }
        vectors: dict[str, list[float]] = {}
        if i > 0:
            for k, d in enumerate(UNIT_DISTANCES_M):
                vectors[f"b{i - 1}u{k}"] = [0.0, -(ROD_M - d), 0.0]
        for k, d in enumerate(UNIT_DISTANCES_M):
            vectors[units[k]] = (np.array([0.0, d, 0.0]) + rng.normal(0, 0.01, 3)).tolist()
        mech["joints"][f"j{i}"] = {
            "type": "revolute",
            "parent": "ground" if i == 0 else f"body{i - 1}",
            "child": f"body{i}",
            "axis": [0.0, 0.0, 1.0],
            "vectors": vectors,
        }
        for k, d in enumerate(UNIT_DISTANCES_M):
            p = np.array([0.0, -d, 0.0])
            rp = r_i @ p
            acc = (
                joint_acc
                + ddphi[i][:, None] * np.cross(ez, rp)
                + (dphi[i] ** 2)[:, None] * np.cross(ez, np.cross(ez, rp))
            )
            f = np.einsum("kji,kj->ki", r_i, acc - G)
            gyro = np.zeros((t.size, 3))
            gyro[:, 2] = dphi[i]
            inputs[units[k]] = UnitInput(
                accel_m_s2=f + rng.normal(0, 1.5e-3 * math.sqrt(rate_hz), f.shape),
                gyro_rad_s=gyro + rng.normal(0, 3e-4 * math.sqrt(rate_hz), gyro.shape),
                accel_noise=accel_noise,
                gyro_noise=gyro_noise,
            )
            mech["logs"][units[k]] = f"{units[k]}.csv"
        rl = r_i @ np.array([0.0, -ROD_M, 0.0])
        joint_acc = (
            joint_acc
            + ddphi[i][:, None] * np.cross(ez, rl)
            + (dphi[i] ** 2)[:, None] * np.cross(ez, np.cross(ez, rl))
        )
    angles = {f"j{i}": phi[i] - (phi[i - 1] if i else 0.0) for i in range(bodies)}
    return mech, inputs, (t * 1e9).astype(np.int64), angles


def pendulum_case(minutes: float) -> tuple[Mechanism, dict[str, UnitInput], np.ndarray]:
    case = filter_inputs(simulate_pendulum(PendulumConfig(duration_s=60.0 * minutes, seed=0)))
    return case.mechanism, case.units, case.t_ns


def dense_steps(model: FilterModel, steps: int) -> float:
    """Seconds per step of the straightforward dense EKF on the same model and data."""
    state = model.initial_state.copy()
    p = model.initial_covariance.copy()
    n = p.shape[0]
    eye = np.eye(n)
    gyro_jac = jacobian_rates(model.gyro)
    accel_mid = 0.5 * (model.accel_body[:-1] + model.accel_body[1:])
    gyro_mid = 0.5 * (model.gyro[:-1] + model.gyro[1:])
    steps = min(steps, model.gyro.shape[0] - 1)
    start = time.perf_counter()
    for k in range(steps):
        h, hmat = evaluate(model.observations, state, model.gyro[k], gyro_jac[k])
        r = measurement_noise(model.observations, hmat)
        s = hmat @ p @ hmat.T + r
        gain = np.linalg.solve(s, hmat @ p).T
        inject(state, model.layout, gain @ (-h))
        ikh = eye - gain @ hmat
        p = ikh @ p @ ikh.T + gain @ r @ gain.T
        state, terms = step(model.process, state, accel_mid[k], gyro_mid[k], float(model.dt_s[k]))
        f = transition_matrix(model.process, terms)
        p = f @ p @ f.T + noise_matrix(model.process, terms)
    return (time.perf_counter() - start) / steps


def filter_steps(
    mech: Mechanism, inputs: dict[str, UnitInput], t_ns: np.ndarray, settings: FilterSettings
) -> tuple[float, int]:
    """Seconds per step of :func:`run_filter`'s loop (its own timer) and the step count."""
    result = run_filter(mech, inputs, t_ns, settings)
    return result.runtime_s / t_ns.size, t_ns.size


_JIT_PROBE = """
import sys, time
sys.path.insert(0, sys.argv[1])
import estimate
from imucal.estimation.run import FilterSettings, run_filter
mech, inputs, t_ns, _ = estimate.chain_case(2, 3.0)
every = int(sys.argv[2]) if len(sys.argv) > 2 else 1
cpu = []
for _ in range(2):
    start = time.process_time()
    result = run_filter(mech, inputs, t_ns, FilterSettings(constraint_update_every=every))
    # CPU outside the loop (whose own timer is wall time; the loop here is 300 steps)
    cpu.append(time.process_time() - start)
# the first run's CPU beyond the second's: importing numba, compiling or loading
print(cpu[0] - cpu[1])
"""


def jit_seconds(update_every: int = 1) -> tuple[float, float]:
    """One-off CPU seconds of the compiled loop in a fresh process: (compile, load from
    cache), CPU time so that the figure does not depend on the machine's load.

    Both include importing numba. The first process gets an empty ``NUMBA_CACHE_DIR``
    (compiles and writes the cache), the second the same directory (loads it). With
    ``update_every`` > 1 the loop of the constraint update every K samples (which a
    2-body chain then runs instead of the small loop).
    """
    out = []
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        here = str(Path(__file__).resolve().parent)
        for _ in range(2):
            done = subprocess.run(
                [sys.executable, "-c", _JIT_PROBE, here, str(update_every)],
                env=env,
                check=True,
                capture_output=True,
                text=True,
            )
            out.append(float(done.stdout.strip().splitlines()[-1]))
    return out[0], out[1]


def truncated(
    inputs: dict[str, UnitInput], t_ns: np.ndarray, count: int
) -> tuple[dict[str, UnitInput], np.ndarray]:
    """The first ``count`` samples of a case."""
    out = {
        u: UnitInput(
            accel_m_s2=d.accel_m_s2[:count],
            gyro_rad_s=None if d.gyro_rad_s is None else d.gyro_rad_s[:count],
            accel_noise=d.accel_noise,
            gyro_noise=d.gyro_noise,
            alignment=d.alignment,
        )
        for u, d in inputs.items()
    }
    return out, t_ns[:count]


def interleaved(
    mech: Mechanism,
    inputs: dict[str, UnitInput],
    t_ns: np.ndarray,
    settings: FilterSettings,
    filter_count: int,
    baseline_count: int,
    repeats: int,
) -> tuple[float, float, float, int, int]:
    """Median s/step of the filter, of the filter forced onto the small mechanisms' loop
    (``kernel.run_steps``: the loop every mechanism ran before the large loop, the same
    loop below ``kernel.LARGE_MIN_STATES`` states or ``LARGE_MIN_ROWS`` rows) and of the
    dense baseline,
    measured alternately."""
    from imucal.estimation import kernel

    seg_inputs, seg_t = truncated(inputs, t_ns, filter_count)
    model = build_model(mech, inputs, t_ns, settings)
    ours, small, base = [], [], []
    threshold = kernel.LARGE_MIN_STATES
    # one run of each loop first, not counted: loading its compiled code (once per
    # process) would count in the first repetition's CPU
    for forced in (threshold, 10**9):
        kernel.LARGE_MIN_STATES = forced
        try:
            filter_steps(mech, seg_inputs, seg_t, settings)[0]
        finally:
            kernel.LARGE_MIN_STATES = threshold
    for _ in range(repeats):
        ours.append(filter_steps(mech, seg_inputs, seg_t, settings)[0])
        kernel.LARGE_MIN_STATES = 10**9
        try:
            small.append(filter_steps(mech, seg_inputs, seg_t, settings)[0])
        finally:
            kernel.LARGE_MIN_STATES = threshold
        with single_threaded_blas():
            base.append(dense_steps(model, baseline_count))
    return (
        float(np.median(ours)),
        float(np.median(small)),
        float(np.median(base)),
        model.layout.size,
        model.observations.rows,
    )


def phase_figures(minutes: float, steps: int) -> None:
    """µs per step of the compiled update and prediction on the pendulum, apart.

    Two compiled loops on the first ``steps`` steps of the pendulum's inputs (compiled
    here, not cached): :func:`kernel.update_into` from the same state and a fixed
    covariance at every step (the state copied, so each step starts alike), and
    :func:`kernel.predict_into` from a covariance reset every 50 steps (so it stays
    finite); both against the whole loop on the same steps (the best of two runs).
    The split is a profile, not the loop: the loop's own steps see other states.
    """
    import numba

    from imucal.estimation import kernel

    @numba.njit
    def predict_loop(km, r, v, ba, att, bg, p0, accel, gyro, dt, work):  # type: ignore[no-untyped-def]
        p = p0.copy()
        for k in range(accel.shape[0]):
            if k % 50 == 0:
                p[:, :] = p0
            kernel.predict_into(km, r, v, ba, att, bg, p, accel[k], gyro[k], dt[k], work)
        return p[0, 0]

    @numba.njit
    def update_loop(km, state, p, gyro, gyro_jac, out, work, noise):  # type: ignore[no-untyped-def]
        r, v, ba, att, bg, u = state
        p_new, innovation, s, mu = out
        scale, match, settings, cap = noise
        total = 0.0
        for k in range(gyro.shape[0]):
            total += kernel.update_into(
                km, r.copy(), v.copy(), ba.copy(), att.copy(), bg.copy(), u.copy(), p,
                gyro[k], gyro_jac[k], 1, p_new, innovation, s, mu, work,
                scale, match, settings, cap,
            )  # fmt: skip
        return total

    mech, inputs, t_ns = pendulum_case(minutes)
    count = min(steps + 1, t_ns.size)
    seg_inputs, seg_t = truncated(inputs, t_ns, count)
    settings = FilterSettings()
    model = build_model(mech, seg_inputs, seg_t, settings)
    km = kernel.pack_model(model.process, model.noise, model.observations)
    n, m = km.n, km.m
    st = model.initial_state
    state = tuple(
        np.array(x, dtype=np.float64, order="C", copy=True)
        for x in (st.r, st.v, st.ba, st.att, st.bg, st.u)
    )
    rng = np.random.default_rng(0)
    a = rng.standard_normal((n, n))
    p0 = model.initial_covariance + 1e-4 * (a @ a.T) / n
    accel = np.ascontiguousarray(0.5 * (model.accel_body[:-1] + model.accel_body[1:]))
    gyro_mid = np.ascontiguousarray(0.5 * (model.gyro[:-1] + model.gyro[1:]))
    dt = np.ascontiguousarray(model.dt_s)
    gyro = np.ascontiguousarray(model.gyro[:-1])
    gyro_jac = np.ascontiguousarray(jacobian_rates(model.gyro)[:-1])
    out = (np.empty((n, n)), np.empty(m), np.empty((m, m)), np.empty(km.adapt_trnn.shape[0]))
    groups = km.n_row_groups
    noise = (np.zeros(m), np.zeros((5, m)), np.zeros(2 + 2 * groups), np.ones(m))
    p_work, u_work = kernel.predict_work(km), kernel.update_work(km)

    def timed(call: Any) -> float:
        call()  # compile
        best = math.inf
        for _ in range(2):
            start = time.perf_counter()
            call()
            best = min(best, time.perf_counter() - start)
        return best / (count - 1) * 1e6

    with single_threaded_blas():
        run_filter(mech, seg_inputs, seg_t, settings)
        loop_us = (
            min(run_filter(mech, seg_inputs, seg_t, settings).runtime_s for _ in "ab") / count * 1e6
        )
        predict_us = timed(
            lambda: predict_loop(
                km, *[x.copy() for x in state[:5]], p0, accel, gyro_mid, dt, p_work
            )
        )
        update_us = timed(lambda: update_loop(km, state, p0, gyro, gyro_jac, out, u_work, noise))
    print(
        f"pendulum phases ({count - 1} steps, n={n}, m={m}): whole loop {loop_us:.1f} us/step; "
        f"update {update_us:.1f} us ({update_us / loop_us:.2f} of the loop), "
        f"prediction {predict_us:.1f} us ({predict_us / loop_us:.2f})"
    )


def chain_phase_figures(bodies: int, steps: int) -> None:
    """CPU µs per step of the update (both loops) and the prediction on a chain.

    As :func:`phase_figures` (a profile, not the loop: each update starts from the same
    state and covariance), on the first ``steps`` steps of ``chain_case(bodies)``, for
    the small mechanisms' update (``kernel.update_into``) and the large one
    (``kernel_large.update_into_large``), and the prediction both use
    (``kernel.predict_into``); CPU
    time of the calling thread (best of three), so that a loaded machine counts less.
    """
    import numba

    from imucal.estimation import kernel, kernel_large

    @numba.njit
    def predict_loop(km, r, v, ba, att, bg, p0, accel, gyro, dt, work):  # type: ignore[no-untyped-def]
        p = p0.copy()
        for k in range(accel.shape[0]):
            if k % 50 == 0:
                p[:, :] = p0
            kernel.predict_into(km, r, v, ba, att, bg, p, accel[k], gyro[k], dt[k], work)
        return p[0, 0]

    @numba.njit
    def update_small(km, state, p, gyro, gyro_jac, out, work, noise):  # type: ignore[no-untyped-def]
        r, v, ba, att, bg, u = state
        p_new, innovation, s, mu = out
        scale, match, settings, cap = noise
        total = 0.0
        for k in range(gyro.shape[0]):
            total += kernel.update_into(
                km, r.copy(), v.copy(), ba.copy(), att.copy(), bg.copy(), u.copy(), p,
                gyro[k], gyro_jac[k], 1, p_new, innovation, s, mu, work,
                scale, match, settings, cap,
            )  # fmt: skip
        return total

    @numba.njit
    def update_large(km, state, p, gyro, gyro_jac, out, work, noise, bufs):  # type: ignore[no-untyped-def]
        r, v, ba, att, bg, u = state
        p_new, innovation, s, mu = out
        scale, match, settings, cap = noise
        lbuf, tbuf, pbuf = bufs
        total = 0.0
        for k in range(gyro.shape[0]):
            total += kernel_large.update_into_large(
                km, r.copy(), v.copy(), ba.copy(), att.copy(), bg.copy(), u.copy(), p,
                gyro[k], gyro_jac[k], 1, p_new, innovation, s, mu, work,
                scale, match, settings, cap, lbuf, tbuf, pbuf,
            )  # fmt: skip
        return total

    mech, inputs, t_ns, _ = chain_case(bodies, max(10.0, steps / 100.0 + 1.0))
    count = min(steps + 1, t_ns.size)
    seg_inputs, seg_t = truncated(inputs, t_ns, count)
    model = build_model(mech, seg_inputs, seg_t, FilterSettings())
    km = kernel.pack_model(model.process, model.noise, model.observations)
    n, m = km.n, km.m
    st = model.initial_state
    state = tuple(
        np.array(x, dtype=np.float64, order="C", copy=True)
        for x in (st.r, st.v, st.ba, st.att, st.bg, st.u)
    )
    rng = np.random.default_rng(0)
    a = rng.standard_normal((n, n))
    p0 = model.initial_covariance + 1e-4 * (a @ a.T) / n
    accel = np.ascontiguousarray(0.5 * (model.accel_body[:-1] + model.accel_body[1:]))
    gyro_mid = np.ascontiguousarray(0.5 * (model.gyro[:-1] + model.gyro[1:]))
    dt = np.ascontiguousarray(model.dt_s)
    gyro = np.ascontiguousarray(model.gyro[:-1])
    gyro_jac = np.ascontiguousarray(jacobian_rates(model.gyro)[:-1])
    out = (np.empty((n, n)), np.empty(m), np.empty((m, m)), np.empty(km.adapt_trnn.shape[0]))
    groups = km.n_row_groups
    noise = (np.zeros(m), np.zeros((5, m)), np.zeros(2 + 2 * groups), np.ones(m))
    blk = kernel_large.BLOCK_ROWS
    bufs = (np.empty(blk * m), np.empty(blk * max(n, m)), np.empty(n * n))

    def timed(call: Any) -> float:
        call()  # compile
        best = math.inf
        for _ in range(3):
            start = time.thread_time()
            call()
            best = min(best, time.thread_time() - start)
        return best / (count - 1) * 1e6

    def fresh() -> list[np.ndarray]:
        return [x.copy() for x in state[:5]]

    with single_threaded_blas():
        figures = {
            "update small": timed(
                lambda: update_small(
                    km, state, p0, gyro, gyro_jac, out, kernel.update_work(km), noise
                )
            ),
            "update large": timed(
                lambda: update_large(
                    km, state, p0, gyro, gyro_jac, out, kernel.update_work(km), noise, bufs
                )
            ),
            "prediction": timed(
                lambda: predict_loop(km, *fresh(), p0, accel, gyro_mid, dt, kernel.predict_work(km))
            ),
        }
    text = ", ".join(f"{k} {v:.0f} us" for k, v in figures.items())
    print(f"chain {bodies} bodies phases ({count - 1} steps, n={n}, m={m}; CPU): {text}")
    update = figures["update small"] / figures["update large"]
    both = figures["update large"] + figures["prediction"]
    print(
        f"  small/large update {update:.2f}x; the large loop's update + prediction "
        f"{both:.0f} us = {1e4 / both:.1f}x real time"
    )


def chain_true_vectors(bodies: int) -> dict[str, dict[str, np.ndarray]]:
    """The true u of :func:`chain_case`'s chain (joint -> unit -> (3,), m; the mechanism
    file's are these plus 1 cm normal errors): a body's units 0.15 and 0.65 m below its
    joint, 0.65 and 0.15 m above the next one."""
    out: dict[str, dict[str, np.ndarray]] = {}
    for i in range(bodies):
        vectors = {}
        if i > 0:
            for k, d in enumerate(UNIT_DISTANCES_M):
                vectors[f"b{i - 1}u{k}"] = np.array([0.0, -(ROD_M - d), 0.0])
        for k, d in enumerate(UNIT_DISTANCES_M):
            vectors[f"b{i}u{k}"] = np.array([0.0, d, 0.0])
        out[f"j{i}"] = vectors
    return out


def chain_accuracy(
    result: Any, angles: dict[str, np.ndarray], bodies: int, after_s: float = 5.0
) -> dict[str, float]:
    """Accuracy of a run on :func:`chain_case`'s chain against its truth: the worst and
    the mean joint's RMS angle error after ``after_s`` (deg), the worst final in-plane u
    error (mm; along the axis u is held), the NIS's mean per row and the share of updates
    above its 99 % bound (steps without an update left out)."""
    from imucal.io.states import nis_statistics

    late = int(after_s * 100)
    rms = [
        float(np.degrees(np.sqrt(np.mean((result.joint_angles_rad[j] - a)[late:] ** 2))))
        for j, a in angles.items()
    ]
    truth = chain_true_vectors(bodies)
    u_err = max(
        float(np.max(np.abs(traj[-1, :2] - truth[joint][unit][:2])))
        for joint, per_unit in result.vectors_m.items()
        for unit, traj in per_unit.items()
    )
    stats = nis_statistics(result.nis, result.nis_dof)
    return {
        **{f"joint_{j}_deg": value for j, value in zip(angles, rms, strict=True)},
        "worst_deg": max(rms),
        "mean_deg": float(np.mean(rms)),
        "u_mm": 1e3 * u_err,
        "nis_per_dof": float(stats["mean_per_dof"]),
        "nis_above_99": float(stats["fraction_above_99"]),
    }


def decimated_figures(chains: list[int], every: list[int], seconds: float, repeats: int) -> None:
    """Speed and accuracy of the constraint update every K samples against the exact
    filter (the named baseline, K = 1), on the same simulated chains in the same run.

    Per chain (``seconds`` long, seed 0): the loop's own timer (wall, s per step) of the
    exact filter and of each K, alternating, medians of ``repeats``; the real-time factor
    (100 Hz); and the accuracy of each against the truth (:func:`chain_accuracy`).
    """
    print(
        f"== constraint update every K samples against the exact filter (K = 1, the "
        f"baseline), {seconds:g} s chains, seed 0, medians of {repeats} alternating runs; "
        "'us/step' the loop's own timer (wall); accuracy against the truth: angles after "
        "5 s, u at the end, NIS over the updates"
    )
    print(
        f"{'case':<18}{'K':>3}{'us/step':>9}{'x real':>8}{'vs K=1':>8}{'worst deg':>11}"
        f"{'mean deg':>10}{'u mm':>7}{'NIS/row':>9}{'>99%':>7}"
    )
    for bodies in chains:
        mech, inputs, t_ns, angles = chain_case(bodies, seconds)
        ks = [1, *[k for k in every if k != 1]]
        times: dict[int, list[float]] = {k: [] for k in ks}
        results: dict[int, Any] = {}
        for k in ks:  # once each first, not counted (loading the compiled loop)
            run_filter(
                mech, *truncated(inputs, t_ns, 50), FilterSettings(constraint_update_every=k)
            )
        for _ in range(repeats):
            for k in ks:
                result = run_filter(mech, inputs, t_ns, FilterSettings(constraint_update_every=k))
                times[k].append(result.runtime_s / t_ns.size)
                results[k] = result
        base = float(np.median(times[1]))
        for k in ks:
            per = float(np.median(times[k]))
            acc = chain_accuracy(results[k], angles, bodies)
            print(
                f"{f'chain {bodies} bodies':<18}{k:>3}{per * 1e6:>9.0f}{0.01 / per:>8.1f}"
                f"{base / per:>8.2f}{acc['worst_deg']:>11.4f}{acc['mean_deg']:>10.4f}"
                f"{acc['u_mm']:>7.2f}{acc['nis_per_dof']:>9.3f}{acc['nis_above_99']:>7.3f}"
            )


def decimated_accuracy(
    chains: list[int], every: list[int], seeds: list[int], seconds: float
) -> None:
    """The accuracy of :func:`decimated_figures` over several seeds: per chain and K,
    the worst joint's RMS angle error, each joint's (the largest ratio over the joints),
    the worst u error and the NIS tail, each as the ratio (difference for the NIS tail)
    to the exact filter's on the same data, the largest over the seeds, and the largest
    figures themselves."""
    print(
        f"== accuracy of the constraint update every K samples against the exact filter "
        f"on the same data: {seconds:g} s chains, seeds {seeds}; per K the largest over the "
        "seeds of: worst-joint RMS / exact's, any joint's RMS / its exact's, u error / "
        "exact's, NIS tail − exact's; then the largest figures, and the NIS's mean per row"
    )
    print(
        f"{'case':<18}{'K':>3}{'worst/exact':>13}{'joint/exact':>13}{'u/exact':>9}"
        f"{'tail diff':>11}"
        f"{'worst deg':>11}{'exact deg':>11}{'u mm':>7}{'exact u':>9}{'NIS/row':>9}"
        f"{'exact':>7}"
    )
    for bodies in chains:
        rows: dict[int, list[tuple[dict[str, float], dict[str, float]]]] = {k: [] for k in every}
        for seed in seeds:
            mech, inputs, t_ns, angles = chain_case(bodies, seconds, seed=seed)
            exact = chain_accuracy(run_filter(mech, inputs, t_ns, FilterSettings()), angles, bodies)
            for k in every:
                settings = FilterSettings(constraint_update_every=k)
                acc = chain_accuracy(run_filter(mech, inputs, t_ns, settings), angles, bodies)
                rows[k].append((acc, exact))
        for k in every:
            pairs = rows[k]
            print(
                f"{f'chain {bodies} bodies':<18}{k:>3}"
                f"{max(a['worst_deg'] / e['worst_deg'] for a, e in pairs):>13.3f}"
                f"{max(a[j] / e[j] for a, e in pairs for j in a if j.startswith('joint_')):>13.3f}"
                f"{max(a['u_mm'] / e['u_mm'] for a, e in pairs):>9.3f}"
                f"{max(a['nis_above_99'] - e['nis_above_99'] for a, e in pairs):>11.4f}"
                f"{max(a['worst_deg'] for a, _ in pairs):>11.4f}"
                f"{max(e['worst_deg'] for _, e in pairs):>11.4f}"
                f"{max(a['u_mm'] for a, _ in pairs):>7.2f}{max(e['u_mm'] for _, e in pairs):>9.2f}"
                f"{max(a['nis_per_dof'] for a, _ in pairs):>9.3f}"
                f"{max(e['nis_per_dof'] for _, e in pairs):>7.3f}"
            )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=6.0, help="pendulum length, min")
    parser.add_argument("--chains", default="2,4,8,16", help="chain sizes (bodies)")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved repetitions")
    parser.add_argument("--steps", type=int, default=2000, help="filter steps per repetition")
    parser.add_argument(
        "--baseline-steps", type=int, default=500, help="dense-baseline steps per repetition"
    )
    parser.add_argument(
        "--numpy-steps", type=int, default=6000, help="pendulum steps for the numpy path"
    )
    parser.add_argument("--no-jit", action="store_true", help="skip the compile-time probe")
    parser.add_argument(
        "--command",
        action="store_true",
        help="also time the whole `imucal estimate` on sample_logs/ (first run and warm)",
    )
    parser.add_argument(
        "--before",
        metavar="REV",
        help="with --command, also time warm runs with the library as at git REV "
        "(benchmarks/before.py; the kernel and its cache unchanged)",
    )
    parser.add_argument(
        "--command-only", action="store_true", help="only the whole-command figures"
    )
    parser.add_argument(
        "--warm-runs",
        type=int,
        default=5,
        help="with --command(-only), warm runs of the command (and as many at --before)",
    )
    parser.add_argument(
        "--phases",
        action="store_true",
        help="only the compiled update and prediction per step on the pendulum, apart",
    )
    parser.add_argument(
        "--chain-phases",
        metavar="B",
        default="",
        help="only the update and prediction of both loops apart, on chains of B bodies "
        "(comma-separated)",
    )
    parser.add_argument(
        "--decimated",
        metavar="K",
        default="4",
        help="constraint update every K samples (comma-separated) against the exact "
        "filter on the chains, speed and accuracy, in the same run ('' to skip)",
    )
    parser.add_argument(
        "--decimated-seconds", type=float, default=20.0, help="length of those chains, s"
    )
    parser.add_argument(
        "--decimated-only", action="store_true", help="only the --decimated figures"
    )
    parser.add_argument(
        "--command-chain-seconds",
        type=float,
        default=60.0,
        help="with --command and --decimated, the length of the 8-body chain the whole "
        "command runs on, s",
    )
    parser.add_argument(
        "--decimated-seeds",
        metavar="S",
        default="",
        help="only the accuracy of --decimated over these seeds (comma-separated)",
    )
    args = parser.parse_args(argv)
    chains = [int(x) for x in args.chains.split(",") if x]
    every = [int(x) for x in args.decimated.split(",") if x]
    if args.decimated_seeds:
        print(f"load average before: {os.getloadavg()} on {os.cpu_count()} cores")
        seeds = [int(x) for x in args.decimated_seeds.split(",") if x]
        decimated_accuracy(chains, every, seeds, args.decimated_seconds)
        print(f"load average after: {os.getloadavg()}")
        return 0
    if args.decimated_only:
        print(f"load average before: {os.getloadavg()} on {os.cpu_count()} cores")
        if not args.no_jit and every:
            # alternating: the exact (small) loop is the baseline
            for k in (1, max(every), 1, max(every)):
                compile_s, load_s = jit_seconds(k)
                print(
                    f"compiled loop for K = {k}, once per process: {compile_s:.1f} s of CPU "
                    f"to import numba and compile (empty cache), {load_s:.1f} s to load it "
                    f"(load {os.getloadavg()[0]:.1f})"
                )
        decimated_figures(chains, every, args.decimated_seconds, args.repeats)
        if args.command:
            chain_command_figures(8, every, args.command_chain_seconds, 3)
        print(f"load average after: {os.getloadavg()}")
        return 0
    if args.chain_phases:
        print(f"load average before: {os.getloadavg()} on {os.cpu_count()} cores")
        for bodies in [int(x) for x in args.chain_phases.split(",") if x]:
            chain_phase_figures(bodies, max(50, int(args.steps * min(1.0, (4.0 / bodies) ** 2))))
        print(f"load average after: {os.getloadavg()}")
        return 0
    if args.phases:
        print(f"load average before: {os.getloadavg()} on {os.cpu_count()} cores")
        phase_figures(args.minutes, args.steps)
        return 0
    if args.command_only:
        command_figures(args.before, args.warm_runs)
        return 0
    print(f"load average before: {os.getloadavg()} on {os.cpu_count()} cores")
    mech, inputs, t_ns = pendulum_case(args.minutes)
    print(f"== pendulum, full run: {t_ns.size} steps (2 bodies, 4 units, 100 Hz)")
    for label, settings in (
        ("KF1", FilterSettings()),
        ("KF2", FilterSettings(estimate_vectors=False)),
    ):
        per_step, count = filter_steps(mech, inputs, t_ns, settings)
        print(
            f"pendulum {label}: {count * per_step:.2f} s for {count} steps = "
            f"{1 / per_step:.0f} steps/s = {0.01 / per_step:.0f}x real time"
        )
    count = min(args.numpy_steps, t_ns.size)
    seg_inputs, seg_t = truncated(inputs, t_ns, count)
    numpy_s = run_filter_reference(mech, seg_inputs, seg_t, FilterSettings()).runtime_s
    compiled_s = min(run_filter(mech, seg_inputs, seg_t, FilterSettings()).runtime_s for _ in "ab")
    print(
        f"pendulum KF1 numpy path (first {count} steps): {numpy_s:.2f} s = "
        f"{count / numpy_s:.0f} steps/s = {0.01 * count / numpy_s:.0f}x real time; "
        f"compiled loop on the same steps {compiled_s:.2f} s, {numpy_s / compiled_s:.1f}x faster"
    )
    if not args.no_jit:
        compile_s, load_s = jit_seconds()
        print(
            f"compiled loop, once per process: {compile_s:.1f} s of CPU to import numba and "
            f"compile (empty cache), {load_s:.1f} s to import numba and load the cache"
        )
    from imucal.estimation import kernel

    print(
        f"== interleaved medians of {args.repeats} repetitions "
        f"({args.steps} filter steps, {args.baseline_steps} dense-baseline steps each); "
        f"'loop': the compiled loop chosen (large from {kernel.LARGE_MIN_STATES} states "
        f"and {kernel.LARGE_MIN_ROWS} rows), "
        "'us/step' the loop's own timer (wall); 'small us': the same filter forced onto "
        "the small loop (the one before issue #12's fifth session), 'vs small' its time "
        "over ours; --chain-phases for CPU figures"
    )
    header = (
        f"{'case':<18}{'states':>7}{'rows':>6}{'loop':>7}{'us/step':>9}{'steps/s':>9}"
        f"{'x real':>8}{'small us':>10}{'vs small':>9}{'dense us':>10}{'speedup':>9}"
        f"{'cost vs first':>15}{'per m n^2 vs first':>20}"
    )
    print(header)
    cases: list[tuple[str, Mechanism, dict[str, UnitInput], np.ndarray]] = [
        ("pendulum KF1", mech, inputs, t_ns)
    ]
    for bodies in chains:
        mc, ic, tc, _ = chain_case(bodies, max(10.0, 1.5 * args.steps / 100.0))
        cases.append((f"chain {bodies} bodies", mc, ic, tc))
    # the exact EKF's covariance is dense (bodies correlate through the joints), so the
    # update costs O(m n^2); the last column divides that out: constant = O(m n^2) growth
    first: float | None = None
    first_mn2 = 1.0
    for label, mc, ic, tc in cases:
        print(f"timing {label} ...", file=sys.stderr)
        # fewer steps for the big chains (the cost per step grows about as bodies^3)
        bodies = len(mc.bodies)
        scale = min(1.0, (4.0 / bodies) ** 2)
        ours, small, base, n, m = interleaved(
            mc,
            ic,
            tc,
            FilterSettings(),
            max(200, int(args.steps * scale)),
            max(50, int(args.baseline_steps * scale)),
            args.repeats,
        )
        if first is None:
            first, first_mn2 = ours, float(m * n * n)
        per_mn2 = (ours / (m * n * n)) / (first / first_mn2)
        loop = "small" if kernel.steps_function(n, m) is kernel.run_steps else "large"
        print(
            f"{label:<18}{n:>7}{m:>6}{loop:>7}{ours * 1e6:>9.0f}{1 / ours:>9.0f}"
            f"{0.01 / ours:>8.1f}{small * 1e6:>10.0f}{small / ours:>9.2f}{base * 1e6:>10.0f}"
            f"{base / ours:>9.2f}{ours / first:>15.2f}{per_mn2:>20.2f}"
        )
    if every:
        decimated_figures(chains, every, args.decimated_seconds, args.repeats)
    if args.command:
        command_figures(args.before, args.warm_runs)
        if every:
            chain_command_figures(8, every, args.command_chain_seconds, 3)
    print(f"load average after: {os.getloadavg()}")
    return 0


def timed_process(
    cmd: list[str], env: dict[str, str], system_s: list[float] | None = None
) -> tuple[float, float, float]:
    """(CPU = user + sys, wall, peak RSS MB) of one process, from ``/usr/bin/time``; the
    system part of the CPU is appended to ``system_s`` when given."""
    with tempfile.NamedTemporaryFile("r") as report:
        timed = ["/usr/bin/time", "-o", report.name, "-f", "%e %U %S %M", *cmd]
        done = subprocess.run(timed, env=env, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            print(done.stderr, file=sys.stderr)
            raise SystemExit(done.returncode)
        wall, user, system, kb = report.read().split()[-4:]
    if system_s is not None:
        system_s.append(float(system))
    return float(user) + float(system), float(wall), int(kb) / 1e3


def chain_command_figures(bodies: int, every: list[int], seconds: float, runs: int) -> None:
    """The whole ``imucal estimate`` on :func:`chain_files`'s chain of ``bodies`` bodies
    (``seconds`` long), in fresh processes with a warm numba cache: the exact filter (the
    baseline) and ``--constraint-update-every K``, alternating, ``runs`` each; CPU (user +
    sys) against the recording's length and against the baseline's median."""
    import statistics

    print(
        f"== whole command: imucal estimate on the {bodies}-body chain ({seconds:g} s, "
        "default noise), exact filter (baseline) against --constraint-update-every K"
    )
    with tempfile.TemporaryDirectory() as tmp:
        mechanism = chain_files(bodies, seconds, Path(tmp))
        env = dict(os.environ)
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        for name in ("OPENBLAS_NUM_THREADS", "ARROW_DEFAULT_MEMORY_POOL"):
            env.pop(name, None)
        prefix = [sys.executable, "-m", "imucal", "estimate", str(mechanism)]
        variants: list[tuple[str, list[str]]] = [("exact (K = 1)", [])]
        for k in every:
            if k != 1:
                variants.append((f"K = {k}", ["--constraint-update-every", str(k)]))
        if len(variants) > 1:
            label, extra = variants[-1]
            variants.append((f"{label}, parquet", [*extra, "--states-format", "parquet"]))
        cpu: dict[str, list[float]] = {label: [] for label, _ in variants}
        loads = [os.getloadavg()[0]]
        for r in range(runs + 1):  # the first round loads (or compiles) the loops
            for i, (label, extra) in enumerate(variants):
                out = Path(tmp) / f"out{r}_{i}"
                used, _, _ = timed_process([*prefix, "-o", str(out), *extra], env)
                if r > 0:
                    cpu[label].append(used)
                loads.append(os.getloadavg()[0])
        base = statistics.median(cpu[variants[0][0]])
        for label, _ in variants:
            med = statistics.median(cpu[label])
            print(
                f"  {label:<24} CPU median {med:6.2f} s (of {len(cpu[label])}: "
                f"{min(cpu[label]):.2f}-{max(cpu[label]):.2f}) = {seconds / med:5.1f}x real "
                f"time, {base / med:4.2f}x less CPU than the exact filter"
            )
        print(
            f"  load average (1 min) during the runs: {min(loads):.1f} to {max(loads):.1f} "
            f"on {os.cpu_count()} cores"
        )


def command_figures(before: str | None = None, warm_runs: int = 5) -> None:
    """The whole ``imucal estimate`` on the bundled 6-minute pendulum, in fresh processes:
    a first run (empty ``NUMBA_CACHE_DIR``) and ``warm_runs`` warm runs (with ``before``,
    alternating with as many of the library at git ``before``, and that code's first run
    after ours); CPU against real time, the median of the warm runs against the median
    at ``before`` measured in the same run, and the first run's extra CPU."""
    import statistics

    root = Path(__file__).resolve().parents[1]
    mechanism = root / "sample_logs" / "mechanism" / "mechanism.yaml"
    duration_s = 360.0
    print("== whole command: imucal estimate sample_logs/mechanism/mechanism.yaml (KF1)")
    print(f"   load average {os.getloadavg()} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(tmp) / "numba"))
        # Python's own bytecode cache as on a user's machine (a session environment may
        # set PYTHONDONTWRITEBYTECODE, which recompiles every module of imucal each run:
        # about 0.1 s of CPU)
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        # the command's own process settings (imucal.runtime), not the caller's
        for name in ("OPENBLAS_NUM_THREADS", "ARROW_DEFAULT_MEMORY_POOL"):
            env.pop(name, None)
        runs: dict[str, list[tuple[float, float, float]]] = {}
        system: dict[str, list[float]] = {}
        plan: list[tuple[str, list[str]]] = [("first run (empty cache)", [])]
        old_label = f"warm, at {before[:10]}" if before else ""
        first_old = f"first at {before[:10]} after ours" if before else ""
        if before:
            # the old code's first run after ours compiles only what it needs beyond
            # ours (kept apart from its warm runs)
            plan.append((first_old, []))
            plan += [("warm", []), (old_label, [])] * warm_runs
        else:
            plan += [("warm", [])] * warm_runs
        plan += [("warm, --states-format parquet", ["--states-format", "parquet"])]
        plan += [("warm, --states-every 10", ["--states-every", "10"])]
        prefix = [sys.executable, "-m", "imucal"]
        if before:
            sys.path.insert(0, str(root / "benchmarks"))
            from before import prepare

            (Path(tmp) / "before").mkdir()
            old_prefix = prepare(before, Path(tmp) / "before")
        loads = [os.getloadavg()[0]]
        for k, (label, extra) in enumerate(plan):
            out = Path(tmp) / f"out{k}"
            head = old_prefix if before and f"at {before[:10]}" in label else prefix
            cmd = [*head, "estimate", str(mechanism), "-o", str(out)]
            runs.setdefault(label, []).append(
                timed_process([*cmd, *extra], env, system.setdefault(label, []))
            )
            loads.append(os.getloadavg()[0])
        warm_cpu = statistics.median(r[0] for r in runs["warm"])
        for label, results in runs.items():
            for (cpu, wall, rss), sys_s in zip(results, system[label], strict=True):
                print(
                    f"  {label:<32} CPU {cpu:6.2f} s (sys {sys_s:4.2f}) = "
                    f"{duration_s / cpu:5.0f}x real time; wall {wall:6.2f} s; RSS {rss:4.0f} MB; "
                    f"CPU {cpu / warm_cpu:5.2f}x the median warm run"
                )
        print(
            f"  load average (1 min) during the runs: {min(loads):.1f} to {max(loads):.1f}, "
            f"median {statistics.median(loads):.1f}, on {os.cpu_count()} cores"
        )
        best = min(r[0] for r in runs["warm"])
        print(
            f"  warm runs now: median {warm_cpu:.2f} s CPU = {duration_s / warm_cpu:.0f}x real "
            f"time (best {best:.2f} s = {duration_s / best:.0f}x, worst "
            f"{duration_s / max(r[0] for r in runs['warm']):.0f}x; {len(runs['warm'])} runs)"
        )
        if before:
            old_cpu = statistics.median(r[0] for r in runs[old_label])
            old_best = min(r[0] for r in runs[old_label])
            print(
                f"  warm runs at {before[:10]}: median {old_cpu:.2f} s CPU = "
                f"{duration_s / old_cpu:.0f}x real time (best {old_best:.2f} s = "
                f"{duration_s / old_best:.0f}x)"
            )
            print(
                f"  median warm run now against at {before[:10]}, same run: "
                f"{old_cpu / warm_cpu:.2f}x less CPU ({duration_s / warm_cpu:.0f}x against "
                f"{duration_s / old_cpu:.0f}x real time)"
            )
        cold_cpu = runs["first run (empty cache)"][0][0]
        print(f"  first run's extra CPU over the median warm run: {cold_cpu - warm_cpu:.1f} s")
        if before:
            extra = runs[first_old][0][0] - old_cpu
            print(
                f"  at {before[:10]}, its first run after ours: {extra:.1f} s of CPU over its "
                "median warm run (what the old code compiles beyond ours)"
            )


if __name__ == "__main__":
    raise SystemExit(main())
