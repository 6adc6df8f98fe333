#!/usr/bin/env bash
# Installs what acr builds against (OpenCV 4.6 with clang for the bindings) and, with --tests,
# what its tests run against too (the Zenoh router zenohd at the zenoh crate's version, built with
# shared memory like the agents so that frames between processes on one host are not copied, the
# Python MCAP reader, the font of the report plots, and a Python venv with rosbags and
# eclipse-zenoh for the ROS 2 compatibility tests).
# Idempotent and quick when everything is there: it checks before touching apt or cargo.
set -euo pipefail
ZENOHD_VERSION=1.10.2
PYTHON_MCAP_VERSION=1.6.0
# The ROS 2 compatibility tests check acr's bytes against implementations it did not write:
# rosbags (CDR, RIHS01 type hashes), eclipse-zenoh (the Zenoh Python binding) and xxhash, in a venv
# of their own (tests/support/python.rs finds it at the same path; ACR_TEST_VENV overrides it).
ROS_TEST_PACKAGES=(rosbags==0.11.9 eclipse-zenoh==1.10.2 xxhash==3.5.0)
ROS_TEST_VENV="${ACR_TEST_VENV:-$HOME/.cache/acr/test-venv}"
with_tests=0
for arg in "$@"; do
  case "$arg" in
    --tests) with_tests=1 ;;
    *) echo "usage: ops/setup.sh [--tests]" >&2; exit 2 ;;
  esac
done
# fonts-dejavu-core: the font of the report plots; openssl: certificates of `acr ops secure`;
# iproute2: the network namespaces of ops/netns; python3-venv: the ROS 2 tests' venv.
packages=(libopencv-dev clang libclang-dev pkg-config fonts-dejavu-core openssl iproute2)
[ $with_tests -eq 1 ] && packages+=(python3-venv)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "ops/setup.sh: installing ${missing[*]}" >&2
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
if [ $with_tests -eq 1 ]; then
  cargo_home="${CARGO_HOME:-$HOME/.cargo}"
  zenohd="$cargo_home/bin/zenohd"
  # cargo records the features of what it installed; a zenohd without shared memory still works
  # (the agents fall back to copying through it) but is replaced.
  with_shm() {
    python3 -c 'import json, sys
d = json.load(open(sys.argv[1]))["installs"]
sys.exit(0 if any(k.startswith("zenohd " + sys.argv[2] + " ") and "shared-memory" in v["features"] for k, v in d.items()) else 1)' \
      "$cargo_home/.crates2.json" "$ZENOHD_VERSION" 2>/dev/null
  }
  if ! "$zenohd" --version 2>/dev/null | grep -q "v$ZENOHD_VERSION" || ! with_shm; then
    echo "ops/setup.sh: installing zenohd $ZENOHD_VERSION with shared memory (about 8 minutes on two cores)" >&2
    cargo install zenohd --version "$ZENOHD_VERSION" --locked --features shared-memory --quiet --force
  fi
  if ! python3 -c "import mcap" 2>/dev/null; then
    echo "ops/setup.sh: installing the Python mcap reader $PYTHON_MCAP_VERSION" >&2
    python3 -m pip install --quiet "mcap==$PYTHON_MCAP_VERSION"
  fi
  if ! "$ROS_TEST_VENV/bin/python" -c "import rosbags, zenoh, xxhash" 2>/dev/null; then
    echo "ops/setup.sh: installing ${ROS_TEST_PACKAGES[*]} into $ROS_TEST_VENV" >&2
    python3 -m venv "$ROS_TEST_VENV"
    "$ROS_TEST_VENV/bin/python" -m pip install --quiet "${ROS_TEST_PACKAGES[@]}"
  fi
fi
