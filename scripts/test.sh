#!/usr/bin/env bash
# Sets up everything the tests need from the registries, builds, and runs every test:
# lints, the Rust tests (cargo test, release profile) and the Python tests (pytest, SB3, torch and
# Ray RLlib included). On a fresh 2-core machine: ~3 min of downloads, ~4 min for the extension's build,
# ~2 min for the Rust tests' build, then the tests themselves.
set -euo pipefail
cd "$(dirname "$0")/.."
export PIP_DISABLE_PIP_VERSION_CHECK=1 CARGO_TERM_COLOR=never
start=$SECONDS
stamp() { echo "   ($((SECONDS - start)) s so far)"; }

echo "== install (PyPI) and build the extension (maturin, release); cargo's progress follows"
log=$(mktemp)
# -v makes pip pass on cargo's "Compiling ..." lines while the wheel builds: those are shown as
# they come, everything goes to the log, which is printed if the install fails.
set +e
python3 -m pip install -v -e ".[train,test,ray]" 2>&1 | tee "$log" |
    grep --line-buffered -E "^\s*(Compiling|Finished|Successfully installed)" | sed -u 's/^ */   /'
status=${PIPESTATUS[0]}
set -e
if [ "$status" -ne 0 ]; then
    tail -n 80 "$log"
    echo "pip install failed (full log: $log)"
    exit 1
fi
stamp
# The browser UI's test drives Debian's Chromium through Playwright (Playwright's own browser
# download is not used). Installed when missing and possible (root with apt); else that test skips.
if ! command -v chromium >/dev/null 2>&1; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        echo "== apt-get install chromium (for the browser UI's test)"
        (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) ||
            echo "   chromium could not be installed: tests/test_explore_ui.py will skip"
        stamp
    else
        echo "   no chromium and no root apt-get: tests/test_explore_ui.py will skip"
    fi
fi
YCB_DIR=$(python3 -c "import fistd.objects as o; print(o.ycb_dir())")
export FISTD_YCB_DIR="$YCB_DIR"

echo "== lint (clippy, which needs a build of its own, is in scripts/lint.sh)"
cargo fmt --check
python3 -m ruff check env agents tests benches
stamp

echo "== cargo test --release (the physics and the GP are slow unoptimised; release builds in ~2 min)"
cargo test --release 2>&1 | grep -vE "^test .* \.\.\. ok$|^$|^running [0-9]+ tests?$"
stamp

echo "== pytest"
python3 -m pytest -q tests
stamp
