"""Multi-piece inputs: a .pvtu, a directory of pieces, a glob pattern. A mesh split into pieces
renders the bits of the whole when its global cell ids are kept (consecutive numbering, or
GlobalCellIds arrays)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import pbvr
from pbvr.cli import main
from pbvr.errors import FormatError, OptionError
from pbvr.io.pieces import piece_files, read_multi, read_pieces
from pbvr.mesh import CellType

meshio = pytest.importorskip("meshio")

from shared_data import DATA  # noqa: E402 (the shared datasets)
CAN = DATA / "can_crush" / "can.vtu"

N_PIECES = 16
SIZE = (96, 72)
MESHIO_NAMES = {CellType.TETRA: "tetra", CellType.HEXAHEDRON: "hexahedron"}


def quiet_read(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        return pbvr.read(path, **kw)


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """``(path of the single-piece file, its mesh, its point field, its cell field or None)``:
    the can-crush mesh of the shared data, else the built-in sample split into tetrahedra."""
    if CAN.is_file():
        return CAN, quiet_read(CAN), "VEL:magnitude", "EQPS"
    mesh = pbvr.sample_mesh(tetrahedra=True)
    path = tmp_path_factory.mktemp("whole") / "bluntfin.vtu"
    write_vtu(path, mesh, np.arange(mesh.n_cells))
    return path, quiet_read(path), "density", None


def write_vtu(path, mesh, cells, *, global_ids=None, ghost=None, extra_point_field=False):
    """Cells ``cells`` of ``mesh`` (one cell type) as a .vtu with only the points they use."""
    (ctype,) = set(CellType(int(t)) for t in mesh.cell_types)
    k = ctype.n_nodes
    conn = mesh.connectivity.reshape(-1, k)[cells]
    used, inverse = np.unique(conn, return_inverse=True)
    point_data = {name: arr[used] for name, arr in mesh.point_data.items()}
    if extra_point_field:
        point_data["extra"] = np.zeros(len(used))
    cell_data = {name: [arr[cells]] for name, arr in mesh.cell_data.items()}
    if global_ids is not None:
        cell_data["GlobalCellIds"] = [np.asarray(global_ids, dtype=np.int64)]
    if ghost is not None:
        cell_data["vtkGhostType"] = [np.asarray(ghost, dtype=np.uint8)]
    meshio.write(path, meshio.Mesh(mesh.points[used], [(MESHIO_NAMES[ctype],
                                                        inverse.reshape(-1, k))],
                                   point_data=point_data, cell_data=cell_data))


def write_pvtu(path, sources):
    path.write_text('<?xml version="1.0"?>\n'
                    '<VTKFile type="PUnstructuredGrid" version="0.1" '
                    'byte_order="LittleEndian">\n  <PUnstructuredGrid GhostLevel="0">\n'
                    + "".join(f'    <Piece Source="{s}"/>\n' for s in sources)
                    + "  </PUnstructuredGrid>\n</VTKFile>\n")
    return path


def split(mesh, directory, *, shuffle=False, global_ids=False, seed=5):
    """Write ``mesh`` as N_PIECES contiguous pieces ``piece_0.vtu`` ... (names not zero-padded)
    and ``pieces.pvtu``. ``shuffle``: the pieces lie on disk in a random order (file ``j``
    holds piece ``order[j]``) with their cells permuted."""
    directory.mkdir(parents=True, exist_ok=True)
    bounds = np.linspace(0, mesh.n_cells, N_PIECES + 1).round().astype(int)
    rng = np.random.default_rng(seed)
    order = rng.permutation(N_PIECES) if shuffle else np.arange(N_PIECES)
    names = []
    for j, piece in enumerate(order):
        cells = np.arange(bounds[piece], bounds[piece + 1])
        if shuffle:
            cells = rng.permutation(cells)
        names.append(f"piece_{j}.vtu")
        write_vtu(directory / names[-1], mesh, cells,
                  global_ids=mesh.cell_ids[cells] if global_ids else None)
    return write_pvtu(directory / "pieces.pvtu", names)


def image(mesh, reference, field):
    """The render of ``mesh`` with the seed, camera, particle size and range of ``reference``."""
    tf = pbvr.TransferFunction("viridis", "0:0.02,1:0.3")
    scalar, _ = reference.scalar(field)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        particles = pbvr.sample(mesh, field, tf, repetitions=4, seed=3, size=SIZE,
                                scalar_range=(float(scalar.min()), float(scalar.max())),
                                particle_size=pbvr.default_particle_size(reference, SIZE),
                                unit_distance=pbvr.default_unit_distance(reference))
    return pbvr.render(particles, tf, size=SIZE,
                       camera=pbvr.Camera.default(reference).orbit(30, 20))


def fields(whole):
    return [f for f in whole[2:] if f]


@pytest.fixture(scope="module")
def consecutive(tmp_path_factory, whole):
    return split(whole[1], tmp_path_factory.mktemp("consecutive") / "pieces")


@pytest.fixture(scope="module")
def shuffled(tmp_path_factory, whole):
    return split(whole[1], tmp_path_factory.mktemp("shuffled") / "pieces", shuffle=True,
                 global_ids=True)


# --- the three ways to name pieces give the image of the whole -------------------------------

@pytest.mark.parametrize("form", ["pvtu", "directory", "glob"])
def test_consecutive_numbering_renders_the_whole(whole, consecutive, form):
    spec = {"pvtu": consecutive, "directory": consecutive.parent,
            "glob": consecutive.parent / "piece_*.vtu"}[form]
    mesh = quiet_read(spec)
    reference = whole[1]
    assert mesh.n_cells == reference.n_cells
    np.testing.assert_array_equal(mesh.cell_ids, np.arange(reference.n_cells))
    np.testing.assert_array_equal(mesh.cell_types, reference.cell_types)
    assert mesh.field_names() == reference.field_names()
    lo, hi = mesh.bounds()
    np.testing.assert_array_equal(lo, reference.bounds()[0])
    np.testing.assert_array_equal(hi, reference.bounds()[1])
    for field in fields(whole):
        a, b = image(mesh, reference, field), image(reference, reference, field)
        assert a.max() > 0.05
        assert np.array_equal(a, b), field


def test_directory_and_glob_sort_numbers_by_value(consecutive):
    names = [p.name for p in piece_files(consecutive.parent)]
    assert names == [f"piece_{j}.vtu" for j in range(N_PIECES)]  # piece_2 before piece_10
    assert [p.name for p in piece_files(consecutive.parent / "piece_*.vtu")] == names
    assert [p.name for p in piece_files(consecutive)] == names


@pytest.mark.parametrize("form", ["pvtu", "directory"])
def test_shuffled_pieces_with_global_ids_render_the_whole(whole, shuffled, form):
    mesh = quiet_read(shuffled if form == "pvtu" else shuffled.parent)
    reference = whole[1]
    assert "GlobalCellIds" not in mesh.cell_data  # consumed as ids, not a field
    assert not np.array_equal(mesh.cell_ids, np.arange(reference.n_cells))
    np.testing.assert_array_equal(np.sort(mesh.cell_ids), np.arange(reference.n_cells))
    for field in fields(whole):
        assert np.array_equal(image(mesh, reference, field), image(reference, reference, field))


def test_shuffled_pieces_without_ids_render_another_image(whole, tmp_path):
    """The control: the same shuffled pieces numbered consecutively give other random streams."""
    pvtu = split(whole[1], tmp_path / "p", shuffle=True, global_ids=False)
    mesh = quiet_read(pvtu)
    field = fields(whole)[0]
    assert not np.array_equal(image(mesh, whole[1], field), image(whole[1], whole[1], field))


@pytest.mark.parametrize("name", ["vtkGlobalCellIds", "GlobalElementIds"])
def test_other_global_id_array_names(whole, tmp_path, name):
    mesh = whole[1]
    half = mesh.n_cells // 2
    for j, cells in enumerate((np.arange(half, mesh.n_cells), np.arange(half))):
        path = tmp_path / f"p{j}.vtu"
        write_vtu(path, mesh, cells, global_ids=mesh.cell_ids[cells])
        text = path.read_text(errors="replace")
        assert "GlobalCellIds" in text
        path.write_bytes(path.read_bytes().replace(b'"GlobalCellIds"', f'"{name}"'.encode()))
    joined = quiet_read(tmp_path)
    assert name not in joined.cell_data
    np.testing.assert_array_equal(joined.cell_ids[:mesh.n_cells - half],
                                  np.arange(half, mesh.n_cells))


def test_ghost_cells_are_dropped(whole, tmp_path):
    """Pieces with a layer of ghost copies of their neighbour's cells (vtkGhostType = 1)."""
    mesh = whole[1]
    bounds = np.linspace(0, mesh.n_cells, 5).round().astype(int)
    names = []
    for k in range(4):
        own = np.arange(bounds[k], bounds[k + 1])
        ghosts = np.arange(bounds[(k + 1) % 4], bounds[(k + 1) % 4] + 25)
        cells = np.concatenate([own, ghosts])
        names.append(f"g{k}.vtu")
        write_vtu(tmp_path / names[-1], mesh, cells, global_ids=mesh.cell_ids[cells],
                  ghost=np.r_[np.zeros(len(own)), np.ones(len(ghosts))])
    joined = quiet_read(write_pvtu(tmp_path / "ghosts.pvtu", names))
    assert joined.n_cells == mesh.n_cells and "vtkGhostType" not in joined.cell_data
    field = fields(whole)[0]
    assert np.array_equal(image(joined, mesh, field), image(mesh, mesh, field))


