"""Meshes (host): the `Mesh` record and its normalisation, OFF/PLY/OBJ readers and writers,
validation, and farthest-point samples of a mesh's vertices.
"""

from jfmaps.mesh.io import load_mesh, save_mesh
from jfmaps.mesh.record import Mesh, MeshError, MeshWarning, face_areas, normalize_mesh
from jfmaps.mesh.sampling import THIN_POINTS, farthest_point_sampling, farthest_samples
from jfmaps.mesh.validate import MeshReport, validate_mesh
