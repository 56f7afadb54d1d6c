#!/usr/bin/env bash
# Builds in release and runs the default scenario: the paper's L2 start with the
# hypercatadioptric camera. Extra arguments go to `trifocal-servo run`, e.g. --set noise_px=1.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet --bin trifocal-servo
exec target/release/trifocal-servo run launch/scenarios/l2-hypercatadioptric.toml --in-process "$@"
