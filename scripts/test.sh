#!/usr/bin/env bash
# The project's test command: installs build dependencies, then checks formatting, lints and
# runs every test.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup-debian.sh
cargo fmt --check
cargo clippy --release --all-targets -- -D warnings
cargo test --release
