"""Stage 2 of the pipeline: the geometric path q(s), s in [0, 1].

Any object that follows :class:`Path` works (``n`` and ``__call__(s, order)``); splines
(:mod:`.splines`), Cartesian curves by IK (:mod:`.cartesian`), the end-clustered re-timing
that the transcription uses (:mod:`.retiming`), boundary states and sub-paths
(:mod:`.states`) and paths joined from segments (:mod:`.segments`) are provided.
"""

from .base import MAX_ORDER, Path, as_waypoints, check_s, evaluate_jet
from .cartesian import CartesianPath, check_q_init
from .retiming import EndClusteredPath
from .segments import JoinedPath
from .splines import SplinePath, StraightPath
from .states import REST, PathState, SubPath

__all__ = ["Path", "SplinePath", "StraightPath", "CartesianPath", "EndClusteredPath",
           "check_s", "evaluate_jet", "as_waypoints", "check_q_init", "MAX_ORDER",
           "PathState", "SubPath", "REST", "JoinedPath"]
