"""VTK XML unstructured-grid reader (``.vtu``).

Data arrays may be ``ascii``, inline ``binary`` (base64) or ``appended`` (raw or base64), each
with a ``UInt32`` or ``UInt64`` size header, uncompressed or compressed by zlib or LZMA (LZ4
needs the ``lz4`` package). Several pieces are joined. Point and cell arrays of numeric types
become fields; others (strings, bits) and the dataset's ``FieldData`` are skipped.

meshio 5.3 fails on three of the five VTK XML files of the test data (a ``String`` array in
``FieldData``; quadratic wedges and pyramids), so pbvr reads VTK XML itself.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..atomic import write_file
from ..errors import FormatError
from ..mesh import Mesh
from ..mesh import CellType
from .cells import VTK_KEPT, VTK_VOXEL, mesh_from_vtk, read_guarded, vtk_xml_root
from .vtk_xml import DECODE_ERRORS, DataArrays, VTK_TYPES, components, named_array, read_attributes, split_appended

def read_vtu(path) -> Mesh:
    """Read a VTK XML ``UnstructuredGrid`` file (memory-mapped: raw appended arrays are
    copied once, into the mesh's arrays)."""
    return read_guarded(path, lambda p, data: VtuFile(p, data).read(), "VTK XML",
                        errors=DECODE_ERRORS, mapped=True)


def open_vtu(path) -> "VtuFile":
    """A ``.vtu`` file opened for reading in parts (:class:`VtuFile`)."""
    return read_guarded(path, VtuFile, "VTK XML", errors=DECODE_ERRORS, mapped=True)


class VtuFile:
    """A VTK XML ``UnstructuredGrid`` file, its XML parsed and its data memory-mapped.

    :meth:`read` gives the whole mesh; :meth:`read_cells` the cells of some ranges with the
    points they use, and :meth:`summary` the counts, bounds and field ranges, both touching
    only the pages they need when the arrays are raw appended data (what VTK and pbvr's
    generators write for large meshes; other encodings are decoded whole, so they work but
    do not bound memory). Global cell ids are the kept cells' numbers in file order, as a
    whole read gives them.
    """

    def __init__(self, path, data):
        self.path = Path(path)
        self.size = len(data)
        xml, appended, appended_base64 = split_appended(self.path, data)
        root, grid = vtk_xml_root(self.path, ("UnstructuredGrid",), xml)
        self.arrays = DataArrays(self.path, root, appended, appended_base64)
        self.pieces = grid.findall("Piece")
        if not self.pieces:
            raise FormatError(f"{path}: no <Piece> element")
        self._sizes = [self._piece_sizes(p, piece) for p, piece in enumerate(self.pieces)]
        self._keep = None

    def _piece_sizes(self, p: int, piece) -> tuple:
        try:
            npts = int(piece.get("NumberOfPoints", ""))
            ncells = int(piece.get("NumberOfCells", "0"))
        except ValueError:
            raise FormatError(f"{self.path}: piece {p}: bad NumberOfPoints / NumberOfCells") \
                from None
        if npts < 0 or ncells < 0 or (not self.arrays.compressor and npts + ncells > self.size):
            raise FormatError(f"{self.path}: piece {p}: implausible sizes {npts} points, "
                              f"{ncells} cells for a {self.size}-byte file")
        return npts, ncells

    @property
    def n_cells(self) -> int:
        """Cells in the file (of every type, kept or not)."""
        return sum(c for _, c in self._sizes)

    @property
    def n_points(self) -> int:
        return sum(n for n, _ in self._sizes)

    def fail(self, what: str):
        raise FormatError(f"{self.path}: {what}")

    # --- the arrays of one piece ----------------------------------------------------------

    def _points(self, p: int) -> np.ndarray:
        piece, (npts, _) = self.pieces[p], self._sizes[p]
        pts_elem = piece.find("Points")
        if pts_elem is None or pts_elem.find("DataArray") is None:
            if npts:
                self.fail(f"piece {p} has no <Points>")
            return np.zeros((0, 3))
        elem = pts_elem.find("DataArray")
        comps = components(self.arrays, elem, "Points")
        if comps != 3:
            self.fail(f"points have {comps} components, expected 3")
        pts = self.arrays.read(elem, 3 * npts, "Points")
        if pts is None:
            self.fail(f"points of type {elem.get('type')!r}")
        return pts.reshape(npts, 3)

    def _cells(self, p: int, *, connectivity: bool = True, span=None) -> tuple:
        """``(ends, connectivity, types)`` of piece ``p`` as the file holds them (VTK XML
        offsets are the cells' ends); ``span``: the cells ``(a, b)`` whose offsets are read
        (and checked), all by default."""
        piece, (_, ncells) = self.pieces[p], self._sizes[p]
        if not ncells:
            empty = np.zeros(0, np.int64)
            return empty, empty, empty
        cells = piece.find("Cells")
        if cells is None:
            self.fail(f"piece {p} has {ncells} cells but no <Cells>")
        ends = named_array(self.arrays, cells, "offsets", ncells, "cell offsets")
        # The one check of the offsets, for every path that reads cells (whole, in ranges, a
        # summary, a piece of many): from 0, never decreasing (block by block: the offsets
        # may be a view of a file of billions of cells).
        bad = ends[0] < 0 or (not self.arrays.compressor and ends[-1] > self.size)
        lo, hi = (0, ncells) if span is None else (max(0, span[0] - 1), min(ncells, span[1]))
        for a in range(lo, hi - 1, _BLOCK * 8):
            if bad:
                break
            block = np.asarray(ends[a:min(hi, a + _BLOCK * 8 + 1)])
            bad = bool(np.any(block[1:] < block[:-1]))
        if bad:
            self.fail(f"piece {p}: cell offsets are not non-decreasing")
        conn = named_array(self.arrays, cells, "connectivity", int(ends[-1]), "connectivity") \
            if connectivity else None
        types = named_array(self.arrays, cells, "types", ncells, "cell types")
        return ends, conn, types

    def _attributes(self, p: int) -> tuple:
        piece, (npts, ncells) = self.pieces[p], self._sizes[p]
        pf, cf = [], []
        read_attributes(self.arrays, piece.find("PointData"), npts, "point", pf)
        read_attributes(self.arrays, piece.find("CellData"), ncells, "cell", cf)
        return dict(pf), dict(cf)

    # --- the whole mesh -------------------------------------------------------------------

    def read(self) -> Mesh:
        """The whole mesh; its pieces joined."""
        all_points, all_types, all_offsets, all_conn = [], [], [], []
        point_fields, cell_fields = [], []
        n_points = n_conn = 0
        for p in range(len(self.pieces)):
            pts = self._points(p)
            ends, conn, types = self._cells(p)
            ends = ends.astype(np.int64)
            pf, cf = self._attributes(p)
            all_points.append(pts)
            all_types.append(types.astype(np.int64))
            all_offsets.append(ends + n_conn)
            all_conn.append(np.add(conn, n_points, dtype=np.int64))
            point_fields.append(pf)
            cell_fields.append(cf)
            n_points += len(pts)
            n_conn += len(conn)
        point_data = _joined(point_fields)
        cell_data = _joined(cell_fields)
        offsets = np.concatenate([[0]] + all_offsets).astype(np.int64)
        return mesh_from_vtk(np.concatenate(all_points, dtype=np.float64),
                             np.concatenate(all_types), offsets, np.concatenate(all_conn),
                             point_data, cell_data, source=str(self.path))

    # --- cell ranges ----------------------------------------------------------------------

    def _one_piece(self, what: str) -> None:
        if len(self.pieces) != 1:
            self.fail(f"{what} needs a file of one <Piece> (this one has {len(self.pieces)})")

    def ranged(self) -> bool:
        """Whether cell ranges and summaries read only what they need: one piece whose
        arrays are raw appended data."""
        if len(self.pieces) != 1:
            return False
        piece = self.pieces[0]
        elems = list(piece.iter("DataArray"))
        return bool(elems) and all(self.arrays.is_view(e) for e in elems)

    def kept(self) -> np.ndarray:
        """Per cell of the file: whether pbvr reads it (its type is one pbvr has; voxels are
        read as hexahedra)."""
        if self._keep is None:
            self._one_piece("reading by cell ranges")
            types = self._cells(0, connectivity=False)[2]
            table = np.zeros(256, dtype=bool)
            table[list(VTK_KEPT)] = True
            table[VTK_VOXEL] = True
            self._keep = table[np.asarray(types, dtype=np.uint8)] if \
                types.size and 0 <= int(types.min()) and int(types.max()) < 256 else \
                np.isin(types, list(VTK_KEPT) + [VTK_VOXEL])
        return self._keep

    def read_cells(self, ranges) -> Mesh:
        """The cells of ``ranges`` (increasing, disjoint ``(start, stop)`` file cell indices)
        as one mesh: the points they use (renumbered in file order), their fields and global
        ids (the kept cells' numbers in the whole file)."""
        self._one_piece("reading by cell ranges")
        npts, ncells = self._sizes[0]
        ranges = [(int(a), int(b)) for a, b in ranges if b > a]
        if any(not 0 <= a < b <= ncells for a, b in ranges) or \
                any(b > c for (_, b), (c, _) in zip(ranges, ranges[1:])):
            raise ValueError(f"cell ranges must be increasing and within 0..{ncells}")
        ends, conn, types = self._cells(0, span=(ranges[0][0], ranges[-1][1]) if ranges else (0, 0))
        pts = self._points(0)
        pf, cf = self._attributes(0)
        keep = self.kept()
        sel_types, sel_sizes, sel_conn, cell_rows, ids = [], [], [], [], []
        before, counted = 0, 0
        for a, b in ranges:
            start = int(ends[a - 1]) if a else 0
            e = ends[a:b].astype(np.int64)
            sizes = np.diff(e, prepend=start)
            if e[-1] > len(conn):  # (non-decreasing: _cells)
                self.fail(f"cell offsets run past the connectivity (cells {a}..{b - 1})")
            kept = keep[a:b]
            if kept.all():
                sel_types.append(types[a:b])
                sel_sizes.append(sizes)
                sel_conn.append(conn[start:int(e[-1])])
                cell_rows.append(slice(a, b))
            else:
                # Only the kept cells, so that points only skipped cells use are not read.
                starts = (np.concatenate([[start], e[:-1]]) - start)[kept]
                ks = sizes[kept]
                first = np.concatenate([[0], np.cumsum(ks)[:-1]]).astype(np.int64)
                index = np.repeat(starts - first, ks) + np.arange(int(ks.sum()))
                sel_types.append(types[a:b][kept])
                sel_sizes.append(ks)
                sel_conn.append(np.asarray(conn[start:int(e[-1])])[index])
                cell_rows.append(np.flatnonzero(kept) + a)
            before += int(np.count_nonzero(keep[counted:a]))
            k = int(np.count_nonzero(kept))
            ids.append(np.arange(before, before + k, dtype=np.uint64))
            before += k
            counted = b
        if not ranges:
            self.fail("no cells in the ranges asked for")
        flat = np.concatenate(sel_conn)
        lo, hi = (int(flat.min()), int(flat.max())) if flat.size else (0, -1)
        if lo < 0 or hi >= npts:
            self.fail(f"connectivity index out of range [{lo}, {hi}] for {npts} points")
        # The points the cells use, in file order: a mask over the span of their indices
        # (linear, no sort; a contiguous block of cells uses a narrow span).
        used = np.zeros(hi - lo + 1, dtype=bool)
        used[flat - lo] = True
        index = np.flatnonzero(used)
        renumber = np.cumsum(used, dtype=np.int64) - 1
        local = renumber[flat - lo]
        del renumber, used
        index += lo
        offsets = np.concatenate([[0], np.cumsum(np.concatenate(sel_sizes))]).astype(np.int64)
        point_data = {k: v[index] for k, v in pf.items()}
        cell_data = {k: np.concatenate([v[r] for r in cell_rows]) for k, v in cf.items()}
        n = sum(b - a for a, b in ranges)
        mesh = mesh_from_vtk(np.asarray(pts[index], dtype=np.float64),
                             np.concatenate(sel_types).astype(np.int64), offsets, local,
                             point_data, cell_data,
                             source=f"{self.path} (cells {ranges[0][0]:,}..{ranges[-1][1] - 1:,}"
                                    f"{', in parts' if len(ranges) > 1 else ''}: {n:,})")
        mesh.cell_ids = np.concatenate(ids)
        return mesh

    def chunks(self, cells_per_chunk: int):
        """Consecutive cell ranges of about ``cells_per_chunk`` cells, covering the file."""
        n = self.n_cells
        k = max(1, -(-n // max(1, int(cells_per_chunk))))
        edges = [i * n // k for i in range(k + 1)]
        return [(edges[i], edges[i + 1]) for i in range(k) if edges[i + 1] > edges[i]]

    # --- summary --------------------------------------------------------------------------

    def summary(self) -> "VtuSummary":
        """Counts, bounds and field ranges of the whole file, read in blocks."""
        return VtuSummary(self)


#: Rows per block of the summary's passes.
_BLOCK = 1 << 22


class VtuSummary:
    """What a summary pass needs of a mesh (the methods of :class:`~pbvr.mesh.Mesh` that
    :class:`pbvr.pipeline.PiecesSummary` calls), computed from a mapped ``.vtu`` in blocks
    without building the mesh: cell and point counts, cell types, the bounds of the points
    cells use, field names and the range of a field. The same numbers as the read mesh's."""

    def __init__(self, vtu: VtuFile):
        from .joining import GHOST_ARRAY, GLOBAL_ID_ARRAYS

        vtu._one_piece("a summary")
        self.vtu, self.source = vtu, str(vtu.path)
        npts, ncells = vtu._sizes[0]
        keep = vtu.kept() if ncells else np.zeros(0, bool)
        self.n_cells, self.n_points = int(np.count_nonzero(keep)), npts
        self.skipped: dict = {}
        ends, conn, types = vtu._cells(0)
        self._pf, self._cf = vtu._attributes(0)
        for name in GLOBAL_ID_ARRAYS + (GHOST_ARRAY,):
            self._pf.pop(name, None)
            self._cf.pop(name, None)
        if not keep.all():
            from .cells import count, vtk_type_name
            codes, counts = np.unique(np.asarray(types[~keep], dtype=np.int64),
                                      return_counts=True)
            for code, k in zip(codes.tolist(), counts.tolist()):
                count(self.skipped, vtk_type_name(code), k)
        if keep.all() and types.dtype.itemsize == 1:
            # A count per code (linear; np.unique would sort the cells).
            per_code = np.bincount(np.asarray(types).view(np.uint8), minlength=256)
            codes = np.flatnonzero(per_code)
            counts = per_code[codes]
        else:
            codes, counts = np.unique(np.asarray(types[keep], dtype=np.int64), return_counts=True)
        self._counts: dict = {}
        for code, k in zip(codes.tolist(), counts.tolist()):
            name = CellType(int(CellType.HEXAHEDRON) if code == VTK_VOXEL else code).name
            self._counts[name] = self._counts.get(name, 0) + k
        # The points kept cells use (blocks of the connectivity).
        self._used = np.zeros(npts, dtype=bool)
        whole = bool(keep.all())
        if whole:
            for a in range(0, len(conn), _BLOCK * 8):
                block = np.asarray(conn[a:a + _BLOCK * 8])
                if block.size and (block.min() < 0 or block.max() >= npts):
                    vtu.fail(f"connectivity index out of range for {npts} points")
                self._used[block] = True
        else:
            ends = np.asarray(ends, dtype=np.int64)
            starts = np.concatenate([[0], ends[:-1]])[keep]
            sizes = ends[keep] - starts
            first = np.concatenate([[0], np.cumsum(sizes)[:-1]])
            index = np.repeat(starts - first, sizes) + np.arange(int(sizes.sum()))
            self._used[np.asarray(conn)[index]] = True
        self._pts = vtu._points(0)

    def cell_type_counts(self) -> dict:
        return dict(self._counts)

    @property
    def point_data(self) -> dict:
        """The point arrays (views of the file: for their names and shapes)."""
        return dict(self._pf)

    @property
    def cell_data(self) -> dict:
        return dict(self._cf)

    def field_names(self) -> list:
        return list(self._pf) + [n for n in self._cf if n not in self._pf]

    def bounds(self):
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        if self.n_cells == 0:
            raise FormatError(f"{self.source}: the mesh has no cells")
        for a in range(0, self.n_points, _BLOCK):
            mask = self._used[a:a + _BLOCK]
            # Min and max in the file's type (exact: the conversion to float64 keeps order),
            # without copying a block whose points are all used.
            block = self._pts[a:a + _BLOCK] if mask.all() else self._pts[a:a + _BLOCK][mask]
            if block.size:
                lo = np.minimum(lo, block.min(axis=0).astype(np.float64))
                hi = np.maximum(hi, block.max(axis=0).astype(np.float64))
        return lo, hi

    def field_range(self, spec: str) -> tuple:
        """``(min, max)`` of the scalar ``spec`` (as :meth:`Mesh.scalar` gives it) over the
        points, or the kept cells of a cell field."""
        from ..mesh import missing_field, scalar_values, split_field_spec

        fields = {**self._cf, **self._pf}
        name, comp = split_field_spec(spec, fields)
        if name in self._pf:
            arr, keep = self._pf[name], None
        elif name in self._cf:
            arr, keep = self._cf[name], self.vtu.kept()
        else:
            from ..errors import FieldError
            raise FieldError(f"{self.source}: {missing_field(spec, fields)}")
        smin, smax, bad = np.inf, -np.inf, 0
        for a in range(0, len(arr), _BLOCK):
            block = arr[a:a + _BLOCK] if keep is None else arr[a:a + _BLOCK][keep[a:a + _BLOCK]]
            values, nonfinite = scalar_values(block, spec, self.source, name=name,
                                              component=comp)
            bad += nonfinite
            if values.size and not nonfinite:
                smin, smax = min(smin, float(values.min())), max(smax, float(values.max()))
        if bad:
            from ..errors import FieldError
            raise FieldError(f"{self.source}: field {spec!r} has {bad} NaN/Inf values")
        return smin, smax


def _joined(fields: list) -> dict:
    """Fields of several pieces joined (those every piece has, with the same components)."""
    first = fields[0]
    return {k: np.concatenate([f[k] for f in fields]) for k in first
            if all(k in f and f[k].shape[1:] == first[k].shape[1:] for f in fields)}


def write_vtu(path, mesh: Mesh, *, point_fields=None, cell_fields=None) -> None:
    """Write ``mesh`` as a VTK XML ``UnstructuredGrid`` of one piece, every array raw appended
    data (``header_type="UInt64"``; points Float64, connectivity Int32 where the indices fit,
    offsets Int64, types UInt8, fields in their own types), the layout :class:`VtuFile` reads
    by cell ranges. Written to a temporary name and renamed when complete. The mesh's cell ids
    go in a ``GlobalCellIds`` array when they are not ``0..n-1``."""
    path = Path(path)
    point_fields = dict(mesh.point_data if point_fields is None else point_fields)
    cell_fields = dict(mesh.cell_data if cell_fields is None else cell_fields)
    if not np.array_equal(mesh.cell_ids, np.arange(mesh.n_cells, dtype=np.uint64)):
        cell_fields["GlobalCellIds"] = mesh.cell_ids.astype(np.int64)
    conn = mesh.connectivity
    conn = conn.astype(np.int32) if mesh.n_points < 2 ** 31 else conn.astype(np.int64)
    names = {v: k for k, v in VTK_TYPES.items()}
    blocks, offset = [], 0

    def array(name, arr, comps=None):
        nonlocal offset
        arr = np.ascontiguousarray(arr)
        arr = arr.astype(arr.dtype.newbyteorder("<"))
        comps = comps or (1 if arr.ndim == 1 else arr.shape[1])
        tag = (f'<DataArray type="{names[arr.dtype.str[1:]]}" Name="{name}" '
               f'NumberOfComponents="{comps}" format="appended" offset="{offset}"/>')
        blocks.append(arr)
        offset += 8 + arr.nbytes
        return tag

    pts = array("Points", mesh.points)
    cells = [array("connectivity", conn), array("offsets", mesh.offsets[1:]),
             array("types", mesh.cell_types)]
    pdata = [array(n, v) for n, v in point_fields.items()]
    cdata = [array(n, v) for n, v in cell_fields.items()]
    head = (f'<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid" version="1.0" '
            f'byte_order="LittleEndian" header_type="UInt64">\n<UnstructuredGrid>\n'
            f'<Piece NumberOfPoints="{mesh.n_points}" NumberOfCells="{mesh.n_cells}">\n'
            f'<PointData>{"".join(pdata)}</PointData>\n<CellData>{"".join(cdata)}</CellData>\n'
            f'<Points>{pts}</Points>\n<Cells>{"".join(cells)}</Cells>\n</Piece>\n'
            f'</UnstructuredGrid>\n<AppendedData encoding="raw">\n_')
    def write(f):
        f.write(head.encode())
        for arr in blocks:
            f.write(np.uint64(arr.nbytes).tobytes())
            f.write(arr.tobytes())
        f.write(b"\n</AppendedData>\n</VTKFile>\n")

    write_file(path, write)
