#!/usr/bin/env bash
# The test command of furuta-mobo (see README): installs what the tests need on a fresh machine
# (the independent Python implementations they compare against, in .venv), then runs every test.
# Extra arguments go to `cargo nextest run` (e.g. `tests/run.sh -p furuta-msgs`).
#
# The tests run under cargo-nextest (.config/nextest.toml): every test in its own process, the
# tests of all binaries scheduled together, every test run even when one fails, and the last line
# counts what passed and failed in all of them. Then it checks that the tests left nothing behind:
# no file in the run's own temporary directory, no process they started. Exit status: non-zero if a
# build or a test failed or something was left behind.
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

# RustDDS's DDS Security plugins link the system's OpenSSL (openssl-sys finds it with pkg-config),
# and the keystore tests check what `furuta security` writes with the openssl command: Debian's
# libssl-dev, pkg-config and openssl, installed once where they are missing.
if ! pkg-config --exists openssl 2>/dev/null || ! command -v openssl >/dev/null; then
    sudo_if_needed=""
    [ "$(id -u)" -eq 0 ] || sudo_if_needed="sudo"
    $sudo_if_needed apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo_if_needed apt-get install -y -qq libssl-dev pkg-config openssl >/dev/null
fi

# cargo-nextest comes with this machine's toolchain; where it does not, it is installed once.
if ! cargo nextest --version >/dev/null 2>&1; then
    cargo install --locked cargo-nextest
fi

# The fake Quanser HIL library (libhil.so + its device process) that the Qube bridge's tests load at
# run time: cargo test does not build a cdylib or another package's binary for them.
cargo build --release --locked -p furuta-fake-hil

# The run's own temporary directory: tempfile, std::env::temp_dir and the Python/Node clients all
# honour TMPDIR, so whatever is in it afterwards was left by a test, whoever else uses /tmp. Every
# process started by a test inherits FURUTA_TEST_RUN, which is how the leftover check finds them
# (and only them: never another user's furuta on a shared machine); only cargo test gets it, not
# this script's own subshells.
run_id="$$-$(date +%s)"
base_tmp="${TMPDIR:-/tmp}"
run_tmp="$(mktemp -d "$base_tmp/furuta-tests-$run_id.XXXXXX")"
log="$base_tmp/furuta-tests-$run_id.log"

# The processes carrying this run's marker (none should remain once cargo test returns): pid and
# command line, one a line.
leftover_processes() {
    local env pid
    for env in /proc/[0-9]*/environ; do
        pid="${env#/proc/}"; pid="${pid%/environ}"
        [ "$pid" = "$$" ] && continue
        # grep opens the file itself, so one of a process that is gone (or a kernel thread's) is
        # silently skipped.
        if grep -qzx "FURUTA_TEST_RUN=$run_id" "$env" 2>/dev/null; then
            printf '%s %s\n' "$pid" "$( { tr '\0' ' ' < "/proc/$pid/cmdline"; } 2>/dev/null || true)"
        fi
    done
}

# Release profile: the numerics tests run thousands of simulated episodes. No doc tests: the
# crates have none (nextest does not run them).
start=$(date +%s)
set +e
TMPDIR="$run_tmp" FURUTA_TEST_RUN="$run_id" cargo nextest run --release --workspace --locked --no-fail-fast "$@" 2>&1 | tee "$log"
status=${PIPESTATUS[0]}
set -e
elapsed=$(( $(date +%s) - start ))

# One line for the whole run, from nextest's `Starting N tests across B binaries (S skipped)` and
# `Summary [...] N tests run: P passed, F failed, ...` lines; the failed tests are the ones it
# lists after the summary (FAIL, TIMEOUT, a signal, a leak that fails).
summary=$(awk -v elapsed="$elapsed" '
    /^ *Starting [0-9]+ tests? across [0-9]+ binar/ { binaries = $5; started = 1 }
    /^ *Summary \[/ {
        summarised = 1
        line = $0
        if (match(line, /[0-9]+ passed/)) passed = substr(line, RSTART, RLENGTH) + 0
        if (match(line, /[0-9]+ failed/)) failed += substr(line, RSTART, RLENGTH) + 0
        if (match(line, /[0-9]+ timed out/)) failed += substr(line, RSTART, RLENGTH) + 0
        if (match(line, /[0-9]+ skipped/)) ignored = substr(line, RSTART, RLENGTH) + 0
        next
    }
    summarised && /^ +(FAIL|TIMEOUT|LEAK-FAIL|ABORT|SIG[A-Z]+) +\[/ {
        name = $0; sub(/^ +[^]]*\] +/, "", name); sub(/^\( *[0-9]+\/[0-9]+\) +/, "", name)
        bad = bad (bad ? ", " : "") name
    }
    END {
        if (!started || !summarised) exit 1
        printf "tests: %d passed, %d failed, %d ignored in %d binaries; failed tests: %s; %d min %d s\n", passed, failed, ignored, binaries, (bad ? bad : "none"), elapsed / 60, elapsed % 60
    }' "$log") || summary=""
rm -f "$log"

# Nothing left behind. Processes first (a live child may still be writing its files); they are
# named, then stopped, and the files named, then removed, so the next run starts clean.
sleep 1
procs=$(leftover_processes)
files=$(cd "$run_tmp" && find . -mindepth 1 -maxdepth 1 | sed 's|^\./||' | sort)
if [ -n "$procs" ]; then
    echo "tests: leftover processes started by the tests (pid, command line):" >&2
    echo "$procs" | sed 's/^/  /' >&2
    echo "$procs" | while read -r pid _; do kill -TERM "$pid" 2>/dev/null || true; done
fi
if [ -n "$files" ]; then
    echo "tests: leftover files in the tests' temporary directory ($run_tmp):" >&2
    echo "$files" | sed 's/^/  /' >&2
fi
rm -rf "$run_tmp"

if [ -z "$summary" ]; then
    echo "tests: no test ran: the build failed (see above)"
    exit $(( status ? status : 1 ))
fi
echo "$summary"
if [ -n "$procs$files" ]; then
    echo "tests: left behind: $(printf '%s' "$procs" | grep -c '^' || true) processes, $(printf '%s' "$files" | grep -c '^' || true) files (named above)"
    exit 1
fi
exit "$status"
