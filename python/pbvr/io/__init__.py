"""File readers. :func:`read` picks one by the file's extension.

=====================  ==========================================  =========================
extension              format                                      reader
=====================  ==========================================  =========================
.vtu                   VTK XML unstructured grid                   :mod:`.vtu`
.vts                   VTK XML structured grid                     :mod:`.vts`
.vtk                   legacy VTK unstructured or structured grid  :mod:`.vtk_legacy`
.pvd                   ParaView collection (time steps, parts)     :mod:`.paraview`
.vtm                   VTK multiblock (nested blocks, joined)      :mod:`.paraview`
.msh                   gmsh (2.2, 4.x; ASCII or binary)            meshio
.xdmf .xmf             XDMF 2 and 3 (HDF5 data needs h5py)         :mod:`.xdmf`
.e .exo .ex2 .exii     Exodus II (netCDF classic, 64-bit offset,   :mod:`.exodus`
.gen                   netCDF-4; needs netCDF4)
.cgns                  CGNS, HDF5 (needs h5py) or ADF              :mod:`.cgns`
.foam, a case          OpenFOAM case (polyMesh, time directories)  :mod:`.openfoam`
directory              (decomposed: processor0, ... as pieces)
.inp .ucd              AVS UCD or Abaqus input, told by content    :mod:`.avs_ucd` / meshio
.kvsml                 KVSML unstructured volume                   :mod:`.kvsml`
.xyz .bin .x .g .p3d   PLOT3D grid (+ Q solution)                  :mod:`.plot3d`
.pvtu, a directory,    several pieces, joined into one mesh        :mod:`.pieces`
a glob pattern
.case .cas .cas.h5     EnSight, Fluent (and its CFF with the       :mod:`.vtk_io` (needs
.vti .vtr              .dat.h5 beside it), VTK XML image data and  VTK: pbvr[vtk])
.pvti .pvtr .pvts      rectilinear grids, through VTK
=====================  ==========================================  =========================

Structured grids (PLOT3D, ``.vts``, legacy ``STRUCTURED_GRID`` / ``RECTILINEAR_GRID`` /
``STRUCTURED_POINTS``, structured blocks of ``.vtm`` and CGNS files) become hexahedra, or
tetrahedra with ``tetrahedra=True``.

Time steps: Exodus II files, ``.pvd`` collections, CGNS files with iterative data, XDMF files
with a temporal collection and OpenFOAM cases; :func:`time_steps` lists their times and ``read(..., time_step=k)`` reads step ``k``
(default: the last). The readers record what they found in ``mesh.metadata``: ``time_steps``,
``time_step``, ``time``, ``times``, and where the format has them ``blocks`` (Exodus element
blocks, ``.vtm`` blocks, XDMF grids), ``zones`` and ``boundaries`` (CGNS), ``patches`` (OpenFOAM),
``node_sets`` and ``side_sets`` (Exodus; their members in ``mesh.sets``); ``pbvr info`` lists
them.

Every reader but PLOT3D's returns a mesh with a ``skipped`` attribute (cells of types pbvr does
not read, by type name); :func:`read` reports them in one :class:`~pbvr.PbvrWarning` line.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import FormatError, OptionError
from ..mesh import CONVERTERS, Mesh
from .avs_ucd import read_avs_ucd
from .formats import (FORMATS, PLOT3D_GRID_EXTENSIONS, STRUCTURED_EXTENSIONS, is_openfoam_case,
                      read_unstructured_format, supported, takes_time_step, time_steps)
from .kvsml import read_kvsml
from .meshio_io import from_meshio, from_pyvista, read_meshio, warn_skipped
from .pieces import adopt_global_ids, is_multi_piece, read_multi, read_pieces
from .plot3d import read_plot3d
from .sample_data import sample_mesh
from .vtk_legacy import read_vtk_legacy
from .vts import read_vts
from .vtk_io import SURFACE_EXTENSIONS, VTK_READERS, extension, from_vtk
from .vtu import read_vtu

__all__ = ["sample_mesh", "FORMATS", "PLOT3D_GRID_EXTENSIONS", "VTK_READERS", "from_meshio", "from_pyvista",
           "from_vtk", "read",
           "read_avs_ucd", "read_kvsml", "read_meshio", "read_pieces", "read_plot3d",
           "read_vtk_legacy", "read_vts", "read_vtu", "time_steps"]


def read(path, *, q=None, tetrahedra: bool = False, time_step: int | None = None) -> Mesh:
    """Read the mesh in ``path``.

    PLOT3D grids (``.xyz .bin .x .g .p3d``) take their Q solution from ``q`` or, when ``q`` is
    not given, from the sibling file named like the grid with ``xyz`` replaced by ``q``
    (``bluntfinxyz.bin`` -> ``bluntfinq.bin``) if it exists.

    ``time_step`` picks a step of an Exodus II file, a ``.pvd`` collection, a CGNS or XDMF file
    or an OpenFOAM case (default: the last; :func:`time_steps` lists them).

    A ``.pvtu`` file, a directory of piece files or a glob pattern (``"out_*.vtu"``) gives the
    pieces joined into one mesh, with their global cell ids (:mod:`.pieces`).
    """
    path = Path(path)
    if time_step is not None and not takes_time_step(path):
        raise OptionError(f"{path}: a time step applies to Exodus II files, .pvd collections, "
                          f"CGNS and XDMF files and OpenFOAM cases only")
    if is_openfoam_case(path) and path.is_dir():
        if q is not None or tetrahedra:
            raise OptionError(f"{path}: a Q solution file and splitting into tetrahedra apply "
                              f"to single structured grid files only")
        from .openfoam import read_openfoam
        mesh = read_openfoam(path, time_step)
        warn_skipped(mesh)
        return adopt_global_ids(mesh)
    if is_multi_piece(path):
        if q is not None or tetrahedra:
            raise OptionError(f"{path}: a Q solution file and splitting into tetrahedra apply "
                              f"to single structured grid files only")
        return read_multi(path, time_step)
    if not path.exists():
        raise FormatError(f"{path}: no such file")
    if path.is_dir():
        raise FormatError(f"{path}: is a directory, not a mesh file")
    if not path.is_file():  # a pipe would block the read until a writer comes
        raise FormatError(f"{path}: not a regular file (a pipe, socket or device)")
    ext = extension(path)
    if ext == ".dat.h5":
        raise FormatError(f"{path}: a Fluent CFF data file; read its case file "
                          f"({path.name[:-len('.dat.h5')]}.cas.h5), which takes the data from it")
    if ext not in PLOT3D_GRID_EXTENSIONS:
        if ext not in FORMATS and ext in VTK_READERS:
            if q is not None or tetrahedra:
                raise OptionError(f"{path}: a Q solution file and splitting into tetrahedra "
                                  f"do not apply to files read through VTK")
            from .vtk_io import read_vtk
            mesh = read_vtk(path)
            warn_skipped(mesh)
            return adopt_global_ids(mesh)
        if ext in SURFACE_EXTENSIONS:
            raise FormatError(f"{path}: {ext} holds surfaces, not volume cells; pbvr renders "
                              f"volume meshes")
        if ext not in FORMATS:
            raise FormatError(f"{path}: unknown file type {ext or '(no extension)'!r}; "
                              f"supported: {supported()}")
        if q is not None:
            raise OptionError(f"{path}: a Q solution file applies to PLOT3D grids only")
        if tetrahedra and ext not in STRUCTURED_EXTENSIONS:
            raise OptionError(f"{path}: splitting into tetrahedra applies to structured grids "
                              f"only (PLOT3D, .vts, structured legacy .vtk, structured blocks "
                              f"of .vtm and CGNS files)")
        mesh = read_unstructured_format(path, tetrahedra=tetrahedra, time_step=time_step)
        warn_skipped(mesh)
        return adopt_global_ids(mesh)
    if q is None and "xyz" in path.name:
        sibling = path.with_name(path.name.replace("xyz", "q"))
        if sibling.is_file():
            q = sibling
    return read_plot3d(path, q, tetrahedra=tetrahedra)


def _from_vtk_warned(obj, source: str = "<vtk dataset>") -> Mesh:
    """:func:`from_vtk`, its skipped cells reported in one warning (:meth:`pbvr.Mesh.from_vtk`)."""
    mesh = from_vtk(obj, source)
    warn_skipped(mesh)
    return mesh


CONVERTERS["vtk"] = _from_vtk_warned
