#!/usr/bin/env bash
# The one list of what vservo's build and tests need on Debian 12, installed only when missing.
#
#   ./scripts/deps.sh          install what is missing (a second run checks and installs nothing)
#   . scripts/deps.sh          the same from another script; also puts ~/.cargo/bin on PATH
#
# Debian packages go through apt-get (with sudo when not root; `apt-get update` only when something
# is missing), the Python MCAP and RTDE clients through pip, maturin, pytest, NumPy and Ray into
# the venv .venv-py (the Python package's build and tests), and the Rust toolchain (rust-version 1.85 in
# Cargo.toml; Debian 12's own rustc is 1.63) through rustup when `cargo` is not found.
# README.md, .ci/run, the Makefile and scripts/demo, scripts/test all use this file.

# Debian packages. Build: C toolchain, pkg-config, clang/libclang (bindgen of the opencv crate),
# OpenCV 4.6, AprilTag, Aravis + libusb (datasets feature `aravis`, on by default), GStreamer
# (OpenCV's videoio). Tests: ViSP's images, DejaVu (plot text), aravis-tools
# (arv-fake-gv-camera-0.8), iproute2 and util-linux (the live tests' network and lock helpers),
# python3-gi and gir1.2-aravis-0.8 (Aravis' Python binding: an independent client of the virtual cell),
# Node.js and npm (the Foxglove WebSocket client of tests/live.rs; only when `node`/`npm` are not
# already on PATH, e.g. from nodesource).
VSERVO_DEBIAN_PACKAGES=(
  build-essential pkg-config clang libclang-dev libopencv-dev
  libapriltag-dev visp-images-data fonts-dejavu-core
  aravis-tools libaravis-dev libusb-1.0-0-dev gstreamer1.0-plugins-base iproute2 util-linux
  python3-gi gir1.2-aravis-0.8 python3-venv
)
VSERVO_NODE_PACKAGES=(nodejs npm)
# npm packages of the live-view test client (tests/live/package.json, locked by
# tests/live/package-lock.json): `npm ci` there when tests/live/node_modules is missing.
VSERVO_NPM_DIR="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/tests/live"
# Python packages (PyPI name -> module the tests import): the MCAP clients for tests/mcap_python.rs,
# ur_rtde (Universal Robots' reference RTDE client, manylinux wheels) for tests/ur.rs.
VSERVO_PIP_PACKAGES=(mcap mcap-ros2-support ur-rtde==1.6.5)
VSERVO_PIP_MODULES=(mcap mcap_ros2 rtde_receive)
VSERVO_RUST_MIN=1.85
# The Python package (python/, issue 21): built with maturin and tested with pytest in a venv of
# the repository (.venv-py, git-ignored; Debian's python3), with NumPy and Ray for vservo.batch.
VSERVO_VENV="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/.venv-py"
VSERVO_VENV_PACKAGES=("maturin==1.16.*" pytest numpy "ray==2.60.*")
VSERVO_VENV_MODULES=(maturin pytest numpy ray)

