"""Partition: which cells and which members a rank holds, and the whole mesh's extent over
the ranks (an allreduce of each rank's, so that every default is one process's)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import defaults
from ..errors import FormatError, OptionError
from ..mesh import mesh_part
from ..plan.extent import Extent


DISTRIBUTIONS = ("members", "gather")


def world():
    """``MPI.COMM_WORLD`` when this process runs under ``mpiexec`` with more than one rank
    (and mpi4py is there), else None."""
    import os

    if not any(k in os.environ for k in ("PMI_RANK", "PMI_SIZE", "OMPI_COMM_WORLD_SIZE",
                                         "PMIX_RANK", "HYDRA_CONTROL_FD")):
        return None
    try:
        from mpi4py import MPI
    except ImportError:
        return None
    comm = MPI.COMM_WORLD
    return comm if comm.Get_size() > 1 else None


def comm_of(comm):
    if comm is None:
        from mpi4py import MPI
        comm = MPI.COMM_WORLD
    return comm


#: A single mesh is cut into this many cell ranges per rank, dealt out in turn.
RANGES_PER_RANK = 32


def cell_range(n_cells: int, rank: int, size: int) -> np.ndarray:
    """The cells of ``rank`` of ``size`` when a single mesh is split by cell ranges: the mesh
    is cut into ``RANGES_PER_RANK x size`` contiguous ranges dealt out in turn, so that each
    rank holds ranges from all over the mesh (the work follows the particles, which a
    transfer function gathers in some regions: one range per rank left one rank with 3/4 of
    the work on the LOx post) and every part is still a set of contiguous ranges."""
    k = RANGES_PER_RANK * size
    edges = [i * n_cells // k for i in range(k + 1)]
    mine = [np.arange(edges[i], edges[i + 1]) for i in range(rank, k, size)]
    return np.concatenate(mine) if mine else np.zeros(0, dtype=np.int64)


def member_range(repetitions: int, rank: int, size: int) -> range:
    """The members ``rank`` of ``size`` owns and draws."""
    return range(rank * repetitions // size, (rank + 1) * repetitions // size)


def scene_parts(scene, comm) -> tuple:
    """This rank's meshes for a :class:`pbvr.scene.Scene`: its block of the pieces of a mesh
    in pieces (cells without global ids numbered across the ranks in piece order), or its
    ranges of the cells of a single mesh: read alone from a .vtu of raw appended arrays
    (the file memory-mapped; no rank holds the whole), else read whole and cut. Returns
    ``(parts, source)``."""
    from mpi4py import MPI

    from ..io.pieces import piece_files, read_piece_block

    rank, size = comm.Get_rank(), comm.Get_size()
    if scene.pieces() is not None:
        block = member_range(len(piece_files(scene.input)), rank, size)
        parts = agreed(comm, lambda: read_piece_block(scene.input, block, time_step=scene.time_step))
        cells = np.array([sum(p.n_cells for p in parts)], dtype=np.int64)
        first = np.zeros(1, dtype=np.int64)
        comm.Exscan(cells, first, op=MPI.SUM)
        if rank == 0:
            first[0] = 0  # Exscan leaves rank 0's buffer undefined
        for p in parts:
            if getattr(p, "numbered", False):
                p.cell_ids = p.cell_ids + np.uint64(first[0])
        if scene.cell_zones:
            # Each rank keeps its pieces' shares of the zones (their cells' global ids, given
            # above, key the random streams as in one process); a zone no rank's pieces have
            # is the same one-line error on every rank.
            from ..scene import check_zones_found, zone_shares

            seen, found = set(), set()
            parts = list(zone_shares(parts, scene.cell_zones, seen, found))
            check_zones_found(scene.cell_zones, set().union(*comm.allgather(seen)),
                              set().union(*comm.allgather(found)), str(scene.input))
        return parts, str(scene.input)
    ranged = ranged_vtu(scene)
    if ranged is not None:
        if scene.cell_zones:
            raise OptionError(f"{scene.input}: --cell-zone selects cells of a mesh with cell "
                              f"zones; a .vtu read in ranges has none")
        # Each rank maps the file and reads only its ranges of cells and the points they use.
        from ..io.joining import GLOBAL_ID_ARRAYS, adopt_global_ids

        k = RANGES_PER_RANK * size
        n = ranged.n_cells
        edges = [i * n // k for i in range(k + 1)]
        mine = [(edges[i], edges[i + 1]) for i in range(rank, k, size) if edges[i + 1] > edges[i]]
        part = agreed(comm, lambda: ranged.read_cells(mine) if mine else None)
        if part is None:
            return [], str(ranged.path)
        if any(e.get("Name") in GLOBAL_ID_ARRAYS for e in ranged.pieces[0].iter("DataArray")):
            part = adopt_global_ids(part)
        part.source = f"{ranged.path} ({part.n_cells:,} of its cells)"
        return [part], str(ranged.path)
    mesh = agreed(comm, scene.load_mesh)
    return [mesh_part(mesh, cell_range(mesh.n_cells, rank, size))], mesh.source


def agreed(comm, work):
    """``work()`` (no collective inside) on every rank; if it fails on any rank, the error is
    raised on every rank (the first failing rank's message, its ``rank`` attribute naming that
    rank), so that no rank goes on into a collective that a failed one never joins (the
    viewer's ranks then stay in step)."""
    from ..errors import PbvrError

    try:
        out, error = work(), None
    except PbvrError as e:
        out, error = None, e
    reports = comm.allgather(None if error is None else (isinstance(error, FormatError), str(error)))
    failed = [(r, got) for r, got in enumerate(reports) if got is not None]
    if not failed:
        return out
    where, (is_format, text) = failed[0]
    if error is None:  # another rank's failure: its message, naming where it arose
        error = (FormatError if is_format else OptionError)(text)
    error.rank = where  # (the first failing rank: the one line rank 0 prints names it)
    raise error


def ranged_vtu(scene):
    """The input's :class:`~pbvr.io.vtu.VtuFile` when it is a single .vtu that can be read
    by cell ranges (one piece of raw appended arrays), else None."""
    from ..io.vtu import open_vtu

    if scene.input is None or scene.q or scene.tetrahedra or scene.time_step is not None:
        return None
    path = Path(scene.input)
    if path.suffix.lower() != ".vtu" or not path.is_file():
        return None
    vtu = open_vtu(path)
    return vtu if vtu.ranged() else None


def global_bounds(parts, comm) -> tuple:
    """The bounds of every rank's parts (an Allreduce)."""
    from mpi4py import MPI

    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for p in parts:
        if p.n_cells:
            a, b = p.bounds()
            lo, hi = np.minimum(lo, a), np.maximum(hi, b)
    comm.Allreduce(MPI.IN_PLACE, lo, op=MPI.MIN)
    comm.Allreduce(MPI.IN_PLACE, hi, op=MPI.MAX)
    return lo, hi


def extent_of_parts(parts, comm, specs=()) -> Extent:
    """The :class:`~pbvr.plan.Extent` of the mesh every rank's ``parts`` make up: each rank's
    merged, then allreduced (one allgather of the small records), with the exact ranges of the
    field ``specs``. Every rank gets the same extent, the one one process gets of the whole
    mesh."""
    return Extent.of_parts(parts, specs, source="the mesh").allreduce(comm)


def summary(parts, field, comm, extent: Extent | None = None) -> tuple:
    """``(field, (lower, upper), (smin, smax))`` over every rank's parts: the default field
    (decided over the whole mesh's extent, :meth:`pbvr.plan.Extent.default_field`), the bounds
    and the field's data range. ``extent``: that of :func:`extent_of_parts` where the caller
    has it (with ``field``'s range), else taken here."""
    if extent is None:
        extent = extent_of_parts(parts, comm, (field,))
    if extent.n_cells == 0:
        raise OptionError("the mesh has no cells")
    field = field if field is not None else extent.default_field()
    lo, hi = extent.field_range(field)
    return field, extent.bounds(), (float(lo), float(hi))


def colour_summary(parts, colour_field: str, comm, given=None,
                   extent: Extent | None = None) -> tuple:
    """The range a colour field's colour map spans over the whole mesh: ``given``, else its
    min..max over every rank's parts (:func:`pbvr.plan.colour_range`), as :func:`pbvr.sample`
    takes it for one mesh."""
    from ..plan.resolve import colour_range

    if given is not None:
        return tuple(map(float, given))
    if extent is None:
        extent = extent_of_parts(parts, comm, (colour_field,))
    return colour_range(extent, colour_field)


def field_extent(parts, name: str, comm) -> tuple:
    """``(min, max)`` of field ``name`` over every rank's parts (infinite where no rank has a
    value)."""
    return extent_of_parts(parts, comm, (name,)).field_range(name)


def field_and_range(parts, field, scalar_range, comm, extent: Extent | None = None) -> tuple:
    """``(field, bounds, scalar range)`` of the whole mesh (:func:`summary`): ``field`` or
    the default one, ``scalar_range`` or the field's range by :func:`pbvr.defaults.range_rule`,
    as :func:`pbvr.sample` takes them for one mesh."""
    chosen, bounds, (lo, hi) = summary(parts, field, comm, extent)
    shown = defaults.range_rule(lo, hi, "the mesh", chosen, scalar_range,
                                named=field is not None)
    return chosen, bounds, shown


def clip_colour(parts, comm, clip, colour_field, colour_range,
                extent: Extent | None = None) -> dict:
    """The clip and colour-field keyword arguments of :func:`pbvr.sample` for a rank's parts,
    the colour range (unless given) the whole mesh's (:func:`colour_summary`)."""
    extra = {}
    if clip is not None:
        extra["clip"] = clip
    if colour_field is not None:
        extra.update(colour_field=colour_field,
                     colour_range=colour_summary(parts, colour_field, comm, colour_range,
                                                 extent))
    return extra
