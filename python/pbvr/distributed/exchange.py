"""Exchange: the particles moved once, to the rank that owns their member (one ``Alltoallv``
per particle array), or all to rank 0 (the ``gather`` baseline)."""

from __future__ import annotations


import numpy as np

from ..particles import ParticleSet
from .partition import member_range


def member_template(sets, comm, members: int, first_member: int = 0) -> tuple:
    """What every rank needs of the sets, even one without cells of its own: ``(template,
    colours, sigma, options)``, the template this rank's first set or an empty set of
    ``members`` members from ``first_member`` with the ranks' particle size, ranges and
    options, ``colours`` whether the sets carry colour values (every rank alike)."""
    info = comm.allgather((sets[0].sigma, sets[0].scalar_range, sets[0].options,
                           sets[0].colour_range) if sets else None)
    sigma, scalar_range, options, colour_range = next(i for i in info if i is not None)
    colours = colour_range is not None
    template = sets[0] if sets else ParticleSet(
        np.zeros((0, 3), np.float32), np.zeros(0, np.float32), np.zeros(0, np.uint32),
        np.zeros(members + 1, np.int64), sigma, scalar_range, {}, dict(options),
        first_member=first_member, colour_scalars=np.zeros(0, np.float32) if colours else None,
        colour_range=colour_range)
    return template, colours, sigma, options


def member_counts(sets, repetitions: int) -> np.ndarray:
    """Particles per member over this rank's sets."""
    c = np.zeros(repetitions, dtype=np.int64)
    for s in sets:
        c += np.diff(s.member_offsets)
    return c


def exchange(sets, repetitions: int, comm, template: ParticleSet | None,
             window: range | None = None, colours: bool = False) -> tuple:
    """Move every particle to the rank that owns its member (one Alltoallv per array): this
    rank's members as one ParticleSet, and the bytes it sent. The sets hold members ``window``
    (default: all ``repetitions``) of the ensemble; with ``colours`` (every rank alike) their
    colour values move too."""
    from mpi4py import MPI

    size, rank = comm.Get_size(), comm.Get_rank()
    window = window if window is not None else range(repetitions)
    if size == 1 and len(sets) == 1:
        return sets[0], 0  # one process holds every member already
    w0 = window.start

    def clip(r):
        own = member_range(repetitions, r, size)
        return range(max(own.start, window.start), max(min(own.stop, window.stop), max(own.start, window.start)))

    owned = [clip(r) for r in range(size)]
    counts = np.zeros(len(window), dtype=np.int64)
    for st in sets:
        counts += np.diff(st.member_offsets)
    # Per destination, set by set: the particles of its members, a contiguous run of each set
    # (members are stored in order); each member's particles come set after set from here,
    # so member m's particles from this rank are the runs of m of every set, in set order.
    send_n = np.array([sum(int(counts[m - w0]) for m in owned[r]) for r in range(size)], dtype=np.int64)
    recv_n = np.empty(size, dtype=np.int64)
    comm.Alltoall(send_n, recv_n)
    all_counts = np.empty((size, len(window)), dtype=np.int64)
    comm.Allgather(counts, all_counts)

    def pack(name, dtype, width):
        parts = []
        for r in range(size):
            for m in owned[r]:
                for st in sets:
                    parts.append(getattr(st, name)[st.member(m - w0)])
        flat = np.concatenate(parts) if parts else np.zeros((0, width) if width > 1 else 0, dtype)
        return np.ascontiguousarray(flat, dtype=dtype).reshape(-1)

    out = {}
    sent = 0
    mine = owned[rank]
    total = int(recv_n.sum())
    arrays_moved = [("positions", np.float32, 3), ("scalars", np.float32, 1),
                    ("normal_codes", np.uint32, 1)]
    if colours:
        arrays_moved.append(("colour_scalars", np.float32, 1))
    for name, dtype, width in arrays_moved:
        buf = pack(name, dtype, width)
        recv = np.empty(total * width, dtype=dtype)
        comm.Alltoallv([buf, send_n * width, MPI._typedict[np.dtype(dtype).char]],
                       [recv, recv_n * width, MPI._typedict[np.dtype(dtype).char]])
        sent += buf.nbytes
        out[name] = recv.reshape(-1, 3) if width == 3 else recv
    # Received: from each source rank, its particles of my members, member by member. Member
    # m of mine: the source ranks' parts of m, in rank order.
    src_start = np.concatenate([[0], np.cumsum(recv_n)])[:-1]
    pieces = {name: [] for name in out}
    sizes = []
    for m in mine:
        n_m = 0
        for r in range(size):
            before = int(all_counts[r, mine.start - w0:m - w0].sum())
            a = int(src_start[r]) + before
            k = int(all_counts[r, m - w0])
            for name in out:
                pieces[name].append(out[name][a:a + k])
            n_m += k
        sizes.append(n_m)
    arrays = {name: (np.concatenate(v) if v else out[name][:0]) for name, v in pieces.items()}
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64) if mine else np.zeros(1, np.int64)
    t = template
    options = dict(t.options) if t is not None else {}
    sigma = t.sigma if t is not None else 1.0
    scalar_range = t.scalar_range if t is not None else (0.0, 1.0)
    member = ParticleSet(np.ascontiguousarray(arrays["positions"]).reshape(-1, 3),
                         arrays["scalars"], arrays["normal_codes"], offsets, sigma, scalar_range,
                         {}, options, first_member=mine.start,
                         colour_scalars=arrays.get("colour_scalars"),
                         colour_range=t.colour_range if t is not None and colours else None)
    return member, sent


