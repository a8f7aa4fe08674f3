"""Triangle meshes: the `Mesh` record, file I/O, validation and normalisation (host-only).

Meshes are read through trimesh with ``process=False`` so that the vertex order is exactly
the file's: trimesh's default processing merges and reorders vertices, which silently
breaks ground-truth indices.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np


class MeshError(ValueError):
    """A mesh that the pipeline cannot use; the message names the problem and the remedy."""


class MeshWarning(UserWarning):
    """A mesh defect that weakens, but does not prevent, the pipeline."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Mesh:
    """A triangle mesh, or a point cloud held as one (`jfmaps.mesh.cloud`).

    Attributes:
        vertices: (n, 3) float64 coordinates.
        faces: (m, 3) integer vertex indices, 0-based.
        cover: how many times the faces cover the surface (static): 1 for a mesh; a
            point cloud's local triangulations cover it `jfmaps.mesh.cloud.COVER` times,
            and every area (`face_areas`) is divided by it.
    """

    vertices: np.ndarray
    faces: np.ndarray
    cover: int = dataclasses.field(default=1, metadata=dict(static=True))

    @property
    def is_cloud(self) -> bool:
        """Whether this is a point cloud (its faces are local triangulations)."""
        return self.cover > 1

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
    """Areas of the faces divided by the record's cover (a point cloud's triangles share
    the surface), (m,) float64."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces)
    return 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1) / mesh.cover


def area_weighted_normals(mesh: Mesh) -> np.ndarray:
    """Per-vertex sums of the normals of the vertex's faces, each of length twice the
    face's area (unnormalised; zero at a vertex in no face), (n, 3) float64. Oriented as the
    faces are (a point cloud's local triangles: `jfmaps.mesh.cloud`)."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces)
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    normals = np.zeros_like(v)
    for c in range(3):
        np.add.at(normals, f[:, c], cross)
    return normals


def make_mesh(vertices, faces, cover: int = 1) -> Mesh:
    """Build a `Mesh` with canonical dtypes, checking only the array shapes (``cover``:
    `Mesh`).

    Raises:
        MeshError: if vertices are not (n, 3) or faces not (m, 3).
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise MeshError(f"vertices must have shape (n, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise MeshError(
            f"faces must have shape (m, 3) (triangles), got {f.shape}; triangulate polygons before building a Mesh"
        )
    if f.size and not np.issubdtype(f.dtype, np.integer):
        if not np.all(np.equal(np.mod(f, 1), 0)):
            raise MeshError("face indices must be integers")
    return Mesh(vertices=v, faces=np.ascontiguousarray(f, dtype=np.int64), cover=int(cover))


def normalize_mesh(mesh: Mesh, *, unit_area: bool = True, center: bool = True) -> Mesh:
    """Centre a mesh at its area-weighted centroid and/or scale it to unit total area.

    Returns:
        A new `Mesh`; the input is unchanged. Vertex order, faces and cover are kept.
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
    return dataclasses.replace(mesh, vertices=v)
