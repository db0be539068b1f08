"""Reductions: films of disjoint members summed to rank 0, and the Z-buffers of a streamed
group reduced by the nearest entry (:func:`nearest`, an ``MPI.Op``)."""

from __future__ import annotations


import numpy as np



def reduce_films(renderer, comm, target) -> int:
    """The films of every rank's ``renderer`` (their integer sums, and squared sums where
    they track noise) summed exactly (``MPI.SUM``) into ``target`` on rank 0 (None on the
    others), with the member ranges of all. Returns the bytes of this rank's sums."""
    from mpi4py import MPI

    sums, squares, ranges = renderer.film_arrays()
    root = comm.Get_rank() == 0
    total = np.empty_like(sums) if root else None
    comm.Reduce(sums, total, op=MPI.SUM, root=0)
    total_sq = None
    if squares is not None:
        total_sq = np.empty_like(squares) if root else None
        comm.Reduce(np.ascontiguousarray(squares), total_sq, op=MPI.SUM, root=0)
    all_ranges = comm.gather(ranges, root=0)
    if root and target is not None:
        target.set_film_arrays(total, total_sq, [rg for rs in all_ranges for rg in rs])
    return sums.nbytes


#: A streamed Z-buffer entry as it travels between ranks: depth bits and colour code, packed
#: (12 bytes), so that a reduction cut into segments never splits an entry.
STREAM_KEY = np.dtype([("depth", "<u4"), ("code", "<u8")], align=False)


def nearest(inbuf, outbuf, datatype) -> None:
    """The reduction of streamed Z-buffers (``MPI.Op``): per entry the smaller ``(depth,
    code)`` pair, the rule of the rasterisers (render/stream.rs); commutative and
    associative (a minimum over a total order), so any reduction tree gives one result."""
    a = np.frombuffer(inbuf, STREAM_KEY)
    b = np.frombuffer(outbuf, STREAM_KEY)
    take = (a["depth"] < b["depth"]) | ((a["depth"] == b["depth"]) & (a["code"] < b["code"]))
    b[take] = a[take]
