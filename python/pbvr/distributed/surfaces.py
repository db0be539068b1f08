"""Surfaces of a mesh held in parts: made by the ranks together (the boundary's faces
matched across the parts), whole on each rank."""

from __future__ import annotations


import numpy as np

from ..errors import OptionError


def surfaces_of_parts(texts, parts, field: str, comm, *, colour_field: str | None = None,
                      clip=None, threads: int = 0) -> list:
    """The surfaces of the scene texts ``texts`` (``--surface`` / ``--isosurface`` specs) for a
    mesh held in ``parts`` by the ranks of ``comm``, whole on every rank (each rank draws all
    of them into its members; docs/CONVENTIONS.md item 22); coloured by ``colour_field`` (else
    ``field``) where a spec says ``field``:

    - ``boundary``: each rank keys the external faces of its parts by their corners; the keys
      of all ranks are gathered to every rank (96 bytes an external face of every part), the
      faces no other part has are the mesh's boundary, and each rank tessellates its own (one
      subdivision count for all, the largest any rank needs);
    - isosurfaces and the cut faces of ``clip``'s planes: each rank marches its cells;
    - side sets and patches: the shares the ranks' parts have (a decomposed OpenFOAM case's
      processors each hold their part of a patch);
    - files: read by every rank.

    The triangles each rank made are then gathered to all and joined in rank order."""
    from mpi4py import MPI

    from .. import surfaces as S
    from ..surface_spec import build, kept_by_planes, no_set_error, parse_surface, set_of_parts

    shown = colour_field or field
    out = []
    for text in texts:
        spec = parse_surface(text)
        if spec.kind == "file":
            out.append(build(spec, None, field))
            continue
        by_field = spec.colour is None
        own = [p for p in parts if p.n_cells]
        if spec.kind in ("sideset", "patch"):
            mine = set_of_parts(spec, parts, shown if by_field else None)
            if not comm.allreduce(mine is not None, op=MPI.LOR):
                raise no_set_error(spec)
            mine = mine if mine is not None else S.join_surfaces([], spec.label)
        elif spec.kind == "boundary":
            mine = boundary_of_parts(parts, shown if by_field else None, comm, threads)
        elif spec.kind == "clip":
            planes = [] if clip is None else list(clip.planes)
            if not planes:
                raise OptionError("--surface clip: there is no --clip-plane or --clip-box to show")
            mine = S.join_surfaces([kept_by_planes(S.plane_section(p, pt, n, shown, threads=threads), clip, k)
                                    for p in own for k, (pt, n) in enumerate(planes)], spec.label)
        else:  # isosurface
            by = colour_field if by_field else None
            mine = S.join_surfaces([S.isosurface(p, field, spec.target, colour_field=by, threads=threads)
                                    for p in own], spec.label)
        pieces = [m for m in comm.allgather(surface_arrays(mine)) if len(m[0])]
        whole = S.join_surfaces([S.Surface(*m) for m in pieces], spec.label) if pieces \
            else mine
        out.append(whole.with_style(alpha=spec.alpha, colour=spec.colour, name=spec.label))
    return out


def surface_arrays(surf) -> tuple:
    """What a rank sends of its share of a surface."""
    return (surf.positions, surf.triangles, surf.normals, surf.scalars)


def boundary_of_parts(parts, field, comm, threads: int):
    """This rank's share of the boundary of the mesh held by all ranks (see
    :func:`surfaces_of_parts`), as :func:`pbvr.surfaces.boundary_of_pieces` finds it for
    pieces read by one process."""
    from mpi4py import MPI

    from .. import _core
    from .. import surfaces as S

    cells, faces, keys, types = [], [], [], []
    parts = [p for p in parts if p.n_cells]  # (a rank may hold no cells: its keys are none)
    for p in parts:
        c, f, key = _core.external_face_keys(p.core(), threads=int(threads))
        cells.append(c)
        faces.append(f)
        keys.append(np.asarray(key, dtype=np.float64).reshape(len(c), 12))
        types.append(np.asarray(p.cell_types)[c])
    # Keys: (n, 12) float64, a face's sorted distinct corner coordinates (+inf padded).
    local = np.concatenate(keys) if keys else np.zeros((0, 12))
    every = comm.allgather(local)
    before = sum(len(k) for k in every[:comm.Get_rank()])
    allkeys = np.ascontiguousarray(np.concatenate(every))
    rows = allkeys.view(np.dtype((np.void, allkeys.dtype.itemsize * 12))).reshape(-1)
    _, inverse, counts = np.unique(rows, return_inverse=True, return_counts=True)
    once = (counts[inverse.reshape(-1)] == 1)[before:before + len(local)]
    ends = np.cumsum([0] + [len(c) for c in cells])
    kept = [once[a:b] for a, b in zip(ends[:-1], ends[1:])]
    need = S.subdivisions_needed(np.concatenate([t[m] for t, m in zip(types, kept)]) if kept else [],
                                 np.concatenate([f[m] for f, m in zip(faces, kept)]) if kept else [])
    subdivisions = comm.allreduce(need if any(m.any() for m in kept) else 1, op=MPI.MAX)
    shares = [S.faces_surface(p, c[m], f[m], field, subdivisions=subdivisions, threads=threads)
              for p, c, f, m in zip(parts, cells, faces, kept) if m.any()]
    return S.join_surfaces(shares, "boundary")
