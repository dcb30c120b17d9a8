#!/usr/bin/env bash
# Pack Mitsuba 3 for a GPU machine that cannot reach a package index, small enough to carry (< 64 MiB).
#
#   bash benchmarks/mitsuba_carry.sh [PYTHON_VERSION]     # default 3.12 (the GPU machines' python3)
#
# The wheels mitsuba 3.9.1 (62.6 MB) and drjit 1.5.0 (5.0 MB) are together 64.4 MiB, over a 64 MiB carry.
# This downloads them for PYTHON_VERSION (here, where PyPI is reachable), keeps of Mitsuba's variant modules
# only scalar_rgb and cuda_ad_rgb (glaze_surface.render uses no other on a GPU; the plugins are shared by all
# variants), drops the C++ headers, and writes build/mitsuba-cuda-cpXY.tar.xz (about 33 MB). On the GPU machine:
#
#   mkdir -p /tmp/mi && tar -xJf build/mitsuba-cuda-cp312.tar.xz -C /tmp/mi && export PYTHONPATH=/tmp/mi:$PYTHONPATH
#   python3 -m glaze_core render glaze-out/default.h5 --device cuda     # logs "Mitsuba variant cuda_ad_rgb ..."
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${1:-3.12}
TAG=cp${PY/./}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
python3 -m pip download -q mitsuba==3.9.1 drjit==1.5.0 --no-deps --only-binary=:all: --python-version "$PY" \
  --platform manylinux_2_28_x86_64 -d "$WORK/wheels"
mkdir "$WORK/tree"
for w in "$WORK"/wheels/*.whl; do (cd "$WORK/tree" && python3 -m zipfile -e "$w" .); done
find "$WORK/tree/mitsuba" -maxdepth 1 -name '*.so' \( -name 'scalar_*' -o -name 'cuda_*' -o -name 'llvm_*' \) \
  ! -name 'scalar_rgb.*' ! -name 'cuda_ad_rgb.*' -delete
rm -rf "$WORK/tree/mitsuba/include" "$WORK/tree/drjit/include"
mkdir -p build
tar -C "$WORK/tree" -cf - . | xz -T2 -6 > "build/mitsuba-cuda-$TAG.tar.xz"
ls -l "build/mitsuba-cuda-$TAG.tar.xz"
