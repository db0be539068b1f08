"""The plan: what to draw, decided once.

- :class:`Extent` (:mod:`.extent`): the mergeable summary of a mesh, its pieces, its ranks and
  its time steps;
- :func:`resolve` (:mod:`.resolve`): the one place where defaults are decided, from a scene and
  an extent, into a frozen :class:`Plan`.
"""

from .extent import Extent
from .resolve import Plan, colour_range, resolve, scalar_range

__all__ = ["Extent", "Plan", "colour_range", "resolve", "scalar_range"]
