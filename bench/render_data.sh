# The stores and transfer functions of bench/render.sh and bench/one.sh, made in the current
# folder when missing ($vv: the volvault binary). Sourced, not run.
[ -f phantom256.raw ] || "$vv" phantom --size 256 -o phantom256 --quiet >/dev/null
# Each volume twice: without the gradient channel (shaded frames take central differences,
# six more trilinear fetches a sample) and with it (--gradients: one fetch of the stored
# gradient, as VTK's fixed-point mapper shades with normals it computes once per volume).
[ -d phantom256.vv ] || "$vv" ingest phantom256.raw --dims 256,256,256 --type u16 -o phantom256.vv --quiet >/dev/null
[ -d phantom256g.vv ] || "$vv" ingest phantom256.raw --dims 256,256,256 --type u16 --gradients -o phantom256g.vv --quiet >/dev/null
tpl=/usr/share/mricron/templates
[ -f ch2better.nii ] || zcat "$tpl/ch2better.nii.gz" >ch2better.nii
[ -d ch2better.vv ] || "$vv" ingest ch2better.nii -o ch2better.vv --quiet >/dev/null
[ -d ch2betterg.vv ] || "$vv" ingest ch2better.nii --gradients -o ch2betterg.vv --quiet >/dev/null
# The same control points for every program, in the stores' original units.
cat >bone.json <<'TF'
{"points": [[1174, 0.75, 0.6, 0.5, 0], [1324, 0.9, 0.8, 0.7, 0.08], [1824, 1, 0.95, 0.85, 0.4], [3024, 1, 1, 1, 0.8]]}
TF
cat >brain.json <<'TF'
{"points": [[40, 0.6, 0.3, 0.2, 0], [80, 0.95, 0.75, 0.6, 0.05], [130, 1, 1, 0.95, 0.3]]}
TF