# --- read_pieces: one piece at a time --------------------------------------------------------

def test_read_pieces_yields_pieces_one_at_a_time(whole, consecutive):
    pieces = read_pieces(consecutive, warn=False)
    assert iter(pieces) is pieces  # a generator, not a list
    first = next(pieces)
    assert first.source == str(consecutive.parent / "piece_0.vtu")
    assert first.cell_ids[0] == 0 and first.n_cells < whole[1].n_cells
    rest = list(pieces)
    assert len(rest) == N_PIECES - 1
    ids = np.concatenate([first.cell_ids] + [p.cell_ids for p in rest])
    np.testing.assert_array_equal(ids, np.arange(whole[1].n_cells))
    assert all(p.field_names() == first.field_names() for p in rest)
    # Points are not merged: the pieces together hold the interface points more than once.
    assert sum(p.n_points for p in [first] + rest) > whole[1].n_points


def test_read_multi_is_what_read_gives(consecutive):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        a, b = read_multi(consecutive), pbvr.read(consecutive)
    np.testing.assert_array_equal(a.connectivity, b.connectivity)
    np.testing.assert_array_equal(a.points, b.points)
    assert a.source == b.source == str(consecutive)


def test_read_warns_once_for_all_pieces(tmp_path, small_tet_mesh):
    for j in range(3):
        m = meshio.Mesh(small_tet_mesh.points, [("tetra", small_tet_mesh.connectivity.reshape(
            -1, 4)[j * 10:(j + 1) * 10]), ("triangle", np.array([[0, 1, 2]]))])
        meshio.write(tmp_path / f"t{j}.vtu", m)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        mesh = pbvr.read(tmp_path)
    assert mesh.n_cells == 30 and mesh.skipped == {"triangle": 3}
    messages = [str(w.message) for w in caught if issubclass(w.category, pbvr.PbvrWarning)]
    assert len(messages) == 1 and "3 cells" in messages[0]


