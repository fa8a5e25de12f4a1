"""VTK baseline for bench/render.sh: renders a raw volume with vtkGPUVolumeRayCastMapper and
vtkFixedPointVolumeRayCastMapper (512x512, 12 views 30 degrees apart about the vertical) and
prints one line per mapper: name, mean ms per frame, frames.

Usage: python3 vtk_render.py MAPPER RAW X Y Z TYPE SX SY SZ TF.json [shade|noshade] [HEADER]
       [AZ,EL,DIST] [PNG-PREFIX] [STEP]
MAPPER is gpu or fixed; one mapper per process (a second window in one process under Xvfb
was seen to lose its X connection). With AZ,EL,DIST the 12 views are those of `volvault
render --orbit AZ,EL,DIST --frames 12 --spin 30` (the same eye, centre, up and 30 degree field
of view; VTK's voxel i sits at i * spacing, VolVault's centre at (i + 0.5) * spacing);
without, VTK's ResetCamera view, 20 degrees up, turning 30 degrees per frame.
The TF file is VolVault's point list in original units: {"points": [[v, r, g, b, a], ...]}
(alpha per voxel of travel; VTK's scalar opacity unit distance is set to one voxel).
With PNG-PREFIX, views 0 and 3 are also written (after their timed frames, untimed) as
PREFIX-0.png and PREFIX-3.png, for bench/matched.sh ("-" for none). STEP: the sample
distance in voxels (default 1).
"""
import json
import math
import sys
import time

import vtk


def place(cam, orbit, k, n, s):
    """The camera of vv_view_orbit() for view k of --orbit AZ,EL,DIST --spin 30."""
    az, el = math.radians(orbit[0] + 30 * k), math.radians(orbit[1])
    ext = [n[a] * s[a] for a in range(3)]
    diag = math.sqrt(sum(e * e for e in ext))
    c = [0.5 * ext[a] - 0.5 * s[a] for a in range(3)]
    d = (math.sin(az) * math.cos(el), -math.cos(az) * math.cos(el), math.sin(el))
    cam.SetFocalPoint(*c)
    cam.SetPosition(*[c[a] + orbit[2] * diag * d[a] for a in range(3)])
    cam.SetViewUp(0, 0, 1)
    cam.SetViewAngle(30)


def volume_property(tfpath, voxel, shade):
    """VolVault's TF file (points in original units, alpha per voxel of travel) and its
    default Phong shading, as a vtkVolumeProperty for a volume of the given voxel size."""
    points = json.load(open(tfpath))["points"]
    color = vtk.vtkColorTransferFunction()
    opacity = vtk.vtkPiecewiseFunction()
    for v, r, g, b, a in points:
        color.AddRGBPoint(v, r, g, b)
        opacity.AddPoint(v, a)
    prop = vtk.vtkVolumeProperty()
    prop.SetColor(color)
    prop.SetScalarOpacity(opacity)
    prop.SetScalarOpacityUnitDistance(voxel)
    prop.SetInterpolationTypeToLinear()
    if shade:
        prop.ShadeOn()
        prop.SetAmbient(0.35)
        prop.SetDiffuse(0.65)
        prop.SetSpecular(0.25)
        prop.SetSpecularPower(24)
    return prop


def offscreen_scene(mapper, prop):
    """A 512x512 off-screen window showing one volume of that mapper and property."""
    volume = vtk.vtkVolume()
    volume.SetMapper(mapper)
    volume.SetProperty(prop)
    ren = vtk.vtkRenderer()
    ren.AddVolume(volume)
    win = vtk.vtkRenderWindow()
    win.SetOffScreenRendering(1)
    win.SetSize(512, 512)
    win.AddRenderer(ren)
    return ren, win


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
    reader.FileLowerLeftOn()  # the file's first row is y = 0, as VolVault reads it
    if typ == "u16":
        reader.SetDataScalarTypeToUnsignedShort()
    else:
        reader.SetDataScalarTypeToUnsignedChar()
    reader.SetHeaderSize(int(sys.argv[12]) if len(sys.argv) > 12 else 0)
    orbit = [float(x) for x in sys.argv[13].split(",")] if len(sys.argv) > 13 else None
    prefix = sys.argv[14] if len(sys.argv) > 14 and sys.argv[14] != "-" else None
    step_vox = float(sys.argv[15]) if len(sys.argv) > 15 else 1.0
    reader.Update()
    prop = volume_property(tfpath, min(sx, sy, sz), shade)
    step = step_vox * min(sx, sy, sz)  # in voxels, as volvault render --step
    names = {"gpu": "vtkGPUVolumeRayCastMapper", "fixed": "vtkFixedPointVolumeRayCastMapper"}
    for name in (names[which],):
        mapper = getattr(vtk, name)()
        mapper.SetInputConnection(reader.GetOutputPort())
        mapper.SetAutoAdjustSampleDistances(0)
        mapper.SetSampleDistance(step)
        if name.startswith("vtkFixed"):
            mapper.SetInteractiveSampleDistance(step)
            mapper.SetImageSampleDistance(1.0)
        ren, win = offscreen_scene(mapper, prop)
        ren.ResetCamera()
        cam = ren.GetActiveCamera()
        cam.Elevation(20)
        cam.OrthogonalizeViewUp()
        win.Render()  # warm-up: uploads, shader compilation
        times = []
        for k in range(12):
            if orbit:
                place(cam, orbit, k, (nx, ny, nz), (sx, sy, sz))
                ren.ResetCameraClippingRange()
            else:
                cam.Azimuth(30)
            t0 = time.perf_counter()
            win.Render()
            times.append((time.perf_counter() - t0) * 1e3)
            if prefix and k in (0, 3):
                grab = vtk.vtkWindowToImageFilter()
                grab.SetInput(win)
                grab.ReadFrontBufferOff()
                grab.Update()
                png = vtk.vtkPNGWriter()
                png.SetFileName("%s-%d.png" % (prefix, k))
                png.SetInputConnection(grab.GetOutputPort())
                png.Write()
        renderer = win.ReportCapabilities().split("\n")
        gl = next((l.split(":", 1)[1].strip() for l in renderer if "OpenGL renderer" in l), "?")
        print("%s %.1f %d %s" % (name, sum(times) / len(times), len(times), gl), flush=True)


if __name__ == "__main__":
    main()
