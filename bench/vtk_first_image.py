"""VTK baseline for bench/first_image.sh: one 512x512 image of a NIfTI file written to a PNG,
as a user would script it: read the file, set the transfer function and shading, place the
camera as `volvault render --orbit AZ,EL,DIST` does, render once, write the PNG. The whole
process is timed from outside (Python start-up and reading the file included).

Usage: python3 vtk_first_image.py MAPPER FILE.nii[.gz] TF.json STEP_VOX OUT.png [AZ,EL,DIST]
MAPPER is gpu or fixed; STEP_VOX the sample distance in voxels (volvault's default is 0.5).
"""
import os
import sys

import vtk

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from vtk_render import offscreen_scene, place, volume_property  # noqa: E402


def main():
    which, path, tfpath, step_vox, out = sys.argv[1:6]
    orbit = [float(x) for x in (sys.argv[6] if len(sys.argv) > 6 else "30,20,1.8").split(",")]
    reader = vtk.vtkNIFTIImageReader()
    reader.SetFileName(path)
    reader.Update()
    img = reader.GetOutput()
    n = img.GetDimensions()
    s = img.GetSpacing()
    voxel = min(s)
    mapper = vtk.vtkGPUVolumeRayCastMapper() if which == "gpu" else vtk.vtkFixedPointVolumeRayCastMapper()
    mapper.SetInputConnection(reader.GetOutputPort())
    mapper.SetAutoAdjustSampleDistances(0)
    mapper.SetSampleDistance(float(step_vox) * voxel)
    if which != "gpu":
        mapper.SetInteractiveSampleDistance(float(step_vox) * voxel)
        mapper.SetImageSampleDistance(1.0)
    ren, win = offscreen_scene(mapper, volume_property(tfpath, voxel, True))
    place(ren.GetActiveCamera(), orbit, 0, n, s)
    ren.ResetCameraClippingRange()
    win.Render()
    grab = vtk.vtkWindowToImageFilter()
    grab.SetInput(win)
    grab.Update()
    writer = vtk.vtkPNGWriter()
    writer.SetFileName(out)
    writer.SetInputConnection(grab.GetOutputPort())
    writer.Write()


if __name__ == "__main__":
    main()
