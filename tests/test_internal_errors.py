"""Damaged inputs that had ended pbvr with an internal error (exit 70) give one line and a
plain failing exit, or render: coordinates corrupted to 1.7e149 (the particle budget's bound
overflowed), a raw-appended .vtu whose cell offsets were flipped, read whole, in ranges of
cells and as a piece of a .pvtu (np.repeat of negative sizes)."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

import pbvr
from conftest import BOX_DIMS, box_points, smooth_field
from pbvr.cli import main
from pbvr.io.structured import structured_hexahedra
from pbvr.mesh import CellType

CAN = Path("/work/shared/data/can_crush/can.vtu")
if not CAN.exists():
    CAN = Path(__file__).resolve().parents[2] / "shared" / "data" / "can_crush" / "can.vtu"


def run(capfd, *argv):
    status = main([str(a) for a in argv])
    return status, capfd.readouterr().err


def corrupt_box(value=1.7e149):
    points = box_points()
    points[0] = value
    return pbvr.Mesh.from_blocks(points, [(CellType.HEXAHEDRON, structured_hexahedra(*BOX_DIMS))],
                                 point_data={"f": smooth_field(box_points())}, source="corrupt")


def test_the_particle_budget_of_huge_coordinates_is_judged_not_overflowed():
    from pbvr import api, defaults

    mesh = corrupt_box()
    tf = pbvr.TransferFunction("viridis", "0:0.5,1:0.5")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        particles = pbvr.sample(mesh, "f", tf, repetitions=2, size=(32, 32))
    assert len(particles) >= 0
    # The bound is the closed form volume * rho_max (where it does not overflow): a limit
    # just under it refuses (with the estimate deciding), a limit at it accepts without.
    box = pbvr.Mesh.from_blocks(box_points(), [(CellType.HEXAHEDRON, structured_hexahedra(*BOX_DIMS))],
                                point_data={"f": smooth_field(box_points())}, source="box")
    sigma, dt = 0.05, 0.2
    alpha = float(np.max(tf.opacity_table))
    lo, hi = box.bounds()
    volume = float(np.prod(np.subtract(hi, lo)))
    bound = 3 * volume * min(-np.log1p(-alpha) / (dt * sigma**2), 1 / sigma**3)
    api.check_particle_budget(box, "f", tf, (0.0, 1.0), sigma, dt, 3, max_particles=int(bound) + 1)
    estimate = api.estimate_particles(box, "f", tf, scalar_range=(0.0, 1.0), repetitions=3,
                                      particle_size=sigma, unit_distance=dt)
    with pytest.raises(pbvr.OptionError, match="particles"):
        api.check_particle_budget(box, "f", tf, (0.0, 1.0), sigma, dt, 3,
                                  max_particles=int(estimate * 0.5))
    # A tiny particle size (its cube underflows) and a huge one (it overflows): judged.
    for s in (1e-120, 1e120):
        try:
            api.check_particle_budget(mesh, "f", tf, (0.0, 1.0), s, dt, 2)
        except pbvr.PbvrError as e:
            assert "particles" in str(e)
    assert defaults.max_particles() > 0


def test_huge_coordinates_render_or_refuse_in_one_line(tmp_path, capfd):
    meshio = pytest.importorskip("meshio")
    mesh = corrupt_box()
    path = tmp_path / "corrupt.vtu"
    meshio.write(path, meshio.Mesh(mesh.points, [("hexahedron", structured_hexahedra(*BOX_DIMS))],
                                   point_data={"f": smooth_field(box_points())}))
    for argv in (["render", path, "-o", tmp_path / "c.png", "--size", "32x32", "--repetitions", "2", "-q"],
                 ["sample", path, "-o", tmp_path / "c.pbvr", "--repetitions", "2", "-q"],
                 ["info", path]):
        status, err = run(capfd, *argv)
        assert status != 70 and "internal error" not in err, err
        assert status == 0 or err.count("\n") == 1, err


def flipped_copy(directory: Path) -> tuple:
    """can.vtu with cell 2000's offset negated and cell 10 made a triangle (skipped, so that
    the reads take their paths for files with skipped cells), and a .pvtu of it after an
    intact piece."""
    data = bytearray(CAN.read_bytes())
    under = data.index(b"_", data.index(b"<AppendedData")) + 1
    lines = bytes(data[:under]).split(b"\n")

    def offset_of(name):
        line = next(l for l in lines if f'Name="{name}"'.encode() in l)
        return under + int(line.split(b'offset="')[1].split(b'"')[0]) + 8  # UInt64 header

    at = offset_of("offsets")
    ends = np.frombuffer(bytes(data[at:at + 8 * 4800]), "<i8").copy()
    ends[2000] = -ends[2000]
    data[at:at + 8 * 4800] = ends.tobytes()
    data[offset_of("types") + 10] = 5
    shutil.copy(CAN, directory / "intact.vtu")
    (directory / "flipped.vtu").write_bytes(bytes(data))
    pvtu = directory / "pieces.pvtu"
    pvtu.write_text('<?xml version="1.0"?>\n<VTKFile type="PUnstructuredGrid" version="0.1" '
                    'byte_order="LittleEndian">\n  <PUnstructuredGrid GhostLevel="0">\n'
                    '    <Piece Source="intact.vtu"/>\n    <Piece Source="flipped.vtu"/>\n'
                    '  </PUnstructuredGrid>\n</VTKFile>\n')
    return directory / "flipped.vtu", pvtu


@pytest.mark.skipif(not CAN.exists(), reason="shared data sets not present")
def test_flipped_cell_offsets_are_one_message_in_every_path(tmp_path, capfd):
    vtu, pvtu = flipped_copy(tmp_path)
    fast = ["--size", "32x32", "--repetitions", "2", "-q"]
    for path in (vtu, pvtu):
        for argv in (["info", path], ["render", path, "-o", tmp_path / "o.png", *fast],
                     ["render", path, "--chunk-cells", "1000", "-o", tmp_path / "o.png", *fast],
                     ["sample", path, "-o", tmp_path / "o.pbvr", "--repetitions", "2", "-q"]):
            status, err = run(capfd, *argv)
            lines = [l for l in err.splitlines() if "warning" not in l]
            assert status not in (0, 70) and len(lines) == 1, err
            assert "cell offsets are not non-decreasing" in lines[0] and str(vtu) in lines[0], err
    assert not (tmp_path / "o.png").exists() and not (tmp_path / "o.pbvr").exists()


def test_a_reference_image_beyond_memory_is_refused_in_one_line(tmp_path):
    """`pbvr reference --size 16000x16000` under `ulimit -v 2000000` had ended with the core's
    allocation abort (exit 134): the image alone (held twice, 24 bytes a pixel) is refused."""
    import subprocess
    import sys

    out = tmp_path / "r.png"
    code = (f"import resource, sys; resource.setrlimit(resource.RLIMIT_AS, ({2_000_000 * 1024}, "
            f"{2_000_000 * 1024})); from pbvr.cli import main; "
            f"sys.exit(main(['reference', '--size', '16000x16000', '-o', {str(out)!r}, '-q']))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 1, done.stderr[-500:]
    assert done.stderr.count("\n") == 1 and "16000x16000 reference image needs" in done.stderr
    assert not out.exists()
