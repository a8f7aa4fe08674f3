"""Shape files (host-only): OFF, PLY and OBJ meshes in and out, and point clouds in.

Meshes are read through trimesh with ``process=False`` so that the vertex order is exactly
the file's: trimesh's default processing merges and reorders vertices, which silently
breaks ground-truth indices. Plain triangle OFF files are parsed directly (fast path).
A file without faces is a point cloud (`jfmaps.mesh.cloud.point_cloud`): PLY and OFF
without faces (a PLY's ``nx ny nz`` vertex properties are its normals), XYZ (``x y z`` or
``x y z nx ny nz`` per line), PTS (an optional first line with the point count, then
``x y z`` and any further columns, ignored, per line) and NumPy ``.npy`` arrays of shape
(n, 3) or (n, 6) (normals in the last three columns).
"""

from __future__ import annotations

import os
import re
import warnings
from pathlib import Path

import numpy as np

from jfmaps.files import atomic_write
from jfmaps.mesh.record import Mesh, MeshError, MeshWarning, make_mesh
from jfmaps.mesh.validate import validate_mesh

MESH_SUFFIXES = (".off", ".ply", ".obj")
CLOUD_SUFFIXES = (".xyz", ".pts", ".npy")  # point clouds only (OFF and PLY may be either)
SHAPE_SUFFIXES = MESH_SUFFIXES + CLOUD_SUFFIXES


def load_mesh(path: str | os.PathLike, *, validate: bool = True, points: bool = False) -> Mesh:
    """Read a shape file without merging or reordering vertices: an OFF, PLY or OBJ
    triangle mesh, or a point cloud (a file without faces, module docstring), returned as
    a cloud record (`jfmaps.mesh.cloud.point_cloud`: its local triangles, oriented by the
    file's normals or estimated ones, coincident points merged and kept).

    Polygonal faces are fan-triangulated by trimesh. With ``validate=True`` the shape is
    passed through `validate_mesh`, which raises on fatal defects and warns on the others.

    Args:
        path: file path with suffix .off, .ply, .obj, .xyz, .pts or .npy.
        validate: run `validate_mesh` on the result.
        points: take a mesh's vertices as a point cloud (its faces dropped,
            `jfmaps.mesh.cloud.as_point_cloud`).

    Returns:
        The `Mesh` (``is_cloud`` for a point cloud), vertex i being the i-th vertex (point)
        of the file.

    Raises:
        MeshError: missing, empty or unreadable file, unsupported suffix, or (with
            ``validate``) a shape the pipeline cannot use (for a cloud: non-finite
            coordinates, too few points, a point in no local triangle).

    Example:
        >>> mesh = load_mesh("wolf0.off")  # doctest: +SKIP
        >>> mesh.vertices.shape  # doctest: +SKIP
        (4344, 3)
        >>> load_mesh("scan.xyz").is_cloud  # doctest: +SKIP
        True
    """
    from jfmaps.mesh.cloud import as_point_cloud

    mesh = _read_shape(Path(path))
    if points:
        mesh = as_point_cloud(mesh)
    if validate:
        validate_mesh(mesh, name=str(path))
    return mesh


def _read_shape(p: Path) -> Mesh:
    """`load_mesh`'s reading: the mesh, or the cloud of a file without faces."""
    if not p.exists():
        raise MeshError(f"{p}: no such file; check the path")
    if not p.is_file():
        raise MeshError(f"{p}: not a regular file")
    if p.suffix.lower() not in SHAPE_SUFFIXES:
        raise MeshError(f"{p}: unsupported shape format {p.suffix!r}; use one of {SHAPE_SUFFIXES}")
    if p.stat().st_size == 0:
        raise MeshError(f"{p}: the file is empty")
    if p.suffix.lower() in CLOUD_SUFFIXES:
        vertices, normals = _read_points(p)
        return _cloud(p, vertices, normals)
    fast = _read_triangle_off(p)
    if fast is not None:
        if fast[1].size == 0:
            return _cloud(p, fast[0], None)
        return make_mesh(*fast)
    _check_off_header(p)
    import trimesh  # host-only; its import alone takes ~0.6 s, so plain triangle OFF skips it

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # maintain_order: trimesh's OBJ reader otherwise drops unreferenced vertices
            tm = trimesh.load(str(p), process=False, maintain_order=True)
            if isinstance(tm, trimesh.Scene):  # several geometries (OBJ groups): one mesh
                tm = trimesh.load(str(p), process=False, force="mesh", maintain_order=True)
    except Exception as exc:  # trimesh raises many unrelated types on malformed files
        raise MeshError(f"{p}: cannot be read as a mesh ({type(exc).__name__}: {exc})") from exc
    vertices = np.asarray(getattr(tm, "vertices", np.zeros((0, 3))), dtype=np.float64)
    faces = np.asarray(getattr(tm, "faces", np.zeros((0, 3))), dtype=np.int64)
    if vertices.size == 0:
        raise MeshError(f"{p}: no vertices could be read (a truncated file?)")
    if faces.size == 0:
        return _cloud(p, vertices, _ply_normals(tm, vertices.shape[0]))
    return make_mesh(vertices, faces.reshape(-1, 3))


