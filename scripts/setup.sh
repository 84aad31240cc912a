#!/usr/bin/env bash
# Set up everything hydroarm needs, from a fresh clone: a .venv made with pip, the package
# installed editable into it (executables in .venv/bin), and a `colcon build --symlink-install`
# into install/ so `ros2 run hydroarm <node>` resolves lib/hydroarm/<node> through the ament index.
# Idempotent and quick when nothing changed.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  echo "[setup] creating .venv with $($PY --version)"
  "$PY" -m venv .venv
fi
stamp=.venv/.hydroarm-requirements
want=$(sha256sum requirements.txt setup.py | sha256sum | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "[setup] installing requirements (pip)"
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -r requirements.txt
  .venv/bin/python -m pip install -q --no-deps -e .
  echo "$want" > "$stamp"
fi
echo "[setup] colcon build --symlink-install"
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/colcon --log-base log build --symlink-install \
  --base-paths . --build-base build --install-base install >/dev/null
echo "[setup] done: .venv/bin has the executables; install/ is the colcon overlay"