# --- the command line ------------------------------------------------------------------------

def run_cli(capfd, *argv):
    try:
        status = main([str(a) for a in argv])
    except SystemExit as e:
        status = e.code
    out, err = capfd.readouterr()
    return status, out, err


def test_cli_renders_a_pvtu_like_the_whole(capfd, tmp_path, whole, consecutive, shuffled):
    common = ("--size", "64x48", "--repetitions", "4", "--seed", "2", "-q")
    outputs = {}
    for name, spec in (("whole", whole[0]), ("pvtu", consecutive), ("shuffled", shuffled),
                       ("glob", consecutive.parent / "piece_*.vtu")):
        out = tmp_path / f"{name}.png"
        status, stdout, stderr = run_cli(capfd, "render", spec, *common, "-o", out)
        assert status == 0, stderr
        assert "Traceback" not in stderr
        outputs[name] = out.read_bytes()
    assert outputs["pvtu"] == outputs["whole"]
    assert outputs["shuffled"] == outputs["whole"]
    assert outputs["glob"] == outputs["whole"]
    status, stdout, _ = run_cli(capfd, "info", consecutive)
    assert status == 0 and f"cells: {whole[1].n_cells:,}" in stdout


# --- errors ----------------------------------------------------------------------------------

def raises(spec, *needles, **kw):
    with pytest.raises(FormatError) as info:
        quiet_read(spec, **kw)
    message = str(info.value)
    assert "\n" not in message
    for needle in needles:
        assert str(needle) in message, (needle, message)
    return message


