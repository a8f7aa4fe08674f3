"""Pictures (host, the ``viz`` extra): colours, renders of maps, functions and errors, error
curves, and the HTML viewer.
"""

from jfmaps.viz.colors import coordinate_colors, correspondence_colors, spread_errors
from jfmaps.viz.deps import VizDependencyError, require
from jfmaps.viz.figures import plot_correspondence, plot_error_curves, plot_error_map, plot_functions
from jfmaps.viz.orient import DEFAULT_VIEWS, find_up_axis, outward_sign
from jfmaps.viz.render import PANEL_PX
from jfmaps.viz.viewer import write_viewer
