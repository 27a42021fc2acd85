#!/usr/bin/env bash
# Sets up everything the tests need from the registries, builds, and runs every test:
# lints, the Rust tests (cargo test) and the Python tests (pytest, SB3 and torch included).
set -euo pipefail
cd "$(dirname "$0")/.."
export PIP_DISABLE_PIP_VERSION_CHECK=1 CARGO_TERM_COLOR=never

echo "== install (PyPI) and build the extension (maturin, release)"
python3 -m pip install --quiet -e ".[train,test]"
YCB_DIR=$(python3 -c "import fistd.objects as o; print(o.ycb_dir())")
export FISTD_YCB_DIR="$YCB_DIR"

echo "== lint (clippy, which needs a build of its own, is in scripts/lint.sh)"
cargo fmt --check
python3 -m ruff check env agents tests benches

echo "== cargo test"
cargo test --quiet 2>&1 | tail -n 60

echo "== pytest"
python3 -m pytest -q tests
