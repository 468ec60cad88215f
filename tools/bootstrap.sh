#!/usr/bin/env bash
# Set up everything hopper needs, idempotently: .venv with the pinned wheels, then colcon build.
# Each step is skipped when its inputs (requirements.lock, the sources under src/) are unchanged.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
log() { printf '[bootstrap] %s\n' "$*" >&2; }

python="${HOPPER_PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  log "creating .venv with $($python --version 2>&1)"
  "$python" -m venv .venv
fi

req_hash="$(sha256sum requirements.lock | cut -d' ' -f1)"
if [ "$(cat .venv/.hopper-requirements 2>/dev/null)" != "$req_hash" ]; then
  log "installing pinned packages (requirements.lock)"
  mkdir -p log
  # uv (its pin in the lock) fetches and installs the wheels in parallel: about 30 s here,
  # where pip took over 2 minutes; pip installs the lock wherever uv cannot be had or fails
  uv_pin="$(grep -E '^uv==' requirements.lock || true)"
  if [ -n "$uv_pin" ] && .venv/bin/python -m pip install --disable-pip-version-check -q \
      "$uv_pin" >log/pip-install.txt 2>&1 && .venv/bin/uv pip install --python .venv/bin/python \
      --compile-bytecode -r requirements.lock >>log/pip-install.txt 2>&1; then
    :
  else
    [ -z "$uv_pin" ] || log "uv did not install the lock (log/pip-install.txt): pip installs it"
    grep -vE '^uv==' requirements.lock > log/requirements-pip.txt  # the rest of the lock
    .venv/bin/python -m pip install --disable-pip-version-check -r log/requirements-pip.txt \
      >>log/pip-install.txt 2>&1 || { grep -E '^ERROR' log/pip-install.txt >&2 || tail -n 20 log/pip-install.txt >&2
        log "pip install failed (full log: log/pip-install.txt)"; exit 1; }
  fi
  echo "$req_hash" > .venv/.hopper-requirements
fi

# Hash of every file under src/ (names and contents) decides whether colcon must run again.
src_hash="$(find src -type f -not -name '*.pyc' -not -path '*/__pycache__/*' -print0 | sort -z \
  | xargs -0 sha256sum | sha256sum | cut -d' ' -f1)"
if [ "$(cat install/.hopper-src 2>/dev/null)" != "$src_hash" ]; then
  mkdir -p log
  # stale from here on: a build that fails or is stopped is made again by the next call, even
  # after the sources are put back as they were
  rm -f install/.hopper-src
  colcon_build() {
    # shellcheck disable=SC1091
    ( source .venv/bin/activate
      export AMENT_PREFIX_PATH="$root/.venv" CMAKE_PREFIX_PATH="$root/.venv"
      colcon --log-base log build --base-paths src --build-base build --install-base install \
        --event-handlers console_cohesion- status- summary+ \
        --cmake-args -DBUILD_TESTING=OFF -DPython3_EXECUTABLE="$root/.venv/bin/python" "$@" )
  }
  build_failed() {
    tail -n 40 log/colcon-build.txt >&2
    log "colcon build failed (full log: log/colcon-build.txt)"
    exit 1
  }
  # The simulation engine's package first (pure Python: seconds), so that numba's compilation
  # of the engine (once per build, about two minutes of one core from nothing, seconds when its
  # cache beside the installed module holds) runs beside the build of the other packages,
  # most of which is the message package's code generation and compilation: a fresh build
  # took 71 s and then the compilation 114 s, one after the other
  log "colcon build, the simulation engine's compilation beside it (1-2 minutes from nothing)"
  # (alone: the others ignored, as if absent, or colcon asks for its dependencies' builds)
  others="$(.venv/bin/colcon --log-base log list --names-only --base-paths src \
    2>log/colcon-build.txt | grep -vx hopper_sim)" || build_failed
  # shellcheck disable=SC2086
  colcon_build --packages-select hopper_sim --packages-ignore $others >>log/colcon-build.txt 2>&1 \
    || build_failed
  # the batch entry point, then the single run's, in one process: after the batch's the single
  # run's compilation takes seconds (from an empty cache, alone: 108 s and then 18 s, 126 s of
  # CPU, against 107 s side by side in two processes with 161 s of CPU, of the two cores the
  # build beside needs too); the package's own setup script (the build beside rewrites the
  # workspace's)
  # shellcheck disable=SC1091
  ( source .venv/bin/activate; set +u; source install/hopper_sim/share/hopper_sim/package.bash
    set -u
    python -c "from hopper_sim import batch, hybrid; batch.warm_up(); hybrid.warm_up()"
  ) >log/engine-compile.txt 2>&1 &
  engine=$!
  # a failed build or a Ctrl-C stops the compilation too (a script's background job ignores
  # the terminal's SIGINT: without this it ran on, alone)
  trap 'pkill -P "$engine" 2>/dev/null || true' EXIT
  trap 'exit 130' INT
  trap 'exit 143' TERM
  colcon_build --packages-skip hopper_sim >>log/colcon-build.txt 2>&1 || build_failed
  wait "$engine" || { tail -n 20 log/engine-compile.txt >&2
    log "engine compilation failed (full log: log/engine-compile.txt)"; exit 1; }
  trap - EXIT INT TERM
  # byte-compiled once here: where PYTHONDONTWRITEBYTECODE is set (it is on these machines)
  # nothing writes them, and every node's start compiled the installed modules again (the
  # plant's, the controller's and the recorder's imports: 0.65-0.70 s of user CPU against 0.72-0.81)
  .venv/bin/python -m compileall -q install >log/compileall.txt 2>&1 \
    || { tail -n 20 log/compileall.txt >&2; log "byte-compiling install/ failed"; exit 1; }
  echo "$src_hash" > install/.hopper-src
fi
