"""CGNS files of the ADF flavour (pbvr.io.adf): the node tree of files written by the CGNS
library's ADF core in its three on-disk forms (tests/data/adf/README.md), and CGNS files
converted by hdf2adf read as their HDF5 originals; damaged files are one-line errors."""

from __future__ import annotations

import shutil
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest

import pbvr
from pbvr.errors import FormatError, PbvrError
from pbvr.io.adf import AdfFile, is_adf

DATA = Path(__file__).parent / "data" / "adf"


def by_name(node):
    return {c.name: c for c in node.children()}


@pytest.mark.parametrize("name", ["little", "big", "legacy"])
def test_the_node_tree_of_each_adf_form(name):
    f = AdfFile(DATA / f"{name}.adf")
    assert f.legacy == (name == "legacy") and f.order == (">" if name == "big" else "<")
    top = [c.name for c in f.root.children()]
    assert top == ["Base"] + [f"Child{k:02d}" for k in range(10)] + ["Empty", "LinkExt", "LinkInt"]
    base = by_name(f.root)["Base"]
    assert base.label == "CGNSBase_t"
    np.testing.assert_array_equal(base.values(), [3, 3])
    kids = by_name(base)
    assert list(kids) == ["Coords", "Str", "Big", "Grow", "Spacer1", "Spacer2", "Cplx"]
    coords = kids["Coords"].values()
    # Dimensions (3, 2) in Fortran order come back reversed, as HDF5 holds them.
    assert coords.dtype == np.float64 and coords.shape == (2, 3)
    np.testing.assert_array_equal(coords, [[1, 2, 3], [4, 5, 6]])
    assert kids["Str"].values().dtype == np.int8
    assert kids["Str"].values().tobytes() == b"Hello"
    big = kids["Big"].values()
    assert big.dtype == np.int64 and big.tolist() == [-1, 1 << 40, 7]
    grow = kids["Grow"]
    assert grow.n_chunks > 1  # written three times, larger each time
    np.testing.assert_array_equal(grow.values(), np.arange(3000, dtype=np.float32))
    if name != "big":  # (the library stores a big-endian file's complex values swapped whole)
        np.testing.assert_array_equal(kids["Cplx"].values(), [1.5 - 2.5j, 3 + 4j])
    assert by_name(f.root)["Empty"].values() is None
    # A link within the file stands for its target; one to a missing file is one line.
    np.testing.assert_array_equal(by_name(f.root)["LinkInt"].values(), coords)
    with pytest.raises(FormatError, match="a link names 'other.cgns', which is not a file"):
        by_name(f.root)["LinkExt"].values()


@pytest.mark.parametrize("name", ["mixed", "steps", "poly"])
def test_adf_cgns_files_read_as_their_hdf5_originals(tmp_path, name):
    pytest.importorskip("h5py")
    import test_cgns as T

    original = tmp_path / f"{name}.cgns"
    {"mixed": lambda p: T.write_case(p), "steps": lambda p: T.write_case(p, steps=[0.0, 0.5, 1.0]),
     "poly": lambda p: T.write_polyhedral(p)}[name](original)
    adf = DATA / f"{name}.cgns"
    assert is_adf(adf) and not is_adf(original)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        for step in ([None] if name != "steps" else [0, 1, 2]):
            a, b = pbvr.read(original, time_step=step), pbvr.read(adf, time_step=step)
            for attr in ("points", "cell_types", "offsets", "connectivity", "cell_ids"):
                np.testing.assert_array_equal(getattr(b, attr), getattr(a, attr), err_msg=attr)
            assert set(b.point_data) == set(a.point_data) and set(b.cell_data) == set(a.cell_data)
            for k in a.point_data:
                np.testing.assert_array_equal(b.point_data[k], a.point_data[k], err_msg=k)
            for k in a.cell_data:
                np.testing.assert_array_equal(b.cell_data[k], a.cell_data[k], err_msg=k)
            assert b.metadata == a.metadata
    assert pbvr.io.time_steps(adf) == pbvr.io.time_steps(original)


def test_hdf2adf_conversions_match_the_files_kept(tmp_path):
    """Where the CGNS tools are installed: today's helpers' files, converted again, read as
    the kept ADF files do (so those stay what the helpers write)."""
    tool = shutil.which("hdf2adf")
    if tool is None:
        pytest.skip("no hdf2adf (apt-get install cgns-convert)")
    pytest.importorskip("h5py")
    import test_cgns as T

    src, out = tmp_path / "mixed.cgns", tmp_path / "mixed_adf.cgns"
    T.write_case(src)
    subprocess.run([tool, str(src), str(out)], check=True, capture_output=True, timeout=120)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        a, b = pbvr.read(out), pbvr.read(DATA / "mixed.cgns")
    np.testing.assert_array_equal(a.connectivity, b.connectivity)
    np.testing.assert_array_equal(a.point_data["Pressure"], b.point_data["Pressure"])


