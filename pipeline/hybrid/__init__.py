"""Hybrid navigation (thesis chapter 7) and path exploration (chapter 8's future work).

:class:`HybridNavigator` replays a topological route: landmark replay across the open
areas (nodes), path following along the paths (edges) for their odometric lengths.
:class:`HybridTeacher` records such a route while the operator switches primitives;
:class:`Explorer` measures a path by following it to where it opens into an open area.
"""

from exanav.pipeline.hybrid.explore import Explorer
from exanav.pipeline.hybrid.navigator import HybridNavigator, make_hybrid_navigator
from exanav.pipeline.hybrid.open_area import OpenAreaCue, band_end_m, open_distance, path_width
from exanav.pipeline.hybrid.teach import HybridTeacher, ScriptedHybridOperator

__all__ = [
    "Explorer",
    "HybridNavigator",
    "HybridTeacher",
    "OpenAreaCue",
    "ScriptedHybridOperator",
    "band_end_m",
    "make_hybrid_navigator",
    "open_distance",
    "path_width",
]
