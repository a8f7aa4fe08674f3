"""Spectral point descriptors: HKS, WKS and landmark kernels (device: pure jax.numpy).

All functions are jittable, vmappable and differentiable with respect to their scales
(times, energies, sigma) and the eigenbasis arrays. Eigenvalues at or below
``ZERO_EVAL_RTOL * max(evals)`` count as zero and are skipped where a logarithm or an
inverse would be undefined.

References:
    HKS: Sun, Ovsjanikov & Guibas, "A concise and provably informative multi-scale
    signature based on heat diffusion", SGP 2009.
    WKS: Aubry, Schlickewei & Cremers, "The wave kernel signature", ICCV workshops 2011.
    Landmark kernels: Ovsjanikov et al., "Functional maps", SIGGRAPH 2012, section 6.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from jfmaps.spectral.basis import Basis

DescriptorKind = Literal["wks", "hks"]


ZERO_EVAL_RTOL = 1e-8


WKS_SIGMA_FACTOR = 7.0  # sigma = 7 (e_max - e_min) / n, as the field uses it


WKS_MARGIN = 2.0  # the energies' ends are pulled in by 2 sigma


def _nonzero(evals: jax.Array) -> jax.Array:
    return evals > ZERO_EVAL_RTOL * jnp.max(evals)


def hks_times(evals: jax.Array, n_scales: int) -> jax.Array:
    """HKS times log-spaced on [4 ln10 / lambda_max, 4 ln10 / lambda_1] (lambda_1 the
    smallest non-zero eigenvalue), (n_scales,); units: length^2."""
    lam1 = jnp.min(jnp.where(_nonzero(evals), evals, jnp.inf))
    lo, hi = 4 * jnp.log(10.0) / jnp.max(evals), 4 * jnp.log(10.0) / lam1
    return jnp.exp(jnp.linspace(jnp.log(lo), jnp.log(hi), n_scales))


def _log_range(evals: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(log lambda_1, log lambda_max) over the non-zero eigenvalues."""
    valid = _nonzero(evals)
    return jnp.log(jnp.min(jnp.where(valid, evals, jnp.inf))), jnp.log(jnp.max(evals))


def wks_energies(evals: jax.Array, n_energies: int) -> tuple[jax.Array, jax.Array]:
    """WKS log-energies and bandwidth, as the field uses them.

    Energies are evenly spaced on [log lambda_1, log lambda_max] (non-zero eigenvalues
    only), ``sigma = 7 * (e_max - e_min) / n_energies``, and both ends are pulled in by
    ``2 sigma``.

    Returns:
        energies (n_energies,), sigma (scalar), both in log-eigenvalue units.
    """
    e_min, e_max = _log_range(evals)
    sigma = WKS_SIGMA_FACTOR * (e_max - e_min) / n_energies
    return jnp.linspace(e_min + WKS_MARGIN * sigma, e_max - WKS_MARGIN * sigma, n_energies), sigma


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class WksParams:
    """WKS scales relative to each shape's spectrum, so that one record serves both shapes
    of a pair (traced; what `jfmaps.learn` can learn). `wks_default_params` gives the
    scales of `wks_energies`.

    Attributes:
        positions: (p,) where each energy lies in the shape's log-eigenvalue range:
            ``e_j = e_min + positions_j (e_max - e_min)``, within [0, 1].
        log_sigma: () log-multiplier of the bandwidth ``7 (e_max - e_min) / n`` (n the
            recipe's count of energies before subsampling); 0: the field's bandwidth.
    """

    positions: jax.Array | np.ndarray
    log_sigma: jax.Array | np.ndarray


