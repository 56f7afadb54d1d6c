#!/usr/bin/env python3
"""Reference vectors for the unified camera model from OpenCV contrib's omnidir (Mei) model.

Writes common/geometry/tests/data/omnidir_mei.json, read by common/geometry/tests/camera.rs.
The Rust `Camera::unified(zeta, f, cx, cy, w, h)` must equal `cv2.omnidir.projectPoints` with
xi = zeta, K = [f 0 cx; 0 f cy; 0 0 1], D = 0 and identity pose (rvec = tvec = 0).

Bearings are drawn uniformly on the unit sphere, restricted to the cap bz > -xi + 0.05 (the part
of the sphere the model maps one-to-one onto the image; below it the formula still returns a
pixel, but one that belongs to another ray) and to pixels within 5000 px of the principal point,
so the file tests the formula, not overflow. Requires numpy and opencv-contrib-python-headless:

    python3 -m venv /tmp/cvenv
    /tmp/cvenv/bin/pip install opencv-contrib-python-headless numpy
    /tmp/cvenv/bin/python tools/gen_omnidir_vectors.py
"""

import json
import pathlib

import cv2
import numpy as np

OUT = pathlib.Path(__file__).resolve().parent.parent / "common/geometry/tests/data/omnidir_mei.json"
SEED = 20240611
PER_CAMERA = 24
# (xi, f, cx, cy, width, height): every xi of interest, with non-centred principal points and
# non-round focal lengths so that no term can be dropped by accident.
CAMERAS = [
    (0.0, 310.25, 322.5, 241.75, 640, 480),
    (0.3, 142.875, 401.0, 299.5, 800, 600),
    (0.6, 95.5, 512.25, 383.0, 1024, 768),
    (0.9, 178.13692828863557, 400.0, 300.0, 800, 600),
    (1.0, 210.06226146291294, 400.0, 300.0, 800, 600),
    (1.0, 512.0, 960.5, 540.25, 1920, 1080),
]


def dump(value, indent: str = "") -> str:
    """JSON with one number list per line: diffable, and small enough to keep in git."""
    inner = indent + "  "
    if isinstance(value, dict):
        items = [f"{inner}{json.dumps(k)}: {dump(v, inner)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + "\n" + indent + "}"
    if isinstance(value, list) and value and isinstance(value[0], (dict, list)):
        items = [inner + dump(v, inner) for v in value]
        return "[\n" + ",\n".join(items) + "\n" + indent + "]"
    # repr of a float round-trips exactly, and json.dumps uses it.
    return json.dumps(value)


def main() -> None:
    rng = np.random.default_rng(SEED)
    cameras = []
    for xi, f, cx, cy, width, height in CAMERAS:
        k = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
        bearings = []
        while len(bearings) < PER_CAMERA:
            b = rng.normal(size=3)
            b /= np.linalg.norm(b)
            if b[2] + xi <= 0.05:
                continue
            m = b[:2] / (b[2] + xi)
            if np.linalg.norm(m) * f > 5000.0:
                continue
            bearings.append(b)
        pts = np.array(bearings, dtype=np.float64).reshape(1, -1, 3)
        pixels, _jacobian = cv2.omnidir.projectPoints(
            pts, np.zeros(3), np.zeros(3), k, float(xi), np.zeros(4)
        )
        pixels = pixels.reshape(-1, 2)
        cameras.append(
            {
                "xi": xi,
                "f_px": f,
                "cx": cx,
                "cy": cy,
                "width": width,
                "height": height,
                "bearings": [[float(c) for c in b] for b in bearings],
                "pixels": [[float(c) for c in p] for p in pixels],
            }
        )
    doc = {
        "about": (
            "Unified-model reference vectors produced by tools/gen_omnidir_vectors.py with "
            f"OpenCV {cv2.__version__} (opencv-contrib-python-headless): "
            "cv2.omnidir.projectPoints(bearings of shape (1,N,3) float64, rvec=0, tvec=0, "
            "K=[f 0 cx; 0 f cy; 0 0 1], xi, D=zeros(4)). Bearings are unit vectors drawn "
            f"uniformly (numpy seed {SEED}) on the cap bz > -xi + 0.05, pixels within 5000 px "
            "of the principal point; some pixels lie outside the image on purpose. "
            "Rust: Camera::unified(xi, f_px, cx, cy, width, height)."
        ),
        "opencv_version": cv2.__version__,
        "cameras": cameras,
    }
    OUT.write_text(dump(doc) + "\n")
    print(f"wrote {OUT} ({OUT.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