@pytest.fixture
def two_pieces(whole, tmp_path):
    """Two small pieces (the first 200 cells of the mesh) in a directory of their own."""
    mesh = whole[1]
    write_vtu(tmp_path / "a.vtu", mesh, np.arange(100))
    write_vtu(tmp_path / "b.vtu", mesh, np.arange(100, 200))
    return tmp_path


def test_missing_piece_file(two_pieces):
    pvtu = write_pvtu(two_pieces / "m.pvtu", ["a.vtu", "nothere.vtu"])
    raises(pvtu, pvtu, "piece 1", "nothere.vtu", "no such file")


def test_missing_pvtu(tmp_path):
    raises(tmp_path / "none.pvtu", "none.pvtu", "no such file")


def test_piece_with_other_fields(whole, two_pieces):
    write_vtu(two_pieces / "b.vtu", whole[1], np.arange(5), extra_point_field=True)
    pvtu = write_pvtu(two_pieces / "f.pvtu", ["a.vtu", "b.vtu"])
    raises(pvtu, pvtu, "b.vtu", "'extra'")
    raises(two_pieces, "b.vtu", "'extra'")


@pytest.mark.parametrize("text, needle", [
    ("<VTKFile type='PUnstructuredGrid'><PUnstructuredGrid>", "XML"),
    ("not xml at all", "XML"),
    ("<VTKFile type='PPolyData'><PPolyData/></VTKFile>", "PPolyData"),
    ("<VTKFile type='PUnstructuredGrid'><PUnstructuredGrid/></VTKFile>", "no <Piece>"),
    ("<VTKFile type='PUnstructuredGrid'><PUnstructuredGrid><Piece/></PUnstructuredGrid>"
     "</VTKFile>", "Source"),
])
def test_bad_pvtu(tmp_path, text, needle):
    pvtu = tmp_path / "bad.pvtu"
    pvtu.write_text(text)
    raises(pvtu, pvtu, needle)


def test_corrupt_piece_names_pvtu_and_piece(two_pieces):
    (two_pieces / "b.vtu").write_bytes((two_pieces / "b.vtu").read_bytes()[:700])
    pvtu = write_pvtu(two_pieces / "c.pvtu", ["a.vtu", "b.vtu"])
    raises(pvtu, pvtu, "piece 1", "b.vtu")


def test_global_ids_in_some_pieces_only(whole, two_pieces):
    write_vtu(two_pieces / "b.vtu", whole[1], np.arange(3), global_ids=[7, 8, 9])
    raises(two_pieces, "b.vtu", "GlobalCellIds")


def test_repeated_global_ids(whole, two_pieces):
    mesh = whole[1]
    write_vtu(two_pieces / "a.vtu", mesh, np.arange(4), global_ids=[0, 1, 2, 3])
    write_vtu(two_pieces / "b.vtu", mesh, np.arange(4, 8), global_ids=[3, 4, 5, 6])
    raises(two_pieces, "1 cells", "id 3", "unique")


def test_negative_global_ids(whole, two_pieces):
    mesh = whole[1]
    write_vtu(two_pieces / "a.vtu", mesh, np.arange(2), global_ids=[0, -1])
    (two_pieces / "b.vtu").unlink()
    raises(two_pieces, "a.vtu", "negative")


def test_empty_directory_and_unmatched_glob(tmp_path):
    raises(tmp_path, tmp_path, "no mesh files")
    raises(tmp_path / "out_*.vtu", "out_*.vtu", "matches no files")
    (tmp_path / "notes.txt").write_text("x")
    raises(tmp_path / "*.txt", "none a mesh file")


def test_plot3d_options_refused(consecutive):
    with pytest.raises(OptionError):
        pbvr.read(consecutive, tetrahedra=True)


