"""VTK baseline for bench/mesh.sh: the surfaces of every label of a raw u8 label volume by
vtkDiscreteFlyingEdges3D (VTK's fastest discrete marching cubes; each label its own surface,
vertices on the edges' midpoints, as `volvault mesh --label all`), the whole volume in memory.
Prints one line: read seconds, surface seconds, triangles, total area.

Usage: python3 vtk_mesh.py RAW X Y Z IDS   (IDS: the number of labels, 1..IDS)
"""
import sys
import time

import numpy as np
import vtk
from vtk.util import numpy_support


def main():
    path, nx, ny, nz, nids = sys.argv[1], *map(int, sys.argv[2:6])
    t0 = time.perf_counter()
    a = np.fromfile(path, np.uint8, nx * ny * nz)
    img = vtk.vtkImageData()
    img.SetDimensions(nx, ny, nz)
    arr = numpy_support.numpy_to_vtk(a, deep=False, array_type=vtk.VTK_UNSIGNED_CHAR)
    img.GetPointData().SetScalars(arr)
    t1 = time.perf_counter()
    fe = vtk.vtkDiscreteFlyingEdges3D()
    fe.SetInputData(img)
    fe.GenerateValues(nids, 1, nids)
    fe.ComputeNormalsOff()
    fe.ComputeGradientsOff()
    fe.ComputeScalarsOff()
    fe.Update()
    t2 = time.perf_counter()
    out = fe.GetOutput()
    mp = vtk.vtkMassProperties()
    tri = vtk.vtkTriangleFilter()
    tri.SetInputData(out)
    mp.SetInputConnection(tri.GetOutputPort())
    mp.Update()
    print("%.3f %.3f %d %.6g" % (t1 - t0, t2 - t1, out.GetNumberOfPolys(), mp.GetSurfaceArea()))


main()
