"""Conversion between functional maps and point maps (device: pure jax.numpy).

Conventions: ``C_12`` is (k2, k1); ``p2p_21`` is (n2,) and gives, for each vertex of
shape 2, its vertex on shape 1, so functions move as ``f2 = f1[p2p_21]``.

The nearest-neighbour search is exact (a full scan, no tree), chunked over the queries
so that no n1 x n2 matrix is ever formed: memory is ``chunk * n1`` scalars with
``chunk * n1 <= NN_BLOCK_ELEMS``. Vertices with zero mass (padding) are never returned.

For dense meshes, `fmap_to_p2p_cells` is the coarse-to-fine search: each shape's vertices
are grouped in spatially compact cells of equal size (`Cells`, built on the host by
`jfmaps.matching.cells.vertex_cells`); each target cell is matched first, through a few
representative vertices, and its vertices are then searched only among the source
vertices of the distinct cells around those images (at most `SEARCH_CELLS`): about
``n2 * SEARCH_CELLS * c`` distances instead of ``n1 * n2``.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from jfmaps.matching.cells import Cells
from jfmaps.spectral.basis import Basis

NN_BLOCK_ELEMS = 1 << 20  # 1M distances per block: 4 MiB in float32, 8 MiB in float64
# (1M rather than 8M: the default program's temporaries on a 5k pair 64 MiB against 174,
# the same maps and time; bench/RESULTS.md, Speed: the whole pipeline)
CELLS_BLOCK_ELEMS = 1 << 23  # the dense path's candidate search (`fmap_to_p2p_cells`), one pair of 50k+ vertices


_ARGMIN_BLOCK = 128  # columns per block of the two-level argmin


SEARCH_CELLS = 8  # source cells searched per target cell by `fmap_to_p2p_cells` (bench/RESULTS.md, "Dense meshes")


@partial(jax.jit, static_argnames=("chunk",))
def _nn_chunked(query, db, db_valid, chunk: int):
    q, n = query.shape[0], db.shape[0]
    n_chunks = -(-q // chunk)
    padded = jnp.pad(query, ((0, n_chunks * chunk - q), (0, 0)))
    # ||x - y||^2 = ||x||^2 - 2 x.y + ||y||^2; ||x||^2 is constant per query row.
    db_sq = jnp.where(db_valid, jnp.sum(db**2, axis=1), jnp.inf)
    B = _ARGMIN_BLOCK
    n_blocks = -(-n // B)
    db = jnp.pad(db, ((0, n_blocks * B - n), (0, 0)))
    db_sq = jnp.pad(db_sq, (0, n_blocks * B - n), constant_values=jnp.inf)

    def one(block):
        # two-level argmin: a plain min per block of B columns (vectorised), the first
        # block holding the row minimum, then the argmin inside it (a full-width argmin
        # is a scalar loop on CPU). Ties go to the lowest index, as with argmin.
        d = (db_sq[None, :] - 2.0 * block @ db.T).reshape(block.shape[0], n_blocks, B)
        best = jnp.argmin(jnp.min(d, axis=2), axis=1)
        inner = jnp.take_along_axis(d, best[:, None, None], axis=1)[:, 0, :]
        return best * B + jnp.argmin(inner, axis=1)

    idx = jax.lax.map(one, padded.reshape(n_chunks, chunk, -1))
    return idx.reshape(-1)[:q]


def nn_search(query: jax.Array, db: jax.Array, db_valid: jax.Array | None = None, *, dtype=None) -> jax.Array:
    """Index of the nearest row of ``db`` for every row of ``query`` (Euclidean, exact).

    Args:
        query: (q, d) points.
        db: (n, d) points.
        db_valid: optional (n,) bool; invalid rows are never returned.
        dtype: compute the distances in this dtype (e.g. float32, twice as fast on a CPU;
            near-ties may then resolve differently); default: the inputs' dtype.

    Returns:
        (q,) int indices into db. Ties go to the lowest index.
    """
    if dtype is not None:
        query, db = query.astype(dtype), db.astype(dtype)
    n = db.shape[0]
    if db_valid is None:
        db_valid = jnp.ones(n, dtype=bool)
    chunk = int(max(1, min(query.shape[0], NN_BLOCK_ELEMS // max(n, 1))))
    return _nn_chunked(query, db, db_valid, chunk)


def fmap_to_p2p(C_12: jax.Array, basis1: Basis, basis2: Basis, *, adjoint: bool = False, nn_dtype=None) -> jax.Array:
    """Point map p2p_21 (n2,) from a functional map C_12 (k2, k1).

    Standard: the rows of ``Phi1 C_12^T`` (shape 1 pushed into the k2-dimensional spectral
    embedding of shape 2) are searched for each row of ``Phi2`` (Ovsjanikov et al. 2012).
    Adjoint: the rows of ``Phi1`` are searched for each row of ``Phi2 C_12`` (the pull-back
    of shape 2 into shape 1's embedding; the same for an orthonormal C).

    Args:
        C_12: (k2, k1) map; the first k1 / k2 basis functions are used.
        basis1, basis2: bases with at least k1 / k2 functions.
        adjoint: use the adjoint embedding.
        nn_dtype: dtype of the nearest-neighbour search (see `nn_search`).

    Returns:
        p2p_21 (n2,) int, vertex indices on shape 1.

    Example:
        >>> p2p_21 = fmap_to_p2p(C_12, basis1, basis2)  # doctest: +SKIP
    """
    k2, k1 = C_12.shape
    phi1 = basis1.evecs[:, :k1]
    phi2 = basis2.evecs[:, :k2]
    valid1 = basis1.mass > 0
    if adjoint:
        return nn_search(phi2 @ C_12, phi1, valid1, dtype=nn_dtype)
    return nn_search(phi2, phi1 @ C_12.T, valid1, dtype=nn_dtype)


def _search_candidates(query, db, db_valid, cand):
    """For each group g, the index in ``cand[g]`` of the nearest ``db`` row to each row of
    ``query[g]``: query (G, q, d), cand (G, r) int (-1: none), result (G, q) positions in
    cand (ties to the lowest position). Groups are processed in blocks of at most
    `CELLS_BLOCK_ELEMS` distances."""
    G, q, d = query.shape
    r = cand.shape[1]
    # a block holds (per, q, r) distances and (per, r, d) gathered rows
    per = max(1, min(G, CELLS_BLOCK_ELEMS // max(max(q, d) * r, 1)))
    n_blocks = -(-G // per)
    pad = n_blocks * per - G
    query = jnp.pad(query, ((0, pad), (0, 0), (0, 0))).reshape(n_blocks, per, q, -1)
    cand = jnp.pad(cand, ((0, pad), (0, 0)), constant_values=-1).reshape(n_blocks, per, r)

    def one(args):
        qb, cb = args
        ok = (cb >= 0) & db_valid[jnp.maximum(cb, 0)]
        x = db[jnp.maximum(cb, 0)]  # (per, r, d)
        sq = jnp.where(ok, jnp.sum(x * x, axis=2), jnp.inf)
        dist = sq[:, None, :] - 2.0 * jnp.einsum("gqd,grd->gqr", qb, x)
        return jnp.argmin(dist, axis=2)

    return jax.lax.map(one, (query, cand)).reshape(n_blocks * per, q)[:G]


def _first_unique(ids: jax.Array, size: int) -> jax.Array:
    """The first ``size`` distinct entries of each row of ``ids`` (G, r) int >= 0, in order
    of first occurrence, padded with -1 where a row has fewer: (G, size)."""
    r = ids.shape[1]
    order = jnp.argsort(ids, axis=1, stable=True)
    ranked = jnp.take_along_axis(ids, order, axis=1)
    first = jnp.concatenate([jnp.ones_like(ranked[:, :1], bool), ranked[:, 1:] != ranked[:, :-1]], axis=1)
    keep = jnp.zeros_like(first).at[jnp.arange(ids.shape[0])[:, None], order].set(first)
    pos = jnp.arange(r)
    picked = jnp.argsort(jnp.where(keep, pos, r + pos), axis=1)[:, :size]
    return jnp.where(jnp.take_along_axis(keep, picked, axis=1), jnp.take_along_axis(ids, picked, axis=1), -1)


@partial(jax.jit, static_argnames=("adjoint", "nn_dtype", "n_cells"))
def fmap_to_p2p_cells(
    C_12: jax.Array,
    basis1: Basis,
    basis2: Basis,
    cells1: Cells,
    cells2: Cells,
    *,
    adjoint: bool = False,
    nn_dtype=None,
    n_cells: int = SEARCH_CELLS,
) -> jax.Array:
    """Point map p2p_21 (n2,) from C_12 (k2, k1) by the coarse-to-fine search (module doc).

    The embeddings are those of `fmap_to_p2p` (standard or adjoint). Steps: (1) the R
    representatives of each target cell (spread over it) are matched to the nearest
    source cell centres; (2) each match is refined among the vertices of the K source
    cells around it; (3) every vertex of the target cell is searched among the vertices
    of the K source cells around each of the R images (R K cells: a cell that straddles
    two parts of the surface, or one stray image, still finds its part), duplicates
    removed and at most ``n_cells`` of them kept, nearest first (the images' own cells,
    then their first neighbours, ...; the R images mostly fall in a few cells: on the
    446k-vertex cat, 8.4 distinct cells of the 32 on average). The result equals
    `fmap_to_p2p` wherever the exact nearest neighbour lies in these candidates (always
    when they cover every source cell); the mismatch rate and its effect on the error on
    real pairs are in bench/RESULTS.md ("Dense meshes"). Cost: about
    ``(R L2 L1 + R L2 K c1 + n2 n_cells c1) k`` flops for L cells of c vertices.

    Args:
        C_12: (k2, k1) map.
        basis1, basis2: bases with at least k1 / k2 functions.
        cells1, cells2: `Cells` of shape 1 (source) and shape 2 (target).
        adjoint: use the adjoint embedding (see `fmap_to_p2p`).
        nn_dtype: dtype of the distance computations (e.g. float32); default: the inputs'.
        n_cells: the most source cells searched per target cell (static, >= 1; R K or
            more: all of them).

    Returns:
        p2p_21 (n2,) int32, vertex indices on shape 1 (0 on padded target vertices, which
        no cell holds).

    Example:
        >>> p2p_21 = fmap_to_p2p_cells(C_12, b1, b2, vertex_cells(v1), vertex_cells(v2))  # doctest: +SKIP
    """
    k2, k1 = C_12.shape
    phi1, phi2 = basis1.evecs[:, :k1], basis2.evecs[:, :k2]
    emb1, emb2 = (phi1, phi2 @ C_12) if adjoint else (phi1 @ C_12.T, phi2)
    if nn_dtype is not None:
        emb1, emb2 = emb1.astype(nn_dtype), emb2.astype(nn_dtype)
    valid1 = basis1.mass > 0
    # a last, empty cell for the slots of rows with fewer than n_cells distinct cells
    m1 = jnp.concatenate([cells1.members, jnp.full_like(cells1.members[:1], -1)])
    L2 = cells2.members.shape[0]

    def around(cells):  # (G, ...) source cells -> (G, ... * K * c1) candidate vertices
        return m1[cells1.neighbours[cells]].reshape(cells.shape[0], -1)

    # (1) coarse: the target cells' representatives among the source cell centres
    reps = cells2.reps.reshape(-1)
    coarse = nn_search(emb2[reps], emb1[cells1.centre], valid1[cells1.centre])
    # (2) refine each image among the cells around it
    cand = around(coarse)
    pos = _search_candidates(emb2[reps][:, None, :], emb1, valid1, cand)[:, 0]
    image_cell = cells1.cell_of[jnp.take_along_axis(cand, pos[:, None], axis=1)[:, 0]].reshape(L2, -1)
    # (3) every target vertex among the distinct cells around its cell's R images, the
    # images' own cells first (neighbour rank-major order)
    near = cells1.neighbours[image_cell].transpose(0, 2, 1).reshape(L2, -1)  # (L2, K R)
    near = _first_unique(near, min(n_cells, near.shape[1]))
    cand = m1[jnp.where(near >= 0, near, m1.shape[0] - 1)].reshape(L2, -1)
    q_idx = cells2.members
    queries = emb2[jnp.maximum(q_idx, 0)]
    pos = _search_candidates(queries, emb1, valid1, cand)  # (L2, c2)
    found = jnp.take_along_axis(cand, pos, axis=1)
    n2 = emb2.shape[0]
    target = jnp.where(q_idx >= 0, q_idx, n2).reshape(-1)  # padding slots write nowhere
    return jnp.zeros(n2, jnp.int32).at[target].set(found.reshape(-1).astype(jnp.int32), mode="drop")


@partial(jax.jit, static_argnames=("k1", "k2"))
def p2p_to_fmap(
    p2p_21: jax.Array, basis1: Basis, basis2: Basis, k1: int | None = None, k2: int | None = None
) -> jax.Array:
    """Functional map ``C_12 = Phi2^+ Pi_21 Phi1 = Phi2^T A2 Phi1[p2p_21]``, (k2, k1).

    Args:
        p2p_21: (n2,) vertex indices on shape 1.
        basis1, basis2: the bases; ``k1``/``k2`` (static) default to their sizes.

    Returns:
        C_12 (k2, k1).
    """
    k1 = basis1.evecs.shape[1] if k1 is None else k1
    k2 = basis2.evecs.shape[1] if k2 is None else k2
    pulled = basis1.evecs[p2p_21, :k1]  # (n2, k1)
    return basis2.evecs[:, :k2].T @ (basis2.mass[:, None] * pulled)