def _cloud(p: Path, vertices: np.ndarray, normals: np.ndarray | None) -> Mesh:
    """The cloud record of a file's points, its refusals naming the file."""
    from jfmaps.mesh.cloud import point_cloud

    try:
        return point_cloud(vertices, normals)
    except MeshError as exc:
        raise MeshError(f"{p}: {exc}") from None


def _ply_normals(tm, n: int) -> np.ndarray | None:
    """A PLY's ``nx ny nz`` vertex properties as trimesh read them (its raw PLY elements,
    kept in ``metadata['_ply_raw']``), or None (another format, or no normals)."""
    raw = getattr(tm, "metadata", {}).get("_ply_raw", {})
    data = raw.get("vertex", {}).get("data", {}) if isinstance(raw, dict) else {}
    try:
        normals = np.column_stack([np.asarray(data[c], dtype=np.float64).ravel() for c in ("nx", "ny", "nz")])
    except (KeyError, TypeError, ValueError):
        return None
    return normals if normals.shape == (n, 3) else None


def _read_points(p: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Coordinates (n, 3) and normals (n, 3) or None of an XYZ, PTS or NPY file (module
    docstring)."""
    suffix = p.suffix.lower()
    if suffix == ".npy":
        try:
            a = np.load(p, allow_pickle=False)
        except Exception as exc:  # numpy raises several types on a malformed file
            raise MeshError(f"{p}: cannot be read as a NumPy array ({type(exc).__name__}: {exc})") from exc
        if a.ndim != 2 or a.shape[1] not in (3, 6) or not np.issubdtype(a.dtype, np.number):
            raise MeshError(f"{p}: expected a numeric (n, 3) or (n, 6) array of points, got {a.dtype} {a.shape}")
        a = a.astype(np.float64)
        return a[:, :3], (a[:, 3:] if a.shape[1] == 6 else None)
    lines = [ln.split("#", 1)[0].split() for ln in p.read_text(errors="replace").splitlines()]
    rows = [(i + 1, tokens) for i, tokens in enumerate(lines) if tokens]
    if suffix == ".pts" and rows and len(rows[0][1]) == 1:  # the point count
        rows = rows[1:]
    if not rows:
        raise MeshError(f"{p}: the file holds no points")
    width = len(rows[0][1])
    for number, tokens in rows:
        if suffix == ".xyz" and (len(tokens) not in (3, 6) or len(tokens) != width):
            raise MeshError(
                f"{p}: line {number} has {len(tokens)} values; expected 3 (x y z) or 6 (x y z nx ny nz), "
                "the same on every line"
            )
        if len(tokens) < 3:
            raise MeshError(f"{p}: line {number} has {len(tokens)} values; expected at least 3 (x y z)")
    try:
        a = np.array([tokens if suffix == ".xyz" else tokens[:3] for _, tokens in rows], dtype=np.float64)
    except ValueError as exc:
        raise MeshError(f"{p}: a value is not a number ({exc})") from None
    return a[:, :3], (a[:, 3:] if a.shape[1] == 6 else None)


_BLANK_LINE = re.compile(r"(?m)^[ \t\f\v\r]*\n")  # a whitespace-only line, newline included


def _read_triangle_off(p: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """Vertices and faces of a plain triangle OFF file, parsed with NumPy; None for
    anything else (other suffixes, polygons, per-face colours, odd headers), which trimesh
    reads. Vertex lines may carry colours after x y z (ignored, as trimesh does).

    The body is first parsed by one C call (`numpy.fromstring`), taken when it holds
    exactly ``3 n + 4 m`` numbers in ``n + m`` lines with every face starting with 3
    (splitting every line in Python is the slow part of reading a dense mesh; measured:
    bench/RESULTS.md, Dense meshes); files with vertex colours go line by line."""
    if p.suffix.lower() != ".off":
        return None
    text = p.read_text(errors="replace")
    if "#" in text:
        text = re.sub(r"#[^\n]*", "", text)
    header: list[list[str]] = []
    pos = 0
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
    one_per_line = (
        body.count("\n") + (last != "") == n + m
        and _BLANK_LINE.search(body) is None
        and (last == "" or last.strip() != "")
    )
    lines = None if one_per_line else [ln for ln in body.splitlines() if ln.strip()]
    if lines is not None:
        if len(lines) != n + m:
            return None
        body = "\n".join(lines)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # fromstring warns on non-numbers; the count check refuses them
        try:
            numbers = np.fromstring(body, dtype=np.float64, sep=" ")
        except ValueError:  # (NumPy >= 2.3 raises where it warned) not plain numbers: trimesh reads it
            return None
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
    with open(p, errors="replace") as fh:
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
            stacklevel=4,  # the caller of load_mesh
        )


def save_mesh(mesh: Mesh, path: str | os.PathLike, *, overwrite: bool = False) -> None:
    """Write a mesh (format from the suffix: .off, .ply, .obj), atomically, keeping every
    vertex in order (unreferenced ones included). OFF and OBJ are written as text with
    17 significant digits (exact round trip of float64); PLY through trimesh. A point
    cloud is written as its points alone (OFF or PLY without faces; it reads back as the
    same cloud).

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
    if mesh.is_cloud:
        if suffix == ".obj":
            raise MeshError(f"{p}: a point cloud is written as .off or .ply (points alone), not .obj")
        f = np.zeros((0, 3), dtype=np.int64)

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