def wks_default_params(n_energies: int, subsample: int = 1) -> WksParams:
    """The `WksParams` of `wks_energies` (``n_energies`` energies, every
    ``subsample``-th kept): positions ``linspace(2 s, 1 - 2 s, n)[::subsample]`` with
    ``s = 7 / n``, log_sigma 0 (float64 host arrays)."""
    s = WKS_SIGMA_FACTOR / n_energies
    return WksParams(
        positions=np.linspace(WKS_MARGIN * s, 1 - WKS_MARGIN * s, n_energies)[::subsample], log_sigma=np.zeros(())
    )


def wks_scales(evals: jax.Array, n_energies: int, params: WksParams) -> tuple[jax.Array, jax.Array]:
    """The log-energies (p,) and bandwidth (scalar) of ``params`` on a shape with
    eigenvalues ``evals`` (`WksParams`); differentiable in ``params``. With
    `wks_default_params` they are `wks_energies`' (subsampled), up to rounding."""
    e_min, e_max = _log_range(evals)
    width = e_max - e_min
    return (
        e_min + jnp.asarray(params.positions) * width,
        WKS_SIGMA_FACTOR * width / n_energies * jnp.exp(params.log_sigma),
    )


def hks(basis: Basis, times: jax.Array, *, scaled: bool = False) -> jax.Array:
    """Heat kernel signature ``h_t(x) = sum_i exp(-t lambda_i) phi_i(x)^2``.

    Args:
        basis: eigenbasis (n, k).
        times: (T,) diffusion times (length^2).
        scaled: divide each scale by its heat trace ``sum_i exp(-t lambda_i)``.

    Returns:
        (n, T) descriptors.

    Example:
        >>> f = hks(basis, hks_times(basis.evals, 16))  # doctest: +SKIP
    """
    coefs = jnp.exp(-jnp.outer(times, basis.evals))  # (T, k)
    out = (basis.evecs**2) @ coefs.T
    if scaled:
        out = out / jnp.sum(coefs, axis=1)
    return out


def _wks_coefs(evals: jax.Array, energies: jax.Array, sigma: jax.Array) -> jax.Array:
    """Normalised band-pass filters (E, k) in log-eigenvalue, zero on zero eigenvalues."""
    valid = _nonzero(evals)
    log_ev = jnp.log(jnp.where(valid, evals, 1.0))
    g = jnp.exp(-((energies[:, None] - log_ev[None, :]) ** 2) / (2 * sigma**2))
    g = jnp.where(valid[None, :], g, 0.0)
    return g / jnp.sum(g, axis=1, keepdims=True)


def wks(basis: Basis, energies: jax.Array, sigma: jax.Array) -> jax.Array:
    """Wave kernel signature ``w_e(x) = sum_i c_e(lambda_i) phi_i(x)^2`` with
    ``c_e(l) ~ exp(-(e - log l)^2 / (2 sigma^2))`` normalised to sum 1 over i.

    Args:
        basis: eigenbasis (n, k).
        energies: (E,) log-energies (see `wks_energies`).
        sigma: bandwidth in log-eigenvalue units.

    Returns:
        (n, E) descriptors.
    """
    return (basis.evecs**2) @ _wks_coefs(basis.evals, energies, sigma).T


def heat_kernel_landmarks(basis: Basis, landmarks: jax.Array, times: jax.Array) -> jax.Array:
    """Heat kernel maps ``k_t(x, l) = sum_i exp(-t lambda_i) phi_i(x) phi_i(l)``.

    Args:
        basis: eigenbasis (n, k).
        landmarks: (L,) vertex indices.
        times: (T,) diffusion times.

    Returns:
        (n, L * T) descriptors, landmark-major (column ``l * T + t``).
    """
    coefs = jnp.exp(-jnp.outer(times, basis.evals))  # (T, k)
    at_l = basis.evecs[landmarks]  # (L, k)
    out = jnp.einsum("nk,lk,tk->nlt", basis.evecs, at_l, coefs)
    return out.reshape(basis.evecs.shape[0], -1)


