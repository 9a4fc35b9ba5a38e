#!/usr/bin/env bash
# The wheels a device call carries, in build/whl_g/ (ignored by git): MuJoCo and MJX with their small deps
# (../shared/tools/device-wheels.sh, in .whl/) and, of the statistics wheels (experiments/device_stats_wheels.sh, in
# .whl_stats/), only those the device's image lacks: rliable, arch, tensorboardX, and pandas 2.3.3 with pytz and tzdata,
# because arch 7.2.0 fails to import against the image's pandas 3 (`deprecate_kwarg`). The image already has
# statsmodels, seaborn, patsy, formulaic, narwhals, wrapt, protobuf, absl-py and etils; carrying them too goes past the
# 64 MiB a call may carry beside the tracked tree. About 31 MB (build/whl_m, MuJoCo and MJX alone: 18 MB). In a
# `run` call: carry ["build/whl_g"] and begin with
#   python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site build/whl_g/*.whl
#   export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
set -euo pipefail
cd "$(dirname "$0")/.."
[ -d .whl ] || ../shared/tools/device-wheels.sh
[ -d .whl_stats ] || bash experiments/device_stats_wheels.sh
rm -rf build/whl_g && mkdir -p build/whl_g
cp .whl/*.whl build/whl_g/
for w in rliable arch tensorboardx pandas pytz tzdata; do cp .whl_stats/"$w"-*.whl build/whl_g/; done
rm -f build/whl_g/absl_py-* build/whl_g/etils-*  # on the image already
# MuJoCo imports PyOpenGL and glfw only to render, which the package never does; without them the tracked tree and
# the wheels stay under the 64 MiB a call may carry
rm -f build/whl_g/pyopengl-* build/whl_g/glfw-*
# the smaller set for calls that make no summaries (no rliable): MuJoCo, MJX and trimesh alone
rm -rf build/whl_m && mkdir -p build/whl_m
for w in mujoco mujoco_core mujoco_mjx trimesh; do cp .whl/"$w"-*.whl build/whl_m/; done
ls build/whl_g; du -sh build/whl_g build/whl_m