def test_damaged_adf_files_are_one_line_errors(tmp_path):
    """Random damage to an ADF CGNS file (bytes changed, the file cut short): a one-line
    error or a mesh, never a traceback or a hang."""
    clean = (DATA / "mixed.cgns").read_bytes()
    rng = np.random.default_rng(7)
    path = tmp_path / "damaged.cgns"
    outcomes = {"error": 0, "read": 0}
    for trial in range(300):
        data = bytearray(clean)
        if trial % 10 == 0:
            data = data[:int(rng.integers(0, len(data)))]
        else:
            for _ in range(int(rng.integers(1, 8))):
                k = int(rng.integers(0, len(data)))
                data[k] = int(rng.integers(0, 256)) if trial % 2 else \
                    ord(rng.choice(list("0123456789ABCDEF ")))
        path.write_bytes(bytes(data))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", pbvr.PbvrWarning)
                pbvr.read(path)
            outcomes["read"] += 1
        except PbvrError as e:
            assert "\n" not in str(e), e
            outcomes["error"] += 1
    assert outcomes["error"] > 50, outcomes
    with pytest.raises(FormatError, match="shorter than an ADF file header|not a CGNS file"):
        path.write_bytes(clean[:100])
        pbvr.read(path)


def _links_file(path, texts):
    """A B-version ADF file whose root holds the link nodes ``L0, L1, ...`` with the link
    texts ``texts`` (``FILE>PATH``), laid out as the ADF core lays out nodes, tables and data
    chunks (pbvr.io.adf's docstring)."""
    import struct

    def ptr(pos):
        return struct.pack("<QI", pos // 4096, pos % 4096)

    head = bytearray(186)
    head[4:24], head[24:28] = b"ADF Database Version", b" B02"
    for tag, at in ((b"AdF0", 32), (b"AdF1", 64), (b"AdF2", 96), (b"AdF3", 102), (b"AdF4", 130),
                    (b"AdF5", 182)):
        head[at:at + 4] = tag
    head[100:101] = b"L"
    head[106:130] = b"010204080408080808080808"
    blank = struct.pack("<QI", 0, 4096)

    def node(name, label, children, table, kind, dims, chunks, data):
        raw = bytearray(246)
        raw[0:4], raw[242:246] = b"NoDe", b"TaiL"
        raw[4:36], raw[36:68] = name.ljust(32).encode(), label.ljust(32).encode()
        raw[68:76] = raw[76:84] = b"%08X" % children
        raw[84:96], raw[96:128] = table, kind.ljust(32).encode()
        raw[128:130] = b"%02X" % len(dims)
        raw[130:226] = np.array(dims + [0] * (12 - len(dims)), "<u8").tobytes()
        raw[226:230], raw[230:242] = b"%04X" % chunks, data
        return raw

    out = bytearray(head) + bytearray(4096 - len(head))

    def put(b):
        at = len(out)
        out.extend(b)
        return at

    kids = []
    for i, text in enumerate(texts):
        raw = text.encode()
        at = len(out)
        put(b"DaTa" + ptr(at + 16 + len(raw)) + raw + b"dEnD")
        kids.append((f"L{i}", put(node(f"L{i}", "", 0, blank, "LK", [len(raw)], 1, ptr(at)))))
    table_at = len(out)
    put(b"SNTb" + ptr(table_at + 16 + 44 * len(kids))
        + b"".join(n.ljust(32).encode() + ptr(a) for n, a in kids) + b"snTE")
    root = put(node("ADF MotherNode", "Root Node of ADF File", len(kids), ptr(table_at), "MT", [],
                    0, blank))
    out[134:146] = ptr(root)
    path.write_bytes(bytes(out))


def test_links_are_followed_once_and_cycles_end(tmp_path):
    """Links naming links twice over (L_i -> /L_{i+1}/L_{i+1}, 40 deep) resolve in one walk
    (each link followed once: walked path by path they would take 2^40 steps); a link to
    itself is a one-line error; a link's label is its target's (the ADF core writes links
    unlabelled)."""
    n = 40
    path = tmp_path / "dag.adf"
    _links_file(path, [f">/L{i + 1}/L{i + 1}" for i in range(n)] + [">"])
    f = AdfFile(path)
    assert by_name(f.root)["L0"]._resolved().name == "ADF MotherNode"
    _links_file(path, [">/L0"])
    with pytest.raises(FormatError, match="leads back to itself"):
        by_name(AdfFile(path).root)["L0"].values()
    little = AdfFile(DATA / "little.adf")
    link = by_name(little.root)["LinkInt"]
    assert link.label == "" and link.target_label == "DataArray_t"


def adf_copy(src, dst):
    """The CGNS/HDF5 file ``src`` (as tests/test_cgns.py writes them) written to ``dst`` in the
    ADF form ``B02`` IEEE little-endian, laid out as the ADF core lays out nodes, sub-node
    tables and data chunks (pbvr.io.adf's docstring): each node's children first, then its
    table, then the node; dimensions in Fortran order (the HDF5 shape reversed)."""
    import struct

    import h5py

    def ptr(pos):
        return struct.pack("<QI", pos // 4096, pos % 4096)

    blank = struct.pack("<QI", 0, 4096)
    head = bytearray(186)
    head[4:24], head[24:28] = b"ADF Database Version", b" B02"
    for tag, at in ((b"AdF0", 32), (b"AdF1", 64), (b"AdF2", 96), (b"AdF3", 102), (b"AdF4", 130),
                    (b"AdF5", 182)):
        head[at:at + 4] = tag
    head[100:101] = b"L"
    head[106:130] = b"010204080408080808080808"
    out = bytearray(head) + bytearray(4096 - len(head))
    kinds = {"C1": "<i1", "I4": "<i4", "I8": "<i8", "R4": "<f4", "R8": "<f8"}

    def text(attrs, key, default):
        v = attrs.get(key)
        return bytes(v).split(b"\0", 1)[0].decode() if v is not None else default

    def write(group, name, label):
        kids = [(text(group[k].attrs, "name", k), write(group[k], text(group[k].attrs, "name", k),
                                                        text(group[k].attrs, "label", "")))
                for k in group if not k.startswith(" ") and hasattr(group[k], "keys")]
        table = blank
        if kids:
            at = len(out)
            out.extend(b"SNTb" + ptr(at + 16 + 44 * len(kids))
                       + b"".join(n.ljust(32).encode() + ptr(a) for n, a in kids) + b"snTE")
            table = ptr(at)
        kind, dims, data = "MT", [], blank
        ds = group.get(" data")
        if ds is not None:
            kind = text(group.attrs, "type", "MT")
            arr = np.asarray(ds[()]).astype(kinds[kind])
            dims = list(arr.shape[::-1])
            raw = arr.tobytes()
            at = len(out)
            out.extend(b"DaTa" + ptr(at + 16 + len(raw)) + raw + b"dEnD")
            data = ptr(at)
        node = bytearray(246)
        node[0:4], node[242:246] = b"NoDe", b"TaiL"
        node[4:36], node[36:68] = name.ljust(32).encode(), label.ljust(32).encode()
        node[68:76] = node[76:84] = b"%08X" % len(kids)
        node[84:96], node[96:128] = table, kind.ljust(32).encode()
        node[128:130] = b"%02X" % len(dims)
        node[130:226] = np.array(dims + [0] * (12 - len(dims)), "<u8").tobytes()
        node[226:230], node[230:242] = (b"0001", data) if ds is not None else (b"0000", blank)
        at = len(out)
        out.extend(node)
        return at

    with h5py.File(src, "r") as f:
        root = write(f, "ADF MotherNode", "Root Node of ADF File")
    out[134:146] = ptr(root)
    Path(dst).write_bytes(bytes(out))


def test_the_adf_copy_of_a_case_reads_as_the_case(tmp_path):
    """The writer above against the files the CGNS library converted: its copy of the
    helpers' case reads as the kept ADF file does."""
    pytest.importorskip("h5py")
    import test_cgns as T

    src, dst = tmp_path / "steps.cgns", tmp_path / "steps_adf.cgns"
    T.write_case(src, steps=[0.0, 0.5, 1.0])
    adf_copy(src, dst)
    assert is_adf(dst)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        for step in (0, 2):
            a, b = pbvr.read(DATA / "steps.cgns", time_step=step), pbvr.read(dst, time_step=step)
            np.testing.assert_array_equal(a.connectivity, b.connectivity)
            np.testing.assert_array_equal(a.points, b.points)
            for k in a.point_data:
                np.testing.assert_array_equal(b.point_data[k], a.point_data[k], err_msg=k)
            for k in a.cell_data:
                np.testing.assert_array_equal(b.cell_data[k], a.cell_data[k], err_msg=k)
            assert b.metadata == a.metadata
