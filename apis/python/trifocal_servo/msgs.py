"""The messages of docs/CONTRACT.md as ctypes structures.

Each payload has the exact C layout of its Rust type (``#[repr(C)]``, little-endian, 8-byte
alignment, every gap an explicit ``_pad``) and a ``type_name()`` static method: iceoryx2's
Python binding takes the payload's type name from it and compares name, size and alignment
with the Rust side when a port opens a service. ``python -m trifocal_servo.check`` compares
every size, alignment, field offset and type name here with ``trifocal-servo contract``.
"""

from __future__ import annotations

import ctypes
import math
import time
from ctypes import c_double, c_uint8, c_uint32, c_uint64
from typing import Iterable, Sequence

CONTRACT_VERSION = 2
MAX_FEATURES = 256
FAILURE_TEXT_CAPACITY = 256


def monotonic_ns() -> int:
    """CLOCK_MONOTONIC in ns: the clock of every ``*_ns`` stamp, shared by all processes."""
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


class source:
    """Values of ``Header.source``: who published a sample (a camera of yours: 100 + n)."""

    UNKNOWN = 0
    SYNTHETIC_CAMERA = 1
    TENSOR = 2
    CONTROL = 3
    PLANT = 4
    LAUNCHER = 5
    TRACKER = 6
    CAMERA_BASE = 100


class feature_flags:
    VALID = 1 << 0


class _Named(ctypes.Structure):
    """A contract structure: ``type_name()`` is ``trifocal_servo/<Class>/v2``."""

    @classmethod
    def zeroed(cls):
        return cls()  # ctypes zero-initialises


def _type_name(cls: type) -> str:
    return f"trifocal_servo/{cls.__name__}/v{CONTRACT_VERSION}"


