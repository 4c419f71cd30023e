"""Stage 5 of the pipeline: b(u) as a C^3 piecewise quartic on a grid of the re-timed path
(:mod:`.quartic`) and the problem data every solver consumes (:mod:`.problem`)."""

from .problem import (TIME_DERIVATIVE_ORDER, Transcription, eval_points, scaled_constraints,
                      transcribe)
from .quartic import GAUSS_POINTS, Grid, PiecewiseQuartic, continuity_matrix, quartic_basis, state_maps

__all__ = ["Grid", "PiecewiseQuartic", "state_maps", "continuity_matrix", "quartic_basis",
           "GAUSS_POINTS", "Transcription", "transcribe", "eval_points", "TIME_DERIVATIVE_ORDER",
           "scaled_constraints"]
