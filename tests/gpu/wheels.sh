#!/usr/bin/env bash
# The wheels the GPU machine lacks (its image has torch, numpy, opencv, onnx, onnxruntime, pytest, tqdm,
# matplotlib, rich, requests, imageio; not viser, rosbags, trimesh, plotly, tomli-w and their needs), for
# its Python 3.12, into .whl/ (git-ignored through .git/info/exclude). Run here, then on the GPU machine:
#   python3 -m pip install -q --no-index --no-deps --target /tmp/site .whl/*.whl && \
#   PYTHONPATH=/tmp/site make gpu-check GPU_PYTHON=python3
set -euo pipefail
cd "$(dirname "$0")/../.."
exclude=$(git rev-parse --git-path info/exclude)
mkdir -p "$(dirname "$exclude")"
grep -qx '/.whl/' "$exclude" 2>/dev/null || echo /.whl/ >> "$exclude"
PY=${PY:-.venv/bin/python}
pkgs=()
for name in viser msgspec websockets zstandard trimesh rosbags apsw backports.zstd lz4 ruamel.yaml tomli_w plotly; do
  v=$("$PY" -m pip show "$name" 2>/dev/null | awk '/^Version:/{print $2}')
  pkgs+=("${name}${v:+==$v}")
done
"$PY" -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
  --platform manylinux2014_x86_64 --platform manylinux1_x86_64 -d .whl "${pkgs[@]}"
du -sh .whl
