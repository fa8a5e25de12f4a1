"""VTK baseline for bench/render.sh: renders a raw volume with vtkGPUVolumeRayCastMapper and
vtkFixedPointVolumeRayCastMapper (512x512, 12 views 30 degrees apart about the vertical) and
prints one line per mapper: name, mean ms per frame, frames.

Usage: python3 vtk_render.py MAPPER RAW X Y Z TYPE SX SY SZ TF.json [shade|noshade] [HEADER]
MAPPER is gpu or fixed; one mapper per process (a second window in one process under Xvfb
was seen to lose its X connection).
The TF file is VolVault's point list in original units: {"points": [[v, r, g, b, a], ...]}
(alpha per voxel of travel; VTK's scalar opacity unit distance is set to one voxel).
"""
import json
import sys
import time

import vtk


def main():
    which = sys.argv[1]
    raw, nx, ny, nz, typ, sx, sy, sz, tfpath = sys.argv[2:11]
    shade = len(sys.argv) > 11 and sys.argv[11] == "shade"
    nx, ny, nz = int(nx), int(ny), int(nz)
    sx, sy, sz = float(sx), float(sy), float(sz)
    reader = vtk.vtkImageReader2()
    reader.SetFileName(raw)
    reader.SetFileDimensionality(3)
    reader.SetDataExtent(0, nx - 1, 0, ny - 1, 0, nz - 1)
    reader.SetDataSpacing(sx, sy, sz)
    reader.SetDataByteOrderToLittleEndian()
    if typ == "u16":
        reader.SetDataScalarTypeToUnsignedShort()
    else:
        reader.SetDataScalarTypeToUnsignedChar()
    reader.SetHeaderSize(int(sys.argv[12]) if len(sys.argv) > 12 else 0)
    reader.Update()
    points = json.load(open(tfpath))["points"]
    color = vtk.vtkColorTransferFunction()
    opacity = vtk.vtkPiecewiseFunction()
    for v, r, g, b, a in points:
        color.AddRGBPoint(v, r, g, b)
        opacity.AddPoint(v, a)
    prop = vtk.vtkVolumeProperty()
    prop.SetColor(color)
    prop.SetScalarOpacity(opacity)
    prop.SetScalarOpacityUnitDistance(min(sx, sy, sz))
    prop.SetInterpolationTypeToLinear()
    if shade:
        prop.ShadeOn()
        prop.SetAmbient(0.35)
        prop.SetDiffuse(0.65)
        prop.SetSpecular(0.25)
        prop.SetSpecularPower(24)
    step = min(sx, sy, sz)  # one voxel, as volvault render --step 1
    names = {"gpu": "vtkGPUVolumeRayCastMapper", "fixed": "vtkFixedPointVolumeRayCastMapper"}
    for name in (names[which],):
        mapper = getattr(vtk, name)()
        mapper.SetInputConnection(reader.GetOutputPort())
        mapper.SetAutoAdjustSampleDistances(0)
        mapper.SetSampleDistance(step)
        if name.startswith("vtkFixed"):
            mapper.SetInteractiveSampleDistance(step)
            mapper.SetImageSampleDistance(1.0)
        volume = vtk.vtkVolume()
        volume.SetMapper(mapper)
        volume.SetProperty(prop)
        ren = vtk.vtkRenderer()
        ren.AddVolume(volume)
        win = vtk.vtkRenderWindow()
        win.SetOffScreenRendering(1)
        win.SetSize(512, 512)
        win.AddRenderer(ren)
        ren.ResetCamera()
        cam = ren.GetActiveCamera()
        cam.Elevation(20)
        cam.OrthogonalizeViewUp()
        win.Render()  # warm-up: uploads, shader compilation
        times = []
        for _ in range(12):
            cam.Azimuth(30)
            t0 = time.perf_counter()
            win.Render()
            times.append((time.perf_counter() - t0) * 1e3)
        renderer = win.ReportCapabilities().split("\n")
        gl = next((l.split(":", 1)[1].strip() for l in renderer if "OpenGL renderer" in l), "?")
        print("%s %.1f %d %s" % (name, sum(times) / len(times), len(times), gl), flush=True)


if __name__ == "__main__":
    main()