vservo_deps() {
  local sudo=()
  if [ "$(id -u)" -ne 0 ]; then
    if ! command -v sudo >/dev/null 2>&1; then
      echo "deps.sh: not root and no sudo: run as root or install sudo" >&2
      return 1
    fi
    sudo=(sudo)
  fi

  # Debian packages that are not installed (dpkg status "ii"), in one dpkg-query.
  local missing=() pkg installed
  installed=" $(dpkg-query -W -f='${db:Status-Abbrev}${Package} \n' "${VSERVO_DEBIAN_PACKAGES[@]}" 2>/dev/null \
    | sed -n 's/^ii  *\([^ :]*\).*/\1/p' | tr '\n' ' ' || true)"
  for pkg in "${VSERVO_DEBIAN_PACKAGES[@]}"; do
    [[ "$installed" == *" $pkg "* ]] || missing+=("$pkg")
  done
  if ! command -v node >/dev/null 2>&1 || ! command -v npm >/dev/null 2>&1; then
    missing+=("${VSERVO_NODE_PACKAGES[@]}")
  fi
  # Python modules that do not import (pip is only looked for when one is missing).
  local i missing_pip=()
  if command -v python3 >/dev/null 2>&1; then
    for i in "${!VSERVO_PIP_MODULES[@]}"; do
      python3 -c "import ${VSERVO_PIP_MODULES[$i]}" >/dev/null 2>&1 || missing_pip+=("${VSERVO_PIP_PACKAGES[$i]}")
    done
    if [ "${#missing_pip[@]}" -gt 0 ] && ! python3 -m pip --version >/dev/null 2>&1; then
      missing+=(python3-pip)
    fi
  else
    missing+=(python3 python3-pip)
    missing_pip=("${VSERVO_PIP_PACKAGES[@]}")
  fi
  export PATH="$HOME/.cargo/bin:$PATH"
  if ! command -v cargo >/dev/null 2>&1; then
    # rustup's installer needs curl and the CA certificates.
    command -v curl >/dev/null 2>&1 || missing+=(curl)
    [ -e /etc/ssl/certs/ca-certificates.crt ] || missing+=(ca-certificates)
  fi
  if [ "${#missing[@]}" -gt 0 ]; then
    echo "deps.sh: installing Debian packages: ${missing[*]}"
    "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -q || return 1
    "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive \
      apt-get install -y -q --no-install-recommends "${missing[@]}" || return 1
  fi

  if [ "${#missing_pip[@]}" -gt 0 ]; then
    echo "deps.sh: installing Python packages: ${missing_pip[*]}"
    # Root installs for everyone; a user outside a virtualenv installs into ~/.local.
    # Debian 12's python3 refuses pip without --break-system-packages (PEP 668).
    local user=()
    if [ "$(id -u)" -ne 0 ] && python3 -c 'import sys; sys.exit(sys.prefix != sys.base_prefix)'; then
      user=(--user)
    fi
    python3 -m pip install --quiet "${user[@]}" "${missing_pip[@]}" \
      || python3 -m pip install --quiet "${user[@]}" --break-system-packages "${missing_pip[@]}" \
      || return 1
  fi

  # The venv of the Python package and its build and test dependencies.
  if [ ! -x "$VSERVO_VENV/bin/python" ]; then
    echo "deps.sh: creating the Python venv $VSERVO_VENV"
    /usr/bin/python3 -m venv "$VSERVO_VENV" || return 1
  fi
  local missing_venv=()
  for i in "${!VSERVO_VENV_MODULES[@]}"; do
    "$VSERVO_VENV/bin/python" -c "import ${VSERVO_VENV_MODULES[$i]}" >/dev/null 2>&1 \
      || missing_venv+=("${VSERVO_VENV_PACKAGES[$i]}")
  done
  if [ "${#missing_venv[@]}" -gt 0 ]; then
    echo "deps.sh: installing into $VSERVO_VENV: ${missing_venv[*]}"
    "$VSERVO_VENV/bin/python" -m pip install --quiet "${missing_venv[@]}" || return 1
  fi
  export VSERVO_VENV

  # The live-view test client's npm packages (exact versions from package-lock.json).
  if [ ! -d "$VSERVO_NPM_DIR/node_modules" ]; then
    echo "deps.sh: installing the npm packages of tests/live (npm ci)"
    (cd "$VSERVO_NPM_DIR" && npm ci --no-audit --no-fund --ignore-scripts) || return 1
  fi

  # The Rust toolchain.
  if ! command -v cargo >/dev/null 2>&1; then
    echo "deps.sh: installing the Rust toolchain (rustup, stable, minimal profile) into ~/.cargo"
    curl --proto '=https' --tlsv1.2 -sSf https://sh.rustup.rs \
      | sh -s -- -y --profile minimal --default-toolchain stable || return 1
  fi
  local have
  have="$(rustc --version 2>/dev/null | awk '{print $2}')"
  if [ "$(printf '%s\n%s\n' "$VSERVO_RUST_MIN" "${have%%-*}" | sort -V | head -n1)" != "$VSERVO_RUST_MIN" ]; then
    if command -v rustup >/dev/null 2>&1; then
      echo "deps.sh: rustc $have is older than $VSERVO_RUST_MIN: rustup update stable"
      rustup update stable || return 1
    else
      echo "deps.sh: rustc $have is older than $VSERVO_RUST_MIN and there is no rustup" \
        "(Debian's own rustc is too old: remove it and rerun, which installs rustup)" >&2
      return 1
    fi
  fi
}

# Run when executed; when sourced, run and leave PATH set for the caller.
if [ "${BASH_SOURCE[0]}" = "$0" ]; then
  # (`|| exit`: a failing check inside is a finding, not a reason to stop; installs return 1.)
  set -uo pipefail
  vservo_deps || exit 1
else
  vservo_deps || return 1
fi
