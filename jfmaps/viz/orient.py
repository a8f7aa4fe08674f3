"""How a shape is looked at (host-only): its up axis, given (``"+y"``, ``"-z"``, ...) or
found (``"auto"``: the floor is the side of the bounding box whose slab of nearest
vertices spreads widest, feet and paws, and up points away from it); the camera of a
view ``(azimuth, elevation)`` in degrees around the up axis, azimuth 0 looking along the
thinnest horizontal axis; and the side the normals face, which decides back-face culling.
"""

from __future__ import annotations

import numpy as np

from jfmaps.mesh.record import Mesh

DEFAULT_VIEWS: tuple[tuple[float, float], ...] = ((-30.0, 10.0), (150.0, 10.0))


_FLOOR_SLAB = 0.03  # fraction of the extent that counts as "touching the floor"


_AXES = {"x": 0, "y": 1, "z": 2}


def find_up_axis(mesh: Mesh) -> str:
    """The shape's up direction, by the floor heuristic: for each of the six sides of the
    bounding box, the vertices within 3% of the extent from it span a footprint (area of
    their bounding rectangle over the box's face); the widest footprint is the floor.

    Args:
        mesh: the shape.

    Returns:
        one of ``"+x", "-x", "+y", "-y", "+z", "-z"``: up points away from the floor.

    Example:
        >>> find_up_axis(load_sample_pair().mesh1)  # TOSCA stands on z = 0  # doctest: +SKIP
        '+z'
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)
    ext = np.maximum(v.max(axis=0) - v.min(axis=0), 1e-300)
    best, best_fp = "+y", -1.0
    for ax, name in enumerate("xyz"):
        rest = [a for a in range(3) if a != ax]
        for sign in (1.0, -1.0):
            h = sign * v[:, ax]
            slab = v[h <= h.min() + _FLOOR_SLAB * ext[ax]][:, rest]
            fp = float(np.prod((slab.max(axis=0) - slab.min(axis=0)) / ext[rest]))
            if fp > best_fp:
                best, best_fp = ("+" if sign > 0 else "-") + name, fp
    return best


def _frame(mesh: Mesh, up: str) -> np.ndarray:
    """(3, 3) rows: right, up, toward the viewer at azimuth 0 (a right-handed frame)."""
    up = find_up_axis(mesh) if up == "auto" else up
    if len(up) != 2 or up[0] not in "+-" or up[1] not in _AXES:
        raise ValueError(f"up must be 'auto' or one of +x, -x, +y, -y, +z, -z; got {up!r}")
    u = np.zeros(3)
    u[_AXES[up[1]]] = 1.0 if up[0] == "+" else -1.0
    v = np.asarray(mesh.vertices, dtype=np.float64)
    ext = v.max(axis=0) - v.min(axis=0)
    horizontal = [a for a in range(3) if a != _AXES[up[1]]]
    toward = np.zeros(3)
    toward[min(horizontal, key=lambda a: ext[a])] = 1.0
    return np.stack([np.cross(u, toward), u, toward])


def _rotation(frame: np.ndarray, view: tuple[float, float]) -> np.ndarray:
    """(3, 3) world -> camera rotation (rows: screen x, screen y, toward the viewer)."""
    az, el = np.deg2rad(view[0]), np.deg2rad(view[1])
    ca, sa, ce, se = np.cos(az), np.sin(az), np.cos(el), np.sin(el)
    turn = np.array([[ca, 0.0, -sa], [0.0, 1.0, 0.0], [sa, 0.0, ca]])  # about up
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, ce, -se], [0.0, se, ce]])  # look down by el
    return tilt @ turn @ frame


def outward_sign(mesh: Mesh) -> float:
    """Whether back faces can be culled: +1 (or -1) when the mesh is closed and
    consistently oriented with outward (inward) normals, 0 otherwise (open surfaces,
    inconsistent or non-manifold faces: every face is drawn).

    Closed and consistent: every directed edge appears once, and so does its reverse; the
    normals' side is the sign of the enclosed signed volume.

    Args:
        mesh: the shape.

    Returns:
        +1.0, -1.0 or 0.0.
    """
    f = np.asarray(mesh.faces, dtype=np.int64)
    n = np.int64(mesh.n_vertices)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    directed = np.sort(e[:, 0] * n + e[:, 1])
    reverse = np.sort(e[:, 1] * n + e[:, 0])
    if np.any(directed[1:] == directed[:-1]) or not np.array_equal(directed, reverse):
        return 0.0
    v = np.asarray(mesh.vertices, dtype=np.float64)
    volume = np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum()
    return float(np.sign(volume))