def wave_kernel_landmarks(basis: Basis, landmarks: jax.Array, energies: jax.Array, sigma: jax.Array) -> jax.Array:
    """Wave kernel maps ``sum_i c_e(lambda_i) phi_i(x) phi_i(l)``; (n, L * E), landmark-major."""
    coefs = _wks_coefs(basis.evals, energies, sigma)
    at_l = basis.evecs[landmarks]
    out = jnp.einsum("nk,lk,ek->nle", basis.evecs, at_l, coefs)
    return out.reshape(basis.evecs.shape[0], -1)


def normalize_descriptors(f: jax.Array, mass: jax.Array) -> jax.Array:
    """Scale each column of f (n, p) to unit area-weighted L2 norm ``sqrt(sum_x A_x f^2)``."""
    norms = jnp.sqrt(jnp.sum(mass[:, None] * f**2, axis=0))
    return f / jnp.where(norms > 0, norms, 1.0)


@partial(jax.jit, static_argnames=("kind", "n_descr", "subsample", "n_landmark_scales", "normalize"))
def compute_descriptors(
    basis: Basis,
    kind: DescriptorKind = "wks",
    n_descr: int = 100,
    *,
    subsample: int = 1,
    landmarks: jax.Array | None = None,
    n_landmark_scales: int = 16,
    normalize: bool = True,
    wks_params: WksParams | None = None,
) -> jax.Array:
    """The descriptor recipe of the pipeline: automatic-scale WKS or HKS, optionally
    with landmark kernels of the same kind, every ``subsample``-th scale kept, each
    column normalised.

    Args:
        basis: eigenbasis (n, k).
        kind: ``"wks"`` or ``"hks"``.
        n_descr: number of automatic scales before subsampling.
        subsample: keep scales 0, s, 2s, ...
        landmarks: optional (L,) vertex indices; adds ``L * n_landmark_scales`` columns.
        n_landmark_scales: scales per landmark (subsampled as well).
        normalize: area-weighted L2 normalisation of each column.
        wks_params: optional `WksParams` (traced) of the kept WKS energies, positions
            (ceil(n_descr / subsample),), instead of the automatic scales (landmark
            kernels keep theirs); None: `wks_energies`.

    Returns:
        (n, p) descriptors with ``p = ceil(n_descr / subsample)`` (+ landmark columns).

    Raises:
        ValueError: unknown kind, non-positive counts, or ``wks_params`` with HKS or of
            the wrong size.
    """
    if kind not in ("wks", "hks"):
        raise ValueError(f"unknown descriptor kind {kind!r}; use 'wks' or 'hks'")
    if n_descr < 1 or subsample < 1:
        raise ValueError(f"n_descr and subsample must be >= 1, got {n_descr}, {subsample}")
    if wks_params is not None:
        p = len(range(0, n_descr, subsample))
        if kind != "wks" or jnp.shape(wks_params.positions) != (p,):
            raise ValueError(
                f"WKS parameters of shape {jnp.shape(wks_params.positions)} do not fit {kind!r} "
                f"descriptors with {p} scales; use descriptor 'wks' and {p} positions"
            )
    if kind == "wks":
        if wks_params is None:
            energies, sigma = wks_energies(basis.evals, n_descr)
            energies = energies[::subsample]
        else:
            energies, sigma = wks_scales(basis.evals, n_descr, wks_params)
        parts = [wks(basis, energies, sigma)]
        if landmarks is not None:
            e_l, s_l = wks_energies(basis.evals, n_landmark_scales)
            parts.append(wave_kernel_landmarks(basis, landmarks, e_l[::subsample], s_l))
    else:
        times = hks_times(basis.evals, n_descr)
        parts = [hks(basis, times[::subsample], scaled=True)]
        if landmarks is not None:
            t_l = hks_times(basis.evals, n_landmark_scales)
            parts.append(heat_kernel_landmarks(basis, landmarks, t_l[::subsample]))
    f = jnp.concatenate(parts, axis=1)
    return normalize_descriptors(f, basis.mass) if normalize else f
