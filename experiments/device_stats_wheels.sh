#!/usr/bin/env bash
# The statistics packages the GPU machine lacks: rliable and what it needs beyond the numpy, scipy and
# matplotlib already there, as CPython 3.12 x86_64 wheels in .whl_stats/ (about 27 MB, ignored by git), at
# the versions this project's CPU tests run with. Without them a sweep's closing summary and the study's
# choice step (rsprior_jax.stats) fail on the device, though the run files are written first. Also tensorboardX
# and protobuf, which a training run's TensorBoard log needs (`train`, `reproduce`; sweeps write none).
# A device call carries .whl_stats beside .whl and installs both:
#   python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl/*.whl .whl_stats/*.whl
set -euo pipefail
cd "$(dirname "$0")/.."
DEST=.whl_stats
rm -rf "$DEST" && mkdir -p "$DEST"
python -m pip wheel -q --no-deps -w "$DEST" "rliable==1.2.0"  # PyPI has its source only
python -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp --abi cp312 \
  --platform manylinux2014_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux_2_28_x86_64 \
  --platform any -d "$DEST" \
  "arch==7.2.0" "pandas==2.3.3" "statsmodels==0.15.0" "seaborn==0.13.2" "patsy==1.0.3" "formulaic==1.2.2" \
  "interface_meta==2.0.1" "narwhals==2.31.0" "wrapt==2.1.2" "pytz==2026.6" "tzdata==2026.6" \
  "tensorboardX==2.6.5" "protobuf==7.37.1"
ls "$DEST"
du -sh "$DEST"
