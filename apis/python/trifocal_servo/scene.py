"""A simulated feature camera's scene: what the synthetic camera (common/pipeline/src/camera.rs)
renders, in Python.

The scene's points are seeded PCG-64 draws of the Rust side, so they are not redrawn here:
``trifocal-servo contract --scene SCENARIO`` prints them with the calibration, the noise and the
faults, and two noise-free reference views that :meth:`Scene.check` reproduces before a camera
runs (a renderer that disagrees with the Rust one refuses to start). The pixel noise is drawn
from Python's own generator: the same distribution, not the same draws, so a Python camera's
run is statistically, not bitwise, the synthetic camera's.
"""

from __future__ import annotations

import json
import math
import os
import random
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

Vec3 = tuple[float, float, float]
Pixel = tuple[float, float]
#: (x_m, y_m, phi_rad) in the target frame.
Pose = tuple[float, float, float]
#: What a camera reports of a point: (track_id, pixel, unit bearing in the robot frame).
Observation = tuple[int, Pixel, Vec3]

#: Closest a point may be to a model's projection centre (geometry's MIN_DEPTH).
MIN_DEPTH = 1e-9


def find_launcher(explicit: str | None = None) -> str:
    """The ``trifocal-servo`` binary: ``explicit``, else ``$TRIFOCAL_SERVO_BIN``, else the
    process that started this one when it is the launcher (a camera of ``[services.camera]``),
    else ``trifocal-servo`` on PATH."""
    if explicit:
        return explicit
    if os.environ.get("TRIFOCAL_SERVO_BIN"):
        return os.environ["TRIFOCAL_SERVO_BIN"]
    try:
        parent = os.readlink(f"/proc/{os.getppid()}/exe")
        if Path(parent).name == "trifocal-servo":
            return parent
    except OSError:
        pass
    on_path = shutil.which("trifocal-servo")
    if on_path:
        return on_path
    raise FileNotFoundError(
        "cannot find the trifocal-servo launcher: put it on PATH, set TRIFOCAL_SERVO_BIN, "
        "or pass its path"
    )


def launcher_json(args: Sequence[str], launcher: str | None = None) -> dict:
    """``trifocal-servo ARGS`` parsed as JSON (its error text on failure)."""
    exe = find_launcher(launcher)
    done = subprocess.run([exe, *args], capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{exe} {' '.join(args)} failed: {done.stderr.strip()}")
    return json.loads(done.stdout)


@dataclass(frozen=True)
class CameraModel:
    """The ideal-lens perspective and unified models of geometry's ``Camera`` (METHOD.md,
    "Camera models"). A calibration with lens distortion is refused: its inverse is not
    reproduced here."""

    model: str  # "perspective" | "unified"
    f_px: float
    fy_px: float
    skew_px: float
    cx: float
    cy: float
    width: int
    height: int
    zeta: float = 0.0

    @classmethod
    def from_calibration(cls, cal: dict) -> "CameraModel":
        if cal.get("distortion") not in (None, {"kind": "none"}, "none"):
            raise ValueError(
                f"camera.distortion = {cal['distortion']}: the Python camera model has no lens "
                "distortion; use a calibration without it"
            )
        if cal["model"] not in ("perspective", "unified"):
            raise ValueError(f"camera.model = {cal['model']!r} is not perspective or unified")
        return cls(
            model=cal["model"],
            f_px=float(cal["f_px"]),
            fy_px=float(cal.get("fy_px") or cal["f_px"]),
            skew_px=float(cal.get("skew_px", 0.0)),
            cx=float(cal["cx"]),
            cy=float(cal["cy"]),
            width=int(cal["width"]),
            height=int(cal["height"]),
            zeta=float(cal.get("zeta") or 0.0),
        )

    def project(self, b: Vec3) -> Pixel | None:
        """The pixel of a robot-frame bearing, None when the sensor does not see it."""
        n = math.sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2])
        if not (n > 0.0 and math.isfinite(n)):
            return None
        bx, by, bz = b[0] / n, b[1] / n, b[2] / n
        if self.model == "perspective":
            # Image u = robot x, image v (down) = robot -z; depth along robot +y.
            nx, ny, depth = bx, -bz, by
        else:
            nx, ny, depth = bx, by, bz + self.zeta
        if depth <= MIN_DEPTH:
            return None
        # In the Rust order of operations, so that pixels agree to the last bits.
        u = nx * (self.f_px / depth) + self.skew_px * (ny / depth) + self.cx
        v = ny * (self.fy_px / depth) + self.cy
        if not (0.0 <= u < self.width and 0.0 <= v < self.height):
            return None
        return (u, v)

    def lift(self, px: Pixel) -> Vec3 | None:
        """The unit robot-frame bearing of a pixel (it may lie just outside the image)."""
        if not (math.isfinite(px[0]) and math.isfinite(px[1])):
            return None
        my = (px[1] - self.cy) / self.fy_px
        mx = (px[0] - self.cx - self.skew_px * my) / self.f_px
        if self.model == "perspective":
            ray = (mx, 1.0, -my)
        else:
            # The paper's eq. 2 in the form without a singularity at the horizon (camera.rs).
            r2 = mx * mx + my * my
            gamma = math.sqrt(1.0 + (1.0 - self.zeta * self.zeta) * r2)
            t = (self.zeta + gamma) / (1.0 + r2)
            ray = (t * mx, t * my, (gamma - self.zeta * r2) / (1.0 + r2))
        n = math.sqrt(ray[0] ** 2 + ray[1] ** 2 + ray[2] ** 2)
        if not (n > 1e-300 and math.isfinite(n)):
            return None
        return (ray[0] / n, ray[1] / n, ray[2] / n)


