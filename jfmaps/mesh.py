"""Triangle meshes: the `Mesh` record, file I/O, validation and normalisation (host-only).

Meshes are read through trimesh with ``process=False`` so that the vertex order is exactly
the file's: trimesh's default processing merges and reorders vertices, which silently
breaks ground-truth indices.
"""

from __future__ import annotations

import dataclasses
import os
import re
import tempfile
import warnings
from pathlib import Path

import jax
import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

__all__ = [
    "Mesh",
    "MeshError",
    "MeshWarning",
    "MeshReport",
    "load_mesh",
    "save_mesh",
    "validate_mesh",
    "normalize_mesh",
    "face_areas",
    "atomic_write",
]

MESH_SUFFIXES = (".off", ".ply", ".obj")


class MeshError(ValueError):
    """A mesh that the pipeline cannot use; the message names the problem and the remedy."""


class MeshWarning(UserWarning):
    """A mesh defect that weakens, but does not prevent, the pipeline."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Mesh:
    """A triangle mesh.

    Attributes:
        vertices: (n, 3) float64 coordinates.
        faces: (m, 3) integer vertex indices, 0-based.
    """

    vertices: np.ndarray
    faces: np.ndarray

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    @property
    def area(self) -> float:
        """Total surface area (in squared units of the coordinates)."""
        return float(face_areas(self).sum())


def face_areas(mesh: Mesh) -> np.ndarray:
    """Areas of the faces, (m,) float64."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces)
    return 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)


