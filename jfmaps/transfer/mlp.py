"""Non-linear (MLP) function transfer (device: jax.numpy + optax; thesis ch. 4).

Nogneng, thesis ch. 4. A functional map that comes from a point map ``T: N -> M`` preserves
every pointwise composition: the image of ``h(phi_1, .., phi_k1)`` is ``h(psi_1, .., psi_k1)``
with ``Psi = Phi2 C_12`` (n2, k1), the images of the basis functions. A small network
``h: R^k1 -> R`` is fitted on shape 1 so that ``h(Phi1[x, :]) ~ f(x)``, minimising the
area-weighted relative loss

    L(h) = sum_x A_x (f(x) - h(Phi1[x, :]))^2 / sum_x A_x f(x)^2,

and evaluated on the rows of ``Phi2 C_12``: ``g(y) = h(Psi[y, :])``. Use a rectangular map
(k2 > k1) so that the k1 basis functions themselves are transferred accurately.

Architecture (thesis section 4.4): one hidden layer of ``width`` (default k1) ReLU units,
and an output that is a linear combination of the hidden layer *and* of the input layer,

    h(x) = v . relu(x W + b) + a . x,

so that the network contains the linear projection: initialised with ``a = Phi1^+ f`` and
``v = 0`` it is exactly the standard transfer ``Phi2 C_12 Phi1^+ f`` (the constant phi_0
among the inputs plays the output's bias). Training (full batch, Adam of optax) keeps the
best parameters seen, so the fitted source loss is never above the projection's.

Beyond the thesis (its section 4.9 notes that the network may exploit directions of Phi1
whose images are wrong): ``robust > 0`` penalises the hidden branch's sensitivity to the
inputs in proportion to the map's own uncertainty about each image ``psi_l``
(`map_uncertainty`), the first-order expected increase of the transfer error if the inputs
on shape 2 carried independent errors of those variances (Bishop 1995: training with input
noise is Tikhonov regularisation of the input gradient). The linear branch is not
penalised: where the map is unreliable the network falls back to the projection.

Units: the fit runs on normalised data (inputs scaled to unit mean square, each function
to unit area-weighted mean square) so that Adam's step and the initialisation do not
depend on the mesh's scale or on the function's units; the scales are folded back into
the returned parameters (exact, ReLU is positively homogeneous), which therefore act on
raw basis rows and give raw function values.
"""

from __future__ import annotations

import dataclasses
import time
from functools import partial
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jfmaps.matching.convert import nn_search
from jfmaps.spectral.basis import Basis

if TYPE_CHECKING:
    import optax

__all__ = [
    "MLP_CHUNK",
    "MLP_STEPS",
    "MLP_TOL",
    "MLPParams",
    "MLPTransfer",
    "apply_mlp",
    "fit_mlp",
    "init_mlp",
    "map_uncertainty",
    "mlp_transfer",
]

MLP_STEPS = 3000  # maximum Adam steps per function
MLP_CHUNK = 250  # steps per compiled call; also the stopping rule's window
MLP_TOL = 1e-4  # stop a function when its best loss improved by less than this (relative) in a window
PROGRESS_AFTER_S = 3.0  # auto progress bar: shown when training is expected to take longer


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class MLPParams:
    """Weights of ``h(x) = v . relu(x W + b) + a . x``, one network or q stacked ones.

    Attributes:
        W: (k1, width) or (q, k1, width) input-to-hidden weights.
        b: (width,) or (q, width) hidden biases.
        v: (width,) or (q, width) hidden-to-output weights.
        a: (k1,) or (q, k1) input-to-output weights (the linear branch; at initialisation
            the projection coefficients ``Phi1^+ f``).
    """

    W: jax.Array
    b: jax.Array
    v: jax.Array
    a: jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class MLPTransfer:
    """Networks fitted by `fit_mlp` / `mlp_transfer`, one per function (q of them).

    Attributes:
        params: `MLPParams` stacked over the q functions, acting on raw basis rows
            (`apply_mlp`).
        loss: (q,) relative source loss ``L(h)`` of ``params`` (the best seen).
        projection_loss: (q,) the loss of the initial network, i.e. of the projection
            ``Phi1 Phi1^+ f``; ``loss <= projection_loss``.
        history: (t, q) the training objective at every step (the loss, plus the
            robustness penalty when on); t = steps run.
        steps: (q,) Adam steps applied to each function before it stalled or ``steps`` ran out.
    """

    params: MLPParams
    loss: jax.Array
    projection_loss: jax.Array
    history: jax.Array
    steps: jax.Array


