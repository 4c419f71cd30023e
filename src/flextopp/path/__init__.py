"""Stage 2 of the pipeline: the geometric path q(s), s in [0, 1].

Any object that follows :class:`Path` works (``n`` and ``__call__(s, order)``); splines
(:mod:`.splines`), Cartesian curves by IK (:mod:`.cartesian`) and the end-clustered re-timing
that the transcription uses (:mod:`.retiming`) are provided.
"""

from .base import MAX_ORDER, Path, as_waypoints, check_s, evaluate_jet
from .cartesian import CartesianPath, check_q_init
from .retiming import EndClusteredPath
from .splines import SplinePath, StraightPath

__all__ = ["Path", "SplinePath", "StraightPath", "CartesianPath", "EndClusteredPath",
           "check_s", "evaluate_jet", "as_waypoints", "check_q_init", "MAX_ORDER"]
