"""Length-matched flyable paths (Eq. 6, Fig. 3-4; Anderson, Beard & McLain's trajectory smoother).

The unicycle of Eq. 6 (``x' = v cos θ, y' = v sin θ, θ' = u, |u| <= c``) flies any curve
made of straight lines and circular arcs of radius ``>= R = v / c``. The planner calls
:func:`smooth` with R at the vehicle's ``v_max``: a path flyable at the fastest speed of
the window is flyable at every slower one (a slower aircraft turns tighter at the same
rate), so the one path serves whatever speed the TOT gives.

Three modules, each importing only those listed above it:

- :mod:`.path`: :class:`Path`, a chain of constant-curvature :class:`Segment` s (a line
  has curvature 0, an arc at most ``1/R`` either way), so its length is exact and its
  curvature known everywhere; :func:`max_deviation` from a route.
- :mod:`.elongation`: doglegs and holding orbits; :func:`elongate` lengthens a path by an
  exact amount clear of the keep-outs (a coalition whose TOT windows are disjoint).
- :mod:`.corners`: each corner's three-arc length-matching transition (Fig. 4) and
  :func:`smooth`, which makes up with doglegs any length tight corners lose.
"""

from .corners import smooth, transition_footprint
from .elongation import elongate
from .path import Path, Segment, max_deviation

__all__ = ["Path", "Segment", "elongate", "max_deviation", "smooth", "transition_footprint"]
