#!/usr/bin/env python3
"""Reference vectors for the camera models with lens distortion, from OpenCV's own functions.

Writes common/geometry/tests/data/distortion.json, read by common/geometry/tests/camera.rs. Each
case is a camera (model, K with fx != fy and, where OpenCV models it, skew; distortion) and
bearings in OpenCV's camera frame (x right, y down, z forward; for omnidir the mirror axis is
z), with:

* ``pixels``: the projections, by ``cv2.omnidir.projectPoints`` (unified model + radtan D),
  ``cv2.projectPoints`` (pinhole + radtan k1 k2 p1 p2 k3) or ``cv2.fisheye.projectPoints``
  (pinhole + equidistant k1..k4);
* ``undistorted``: ``cv2.omnidir.undistortPoints`` / ``cv2.undistortPoints`` / ``cv2.fisheye.undistortPoints``
  (both with criteria of 100 iterations, eps 1e-15) of those pixels, the normalised
  points (x/z, y/z) of the bearings as OpenCV recovers them (bearings with z > 0.1 only: the
  normalised point of a ray at or behind z = 0 does not exist).

Requires numpy and opencv-contrib-python-headless:

    python3 -m venv /tmp/cvenv
    /tmp/cvenv/bin/pip install opencv-contrib-python-headless numpy
    /tmp/cvenv/bin/python tools/gen_distortion_vectors.py
"""

import json
import pathlib

import cv2
import numpy as np

# The same diffable JSON layout as the omnidir vectors.
from gen_omnidir_vectors import dump

DATA = pathlib.Path(__file__).resolve().parent.parent / "common/geometry/tests/data"
OUT = DATA / "distortion.json"
SEED = 20261221
PER_CAMERA = 40
# OpenCV's iterative undistortion, run to convergence (its default stops after a few steps).
CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15)

# (name, model, xi, fx, fy, skew, cx, cy, width, height, distortion)
CAMERAS = [
    ("omnidir-hyper", "unified", 0.9, 181.25, 176.5, 0.75, 402.5, 297.25, 800, 600,
     {"kind": "radtan", "k1": -0.052, "k2": 0.011, "p1": 1.3e-3, "p2": -7e-4}),
    ("omnidir-para", "unified", 1.0, 212.0, 209.5, 0.0, 398.0, 303.5, 800, 600,
     {"kind": "radtan", "k1": 0.031, "k2": -0.004, "p1": -6e-4, "p2": 9e-4}),
    ("omnidir-wide", "unified", 0.8, 320.0, 318.5, -0.4, 640.5, 480.25, 1280, 960,
     {"kind": "radtan", "k1": -0.21, "k2": 0.06, "p1": 2e-4, "p2": 4e-4}),
    ("pinhole-radtan", "perspective", None, 402.5, 398.75, 0.0, 401.0, 299.0, 800, 600,
     {"kind": "radtan", "k1": -0.28, "k2": 0.07, "p1": 1.2e-3, "p2": -8e-4, "k3": 0.0}),
    ("pinhole-radtan-k3", "perspective", None, 615.0, 612.0, 0.0, 642.0, 361.0, 1280, 720,
     {"kind": "radtan", "k1": 0.11, "k2": -0.24, "p1": -3e-4, "p2": 5e-4, "k3": 0.12}),
    # Skew 0: OpenCV's fisheye.undistortPoints ignores the skew its projectPoints applies.
    ("pinhole-equidistant", "perspective", None, 300.0, 301.5, 0.0, 400.5, 300.5, 800, 600,
     {"kind": "equidistant", "k1": 0.043, "k2": -0.011, "k3": 0.0021, "k4": -2.3e-4}),
]


def coefficients(d):
    if d["kind"] == "radtan":
        return np.array([d["k1"], d["k2"], d["p1"], d["p2"]] + ([d["k3"]] if "k3" in d else []))
    return np.array([d["k1"], d["k2"], d["k3"], d["k4"]])


