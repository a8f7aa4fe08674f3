"""Per-face differential geometry of a mesh: normals, areas, barycentric gradients
(host-only, NumPy float64). Feeds `jfmaps.fmap.operators.orientation_operators`.
"""

from __future__ import annotations

import numpy as np

from jfmaps.fmap.operators import FaceGeometry
from jfmaps.mesh.record import Mesh


def compute_face_geometry(mesh: Mesh) -> FaceGeometry:
    """Face normals, areas and the gradients of the hat functions of each corner.

    For a face (v0, v1, v2) with unit normal n and area a, the hat function of corner c
    has gradient ``n x (v_{c+2} - v_{c+1}) / (2 a)`` (it is 1 at v_c, 0 on the opposite
    edge). Faces of zero area get zero gradients and zero area, so they contribute
    nothing. A point cloud's areas are divided by its cover (`jfmaps.mesh.record.Mesh`),
    so that face integrals are those of the sampled surface.

    Returns:
        `FaceGeometry` with numpy arrays: faces (m, 3), areas (m,), normals (m, 3),
        grad_bary (m, 3, 3).
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    p = v[f]  # (m, 3, 3)
    cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    twice_area = np.linalg.norm(cross, axis=1)
    ok = twice_area > 0
    safe = np.where(ok, twice_area, 1.0)
    normals = np.where(ok[:, None], cross / safe[:, None], 0.0)
    opposite = np.roll(p, -2, axis=1) - np.roll(p, -1, axis=1)  # v_{c+2} - v_{c+1}
    grad = np.cross(normals[:, None, :], opposite) / safe[:, None, None]
    grad = np.where(ok[:, None, None], grad, 0.0)
    return FaceGeometry(faces=f, areas=0.5 * twice_area / mesh.cover, normals=normals, grad_bary=grad)
