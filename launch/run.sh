#!/usr/bin/env bash
# Builds in release and runs the default scenario as separate processes over iceoryx2: the
# paper's L2 start with the hypercatadioptric camera. Extra arguments go to
# `trifocal-servo run`, e.g. --set noise_px=1, --in-process, --domain NAME.
set -euo pipefail
cd "$(dirname "$0")/.."
# The launcher and the four services it spawns (it finds them next to itself).
cargo build --release --quiet --bins
exec target/release/trifocal-servo run launch/scenarios/l2-hypercatadioptric.toml "$@"
