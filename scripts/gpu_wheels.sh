#!/usr/bin/env bash
# Fill .whl/ (git-ignored) with the wheels a bare CUDA machine lacks (it has torch, Lightning, timm,
# torchmetrics, OpenCV, pytest, rich, PyYAML and scipy, but no package index), for Python 3.12 on x86-64. Run it here,
# then carry .whl along and run scripts/gpu_check.sh there.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
mkdir -p .whl
exclude="$(git rev-parse --git-common-dir)/info/exclude"
grep -qx '/.whl/' "$exclude" 2>/dev/null || echo '/.whl/' >> "$exclude"
platforms=()
for tag in manylinux_2_28_x86_64 manylinux_2_27_x86_64 manylinux_2_17_x86_64 manylinux2014_x86_64 manylinux1_x86_64; do
  platforms+=(--platform "$tag")
done
# binary wheels (openexr has a compiled extension)
"$PY" -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  "${platforms[@]}" -d .whl "hydra-core==1.3.*" "omegaconf==2.3.*" "openexr==3.*" "mambapy==1.2.*" \
  "pyrealsense2==2.*" "isal==1.*"
# pure-Python packages published as source only: build their wheels here
"$PY" -m pip wheel -q --no-deps -w .whl "antlr4-python3-runtime==4.9.3"
ls -1 .whl
