"""The prediction in compiled code (:func:`predict_into`): the nominal state and
F P Fᵀ + Q with the sparse E = F − I.

As :func:`imucal.estimation.process.step` and
:func:`imucal.estimation.process.propagate_covariance`; see
:mod:`imucal.estimation.kernel`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

import imucal.estimation.kernel_cache  # noqa: F401  (numba's cache of all kernel files)
from imucal.estimation.kernel_model import FloatArray, IntArray, KernelModel
from imucal.estimation.kernel_rotations import (
    _copy3,
    _matmul3,
    _matmul3t,
    _matvec,
    _rodrigues,
    _skew,
)


class PredictWork(NamedTuple):
    """Work arrays of one prediction (:func:`predict_work`), reused from step to step.

    Shapes: ``e_val`` (ne,); ``ep``, ``me_t`` (core, n); ``mt`` (core, n), the columns
    ``first … core − 1`` of M transposed (rows below ``first`` unused).
    """

    e_val: FloatArray
    ep: FloatArray
    mt: FloatArray
    me_t: FloatArray


@numba.njit(cache=True)
def predict_work(km: KernelModel) -> PredictWork:
    """Allocate the work arrays of :func:`predict_into` for the model's sizes."""
    return _predict_work(km.n, km.core, km.e_row.shape[0])


@numba.njit(cache=True)
def _predict_work(n: int, core: int, entries: int) -> PredictWork:
    """:func:`predict_work` from the sizes: n states, ``core``, the non-zeros of E."""
    return PredictWork(
        np.zeros(entries), np.zeros((core, n)), np.zeros((core, n)), np.zeros((core, n))
    )


@numba.njit(cache=True)
def _propagate_covariance(
    e_row: IntArray,
    e_col: IntArray,
    e_val: FloatArray,
    first: int,
    p: FloatArray,
    ep: FloatArray,
    mt: FloatArray,
    me_t: FloatArray,
) -> None:
    """P ← F P Fᵀ (n, n) in place, F = I + E with E's values ``e_val`` at
    (``e_row``, ``e_col``) (:class:`KernelModel` fields), as process.propagate_covariance
    without Q. E is non-zero in the rows and columns ``first … core − 1`` only; ``ep``,
    ``mt`` and ``me_t`` are the work arrays of :class:`PredictWork`.
    """
    n = p.shape[0]
    core = ep.shape[0]
    # P⁻ = F P Fᵀ + Q with F = I + E: M = P + E P[first:core], M += M[:, first:core] Eᵀ
    ne = e_val.shape[0]
    for i in range(core):
        for j in range(n):
            ep[i, j] = 0.0
    for e in range(ne):
        row = e_row[e]
        col = e_col[e]
        f = e_val[e]
        for j in range(n):
            ep[row, j] += f * p[col, j]
    for i in range(core):
        for j in range(n):
            p[i, j] += ep[i, j]
    # (M[:, first:core] Eᵀ)ᵀ = E M[:, first:core]ᵀ as row operations on Mᵀ (E reads only
    # the columns first … core − 1 of M, so only those are transposed)
    for j in range(n):
        for i in range(first, core):
            mt[i, j] = p[j, i]
    for i in range(core):
        for j in range(n):
            me_t[i, j] = 0.0
    for e in range(ne):
        row = e_row[e]
        col = e_col[e]
        f = e_val[e]
        for j in range(n):
            me_t[row, j] += f * mt[col, j]
    for j in range(n):
        for i in range(core):
            p[j, i] += me_t[i, j]


