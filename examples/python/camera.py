#!/usr/bin/env python3
"""A feature camera in Python: the synthetic camera's scene, rendered from the plant's ground
truth, published over iceoryx2 with the trifocal_servo package (apis/python).

Declare it in a scenario (or with --set) and run the launcher:

    trifocal-servo run launch/scenarios/l2-hypercatadioptric.toml \
        --set timing.mode=realtime \
        --set 'services.camera={ command = ["python3", "examples/python/camera.py"] }'

The launcher appends ``--domain NAME --scenario RUN_DIR/scenario.toml --run-dir RUN_DIR``. The
camera publishes the target view once, then a frame per tick: in realtime every Ts of the wall
clock from the latest pose moved on to the exposure, in lockstep frame n from pose n. On SIGTERM
it writes ``RUN_DIR/<service>_frames.json`` (what it sent) and exits 0.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from trifocal_servo import ipc, msgs
from trifocal_servo.scene import Scene, pose_at


def main() -> int:
    run = ipc.RunArgs.parse()
    own = argparse.ArgumentParser(prog="camera.py")
    own.add_argument("--camera-number", type=int, default=1, help="header.source = 100 + N")
    own.add_argument("--launcher", help="the trifocal-servo binary (for the scene)")
    opts = own.parse_args(run.rest)
    if run.scenario is None or run.run_dir is None:
        own.error("--scenario and --run-dir are missing: start it from a scenario's [services.camera]")

    stop = ipc.Stop()  # first: a stop order during start-up must not kill the process
    scene = Scene.load(run.scenario, opts.launcher)
    # Refuse to run a renderer that disagrees with the Rust synthetic camera.
    check_error = scene.check()
    source = msgs.source.CAMERA_BASE + opts.camera_number

    node = ipc.open_node(ipc.run_config(run.run_dir, run.domain), run.service)
    ports = ipc.CameraPorts.open(node, ground_truth=True)

    with ports.target_view.loan() as view:
        view.header.set(0, msgs.monotonic_ns(), source)
        view.extend(scene.render((0.0, 0.0, 0.0)))
        target_len = view.len

    realtime = scene.mode == "realtime"
    seq = 0
    latest: msgs.GroundTruthPose | None = None
    first_ns: int | None = None
    due: float | None = None  # the next tick, time.monotonic() s

    def send(pose: tuple[float, float, float], capture_ns: int, time_s: float) -> None:
        nonlocal seq
        # History for late subscribers of the target view, before this wake-up's frame.
        ports.target_view.update_connections()
        with ports.frames.loan() as frame:
            frame.header.set(seq, capture_ns, source)
            frame.time_s = time_s
            frame.extend(scene.render(pose, seq))
        seq += 1

    while not stop.requested:
        if realtime and latest is not None:
            # A fixed schedule (a plain sleep of Ts would fall behind by each frame's time).
            due += scene.period_s
            time.sleep(max(0.0, due - time.monotonic()))
            if stop.requested:
                break
        elif not ports.poses.wait(0.2):
            # Lockstep, or realtime before the start: woken by the plant's poses only.
            continue
        for p in ports.poses.drain():
            latest = p
            if not realtime and p.header.seq == seq:
                send((p.x_m, p.y_m, p.phi_rad), msgs.monotonic_ns(), seq * scene.period_s)
        if realtime and latest is not None:
            now = msgs.monotonic_ns()
            if first_ns is None:
                first_ns, due = now, time.monotonic()
            # The exposure's pose: the latest, moved on with the command it carries.
            dt = max(0, now - latest.header.capture_ns) * 1e-9
            pose = pose_at((latest.x_m, latest.y_m, latest.phi_rad), latest.v_mps, latest.w_radps, dt)
            send(pose, now, (now - first_ns) * 1e-9)

    report = {
        "frames_sent": ports.frames.count,
        "last_seq": seq - 1,
        "target_view_features": target_len,
        "reference_bearing_error": check_error,
    }
    (run.run_dir / f"{run.service}_frames.json").write_text(json.dumps(report) + "\n")
    print(f"camera: stopped after {seq} frames", flush=True)
    # Ports before the node: iceoryx2 removes their resources as they go.
    del ports
    del node
    return 0


if __name__ == "__main__":
    sys.exit(main())
