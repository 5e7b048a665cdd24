#!/bin/sh
# Regenerates the compressed fixtures (see README.md). Needs meshprep, and
# @gltf-transform/cli and gltfpack from npm on PATH (npm install --prefix DIR ...).
set -e
T=$(mktemp -d)
cd "$(dirname "$0")"
SHARED=../../../../shared/meshes
meshprep refine "$SHARED/spot.obj" "$T/full.glb" --theta 0.5 --force
gltf-transform simplify "$T/full.glb" "$T/small.glb" --ratio 0.12 --error 0.01
python - "$T/small.glb" <<'PY'
import sys
import pygltflib
document = pygltflib.GLTF2.load(sys.argv[1])
for mesh in document.meshes:
    mesh.extras = {}  # the refine tag is not true after simplify: leave none
document.save("spot.glb")
PY
RIGGED=$SHARED/gltf-samples/RiggedSimple/glTF-Binary/RiggedSimple.glb
gltf-transform meshopt spot.glb spot_meshopt.glb
gltf-transform draco spot.glb spot_draco.glb
gltfpack -i spot.glb -o spot_gltfpack_cc.glb -cc -vn 12 -vpf
gltfpack -i spot.glb -o spot_gltfpack_cf.glb -cf
# KHR_meshopt_compression: glTF-Transform 4.5 cannot read it; the test compares it with
# the EXT_meshopt_compression file of the same options
gltfpack -i spot.glb -o spot_gltfpack_khr.glb -cc -ce khr -vn 12 -vpf
gltfpack -i "$RIGGED" -o rigged_gltfpack_cc.glb -cc
gltf-transform draco "$RIGGED" rigged_draco.glb
for f in spot_meshopt spot_draco spot_gltfpack_cc spot_gltfpack_cf rigged_gltfpack_cc rigged_draco; do
    gltf-transform copy "$f.glb" "${f}.copy.glb"
done
rm -r "$T"