@numba.njit(cache=True)
def _add_process_noise(
    isotropic_accel: int,
    accel_white_var: FloatArray,
    accel_gm_var: FloatArray,
    accel_rw_var: FloatArray,
    gyro_alignment: FloatArray,
    gyro_white_var: FloatArray,
    gyro_gm_var: FloatArray,
    gyro_rw_var: FloatArray,
    noise_all: IntArray,
    c_unit: FloatArray,
    phi_a: FloatArray,
    phi_g: FloatArray,
    dt: float,
    p: FloatArray,
) -> None:
    """P += Q (n, n) in place, as process.noise_matrix: the terms in the order of
    ``NoiseIndex.all`` (``noise_all``, flat indices into P).

    The noise arrays and flags are the :class:`KernelModel` fields; ``c_unit`` (nu, 3, 3)
    the units' accelerometer-to-reference matrices at mid-step, ``phi_a`` (nu, 3) and
    ``phi_g`` (nb, 3) the Gauss-Markov decays over the step, ``dt`` the step, s.
    """
    nu, nb, n = c_unit.shape[0], phi_g.shape[0], p.shape[0]
    # process noise, in the order of NoiseIndex.all
    qa = np.empty((nu, 3, 3))
    for i in range(nu):
        if isotropic_accel:
            for p_ in range(3):
                for q in range(3):
                    qa[i, p_, q] = (1.0 if p_ == q else 0.0) * (accel_white_var[i, 0] * dt)
        else:
            for p_ in range(3):
                for q in range(3):
                    acc = 0.0
                    for k in range(3):
                        acc += c_unit[i, p_, k] * accel_white_var[i, k] * c_unit[i, q, k]
                    qa[i, p_, q] = acc * dt
    flat = p.reshape(n * n)
    idx = noise_all
    pos = 0
    for factor in (1.0, 0.5 * dt, 0.5 * dt, 0.25 * dt * dt):
        for i in range(nu):
            for p_ in range(3):
                for q in range(3):
                    flat[idx[pos]] += factor * qa[i, p_, q]
                    pos += 1
    for i in range(nu):
        for q in range(3):
            flat[idx[pos]] += accel_gm_var[i, q] * (1.0 - phi_a[i, q] * phi_a[i, q]) + (
                accel_rw_var[i, q] * dt
            )
            pos += 1
    for b in range(nb):
        ga = gyro_alignment[b]
        for p_ in range(3):
            for q in range(3):
                acc = 0.0
                for k in range(3):
                    acc += ga[p_, k] * gyro_white_var[b, k] * ga[q, k]
                flat[idx[pos]] += acc * dt
                pos += 1
    for b in range(nb):
        for q in range(3):
            flat[idx[pos]] += gyro_gm_var[b, q] * (1.0 - phi_g[b, q] * phi_g[b, q]) + (
                gyro_rw_var[b, q] * dt
            )
            pos += 1


