"""Pictures (host, the ``viz`` extra): colours, renders of maps, functions and errors, error
curves, and the HTML viewer.
"""

from jfmaps.viz.core import (
    DEFAULT_VIEWS,
    PANEL_PX,
    VizDependencyError,
    coordinate_colors,
    correspondence_colors,
    find_up_axis,
    outward_sign,
    plot_correspondence,
    plot_error_curves,
    plot_error_map,
    plot_functions,
    require,
    spread_errors,
    write_viewer,
)

__all__ = [
    "DEFAULT_VIEWS",
    "PANEL_PX",
    "coordinate_colors",
    "correspondence_colors",
    "find_up_axis",
    "outward_sign",
    "plot_correspondence",
    "plot_error_curves",
    "plot_error_map",
    "plot_functions",
    "require",
    "spread_errors",
    "VizDependencyError",
    "write_viewer",
]
