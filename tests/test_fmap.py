import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jfmaps import laplacian_mask, solve_standard, standard_energy


def problem(k1=7, k2=9, p=5, seed=0):
    rng = np.random.default_rng(seed)
    F = rng.normal(size=(k1, p))
    G = rng.normal(size=(k2, p))
    ev1 = np.sort(rng.uniform(0, 10, k1))
    ev2 = np.sort(rng.uniform(0, 10, k2))
    return F, G, ev1, ev2


@pytest.mark.parametrize("kind", ["standard", "resolvent"])
def test_row_solve_equals_dense_lstsq(kind):
    F, G, ev1, ev2 = problem()
    k1, k2 = F.shape[0], G.shape[0]
    mask = np.asarray(laplacian_mask(jnp.array(ev1), jnp.array(ev2), kind))
    w_d, w_l = 0.7, 0.3
    C = np.asarray(solve_standard(F, G, mask, w_d, w_l))
    # vectorised energy: vec(C F) = (F^T kron I_k2) vec(C) (column-major vec)
    A_desc = np.sqrt(w_d) * np.kron(F.T, np.eye(k2))
    A_lap = np.diag(np.sqrt(w_l * mask.ravel(order="F")))
    A = np.vstack([A_desc, A_lap])
    b = np.concatenate([np.sqrt(w_d) * G.ravel(order="F"), np.zeros(k1 * k2)])
    ref = np.linalg.lstsq(A, b, rcond=None)[0].reshape((k2, k1), order="F")
    np.testing.assert_allclose(C, ref, rtol=1e-8, atol=1e-10)


def test_fixed_constant_column_equals_constrained_lstsq():
    F, G, ev1, ev2 = problem(seed=7)
    k1, k2 = F.shape[0], G.shape[0]
    mask = np.asarray(laplacian_mask(jnp.array(ev1), jnp.array(ev2)))
    c0 = np.zeros(k2)
    c0[0] = 1.3
    C = np.asarray(solve_standard(F, G, mask, 1.0, 0.05, c0))
    np.testing.assert_allclose(C[:, 0], c0, atol=1e-14)
    A = np.vstack([np.kron(F.T, np.eye(k2)), np.diag(np.sqrt(0.05 * mask.ravel(order="F")))])
    b = np.concatenate([G.ravel(order="F"), np.zeros(k1 * k2)])
    free = np.arange(k2, k1 * k2)  # column-major: the first k2 unknowns are column 0
    x = np.linalg.lstsq(A[:, free], b - A[:, :k2] @ c0, rcond=None)[0]
    np.testing.assert_allclose(C[:, 1:], x.reshape((k2, k1 - 1), order="F"), rtol=1e-8, atol=1e-10)


def test_solution_beats_perturbations():
    F, G, ev1, ev2 = problem(seed=3)
    mask = laplacian_mask(jnp.array(ev1), jnp.array(ev2))
    C = solve_standard(F, G, mask, 1.0, 1e-2)
    e0 = standard_energy(C, F, G, mask, 1.0, 1e-2)
    rng = np.random.default_rng(4)
    for _ in range(20):
        D = 1e-3 * rng.normal(size=C.shape)
        assert standard_energy(C + D, F, G, mask, 1.0, 1e-2) > e0


def test_masks():
    ev1 = jnp.array([0.0, 1.0, 4.0])
    ev2 = jnp.array([0.0, 2.0])
    std = laplacian_mask(ev1, ev2, "standard")
    np.testing.assert_allclose(std, [[0, 1, 16], [4, 1, 4]])
    res = np.asarray(laplacian_mask(ev1, ev2, "resolvent"))
    assert res.shape == (2, 3) and res[0, 0] == 0 and np.all(res >= 0)
    with pytest.raises(ValueError, match="unknown Laplacian mask"):
        laplacian_mask(ev1, ev2, "other")


def test_grad_through_solver_matches_fd():
    F, G, ev1, ev2 = problem(seed=5)
    mask = laplacian_mask(jnp.array(ev1), jnp.array(ev2))

    def loss(w):
        return jnp.sum(solve_standard(F, G, mask, 1.0, w) ** 2)

    w0, h = 0.05, 1e-6
    fd = (loss(w0 + h) - loss(w0 - h)) / (2 * h)
    assert float(jax.grad(loss)(w0)) == pytest.approx(float(fd), rel=1e-6)