@numba.njit(cache=True)
def _transition_values(
    ident: int,
    ub: IntArray,
    alignment: FloatArray,
    gyro_alignment: FloatArray,
    att_mid: FloatArray,
    f_body: FloatArray,
    rot_all: FloatArray,
    jr_all: FloatArray,
    phi_a: FloatArray,
    phi_g: FloatArray,
    dt: float,
    c_unit: FloatArray,
    e_val: FloatArray,
) -> None:
    """The values of E = F − I (ne,) into ``e_val``, in the order of ProcessModel.e_index,
    and the units' accelerometer-to-reference matrices at mid-step into ``c_unit``
    (nu, 3, 3), as process.step's terms.

    ``ident``, ``ub`` (unit_body), ``alignment`` and ``gyro_alignment`` are the
    :class:`KernelModel` fields; ``att_mid`` (nb, 3, 3) the attitudes at mid-step,
    ``f_body`` (nu, 3) the bias-corrected specific forces, ``rot_all``/``jr_all``
    (2 nb, 3, 3) exp and J_r of the half and whole rotation of each body, ``phi_a``/
    ``phi_g`` the Gauss-Markov decays, ``dt`` the step, s.
    """
    nu, nb = f_body.shape[0], att_mid.shape[0]
    pos = 0
    for _ in range(3 * nu):
        e_val[pos] = dt
        pos += 1
    af = np.empty((nu, 3, 3))
    v_theta = np.empty((nu, 3, 3))
    v_bg = np.empty((nu, 3, 3))
    fx = np.empty((3, 3))
    jga = np.empty((nb, 3, 3))
    for b in range(nb):
        if ident:
            _copy3(jr_all[b], jga[b])
        else:
            _matmul3(jr_all[b], gyro_alignment[b], jga[b])
    for i in range(nu):
        a_unit = att_mid[ub[i]]
        if ident:
            _copy3(a_unit, c_unit[i])
        else:
            _matmul3(a_unit, alignment[i], c_unit[i])
        _skew(f_body[i], fx)
        _matmul3(a_unit, fx, af[i])
        _matmul3t(af[i], rot_all[ub[i]], v_theta[i])
        _matmul3(af[i], jga[ub[i]], v_bg[i])
        for p_ in range(3):
            for q in range(3):
                v_theta[i, p_, q] *= -dt
                v_bg[i, p_, q] *= 0.5 * dt * dt
    for i in range(nu):
        for p_ in range(3):
            for q in range(3):
                e_val[pos] = v_theta[i, p_, q]
                pos += 1
    for i in range(nu):
        for p_ in range(3):
            for q in range(3):
                e_val[pos] = (0.5 * dt) * v_theta[i, p_, q]
                pos += 1
    for i in range(nu):
        for p_ in range(3):
            for q in range(3):
                e_val[pos] = c_unit[i, p_, q] * (-dt)
                pos += 1
    for i in range(nu):
        for p_ in range(3):
            for q in range(3):
                e_val[pos] = (0.5 * dt) * (c_unit[i, p_, q] * (-dt))
                pos += 1
    for i in range(nu):
        for q in range(3):
            e_val[pos] = phi_a[i, q] - 1.0
            pos += 1
    for b in range(nb):
        for p_ in range(3):
            for q in range(3):
                e_val[pos] = rot_all[nb + b, q, p_] - (1.0 if p_ == q else 0.0)
                pos += 1
    tmp33 = np.empty((3, 3))
    for b in range(nb):
        if ident:
            _copy3(jr_all[nb + b], tmp33)
        else:
            _matmul3(jr_all[nb + b], gyro_alignment[b], tmp33)
        for p_ in range(3):
            for q in range(3):
                e_val[pos] = tmp33[p_, q] * (-dt)
                pos += 1
    for b in range(nb):
        for q in range(3):
            e_val[pos] = phi_g[b, q] - 1.0
            pos += 1
    for i in range(nu):
        for p_ in range(3):
            for q in range(3):
                e_val[pos] = v_bg[i, p_, q]
                pos += 1
    for i in range(nu):
        for p_ in range(3):
            for q in range(3):
                e_val[pos] = (0.5 * dt) * v_bg[i, p_, q]
                pos += 1


@numba.njit(cache=True)
def predict_into(
    km: KernelModel,
    r: FloatArray,
    v: FloatArray,
    ba: FloatArray,
    att: FloatArray,
    bg: FloatArray,
    p: FloatArray,
    accel_body: FloatArray,
    gyro: FloatArray,
    dt: float,
    work: PredictWork,
) -> None:
    """process.step and process.propagate_covariance, in place (u is constant).

    Parameters
    ----------
    km
        Packed model.
    r, v, ba, att, bg
        Nominal state at step k, replaced by the state at k+1.
    p
        Shape (n, n), covariance at k, replaced by the predicted one.
    accel_body, gyro
        Shape (nu, 3) / (nb, 3), the step's inputs (means of both ends).
    dt
        Step, s.
    work
        Work arrays from :func:`predict_work` (reused from step to step).
    """
    c_unit = np.empty((km.nu, 3, 3))
    phi_a = np.empty((km.nu, 3))
    phi_g = np.empty((km.nb, 3))
    predict_state_into(
        km, r, v, ba, att, bg, accel_body, gyro, dt, work.e_val, c_unit, phi_a, phi_g
    )
    # P⁻ = F P Fᵀ + Q
    _propagate_covariance(km.e_row, km.e_col, work.e_val, 3 * km.nu, p, work.ep, work.mt, work.me_t)
    _add_process_noise(
        km.isotropic_accel,
        km.accel_white_var,
        km.accel_gm_var,
        km.accel_rw_var,
        km.gyro_alignment,
        km.gyro_white_var,
        km.gyro_gm_var,
        km.gyro_rw_var,
        km.noise_all,
        c_unit,
        phi_a,
        phi_g,
        dt,
        p,
    )