def bearing(pose: Pose, height: float, point: Vec3) -> Vec3 | None:
    """Unit bearing of a world point from a camera at ``pose`` and ``height``, in its robot
    frame: ``Rz(phi)^T (X - C)``."""
    dx, dy, dz = point[0] - pose[0], point[1] - pose[1], point[2] - height
    s, c = math.sin(pose[2]), math.cos(pose[2])
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    n = math.sqrt(lx * lx + ly * ly + dz * dz)
    if n <= 1e-12:
        return None
    return (lx / n, ly / n, dz / n)


def pose_at(pose: Pose, v: float, w: float, dt: float) -> Pose:
    """The unicycle moved on by ``dt`` s at (v, w), exactly (trifocal_control::integrate):
    x' = -sin(phi) v, y' = cos(phi) v, phi' = w."""
    half = 0.5 * w * dt
    sinc = 1.0 - half * half / 6.0 if abs(half) < 1e-4 else math.sin(half) / half
    chord = v * dt * sinc
    mid = pose[2] + half
    return (pose[0] - chord * math.sin(mid), pose[1] + chord * math.cos(mid), pose[2] + w * dt)


@dataclass
class Scene:
    """A scenario's point scene as the synthetic camera renders it."""

    camera: CameraModel
    points: list[Vec3]
    noise_px: float
    dropout: float
    wrong_match_rate: float
    empty_frames: set[int]
    nan_frames: set[int]
    start: Pose
    period_s: float
    mode: str  # "lockstep" | "realtime"
    reference: dict
    rng: random.Random = field(default_factory=random.Random)
    #: The cameras' height above the plane of the points' heights (camera.rs: 0).
    height: float = 0.0

    @classmethod
    def from_json(cls, scene: dict, seed: int | None = None) -> "Scene":
        if scene.get("camera_output", "features") != "features":
            raise ValueError(
                f"camera.output = {scene['camera_output']!r}: this scene renders features only"
            )
        faults = scene.get("faults", {})
        return cls(
            camera=CameraModel.from_calibration(scene["camera"]),
            points=[tuple(p) for p in scene["points"]],
            noise_px=float(scene["noise_px"]),
            dropout=float(scene["dropout"]),
            wrong_match_rate=float(scene["wrong_match_rate"]),
            empty_frames=set(faults.get("empty_frames", [])),
            nan_frames=set(faults.get("nan_frames", [])),
            start=tuple(scene["start"]),
            period_s=float(scene["timing"]["period_s"]),
            mode=scene["timing"]["mode"],
            reference=scene["reference"],
            rng=random.Random(scene["seed"] if seed is None else seed),
        )

    @classmethod
    def load(cls, scenario: Path | str, launcher: str | None = None) -> "Scene":
        """The scene of a (resolved) scenario file, from ``trifocal-servo contract --scene``."""
        return cls.from_json(launcher_json(["contract", "--scene", str(scenario)], launcher))

    def _observe(self, pose: Pose, point: Vec3, noise_px: float) -> tuple[Pixel, Vec3] | None:
        b = bearing(pose, self.height, point)
        px = self.camera.project(b) if b is not None else None
        if px is None:
            return None
        noisy = (px[0] + self.rng.gauss(0.0, 1.0) * noise_px, px[1] + self.rng.gauss(0.0, 1.0) * noise_px)
        lifted = self.camera.lift(noisy)
        return None if lifted is None else (noisy, lifted)

    def render(self, pose: Pose, seq: int | None = None, exact: bool = False) -> list[Observation]:
        """What the camera at ``pose`` sees: every visible point under its index as track id,
        with pixel noise, dropout and wrong matches, then frame ``seq``'s injected faults
        (none for the target view: ``seq=None``). ``exact``: no noise and no faults."""
        noise = 0.0 if exact else self.noise_px
        seen: list[Observation] = []
        for track_id, point in enumerate(self.points):
            got = self._observe(pose, point, noise)
            if got is None:
                continue
            if not exact and self.dropout > 0.0 and self.rng.random() < self.dropout:
                continue
            pixel, b = got
            if not exact and self.wrong_match_rate > 0.0 and self.rng.random() < self.wrong_match_rate:
                # The tracker latched onto another point: its measurement under this id.
                other = self._observe(pose, self.rng.choice(self.points), noise)
                if other is not None:
                    pixel, b = other
            seen.append((track_id, pixel, b))
        if exact or seq is None:
            return seen
        if seq in self.empty_frames:
            return []
        if seq in self.nan_frames:
            nan = float("nan")
            return [(i, p, (nan, nan, nan)) for i, p, _ in seen]
        return seen

    def check(self, tolerance: float = 1e-9) -> float:
        """Renders the Rust side's noise-free reference views (target and start) and returns the
        largest bearing difference; raises ValueError when ids or bearings disagree."""
        worst = 0.0
        for name in ("target", "start"):
            ref = self.reference[name]
            mine = self.render(tuple(ref["pose"]), exact=True)
            ids = [f[0] for f in ref["features"]]
            if [m[0] for m in mine] != ids:
                raise ValueError(
                    f"the {name} view shows points {[m[0] for m in mine]}, the Rust camera {ids}"
                )
            for (_, _, b), (_, _, rb) in zip(mine, ref["features"]):
                worst = max(worst, max(abs(x - y) for x, y in zip(b, rb)))
        if worst > tolerance:
            raise ValueError(f"bearings differ from the Rust camera's by {worst:.3g} (> {tolerance})")
        return worst