class Header(_Named):
    _fields_ = [
        ("seq", c_uint64),
        ("capture_ns", c_uint64),
        ("publish_ns", c_uint64),
        ("source", c_uint32),
        ("_pad", c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name(Header)

    def set(self, seq: int, capture_ns: int, source: int) -> None:
        self.seq, self.capture_ns, self.publish_ns, self.source, self._pad = (
            seq,
            capture_ns,
            0,
            source,
            0,
        )

    def stamp_publish(self) -> None:
        self.publish_ns = monotonic_ns()


class Feature(_Named):
    _fields_ = [
        ("track_id", c_uint32),
        ("flags", c_uint32),
        ("pixel", c_double * 2),
        ("bearing", c_double * 3),
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name(Feature)

    def is_usable(self) -> bool:
        """VALID, every value finite, a bearing that is not zero (``Feature::is_usable``)."""
        values = list(self.pixel) + list(self.bearing)
        return (
            bool(self.flags & feature_flags.VALID)
            and all(math.isfinite(v) for v in values)
            and any(v != 0.0 for v in self.bearing)
        )


class IdBearing(_Named):
    _fields_ = [("track_id", c_uint32), ("_pad", c_uint32), ("bearing", c_double * 3)]

    @staticmethod
    def type_name() -> str:
        return _type_name(IdBearing)


class _FeatureList:
    """``features[..len]`` with the Rust accessors: ``push``, ``features``, ``check``."""

    def push(
        self, track_id: int, pixel: Sequence[float], bearing: Sequence[float]
    ) -> bool:
        """Appends a VALID feature; False (nothing stored) when the frame is full."""
        n = self.len
        if n >= MAX_FEATURES:
            return False
        f = self.features[n]
        f.track_id, f.flags = track_id, feature_flags.VALID
        f.pixel[0], f.pixel[1] = pixel
        f.bearing[0], f.bearing[1], f.bearing[2] = bearing
        self.len = n + 1
        return True

    def extend(self, features: Iterable[tuple[int, Sequence[float], Sequence[float]]]) -> int:
        """Pushes (track_id, pixel, bearing) tuples until full; returns how many were stored."""
        stored = 0
        for track_id, pixel, bearing in features:
            if not self.push(track_id, pixel, bearing):
                break
            stored += 1
        return stored

    def used(self) -> list[Feature]:
        """``features[..len]``, ``len`` clamped to the capacity (``features()`` in Rust)."""
        return list(self.features[: min(self.len, MAX_FEATURES)])

    def check(self) -> str | None:
        """Why consumers would refuse this frame (``FeatureFrame::check``), None if usable."""
        if self.len > MAX_FEATURES:
            return f"len {self.len} exceeds the capacity of {MAX_FEATURES}"
        if self.len == 0:
            return "no features"
        for i, f in enumerate(self.used()):
            if not f.is_usable():
                return f"feature {i} is flagged invalid, not finite or has a zero bearing"
        return None


class FeatureFrame(_Named, _FeatureList):
    """What the camera saw at one tick (topic ``trifocal_servo/feature_frame``)."""

    _fields_ = [
        ("header", Header),
        ("time_s", c_double),
        ("len", c_uint32),
        ("_pad", c_uint32),
        ("features", Feature * MAX_FEATURES),
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name(FeatureFrame)


class TargetView(_Named, _FeatureList):
    """The teach view p'' at the target pose (topic ``trifocal_servo/target_view``)."""

    _fields_ = [
        ("header", Header),
        ("len", c_uint32),
        ("_pad", c_uint32),
        ("features", Feature * MAX_FEATURES),
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name(TargetView)


class ReferenceViews(_Named):
    _fields_ = [
        ("header", Header),
        ("refs_seq", c_uint64),
        ("kind", c_uint32),
        ("normaliser", c_uint32),
        ("tz_norm", c_double),
        ("alpha", c_double),
        ("phi1_rad", c_double),
        ("phi2_0_rad", c_double),
        ("target_len", c_uint32),
        ("initial_len", c_uint32),
        ("target", IdBearing * MAX_FEATURES),
        ("initial", IdBearing * MAX_FEATURES),
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name(ReferenceViews)


class TensorEstimate(_Named):
    _fields_ = [
        ("header", Header),
        ("refs_seq", c_uint64),
        ("kind", c_uint32),
        ("status", c_uint32),
        ("tensor", c_double * 27),
        ("matched", c_uint32),
        ("used", c_uint32),
        ("rejected", c_uint32),
        ("_pad", c_uint32),
        ("singular_ratio", c_double),
        ("rms_residual", c_double),
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name(TensorEstimate)


class VelocityCommand(_Named):
    _fields_ = [("header", Header), ("v_mps", c_double), ("w_radps", c_double)]

    @staticmethod
    def type_name() -> str:
        return _type_name(VelocityCommand)


class Odometry(_Named):
    _fields_ = [
        ("header", Header),
        ("distance_m", c_double),
        ("v_mps", c_double),
        ("w_radps", c_double),
        ("heading_rad", c_double),
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name(Odometry)


class GroundTruthPose(_Named):
    """The plant's pose (simulation only): ``capture_ns`` is when the robot is there, and
    (v, w) the command it applies from then on."""

    _fields_ = [
        ("header", Header),
        ("x_m", c_double),
        ("y_m", c_double),
        ("phi_rad", c_double),
        ("v_mps", c_double),
        ("w_radps", c_double),
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name(GroundTruthPose)


class Telemetry(_Named):
    _fields_ = [
        ("header", Header),
        ("t_s", c_double),
        ("xi1", c_double),
        ("xi2", c_double),
        ("xi1d", c_double),
        ("xi2d", c_double),
        ("psi_rad", c_double),
        ("features_used", c_uint32),
        ("phase", c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name(Telemetry)


class RunControl(_Named):
    _fields_ = [("header", Header), ("command", c_uint32), ("_pad", c_uint32)]

    @staticmethod
    def type_name() -> str:
        return _type_name(RunControl)


class RunFailure(_Named):
    _fields_ = [
        ("header", Header),
        ("kind", c_uint32),
        ("got", c_uint32),
        ("need", c_uint32),
        ("text_len", c_uint32),
        ("value", c_double),
        ("text", c_uint8 * FAILURE_TEXT_CAPACITY),
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name(RunFailure)

    def message(self) -> str:
        n = min(self.text_len, FAILURE_TEXT_CAPACITY)
        return bytes(self.text[:n]).decode("utf-8", errors="replace")


#: Capacity of ``ControlCheckpoint.controller``, words.
CONTROLLER_WORDS = 64


class ControlCheckpoint(_Named):
    """Control's state after a step, for a restarted control (the words of ``controller``
    are the control library's own)."""

    _fields_ = [
        ("header", Header),
        ("steps", c_uint64),
        ("refs_seq", c_uint64),
        ("next_refs_seq", c_uint64),
        ("stage", c_uint32),
        ("controller_len", c_uint32),
        ("t0_s", c_double),
        ("last_v_mps", c_double),
        ("last_w_radps", c_double),
        ("t_s", c_double),
        ("xi1", c_double),
        ("xi2", c_double),
        ("xi1d", c_double),
        ("xi2d", c_double),
        ("psi_rad", c_double),
        ("features_used", c_uint32),
        ("phase", c_uint32),
        ("controller", c_double * CONTROLLER_WORDS),
        ("initial_len", c_uint32),
        ("_pad", c_uint32),
        ("initial", IdBearing * MAX_FEATURES),
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name(ControlCheckpoint)


class ImageHeader(_Named):
    """The user header of an image sample (the payload is a slice of ``c_uint8``)."""

    _fields_ = [
        ("header", Header),
        ("time_s", c_double),
        ("width", c_uint32),
        ("height", c_uint32),
        ("stride", c_uint32),
        ("format", c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name(ImageHeader)


PIXEL_FORMAT_MONO8 = 1
#: Largest image a sample may carry (``trifocal_msgs::image``), and the largest row stride.
MAX_IMAGE_WIDTH = 4096
MAX_IMAGE_HEIGHT = 2048
MAX_IMAGE_STRIDE = 4096

#: The elements messages are made of, then every message, in the contract's order.
ELEMENTS: tuple[type[ctypes.Structure], ...] = (Header, Feature, IdBearing)
MESSAGES: tuple[type[ctypes.Structure], ...] = (
    FeatureFrame,
    TargetView,
    ReferenceViews,
    TensorEstimate,
    VelocityCommand,
    Odometry,
    GroundTruthPose,
    Telemetry,
    RunControl,
    RunFailure,
    ControlCheckpoint,
)
