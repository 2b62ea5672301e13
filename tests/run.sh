#!/usr/bin/env bash
# The test command of furuta-mobo (see README): installs what the tests need on a fresh machine
# (the independent Python implementations they compare against, in .venv), then runs every test.
# Extra arguments go to `cargo test` (e.g. `tests/run.sh -p furuta-msgs`).
set -euo pipefail
cd "$(dirname "$0")/.."

if [ ! -x .venv/bin/python ]; then
    python3 -m venv .venv
fi
.venv/bin/python -m pip install --quiet --disable-pip-version-check -r tests/python/requirements.txt
export FURUTA_PYTHON="$PWD/.venv/bin/python"
# The TypeScript MCAP reader (@mcap/core with @mcap/support's decoders), pinned by package-lock.json.
# npm ci rebuilds node_modules from scratch: only when it does not hold the locked tree already.
if ! cmp -s tests/js/package-lock.json tests/js/node_modules/.furuta-installed-lock; then
    npm ci --prefix tests/js --no-audit --no-fund --silent
    cp tests/js/package-lock.json tests/js/node_modules/.furuta-installed-lock
fi

# The fake Quanser HIL library (libhil.so + its device process) that the Qube bridge's tests load at
# run time: cargo test does not build a cdylib or another package's binary for them.
cargo build --release --locked -p furuta-fake-hil

# Release profile: the numerics tests run thousands of simulated episodes.
cargo test --release --workspace --locked "$@"
