#!/usr/bin/env bash
# Every linter the project keeps clean: rustfmt, clippy (all targets, warnings are errors), ruff.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo fmt --check
cargo clippy --quiet --all-targets -- -D warnings
python3 -m ruff check env agents tests benches
python3 -m ruff format --check .