@numba.njit(cache=True)
def predict_state_into(
    km: KernelModel,
    r: FloatArray,
    v: FloatArray,
    ba: FloatArray,
    att: FloatArray,
    bg: FloatArray,
    accel_body: FloatArray,
    gyro: FloatArray,
    dt: float,
    e_val: FloatArray,
    c_unit: FloatArray,
    phi_a: FloatArray,
    phi_g: FloatArray,
) -> None:
    """process.step in place, and the terms of the covariance's prediction.

    Parameters
    ----------
    km
        Packed model.
    r, v, ba, att, bg
        Nominal state at step k, replaced by the state at k+1.
    accel_body, gyro
        Shape (nu, 3) / (nb, 3), the step's inputs (means of both ends).
    dt
        Step, s.
    e_val, c_unit, phi_a, phi_g
        Out: the values of E = F − I (ne,), the units' accelerometer-to-reference
        matrices at mid-step (nu, 3, 3) and the Gauss-Markov decays of the accelerometer
        (nu, 3) and gyroscope (nb, 3) biases over the step (:func:`_add_process_noise`'s
        inputs).
    """
    nu, nb = km.nu, km.nb
    ub = km.unit_body
    ident = km.identity_alignment
    omega = np.empty((nb, 3))
    d = np.empty(3)
    for b in range(nb):
        for i in range(3):
            d[i] = gyro[b, i] - bg[b, i]
        if ident:
            for i in range(3):
                omega[b, i] = d[i]
        else:
            _matvec(km.gyro_alignment[b], d, omega[b])
    phi = np.empty((2 * nb, 3))
    for b in range(nb):
        for i in range(3):
            phi[b, i] = 0.5 * dt * omega[b, i]
            phi[nb + b, i] = dt * omega[b, i]
    rot_all = np.empty((2 * nb, 3, 3))
    jr_all = np.empty((2 * nb, 3, 3))
    _rodrigues(phi, rot_all, jr_all)
    f_body = np.empty((nu, 3))
    for i in range(nu):
        if ident:
            for q in range(3):
                f_body[i, q] = accel_body[i, q] - ba[i, q]
        else:
            _matvec(km.alignment[i], ba[i], d)
            for q in range(3):
                f_body[i, q] = accel_body[i, q] - d[q]
    att_mid = np.empty((nb, 3, 3))
    for b in range(nb):
        _matmul3(att[b], rot_all[b], att_mid[b])
    accel_ref = np.empty((nu, 3))
    for i in range(nu):
        _matvec(att_mid[ub[i]], f_body[i], d)
        for q in range(3):
            accel_ref[i, q] = d[q] + km.gravity[q]
    for i in range(nu):
        for q in range(3):
            phi_a[i, q] = math.exp(-km.accel_beta[i, q] * dt)
    for b in range(nb):
        for q in range(3):
            phi_g[b, q] = math.exp(-km.gyro_beta[b, q] * dt)
    # Jacobian blocks (E = F − I), in the order of ProcessModel.e_index
    _transition_values(
        ident,
        ub,
        km.alignment,
        km.gyro_alignment,
        att_mid,
        f_body,
        rot_all,
        jr_all,
        phi_a,
        phi_g,
        dt,
        c_unit,
        e_val,
    )
    tmp33 = np.empty((3, 3))
    # new nominal state
    for i in range(nu):
        for q in range(3):
            r[i, q] = r[i, q] + v[i, q] * dt + (0.5 * dt * dt) * accel_ref[i, q]
            v[i, q] = v[i, q] + accel_ref[i, q] * dt
            ba[i, q] = ba[i, q] * phi_a[i, q]
    for b in range(nb):
        _matmul3(att[b], rot_all[nb + b], tmp33)
        _copy3(tmp33, att[b])
        for q in range(3):
            bg[b, q] = bg[b, q] * phi_g[b, q]
