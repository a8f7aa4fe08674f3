"""Meshes and point clouds (host): the `Mesh` record and its normalisation, OFF/PLY/OBJ
readers and writers and the point-cloud readers, point clouds as records
(`jfmaps.mesh.cloud`), validation, farthest-point samples of a mesh's vertices and random
surface samples.
"""

from jfmaps.mesh.cloud import as_point_cloud, point_cloud
from jfmaps.mesh.io import load_mesh, save_mesh
from jfmaps.mesh.record import Mesh, MeshError, MeshWarning, face_areas, normalize_mesh
from jfmaps.mesh.sampling import THIN_POINTS, farthest_point_sampling, farthest_samples, surface_samples
from jfmaps.mesh.validate import MeshReport, validate_mesh