def make_mesh(vertices, faces) -> Mesh:
    """Build a `Mesh` with canonical dtypes, checking only the array shapes.

    Raises:
        MeshError: if vertices are not (n, 3) or faces not (m, 3).
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise MeshError(f"vertices must have shape (n, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise MeshError(
            f"faces must have shape (m, 3) (triangles), got {f.shape}; "
            "triangulate polygons before building a Mesh"
        )
    if f.size and not np.issubdtype(f.dtype, np.integer):
        if not np.all(np.equal(np.mod(f, 1), 0)):
            raise MeshError("face indices must be integers")
    return Mesh(vertices=v, faces=np.ascontiguousarray(f, dtype=np.int64))


def load_mesh(path: str | os.PathLike, *, validate: bool = True) -> Mesh:
    """Read an OFF, PLY or OBJ triangle mesh without merging or reordering vertices.

    Polygonal faces are fan-triangulated by trimesh. With ``validate=True`` the mesh is
    passed through `validate_mesh`, which raises on fatal defects and warns on the others.

    Args:
        path: file path with suffix .off, .ply or .obj.
        validate: run `validate_mesh` on the result.

    Returns:
        The `Mesh`, vertex i being the i-th vertex of the file.

    Raises:
        MeshError: missing, empty or unreadable file, unsupported suffix, or (with
            ``validate``) a mesh the pipeline cannot use.

    Example:
        >>> mesh = load_mesh("wolf0.off")  # doctest: +SKIP
        >>> mesh.vertices.shape
        (4344, 3)
    """
    p = Path(path)
    if not p.exists():
        raise MeshError(f"{p}: no such file; check the path")
    if not p.is_file():
        raise MeshError(f"{p}: not a regular file")
    if p.suffix.lower() not in MESH_SUFFIXES:
        raise MeshError(f"{p}: unsupported mesh format {p.suffix!r}; use one of {MESH_SUFFIXES}")
    if p.stat().st_size == 0:
        raise MeshError(f"{p}: the file is empty")
    fast = _read_triangle_off(p)
    if fast is not None:
        mesh = make_mesh(*fast)
        if validate:
            validate_mesh(mesh, name=str(p))
        return mesh
    _check_off_header(p)
    import trimesh  # host-only; its import alone takes ~0.6 s, so plain triangle OFF skips it

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # maintain_order: trimesh's OBJ reader otherwise drops unreferenced vertices
            tm = trimesh.load(str(p), process=False, force="mesh", maintain_order=True)
    except Exception as exc:  # trimesh raises many unrelated types on malformed files
        raise MeshError(f"{p}: cannot be read as a mesh ({type(exc).__name__}: {exc})") from exc
    vertices = np.asarray(getattr(tm, "vertices", np.zeros((0, 3))), dtype=np.float64)
    faces = np.asarray(getattr(tm, "faces", np.zeros((0, 3))), dtype=np.int64)
    if vertices.size == 0 or faces.size == 0:
        raise MeshError(f"{p}: no triangles could be read (a point cloud, or a truncated file?)")
    mesh = make_mesh(vertices, faces.reshape(-1, 3))
    if validate:
        validate_mesh(mesh, name=str(p))
    return mesh


_BLANK_LINE = re.compile(r"(?m)^[ \t\f\v\r]*\n")  # a whitespace-only line, newline included


def _read_triangle_off(p: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """Vertices and faces of a plain triangle OFF file, parsed with NumPy; None for
    anything else (other suffixes, polygons, per-face colours, odd headers), which trimesh
    reads. Vertex lines may carry colours after x y z (ignored, as trimesh does).

    The body is first parsed by one C call (`numpy.fromstring`), taken when it holds
    exactly ``3 n + 4 m`` numbers in ``n + m`` lines with every face starting with 3
    (a 446k-vertex file: about 1 s, where splitting every line in Python took 20 s); files
    with vertex colours go line by line."""
    if p.suffix.lower() != ".off":
        return None
    text = p.read_text(errors="replace")
    if "#" in text:
        text = re.sub(r"#[^\n]*", "", text)
    header, pos = [], 0
    while len(header) < 2 and pos < len(text):  # the first non-empty lines: 'OFF' and the counts
        end = text.find("\n", pos)
        end = len(text) if end < 0 else end
        tokens, pos = text[pos:end].split(), end + 1
        if tokens:
            header.append(tokens)
            if len(header) == 1 and len(tokens) > 1:
                header.append(tokens[1:])
    if not header or header[0][0] != "OFF" or len(header) < 2:
        return None
    try:
        n, m = int(header[1][0]), int(header[1][1])
    except (IndexError, ValueError):
        return None
    body = text[pos:]
    # one record per line and no blank line (else the line-by-line check below)
    last = body[body.rfind("\n") + 1 :]  # after the last newline ('' when the file ends with one)
    one_per_line = (body.count("\n") + (last != "") == n + m and _BLANK_LINE.search(body) is None
                    and (last == "" or last.strip() != ""))
    lines = None if one_per_line else [ln for ln in body.splitlines() if ln.strip()]
    if lines is not None:
        if len(lines) != n + m:
            return None
        body = "\n".join(lines)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # fromstring warns on non-numbers; the count check refuses them
        numbers = np.fromstring(body, dtype=np.float64, sep=" ")
    if numbers.size == 3 * n + 4 * m:
        vertices, raw = numbers[: 3 * n].reshape(n, 3), numbers[3 * n :].reshape(m, 4)
    else:  # vertex colours (ragged rows), or not a plain triangle OFF
        lines = body.splitlines() if lines is None else lines  # (one per line: none blank)
        try:
            vertices = np.array([ln.split()[:3] for ln in lines[:n]], dtype=np.float64)
            raw = np.array([ln.split() for ln in lines[n:]], dtype=np.float64)
        except ValueError:
            return None
    if vertices.shape != (n, 3) or raw.shape != (m, 4):
        return None
    faces = raw.astype(np.int64)
    if np.any(faces != raw) or np.any(faces[:, 0] != 3):
        return None
    return vertices, faces[:, 1:]


def _check_off_header(p: Path) -> None:
    """Detect malformed and truncated OFF files before trimesh, which reads some of them
    without complaint and fails obscurely on others."""
    if p.suffix.lower() != ".off":
        return
    with open(p, "r", errors="replace") as fh:
        lines = [ln.split("#", 1)[0].strip() for ln in fh]
    lines = [ln for ln in lines if ln]
    if not lines:
        raise MeshError(f"{p}: the file holds no data")
    tokens = lines[0].split()
    body = lines[1:]
    if tokens[0].upper().endswith("OFF"):
        tokens = tokens[1:]
        if not tokens and body:
            tokens, body = body[0].split(), body[1:]
    try:
        n_decl, m_decl = int(tokens[0]), int(tokens[1])
    except (IndexError, ValueError):
        raise MeshError(f"{p}: malformed OFF header (expected 'OFF' then 'n_vertices n_faces n_edges')") from None
    if len(body) < n_decl + m_decl:
        raise MeshError(
            f"{p}: the OFF header declares {n_decl} vertices and {m_decl} faces but the file "
            f"has only {len(body)} data lines (truncated file?)"
        )
    polygons = sum(1 for ln in body[n_decl : n_decl + m_decl] if ln.split()[0] != "3")
    if polygons:
        warnings.warn(
            f"{p}: {polygons} faces are not triangles; they are fan-triangulated on loading",
            MeshWarning,
            stacklevel=3,
        )


def atomic_write(path: str | os.PathLike, write) -> None:
    """Write a file atomically: ``write(tmp_path)`` then rename over ``path``.

    A reader never sees a half-written file, and an interrupted write leaves the old file.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp" + p.suffix, dir=p.parent)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, p)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def save_mesh(mesh: Mesh, path: str | os.PathLike, *, overwrite: bool = False) -> None:
    """Write a mesh (format from the suffix: .off, .ply, .obj), atomically, keeping every
    vertex in order (unreferenced ones included). OFF and OBJ are written as text with
    17 significant digits (exact round trip of float64); PLY through trimesh.

    Raises:
        FileExistsError: if ``path`` exists and ``overwrite`` is False.
        MeshError: unsupported suffix.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise MeshError(f"{p}: unsupported mesh format {p.suffix!r}; use one of {MESH_SUFFIXES}")
    if p.exists() and not overwrite:
        raise FileExistsError(f"{p} exists; pass overwrite=True to replace it")
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)

    def write(tmp):
        if suffix == ".ply":
            import trimesh

            trimesh.Trimesh(v, f, process=False).export(tmp, file_type="ply")
            return
        with open(tmp, "w") as fh:
            if suffix == ".off":
                fh.write(f"OFF\n{len(v)} {len(f)} 0\n")
                np.savetxt(fh, v, fmt="%.17g")
                np.savetxt(fh, np.hstack([np.full((len(f), 1), 3), f]), fmt="%d")
            else:
                np.savetxt(fh, v, fmt="v %.17g %.17g %.17g")
                np.savetxt(fh, f + 1, fmt="f %d %d %d")

    atomic_write(p, write)


@dataclasses.dataclass(frozen=True)
class MeshReport:
    """What `validate_mesh` found. Counts, with up to 5 example indices each.

    Attributes:
        n_vertices, n_faces: sizes.
        nonfinite_vertices: vertices with a NaN or infinite coordinate (fatal).
        out_of_range_faces: faces with an index outside [0, n) (fatal).
        degenerate_faces: faces of zero area, repeated indices included (warned; the
            Laplacian ignores them).
        duplicate_faces: faces listing the same vertex set as an earlier face (warned).
        unreferenced_vertices: vertices in no face of positive area (fatal: zero mass).
        nonmanifold_edges: edges shared by more than two faces (warned).
        nonmanifold_vertices: vertices whose faces form several fans ("bow-ties",
            warned).
        boundary_loops: number of boundary loops (information).
        components: number of connected components (warned when > 1: each one adds a
            zero eigenvalue).
    """

    n_vertices: int
    n_faces: int
    nonfinite_vertices: tuple[int, tuple[int, ...]]
    out_of_range_faces: tuple[int, tuple[int, ...]]
    degenerate_faces: tuple[int, tuple[int, ...]]
    duplicate_faces: tuple[int, tuple[int, ...]]
    unreferenced_vertices: tuple[int, tuple[int, ...]]
    nonmanifold_edges: tuple[int, tuple[int, ...]]
    nonmanifold_vertices: tuple[int, tuple[int, ...]]
    boundary_loops: int
    components: int


def _row_ids(rows: np.ndarray, base: int) -> np.ndarray:
    """One int64 per row of non-negative integers below ``base``, ordered and equal as the
    rows are (mixed-radix digits; 1D sorts instead of ``np.unique(axis=0)``, which sorts
    rows as byte strings and took most of the 29 s of validating a 446k-vertex mesh).
    Rows too wide for 63 bits get their rank among the distinct rows instead."""
    rows = np.asarray(rows, dtype=np.int64)
    if float(base) ** rows.shape[1] < 2.0**63:
        key = np.zeros(rows.shape[0], dtype=np.int64)
        for j in range(rows.shape[1]):
            key = key * base + rows[:, j]
        return key
    return np.unique(rows, axis=0, return_inverse=True)[1].ravel()


def _nonmanifold_vertices(f: np.ndarray, n: int) -> np.ndarray:
    """Vertices whose incident faces split into more than one edge-connected fan.

    Nodes are face corners (node ``h = c * m + face``, also the half-edge from that corner
    to the next one); two corners are joined when their faces share an edge through the
    corners' common vertex. A vertex is manifold when all its corners fall into one
    connected component (each corner's label equals the smallest at its vertex). At 446k
    vertices 0.5 s, where joining corners through sorted (edge, corner) tables took 1.7-5 s.
    """
    m = f.shape[0]
    if m == 0:
        return np.zeros(0, dtype=np.int64)
    M = 3 * m
    a = np.ascontiguousarray(f.T, dtype=np.int64).ravel()  # the vertex of each corner node (int64: ids below)
    nxt = np.arange(M) + m
    nxt[2 * m :] -= M  # the next corner of the same face
    b = a[nxt]  # half-edge h runs from a[h] to b[h]
    ids = np.minimum(a, b) * n + np.maximum(a, b)
    order = np.argsort(ids, kind="stable")
    same = ids[order[1:]] == ids[order[:-1]]
    u, w = order[:-1][same], order[1:][same]  # two half-edges of one edge
    flip = a[w] != a[u]  # w runs the other way
    rows = np.concatenate([u, nxt[u]])  # u's corners at a[u] and at b[u]
    cols = np.concatenate([np.where(flip, nxt[w], w), np.where(flip, w, nxt[w])])  # w's there
    g = sp.coo_matrix((np.ones(rows.size, dtype=np.int8), (rows, cols)), shape=(M, M))
    _, labels = csgraph.connected_components(g, directed=False)
    smallest = np.full(n, M, dtype=labels.dtype)
    np.minimum.at(smallest, a, labels)
    return np.unique(a[labels != smallest[a]])


def _count(idx: np.ndarray) -> tuple[int, tuple[int, ...]]:
    idx = np.asarray(idx).ravel()
    return int(idx.size), tuple(int(i) for i in idx[:5])


def validate_mesh(mesh: Mesh, *, name: str = "mesh", warn: bool = True) -> MeshReport:
    """Check a mesh for the defects that break or weaken the pipeline.

    Fatal (raise `MeshError`): no faces, non-finite coordinates, face indices out of range,
    vertices in no face of positive area (they get zero mass, which makes the generalised
    eigenproblem singular). Warned (`MeshWarning`): degenerate and duplicate faces,
    non-manifold edges, several connected components. Boundary loops are only reported.

    Args:
        mesh: the mesh.
        name: how messages refer to the mesh (a file name, say).
        warn: emit `MeshWarning`s for the non-fatal defects.

    Returns:
        A `MeshReport` with counts and example indices.

    Raises:
        MeshError: for the fatal defects above, naming counts, examples and a remedy.
    """
    v = np.asarray(mesh.vertices)
    f = np.asarray(mesh.faces)
    n, m = v.shape[0], f.shape[0]
    if m == 0 or n < 3:
        raise MeshError(f"{name}: needs at least one triangle (has {n} vertices, {m} faces)")
    nonfinite = np.flatnonzero(~np.all(np.isfinite(v), axis=1))
    if nonfinite.size:
        c, ex = _count(nonfinite)
        raise MeshError(
            f"{name}: {c} vertices have non-finite coordinates (e.g. {list(ex)}); "
            "repair or remove them"
        )
    bad_faces = np.flatnonzero(np.any((f < 0) | (f >= n), axis=1))
    if bad_faces.size:
        c, ex = _count(bad_faces)
        raise MeshError(
            f"{name}: {c} faces index vertices outside [0, {n}) (e.g. faces {list(ex)}); "
            "the file is corrupt or 1-based"
        )
    areas = face_areas(mesh)
    scale = max(float(np.ptp(v, axis=0).max()), np.finfo(float).tiny)
    positive = areas > 1e-14 * scale**2
    degenerate = np.flatnonzero(~positive)
    good = np.flatnonzero(positive)
    _, first = np.unique(_row_ids(np.sort(f, axis=1), n), return_index=True)
    is_first = np.zeros(m, dtype=bool)
    is_first[first] = True
    duplicate = np.flatnonzero(~is_first)
    referenced = np.zeros(n, dtype=bool)
    referenced[f[good].ravel()] = True
    unreferenced = np.flatnonzero(~referenced)

    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, edge_first, counts = np.unique(_row_ids(edges, n), return_index=True, return_counts=True)
    uniq = edges[edge_first]
    nonmanifold = np.flatnonzero(counts > 2)
    bnd = uniq[counts == 1]
    if bnd.size:
        g = sp.coo_matrix((np.ones(len(bnd)), (bnd[:, 0], bnd[:, 1])), shape=(n, n))
        n_bc, labels = csgraph.connected_components(g, directed=False)
        boundary_loops = int(np.count_nonzero(np.bincount(labels[bnd.ravel()])))
    else:
        boundary_loops = 0
    adj = sp.coo_matrix((np.ones(len(uniq)), (uniq[:, 0], uniq[:, 1])), shape=(n, n))
    n_comp, labels = csgraph.connected_components(adj, directed=False)
    components = int(np.count_nonzero(np.bincount(labels[referenced]))) if referenced.any() else 0

    report = MeshReport(
        n_vertices=n,
        n_faces=m,
        nonfinite_vertices=_count(nonfinite),
        out_of_range_faces=_count(bad_faces),
        degenerate_faces=_count(degenerate),
        duplicate_faces=_count(duplicate),
        unreferenced_vertices=_count(unreferenced),
        nonmanifold_edges=_count(nonmanifold),
        nonmanifold_vertices=_count(_nonmanifold_vertices(f[good], n)),
        boundary_loops=boundary_loops,
        components=components,
    )
    if unreferenced.size:
        c, ex = report.unreferenced_vertices
        raise MeshError(
            f"{name}: {c} vertices belong to no triangle of positive area (e.g. {list(ex)}); "
            "they would get zero mass. Remove them (this renumbers vertices, so remap any "
            "ground truth) or fix the faces"
        )
    if warn:
        notes = []
        if degenerate.size:
            notes.append(
                f"{report.degenerate_faces[0]} degenerate (zero-area) faces, e.g. "
                f"{list(report.degenerate_faces[1])}, ignored by the Laplacian"
            )
        if duplicate.size:
            notes.append(f"{report.duplicate_faces[0]} duplicate faces, e.g. {list(report.duplicate_faces[1])}")
        if nonmanifold.size:
            notes.append(f"{report.nonmanifold_edges[0]} non-manifold edges")
        if report.nonmanifold_vertices[0]:
            c, ex = report.nonmanifold_vertices
            notes.append(f"{c} non-manifold vertices (bow-ties), e.g. {list(ex)}")
        if components > 1:
            notes.append(
                f"{components} connected components (each adds a zero eigenvalue; "
                "descriptors cannot tell the components apart)"
            )
        if notes:
            warnings.warn(f"{name}: " + "; ".join(notes), MeshWarning, stacklevel=2)
    return report


def normalize_mesh(mesh: Mesh, *, unit_area: bool = True, center: bool = True) -> Mesh:
    """Centre a mesh at its area-weighted centroid and/or scale it to unit total area.

    Returns:
        A new `Mesh`; the input is unchanged. Vertex order and faces are kept.
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces)
    areas = face_areas(mesh)
    total = areas.sum()
    if total <= 0:
        raise MeshError("cannot normalise a mesh of zero area")
    if center:
        centroids = v[f].mean(axis=1)
        v = v - (areas[:, None] * centroids).sum(axis=0) / total
    if unit_area:
        v = v / np.sqrt(total)
    return Mesh(vertices=v, faces=f)