def main() -> None:
    rng = np.random.default_rng(SEED)
    cases = []
    for name, model, xi, fx, fy, skew, cx, cy, width, height, dist in CAMERAS:
        k = np.array([[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        dc = coefficients(dist)
        bearings = []
        while len(bearings) < PER_CAMERA:
            b = rng.normal(size=3)
            b /= np.linalg.norm(b)
            if model == "unified":
                # Well inside the cap the model maps one-to-one (and the distortion's valid disc).
                m = b[:2] / (b[2] + xi) if b[2] + xi > 0.05 else None
                if m is None or np.linalg.norm(m) > 1.2:
                    continue
            else:
                if b[2] < 0.2 or np.linalg.norm(b[:2] / b[2]) > 1.0:
                    continue
            bearings.append(b)
        pts = np.array(bearings, dtype=np.float64).reshape(1, -1, 3)
        zero = np.zeros(3)
        if model == "unified":
            pixels, _ = cv2.omnidir.projectPoints(pts, zero, zero, k, float(xi), dc)
        elif dist["kind"] == "radtan":
            pixels, _ = cv2.projectPoints(pts, zero, zero, k, dc)
        else:
            pixels, _ = cv2.fisheye.projectPoints(pts, zero, zero, k, dc, alpha=skew / fx)
        pixels = pixels.reshape(-1, 2)
        front = [i for i, b in enumerate(bearings) if b[2] > 0.1]
        distorted = pixels[front].reshape(1, -1, 2)
        if model == "unified":
            undistorted = cv2.omnidir.undistortPoints(distorted, k, dc, np.array([xi]), np.eye(3))
        elif dist["kind"] == "radtan":
            undistorted = cv2.undistortPoints(distorted, k, dc, None, None, None, CRITERIA)
        else:
            undistorted = cv2.fisheye.undistortPoints(distorted, k, dc, None, None, None, CRITERIA)
        undistorted = undistorted.reshape(-1, 2)
        cases.append(
            {
                "name": name,
                "model": model,
                "xi": xi,
                "fx": fx,
                "fy": fy,
                "skew": skew,
                "cx": cx,
                "cy": cy,
                "width": width,
                "height": height,
                "distortion": dist,
                "bearings": [[float(c) for c in b] for b in bearings],
                "pixels": [[float(c) for c in p] for p in pixels],
                "front": front,
                "undistorted": [[float(c) for c in p] for p in undistorted],
            }
        )
    doc = {
        "about": (
            "Camera models with distortion, by tools/gen_distortion_vectors.py with OpenCV "
            f"{cv2.__version__} (opencv-contrib-python-headless): cv2.omnidir.projectPoints / "
            "undistortPoints (unified + radtan D), cv2.projectPoints / undistortPoints "
            "(pinhole + radtan), cv2.fisheye.projectPoints / undistortPoints (pinhole + "
            "equidistant; undistortion criteria 100 iterations, eps 1e-15), rvec = tvec = 0, K = [fx skew cx; 0 fy cy; 0 0 1]. Bearings in "
            f"OpenCV's camera frame (numpy seed {SEED}); 'undistorted' are the normalised "
            "points (x/z, y/z) of the bearings listed in 'front'."
        ),
        "opencv_version": cv2.__version__,
        "cases": cases,
    }
    OUT.write_text(dump(doc) + "\n")
    print(f"wrote {OUT} ({OUT.stat().st_size} bytes)")
    write_filestorage()


def write_filestorage() -> None:
    """Each case's calibration as cv2.FileStorage writes it, YAML and JSON, under the names a
    calibration script typically uses (tests/data/calibrations/NAME.yaml, NAME.json)."""
    folder = DATA / "calibrations"
    folder.mkdir(exist_ok=True)
    for name, model, xi, fx, fy, skew, cx, cy, width, height, dist in CAMERAS:
        k = np.array([[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        d = coefficients(dist).reshape(1, -1)
        for ext in ("yaml", "json"):
            path = folder / f"{name}.{ext}"
            fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
            fs.write("image_width", width)
            fs.write("image_height", height)
            fs.write("K", k)
            fs.write("D", d)
            if xi is not None:
                fs.write("xi", np.array([[xi]]))
            if dist["kind"] == "equidistant":
                fs.write("distortion_model", "equidistant")
            fs.release()
            print(f"wrote {path}")


if __name__ == "__main__":
    main()