def _forward(p: MLPParams, X: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Output (n,) of one network and its pre-activations (n, width)."""
    z = X @ p.W + p.b
    return jax.nn.relu(z) @ p.v + X @ p.a, z


def apply_mlp(params: MLPParams, X: jax.Array) -> jax.Array:
    """Evaluate fitted networks on rows of inputs.

    Args:
        params: one network (``a`` of shape (k1,)) or q stacked ones (``a`` (q, k1)).
        X: (n, k1) inputs: ``Phi1[:, :k1]`` on the source, ``Phi2[:, :k2] @ C_12`` on a
            target (any target: the networks are not tied to the shape they were
            evaluated on in `mlp_transfer`).

    Returns:
        (n,) for one network, (n, q) for q stacked ones.

    Example:
        >>> g = apply_mlp(fitted.params, basis2.evecs[:, :k2] @ C_12)  # doctest: +SKIP
    """
    if params.a.ndim == 1:
        return _forward(params, X)[0]
    return jax.vmap(lambda p: _forward(p, X)[0], out_axes=1)(params)


def init_mlp(key: jax.Array, a: jax.Array, width: int) -> MLPParams:
    """Networks initialised at the projection: linear weights ``a``, hidden-to-output 0.

    The hidden layer is drawn once from ``key`` (He-normal, std ``sqrt(2 / k1)``, for
    inputs of unit mean square; biases 0) and shared by all q networks, so that fitting a
    function does not depend on which other functions are fitted with it.

    Args:
        key: a `jax.random.key`.
        a: (k1,) or (k1, q) projection coefficients ``Phi1^+ f``.
        width: hidden units (static).

    Returns:
        `MLPParams`, single for a (k1,), stacked over q for a (k1, q); the network's output
        is ``X @ a`` exactly.
    """
    k1 = a.shape[0]
    W = jax.random.normal(key, (k1, width), a.dtype) * np.sqrt(2.0 / k1)
    zeros = jnp.zeros(width, a.dtype)
    if a.ndim == 1:
        return MLPParams(W=W, b=zeros, v=zeros, a=a)
    q = a.shape[1]
    tile = lambda x: jnp.broadcast_to(x, (q,) + x.shape)  # noqa: E731
    return MLPParams(W=tile(W), b=tile(zeros), v=tile(zeros), a=a.T)


@jax.jit
def map_uncertainty(C_12: jax.Array, basis1: Basis, basis2: Basis) -> jax.Array:
    """Error variance of the network's inputs on shape 2, per input direction, (k1,).

    The network is fitted on the rows of ``Phi1`` and evaluated on the rows of
    ``Psi = Phi2 C_12``. A row ``Psi[y]`` that is no row of ``Phi1`` asks the network to
    extrapolate; its residual to the nearest source row, ``r(y) = Psi[y] - Phi1[T(y)]``
    with ``T(y) = argmin_x ||Psi[y] - Phi1[x]||`` (the adjoint conversion of C_12 to a
    point map), is the part of the image that no source point explains. Returned: its
    area-weighted mean square per direction, ``sum_y A2_y r_l(y)^2 / area2``, in the units
    of ``phi_l^2`` (1 / area; compare with ``phi_l``'s own mean square, 1 / area1). It
    grows with the map's distortion, truncation and noise; a wrong map that still lands on
    the source (a symmetric flip) does not show.

    Args:
        C_12: (k2, k1) functional map.
        basis1, basis2: bases with at least k1 / k2 functions.

    Returns:
        (k1,) variances (0 for the constant function of a map that sends constants to
        constants).
    """
    k2, k1 = C_12.shape
    psi, phi1 = basis2.evecs[:, :k2] @ C_12, basis1.evecs[:, :k1]
    r = psi - phi1[nn_search(psi, phi1, basis1.mass > 0)]
    return basis2.mass @ r**2 / jnp.sum(basis2.mass)


class _State(NamedTuple):
    params: MLPParams
    opt: optax.OptState
    best: MLPParams
    best_obj: jax.Array
    best_loss: jax.Array


def _objective(p: MLPParams, X, f, w, noise):
    """(loss + penalty, loss) of one normalised network; ``w`` = mass / area, so that
    ``sum w f^2 = 1`` for the normalised f."""
    out, z = _forward(p, X)
    loss = jnp.sum(w * (out - f) ** 2)
    if noise is None:
        return loss, loss
    grad_in = ((z > 0) * p.v) @ p.W.T  # (n, k1): d(hidden branch)/d(input) at every vertex
    return loss + jnp.sum(w[:, None] * noise * grad_in**2), loss


@partial(jax.jit, static_argnames=("n_steps",))
def _train_chunk(state: _State, X, F, w, noise, active, remaining, lr, n_steps: int):
    """``n_steps`` Adam steps of every active network (vmapped); steps >= ``remaining``
    and inactive networks leave parameters, optimiser state and best record unchanged. Returns the new
    state and the objective at every step (q, n_steps)."""
    import optax  # here, not at import: `import jfmaps` and the CLI do not pay for it

    opt = optax.adam(lr)

    def one(state: _State, f, active):
        def step(st: _State, i):
            (obj, loss), g = jax.value_and_grad(_objective, has_aux=True)(st.params, X, f, w, noise)
            go = active & (i < remaining)
            better = go & (obj < st.best_obj)  # frozen networks keep their record as it was

            def pick(new: jax.Array, old: jax.Array) -> jax.Array:
                return jnp.where(better, new, old)

            upd, opt_state = opt.update(g, st.opt, st.params)

            def keep(new: jax.Array, old: jax.Array) -> jax.Array:
                return jnp.where(go, new, old)

            params = jax.tree_util.tree_map(keep, optax.apply_updates(st.params, upd), st.params)
            return _State(
                params=params,
                opt=jax.tree_util.tree_map(keep, opt_state, st.opt),
                best=jax.tree_util.tree_map(pick, st.params, st.best),
                best_obj=pick(obj, st.best_obj),
                best_loss=pick(loss, st.best_loss),
            ), obj

        return jax.lax.scan(step, state, jnp.arange(n_steps))

    return jax.vmap(one, in_axes=(0, 1, 0))(state, F, active)


def _check_positive_int(name: str, value) -> None:
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")


def fit_mlp(
    X: jax.Array,
    f: jax.Array,
    mass: jax.Array,
    *,
    steps: int = MLP_STEPS,
    lr: float = 1e-3,
    seed: int = 0,
    width: int | None = None,
    tol: float = MLP_TOL,
    chunk: int = MLP_CHUNK,
    noise: jax.Array | None = None,
    progress: bool | None = None,
) -> MLPTransfer:
    """Fit one network ``h: R^k1 -> R`` per function on the source (thesis ch. 4).

    Minimises ``sum_x A_x (f(x) - h(X[x]))^2 / sum_x A_x f(x)^2`` (plus, with ``noise``,
    ``sum_x A_x sum_l noise_l (d h_hidden / d X_l)^2`` over the same denominator) by full-
    batch Adam from the projection (`init_mlp`); all q functions are trained at once
    (``vmap``), each independently of the others.

    Stopping rule: at most ``steps`` Adam steps per function, run in compiled chunks of
    ``chunk`` steps; after each chunk, a function whose best objective improved by less
    than ``tol`` (relative) over the chunk is frozen, and training ends when all are
    frozen or the steps are spent. The parameters returned are the best seen (lowest
    objective), so the loss never ends above the projection's. Deterministic: the same
    seed, inputs and device give the same bits.

    Args:
        X: (n, k1) inputs, e.g. ``Phi1[:, :k1]``.
        f: (n,) or (n, q) functions, none identically zero.
        mass: (n,) lumped vertex areas (0 on padded vertices).
        steps: maximum Adam steps.
        lr: Adam's learning rate (on the normalised problem: inputs and functions of unit
            mean square; see the module doc).
        seed: seed of the hidden layer's initialisation (`jax.random.key`).
        width: hidden units; default k1.
        tol: relative improvement per chunk under which a function stops (0: run all steps).
        chunk: steps per compiled call (the window of the stopping rule, the progress
            bar's tick).
        noise: optional (k1,) error variances of the inputs, in units of X^2; penalises the
            hidden branch's sensitivity to them (`mlp_transfer`'s ``robust``).
        progress: show a tqdm progress bar on stderr; None: when the whole training is
            expected to take over `PROGRESS_AFTER_S` seconds (judged after the first chunk).

    Returns:
        `MLPTransfer` (params act on raw X and give raw f values).

    Raises:
        ValueError: bad shapes, a zero or non-finite function, bad settings.

    Example:
        >>> fit = fit_mlp(basis1.evecs[:, :10], xyz1, basis1.mass, steps=2000)  # doctest: +SKIP
        >>> bool(jnp.all(fit.loss <= fit.projection_loss))  # doctest: +SKIP
        True
    """
    X, f, mass = jnp.asarray(X), jnp.asarray(f), jnp.asarray(mass)
    vec = f.ndim == 1
    F = f[:, None] if vec else f
    if X.ndim != 2 or F.ndim != 2 or F.shape[0] != X.shape[0] or mass.shape != (X.shape[0],):
        raise ValueError(
            f"X must be (n, k1) (the source's basis rows), f (n,) or (n, q) and mass (n,) "
            f"with the same n; got X {X.shape}, f {f.shape}, mass {mass.shape}"
        )
    for name, value in (("steps", steps), ("chunk", chunk)):
        _check_positive_int(name, value)
    width = X.shape[1] if width is None else width
    _check_positive_int("width", width)
    if not lr > 0 or not tol >= 0:
        raise ValueError(f"lr must be > 0 and tol >= 0, got lr={lr!r}, tol={tol!r}")
    if not bool(jnp.all(jnp.isfinite(F))):
        raise ValueError("f has non-finite values; fix or drop those functions")
    area = jnp.sum(mass)
    w = mass / area
    f_scale = jnp.sqrt(jnp.sum(w[:, None] * F**2, axis=0))  # (q,) RMS of each function
    if not bool(jnp.all(f_scale > 0)):
        bad = int(np.flatnonzero(np.asarray(f_scale) <= 0)[0])
        raise ValueError(f"function {bad} is zero on the source (nothing to fit); drop it")
    x_scale = jnp.sqrt(jnp.sum(w * jnp.mean(X**2, axis=1)))  # RMS of the inputs
    if noise is not None:
        noise = jnp.asarray(noise, X.dtype)
        if noise.shape != (X.shape[1],) or not bool(jnp.all(noise >= 0)):
            raise ValueError(f"noise must be ({X.shape[1]},) non-negative variances, got shape {noise.shape}")
        noise = noise / x_scale**2
    Xn, Fn = X / x_scale, F / f_scale

    # the weighted least-squares projection onto span(X): Phi1^+ f = Phi1^T A f for a basis
    gram = Xn.T @ (w[:, None] * Xn)
    params = init_mlp(jax.random.key(seed), jnp.linalg.solve(gram, Xn.T @ (w[:, None] * Fn)), width)
    q = F.shape[1]
    import optax

    state = _State(
        params,
        jax.vmap(optax.adam(lr).init)(params),
        params,
        jnp.full(q, jnp.inf, X.dtype),
        jnp.full(q, jnp.inf, X.dtype),
    )
    n_chunk = min(chunk, steps)
    active = np.ones(q, bool)
    applied = np.zeros(q, np.int64)
    history, bar, done, prev = [], None, 0, None
    t0 = time.perf_counter()
    while done < steps and active.any():
        remaining = min(n_chunk, steps - done)
        state, hist = _train_chunk(state, Xn, Fn, w, noise, jnp.asarray(active), remaining, lr, n_chunk)
        hist = np.asarray(hist)
        history.append(hist[:, :remaining].T)
        applied += active * remaining
        done += remaining
        after = np.asarray(state.best_obj)
        before = hist[:, 0] if prev is None else prev  # the best objective at the window's start
        active &= before - after >= tol * before
        prev = after
        if (
            bar is None
            and done < steps
            and active.any()
            and (progress or (progress is None and (time.perf_counter() - t0) * steps / done > PROGRESS_AFTER_S))
        ):
            from tqdm.auto import tqdm

            bar = tqdm(total=steps, initial=done, unit="step", desc="MLP transfer", leave=False)
        elif bar is not None:
            bar.update(remaining)
        if bar is not None:
            bar.set_postfix(loss=f"{float(np.mean(after)):.3g}", active=int(active.sum()))
    if bar is not None:
        bar.close()

    best, losses = state.best, np.concatenate(history, axis=0)
    return MLPTransfer(
        params=MLPParams(
            W=best.W / x_scale, b=best.b, v=best.v * f_scale[:, None], a=best.a * (f_scale[:, None] / x_scale)
        ),
        loss=state.best_loss,
        projection_loss=jnp.asarray(losses[0]),  # step 0 evaluates the initial network
        history=jnp.asarray(losses),
        steps=jnp.asarray(applied),
    )


def mlp_transfer(
    C_12: jax.Array,
    basis1: Basis,
    basis2: Basis,
    f: jax.Array,
    *,
    steps: int = MLP_STEPS,
    lr: float = 1e-3,
    seed: int = 0,
    width: int | None = None,
    tol: float = MLP_TOL,
    chunk: int = MLP_CHUNK,
    robust: float = 0.0,
    progress: bool | None = None,
) -> tuple[jax.Array, MLPTransfer]:
    """Non-linear transfer of functions of shape 1 to shape 2 (thesis ch. 4).

    Fits ``h`` with ``h(Phi1[x, :k1]) ~ f(x)`` on shape 1 (`fit_mlp`: stopping rule,
    best-parameter rule, determinism) and returns ``h(Phi2[:, :k2] @ C_12)``.

    Args:
        C_12: (k2, k1) functional map; rectangular (k2 > k1) so that the images of the
            k1 basis functions are accurate (thesis section 4.6).
        basis1, basis2: bases with at least k1 / k2 functions.
        f: (n1,) or (n1, q) functions on shape 1, none identically zero.
        steps, lr, seed, width, tol, chunk, progress: training (`fit_mlp`); Adam at
            ``lr = 1e-3`` as in the thesis, one hidden layer of width k1 by default.
        robust: weight of the uncertainty penalty (0: the thesis' plain fit). The input
            variances are ``robust * map_uncertainty(C_12, basis1, basis2)``, so at
            ``robust = 1`` the penalty is the first-order expected increase of the
            relative squared transfer error caused by the hidden branch, if the inputs on
            shape 2 erred independently with those variances. Measured (bench/RESULTS.md,
            9 FAUST / SCAPE / SMAL pairs with computed maps): robust = 10 lowers the error
            on poor maps (mean 0.553 -> 0.487 on coordinates) and costs a little on good
            ones (0.158 -> 0.173).

    Returns:
        g: (n2,) or (n2, q) transferred functions; the network initialised at the
            projection gives exactly `standard_transfer`.
        fitted: `MLPTransfer` (its params stacked over q, q = 1 for a vector f); apply it to
            another target with ``apply_mlp(fitted.params, Phi3[:, :k3] @ C_13)``.

    Raises:
        ValueError: bad shapes or settings, a zero or non-finite function.

    Example:
        >>> C_12 = jfmaps.p2p_to_fmap(p2p_21, basis1, basis2, 10, 50)  # doctest: +SKIP
        >>> g, fitted = mlp_transfer(C_12, basis1, basis2, xyz1)  # doctest: +SKIP
        >>> g.shape, fitted.loss.shape  # doctest: +SKIP
        ((n2, 3), (3,))
    """
    C_12 = jnp.asarray(C_12)
    if C_12.ndim != 2 or C_12.shape[1] > basis1.k or C_12.shape[0] > basis2.k:
        raise ValueError(
            f"C_12 must be (k2, k1) with k1 <= {basis1.k} and k2 <= {basis2.k} (the bases' "
            f"sizes), got shape {C_12.shape}"
        )
    if not robust >= 0:
        raise ValueError(f"robust must be >= 0 (0: off), got {robust!r}")
    k2, k1 = C_12.shape
    noise = None
    if robust > 0:
        noise = robust * map_uncertainty(C_12, basis1, basis2)
    fitted = fit_mlp(
        basis1.evecs[:, :k1],
        f,
        basis1.mass,
        steps=steps,
        lr=lr,
        seed=seed,
        width=width,
        tol=tol,
        chunk=chunk,
        noise=noise,
        progress=progress,
    )
    g = apply_mlp(fitted.params, basis2.evecs[:, :k2] @ C_12)
    return (g[:, 0] if jnp.ndim(f) == 1 else g), fitted
