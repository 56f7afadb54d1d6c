#!/usr/bin/env python3
"""A camera in Python, with the trifocal_servo package (apis/python): a feature camera that
renders the synthetic camera's scene from the plant's ground truth, or (``--images FOLDER``) an
image camera that plays a recording as a real camera would stream it.

Declare it in a scenario (or with --set) and run the launcher:

    trifocal-servo run launch/scenarios/l2-hypercatadioptric.toml \
        --set timing.mode=realtime \
        --set 'services.camera={ command = ["python3", "examples/python/camera.py"] }'

The launcher appends ``--domain NAME --scenario RUN_DIR/scenario.toml --run-dir RUN_DIR``. The
camera publishes the target view once, then a frame per tick: in realtime every Ts of the wall
clock from the latest pose moved on to the exposure, in lockstep frame n from pose n. On SIGTERM
it writes ``RUN_DIR/<service>_frames.json`` (what it sent) and exits 0.

With ``--images FOLDER`` (a recording, ``trifocal-servo run --record-images``, or a folder of
PNGs with ``teach/target.png``) it is an image camera that reads no pose: declare it with
``subscribes = []``, ``camera.output = "images"`` and ``timing.mode = "realtime"``:

    CAMERA='{ command = ["python3", "examples/python/camera.py", "--images", "DIR/recording"], subscribes = [] }'
    trifocal-servo run launch/scenarios/l2-hypercatadioptric.toml \
        --set timing.mode=realtime --set camera.output=images --set "services.camera=$CAMERA"

It publishes the teach image once on ``target_image``, waits until the tracker listens on
``image`` (a camera that streams to nobody loses its first frames), then sends one recorded
frame per Ts in order (seq from 0, exposed now, ``time_s`` since frame 0); at the recording's
end it stops sending and waits for SIGTERM. The built-in tracker does the rest.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from trifocal_servo import ipc, msgs, png
from trifocal_servo.recording import Recording
from trifocal_servo.scene import Scene, launcher_json, pose_at

#: How often a waiting image camera looks at the tracker's subscription and the stop flag, s.
WAIT_S = 0.02


def main() -> int:
    run = ipc.RunArgs.parse()
    own = argparse.ArgumentParser(prog="camera.py")
    own.add_argument("--camera-number", type=int, default=1, help="header.source = 100 + N")
    own.add_argument("--launcher", help="the trifocal-servo binary (for the scene)")
    own.add_argument("--images", type=Path, metavar="FOLDER", help="play this recording's images")
    opts = own.parse_args(run.rest)
    if run.scenario is None or run.run_dir is None:
        own.error("--scenario and --run-dir are missing: start it from a scenario's [services.camera]")

    stop = ipc.Stop()  # first: a stop order during start-up must not kill the process
    if opts.images is not None:
        return play_images(run, opts, stop)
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


def play_images(run: ipc.RunArgs, opts, stop: ipc.Stop) -> int:
    """The image camera: the recording's teach image, then a frame per tick (see the top)."""
    scene = launcher_json(["contract", "--scene", str(run.scenario)], opts.launcher)
    width, height = int(scene["camera"]["width"]), int(scene["camera"]["height"])
    period_s = float(scene["timing"]["period_s"])
    if scene["timing"]["mode"] != "realtime" or scene.get("camera_output") != "images":
        raise SystemExit(
            "camera.py --images plays images on its own clock: the scenario needs "
            'timing.mode = "realtime" and camera.output = "images" (and subscribes = [])'
        )
    recording = Recording.open(opts.images)
    if recording.teach_image is None:
        raise SystemExit(f"{opts.images}: no teach image (teach/target.png)")
    # Every image at the size of [camera] before anything is sent (the IHDR only).
    for path in [recording.teach_image, *recording.frames]:
        if png.read_size(path) != (width, height):
            w, h = png.read_size(path)
            raise SystemExit(f"{path} is {w} x {h} px, the scenario's [camera] {width} x {height}")
    source = msgs.source.CAMERA_BASE + opts.camera_number

    node = ipc.open_node(ipc.run_config(run.run_dir, run.domain), run.service)
    ports = ipc.ImageCameraPorts.open(node, width, height)
    teach = png.read_grey(recording.teach_image)
    ports.target_image.send(teach.pixels, 0, msgs.monotonic_ns(), source, 0.0)

    # The tracker subscribes to `image` once it has taught from the teach image (history 1:
    # delivered by update_connections); frames sent before would be lost.
    while not stop.requested and ports.frames.subscribers() == 0:
        ports.target_image.update_connections()
        time.sleep(WAIT_S)

    seq = 0
    first_ns = 0
    due = time.monotonic()
    upcoming = png.read_grey(recording.frames[0]).pixels
    while not stop.requested and upcoming is not None:
        time.sleep(max(0.0, due - time.monotonic()))
        if stop.requested:
            break
        now = msgs.monotonic_ns()
        first_ns = first_ns or now
        ports.target_image.update_connections()
        ports.frames.send(upcoming, seq, now, source, (now - first_ns) * 1e-9)
        seq += 1
        # The next frame is decoded while waiting for its tick; ticks slept through are
        # skipped (not fired in a burst), as the Rust camera does.
        upcoming = None
        if seq < len(recording.frames):
            upcoming = png.read_grey(recording.frames[seq]).pixels
        due += period_s
        late = time.monotonic() - due
        if late > 0:
            due += period_s * (int(late / period_s) + 1)
    if upcoming is None:
        print(f"camera: the recording ended after {seq} frames; waiting to be stopped", flush=True)
    while not stop.requested:
        ports.target_image.update_connections()
        time.sleep(0.2)

    report = {
        "frames_sent": ports.frames.count,
        "last_seq": seq - 1,
        "recording_frames": len(recording.frames),
        "teach_image": [teach.width, teach.height],
    }
    (run.run_dir / f"{run.service}_frames.json").write_text(json.dumps(report) + "\n")
    print(f"camera: stopped after {seq} frames", flush=True)
    del ports
    del node
    return 0


if __name__ == "__main__":
    sys.exit(main())