def test_cli_missing_piece_is_one_line(capfd, two_pieces):
    pvtu = write_pvtu(two_pieces / "m.pvtu", ["a.vtu", "gone.vtu"])
    status, _, err = run_cli(capfd, "render", pvtu, "-o", two_pieces / "x.png", "-q")
    assert status == 1
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("pbvr: error: ")
    assert str(pvtu) in lines[0] and "gone.vtu" in lines[0]


# --- sampling piece by piece ------------------------------------------------------------------

def test_sampling_piece_by_piece_gives_the_particles_of_the_whole(whole, shuffled):
    """pbvr.sample_pieces holds one piece at a time and gives, member by member, the same set
    of particles as sampling the joined mesh, hence the same image, bit for bit."""
    field = fields(whole)[0]
    tf = pbvr.TransferFunction("viridis", "0:0.02,1:0.3")
    kw = dict(repetitions=5, seed=7, size=SIZE)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        joined = pbvr.sample(whole[1], field, tf, **kw)
        pieces = pbvr.sample_pieces(lambda: pbvr.read_pieces(shuffled), field, tf, **kw)
    assert pieces.options["pieces"] == N_PIECES
    np.testing.assert_array_equal(pieces.member_offsets, joined.member_offsets)
    assert pieces.sigma == joined.sigma and pieces.scalar_range == joined.scalar_range

    def rows(p, m):
        r = p.member(m)
        table = np.column_stack([p.positions[r].view(np.uint32), p.scalars[r].view(np.uint32),
                                 p.normal_codes[r]])
        return table[np.lexsort(table.T[::-1])]

    for m in range(5):
        np.testing.assert_array_equal(rows(pieces, m), rows(joined, m))
    cam = pbvr.Camera.default(whole[1]).orbit(30, 20)
    np.testing.assert_array_equal(pbvr.render(pieces, tf, camera=cam, size=SIZE),
                                  pbvr.render(joined, tf, camera=cam, size=SIZE))


def test_clipped_and_coloured_pieces_give_the_particles_of_the_whole(whole, shuffled, capfd, tmp_path):
    """A clip plane and a colour field (its range taken over every piece) piece by piece: the
    particles and colour values of the joined mesh, member by member, and the same image
    through the command line."""
    field = fields(whole)[0]
    mesh = whole[1]
    other = next(n for n in mesh.field_names() if n != field.split(":")[0] and
                 np.ptp(mesh.scalar(n)[0]) > 0)
    lo, hi = mesh.bounds()
    centre = [(a + b) / 2 for a, b in zip(lo, hi)]
    clip = pbvr.Clip(planes=[(centre, (1.0, 0.2, 0.0))])
    tf = pbvr.TransferFunction("viridis", "0:0.02,1:0.3")
    kw = dict(repetitions=4, seed=3, size=SIZE, clip=clip, colour_field=other)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        joined = pbvr.sample(mesh, field, tf, **kw)
        pieces = pbvr.sample_pieces(lambda: pbvr.read_pieces(shuffled), field, tf, **kw)
    assert pieces.colour_range == joined.colour_range and pieces.colour_scalars is not None
    np.testing.assert_array_equal(pieces.member_offsets, joined.member_offsets)

    def rows(p, m):
        r = p.member(m)
        t = np.column_stack([p.positions[r].view(np.uint32), p.scalars[r].view(np.uint32),
                             p.normal_codes[r], p.colour_scalars[r].view(np.uint32)])
        return t[np.lexsort(t.T[::-1])]

    for m in range(4):
        np.testing.assert_array_equal(rows(pieces, m), rows(joined, m))
    opts = ("--size", "64x48", "--repetitions", "4", "--seed", "2", "-q", "--field", field,
            "--color-field", other, "--clip-plane=" + ",".join(map(str, [*centre, 1, 0.2, 0])))
    images = []
    for name, spec in (("whole", whole[0]), ("shuffled", shuffled)):
        out = tmp_path / f"{name}.npy"
        status, _, err = run_cli(capfd, "render", spec, *opts, "-o", out)
        assert status == 0, err
        images.append(np.load(out))
    np.testing.assert_array_equal(images[1], images[0])
