"""Distributed runs over MPI (mpi4py): cell-parallel sampling, member-parallel rendering.

A member's image needs all of that member's particles and no other member's, and films of
disjoint members add up exactly (docs/CONVENTIONS.md item 14). So:

1. each rank holds a share of the cells (pieces ``r, r + N, ...`` of a mesh in pieces, or a
   range of the cells of a single mesh) and the summary (bounds, field range, hence the
   defaults) is an ``allreduce``, not a read of everything on rank 0;
2. each rank samples its cells for every member (global cell ids key the random streams, so
   the particles do not depend on ``N``);
3. the particles move once, to the rank that owns their member (members ``r L / N .. (r + 1)
   L / N`` on rank ``r``): one ``Alltoallv`` per particle array;
4. each rank draws its members into its film, and the films are reduced (an ``MPI.SUM`` of
   their integer sums, tree-reduced by MPI) to rank 0, which resolves the image. A new view
   costs a film reduction (32 bytes a pixel, padded to whole tiles), not a particle transfer.

``distribution="gather"`` is the baseline (JAEA's in-situ PBVR): every particle to rank 0,
which draws them all. Both give the bits of a single-process ``pbvr render``. Functions take a
``comm`` (default ``MPI.COMM_WORLD``), so they run serially with ``COMM_SELF``.

Variations on the same steps: :func:`render_to_noise` (members added in batches until rank 0's
estimate of the reduced film reaches a target), :func:`render_streamed` (no particle set held:
each group of members' Z-buffers reduced by the nearest entry, :func:`nearest`),
:func:`surfaces_of_parts` (the surfaces made by all ranks, whole on each), the viewer's
:func:`serve_worker` (rank 0's side: :mod:`pbvr.viewer.distributed_engine`), and
:func:`reduce_films`, the one reduction of films they share.

The modules: :mod:`.partition` (cells, members, the extent over the ranks), :mod:`.exchange`
(particles to their member's rank), :mod:`.reduce` (films and Z-buffers), :mod:`.surfaces`,
:mod:`.session` (the strategies) and :mod:`.ranks` (the viewer's other ranks).
"""

from __future__ import annotations

from ..mesh import mesh_part
from .partition import (DISTRIBUTIONS, RANGES_PER_RANK, agreed, cell_range, clip_colour,
                        colour_summary, comm_of, extent_of_parts, field_and_range, field_extent,
                        global_bounds, member_range, ranged_vtu, scene_parts, summary, world)
from .exchange import exchange, gather_particles, member_counts, member_template
from .reduce import STREAM_KEY, nearest, reduce_films
from .surfaces import boundary_of_parts, surface_arrays, surfaces_of_parts
from .session import Session, member_block, render, render_streamed, render_to_noise, sample_parts
from .ranks import RankState, serve_worker

__all__ = [
    "DISTRIBUTIONS", "RANGES_PER_RANK", "RankState", "STREAM_KEY", "Session", "agreed",
    "boundary_of_parts", "cell_range", "clip_colour", "colour_summary", "comm_of", "exchange",
    "extent_of_parts", "field_and_range", "field_extent", "gather_particles", "global_bounds",
    "member_block", "member_counts", "member_range", "member_template", "mesh_part", "nearest",
    "ranged_vtu", "reduce_films", "render", "render_streamed", "render_to_noise", "sample_parts",
    "scene_parts", "serve_worker", "summary", "surface_arrays", "surfaces_of_parts", "world"
]
