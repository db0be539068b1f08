"""The inputs of the images in docs/formats/ (one per format family), written by
:func:`write_inputs` from the shared can-crush mesh (Exodus, gmsh, .pvd, .vtm) and the test
cases of the CGNS and OpenFOAM readers; README.md's reader table gives the command of each
image. The test checks that every input reads as the images show."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

import pbvr

from shared_data import DATA  # noqa: E402 (the shared datasets)

CAN = DATA / "can_crush" / "can.vtu"


def write_inputs(out) -> dict:
    """The image inputs written into directory ``out``: ``{family: path}``."""
    import meshio

    sys.path.insert(0, str(Path(__file__).parent))
    from test_cgns import write_case as write_cgns
    from test_openfoam import write_case as write_foam

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    m = pbvr.read(CAN)
    cells = [("hexahedron", m.connectivity.reshape(-1, 8))]
    eqps = {"EQPS": [m.cell_data["EQPS"]]}
    meshio.write(out / "can.exo", meshio.Mesh(
        m.points, cells,
        point_data={"DISPL_magnitude": np.linalg.norm(m.point_data["DISPL"], axis=1)}))
    meshio.write(out / "can.msh", meshio.Mesh(m.points, cells, cell_data=eqps,
                                              point_data={"DISPL": m.point_data["DISPL"]}),
                 file_format="gmsh22", binary=True)
    shutil.copy(CAN, out / "can.vtu")
    (out / "can.pvd").write_text('<VTKFile type="Collection" version="0.1"><Collection>'
                                 '<DataSet timestep="0" part="0" file="can.vtu"/>'
                                 '</Collection></VTKFile>\n')
    (out / "can.vtm").write_text('<VTKFile type="vtkMultiBlockDataSet" version="1.0">'
                                 '<vtkMultiBlockDataSet><DataSet index="0" name="can" '
                                 'file="can.vtu"/></vtkMultiBlockDataSet></VTKFile>\n')
    write_cgns(out / "case.cgns")
    if not (out / "foam").exists():
        (out / "foam").mkdir()
        write_foam(out / "foam")
    return {"exodus": out / "can.exo", "gmsh": out / "can.msh", "cgns": out / "case.cgns",
            "pvd": out / "can.pvd", "vtm": out / "can.vtm",
            "openfoam": out / "foam" / "case.foam"}


@pytest.mark.skipif(not CAN.is_file(), reason="the shared can-crush mesh is not there")
@pytest.mark.filterwarnings("ignore:.*skipped 3 cells of types:pbvr.PbvrWarning")
def test_image_inputs_read(tmp_path):
    pytest.importorskip("meshio", reason="meshio writes the Exodus and gmsh inputs")
    pytest.importorskip("h5py", reason="the CGNS input needs h5py")
    paths = write_inputs(tmp_path)
    cells = {name: pbvr.read(path).n_cells for name, path in paths.items()}
    assert cells == {"exodus": 4800, "gmsh": 4800, "cgns": 11, "pvd": 4800, "vtm": 4800,
                     "openfoam": 45}
    can = pbvr.read(CAN)
    np.testing.assert_allclose(pbvr.read(paths["gmsh"]).cell_data["EQPS"],
                               can.cell_data["EQPS"])
    np.testing.assert_allclose(pbvr.read(paths["exodus"]).point_data["DISPL_magnitude"],
                               np.linalg.norm(can.point_data["DISPL"], axis=1))


def test_images_are_small():
    images = sorted((Path(__file__).resolve().parents[1] / "docs" / "formats").glob("*.png"))
    assert {p.stem for p in images} >= {"exodus", "gmsh", "cgns", "pvd", "vtm", "openfoam"}
    for p in images:
        assert p.stat().st_size < 60_000, p
        assert p.read_bytes()[16:24] == (256).to_bytes(4, "big") + (192).to_bytes(4, "big")


def readme_image_commands() -> dict:
    """``{family: argv}`` of README.md's reader table: ``pbvr render ... -o docs/formats/X.png``,
    ``$O`` expanded, the input directory ``/tmp/fmt`` left to the caller."""
    import re
    import shlex

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    o = re.search(r'`O="([^"]+)"`', text).group(1)
    out = {}
    for cmd in re.findall(r"`(pbvr render /tmp/fmt/[^`]+ -o docs/formats/\w+\.png)`", text):
        argv = shlex.split(cmd.replace("$O", o))[1:]
        out[Path(argv[-1]).stem] = argv
    return out


@pytest.mark.filterwarnings("ignore:.*skipped 3 cells of types:pbvr.PbvrWarning")
def test_the_images_are_what_the_readme_commands_make(tmp_path, capfd):
    # Each image of docs/formats/ is the one its README command renders, bit for bit (those of
    # the can-crush mesh where the shared data is there).
    pytest.importorskip("meshio", reason="meshio writes the Exodus and gmsh inputs")
    pytest.importorskip("h5py", reason="the CGNS input needs h5py")
    from PIL import Image

    from pbvr.cli import main

    commands = readme_image_commands()
    assert set(commands) == {"exodus", "gmsh", "cgns", "pvd", "vtm", "openfoam"}
    if CAN.is_file():
        write_inputs(tmp_path / "fmt")
    else:
        sys.path.insert(0, str(Path(__file__).parent))
        from test_cgns import write_case as write_cgns
        from test_openfoam import write_case as write_foam

        (tmp_path / "fmt" / "foam").mkdir(parents=True)
        write_cgns(tmp_path / "fmt" / "case.cgns")
        write_foam(tmp_path / "fmt" / "foam")
    docs = Path(__file__).resolve().parents[1] / "docs" / "formats"
    checked = 0
    for name, argv in commands.items():
        argv = [a.replace("/tmp/fmt", str(tmp_path / "fmt")) for a in argv[:-1]] + [str(tmp_path / f"{name}.png")]
        if not Path(argv[1]).exists():
            continue  # (the can-crush inputs, without the shared data)
        assert main(argv + ["-q"]) == 0, capfd.readouterr().err
        made = np.asarray(Image.open(tmp_path / f"{name}.png"))
        assert np.array_equal(made, np.asarray(Image.open(docs / f"{name}.png"))), name
        checked += 1
    assert checked >= 2