def gather_particles(sets, repetitions, comm, template, colours: bool = False) -> tuple:
    """The baseline: every particle to rank 0 (members in order), nothing elsewhere."""
    size, rank = comm.Get_size(), comm.Get_rank()
    if size == 1:
        return exchange(sets, repetitions, comm, template, colours=colours)
    # Rank 0 owns every member: an exchange where the other ranks own none.
    counts = member_counts(sets, repetitions)
    local = []
    for m in range(repetitions):
        for s in sets:
            local.append((m, s))
    arrays = {}
    sent = 0
    for name in ("positions", "scalars", "normal_codes") + (("colour_scalars",) if colours else ()):
        parts = [getattr(s, name)[s.member(m)] for m, s in local]
        buf = np.concatenate(parts) if parts else getattr(sets[0], name)[:0]
        sent += buf.nbytes if rank else 0
        arrays[name] = comm.gather(buf, root=0)
    all_counts = comm.gather(counts, root=0)
    colour_range = template.colour_range if colours else None
    if rank != 0:
        empty = ParticleSet(template.positions[:0], template.scalars[:0], template.normal_codes[:0],
                            np.zeros(1, np.int64), template.sigma, template.scalar_range, {},
                            dict(template.options), first_member=0,
                            colour_scalars=np.zeros(0, np.float32) if colours else None,
                            colour_range=colour_range)
        return empty, sent
    starts = [np.concatenate([[0], np.cumsum(c)]) for c in all_counts]
    pieces = {name: [] for name in arrays}
    sizes = []
    for m in range(repetitions):
        for r in range(size):
            a, b = int(starts[r][m]), int(starts[r][m + 1])
            for name in arrays:
                pieces[name].append(arrays[name][r][a:b])
        sizes.append(sum(int(c[m]) for c in all_counts))
    cat = {name: np.concatenate(v) for name, v in pieces.items()}
    return ParticleSet(cat["positions"].reshape(-1, 3), cat["scalars"], cat["normal_codes"],
                       np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64), template.sigma,
                       template.scalar_range, {}, dict(template.options), first_member=0,
                       colour_scalars=cat.get("colour_scalars"), colour_range=colour_range), sent
