"""The VTK side of the benchmarks that compare against VTK (bench/vtk_crosscheck.py,
bench/paper_tables.py): the transfer function and camera as VTK takes them, and one offscreen render.

This module is imported by the child scripts those benchmarks run in a separate interpreter
that has ``vtk`` (VTK is not a pbvr dependency); pbvr's own interpreter never imports it.

Transfer function: pbvr's tables have N entries at ``s_i = smin + i / (N - 1) (smax - smin)``;
VTK's unstructured integrators read the scalar opacity as an attenuation coefficient per
ScalarOpacityUnitDistance, so the opacity curve gets ``(s_i, -ln(1 - alpha_i))`` with unit
distance dt: VTK's attenuation is then pbvr's ``tau_i`` at every entry and linear in between
(bench/vtk_crosscheck.py explains it in full).
"""

import math
import time

import numpy as np
import vtk
from vtk.util import numpy_support


def volume_property(cfg) -> "vtk.vtkVolumeProperty":
    """Colour and opacity from ``cfg`` (scalar_range, colour_table, opacity_table,
    unit_distance); shading off, linear interpolation."""
    lo, hi = cfg["scalar_range"]
    colour = np.asarray(cfg["colour_table"], dtype=np.float64)
    alpha = np.asarray(cfg["opacity_table"], dtype=np.float64)
    n = len(alpha)
    s = lo + (hi - lo) * np.arange(n) / (n - 1)
    ctf = vtk.vtkColorTransferFunction()
    ctf.SetColorSpaceToRGB()
    ctf.SetClamping(1)
    otf = vtk.vtkPiecewiseFunction()
    otf.SetClamping(1)
    for i in range(n):
        ctf.AddRGBPoint(float(s[i]), *map(float, colour[i]))
        otf.AddPoint(float(s[i]), float(-math.log1p(-alpha[i])))
    prop = vtk.vtkVolumeProperty()
    prop.SetColor(ctf)
    prop.SetScalarOpacity(otf)
    prop.SetScalarOpacityUnitDistance(cfg["unit_distance"])
    prop.ShadeOff()
    prop.SetInterpolationTypeToLinear()
    return prop


def render(mapper, prop, cfg, image_path, turns=()) -> dict:
    """Render ``mapper`` offscreen at ``cfg["size"]`` with ``cfg["camera"]`` on black; save
    the image (float RGB in [0, 1], row 0 at the top) to ``image_path`` (.npy); then, for each
    azimuth step in ``turns``, turn the camera and time one more render. Returns the first
    render's seconds, the later renders' seconds, the window class and the clipping range."""
    W, H = cfg["size"]
    cc = cfg["camera"]
    rw = vtk.vtkRenderWindow()
    rw.SetOffScreenRendering(1)
    rw.SetMultiSamples(0)
    rw.SetSize(W, H)
    ren = vtk.vtkRenderer()
    ren.SetBackground(0.0, 0.0, 0.0)
    rw.AddRenderer(ren)
    vol = vtk.vtkVolume()
    vol.SetMapper(mapper)
    vol.SetProperty(prop)
    ren.AddVolume(vol)
    cam = ren.GetActiveCamera()
    cam.SetPosition(*cc["position"])
    cam.SetFocalPoint(*cc["focal_point"])
    cam.SetViewUp(*cc["view_up"])
    cam.SetViewAngle(cc["view_angle"])
    cam.SetParallelProjection(1 if cc["parallel_projection"] else 0)
    cam.SetParallelScale(cc["parallel_scale"])
    ren.ResetCameraClippingRange()
    t0 = time.perf_counter()
    rw.Render()
    first = time.perf_counter() - t0
    clipping = list(cam.GetClippingRange())
    w2i = vtk.vtkWindowToImageFilter()
    w2i.SetInput(rw)
    w2i.SetInputBufferTypeToRGB()
    w2i.ReadFrontBufferOff()
    w2i.Update()
    img = w2i.GetOutput()
    w, h, _ = img.GetDimensions()
    arr = numpy_support.vtk_to_numpy(img.GetPointData().GetScalars()).reshape(h, w, -1)[:, :, :3]
    np.save(image_path, np.flipud(arr).astype(np.float32) / 255.0)
    frames = []
    for turn in turns:
        cam.Azimuth(turn)
        t0 = time.perf_counter()
        rw.Render()
        frames.append(time.perf_counter() - t0)
    out = {"first_render_s": first, "frame_s": frames, "window_class": rw.GetClassName(),
           "clipping_range": clipping}
    del w2i, rw
    return out
