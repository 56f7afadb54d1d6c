"""Joining a run over iceoryx2: the launcher's arguments, the run's domain, a node, the
contract's topics with their settings, and the ports of a camera.

The launcher starts a process of ``[services.<name>]`` with its command and arguments, then
``--domain NAME --scenario RUN_DIR/scenario.toml --run-dir RUN_DIR`` (and the graph's name in
``TRIFOCAL_SERVICE``). The run's iceoryx2 configuration is ``RUN_DIR/config/iceoryx2.toml``
(its ``global.prefix`` is the domain): :func:`run_config` loads it, and derives the same
prefix from the domain name only for a process started by hand without a run directory.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import importlib.metadata
import os
import re
import signal
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence, TypeVar

from . import msgs
from .topics import (
    FEATURE_FRAME,
    GROUND_TRUTH_POSE,
    IMAGE,
    TARGET_IMAGE,
    TARGET_VIEW,
    Topic,
    event_id,
)

#: The iceoryx2 release the Rust side is built with (Cargo.lock): iceoryx2 refuses a service
#: that another version created, so the wheel must be exactly this one.
ICEORYX2_VERSION = "0.10.0"


def _import_iceoryx2():
    try:
        found = importlib.metadata.version("iceoryx2")
    except importlib.metadata.PackageNotFoundError:
        raise ImportError(
            f"the iceoryx2 Python package is not installed: pip install iceoryx2=={ICEORYX2_VERSION}"
        ) from None
    if found != ICEORYX2_VERSION:
        raise ImportError(
            f"iceoryx2 {found} is installed, but the run's services use iceoryx2 "
            f"{ICEORYX2_VERSION} and iceoryx2 refuses services of another version: "
            f"pip install iceoryx2=={ICEORYX2_VERSION}"
        )
    import iceoryx2

    return iceoryx2


iox2 = _import_iceoryx2()

#: The domain the launcher uses unless told otherwise: iceoryx2's own default config.
DEFAULT_DOMAIN = "default"
_DOMAIN_NAME = re.compile(r"^[A-Za-z0-9_-]{1,40}$")


def domain_prefix(name: str) -> str | None:
    """The ``global.prefix`` of a domain: ``tfs_NAME.``; None for ``default`` (iceoryx2's own
    default prefix). Names are 1 to 40 letters, digits, ``_`` or ``-``."""
    if not _DOMAIN_NAME.match(name):
        raise ValueError(
            f"invalid domain name {name!r}: use 1 to 40 characters among letters, digits, _ and -"
        )
    return None if name == DEFAULT_DOMAIN else f"tfs_{name}."


@dataclass(frozen=True)
class RunArgs:
    """What the launcher appends to a process's command line."""

    domain: str
    scenario: Path | None
    run_dir: Path | None
    service: str  # the name the graph gives the process (its node name)
    rest: list[str]  # the arguments of the scenario's own `args`, untouched

    @classmethod
    def parse(cls, argv: Sequence[str] | None = None, default_service: str = "camera") -> "RunArgs":
        p = argparse.ArgumentParser(add_help=False)
        p.add_argument("--domain", default=DEFAULT_DOMAIN)
        p.add_argument("--scenario", type=Path)
        p.add_argument("--run-dir", type=Path)
        known, rest = p.parse_known_args(argv)
        return cls(
            domain=known.domain,
            scenario=known.scenario,
            run_dir=known.run_dir,
            service=os.environ.get("TRIFOCAL_SERVICE", default_service),
            rest=rest,
        )


def run_config(run_dir: Path | None = None, domain: str | None = None):
    """The run's iceoryx2 config: ``RUN_DIR/config/iceoryx2.toml`` (what the launcher wrote),
    else iceoryx2's default config with the domain's prefix."""
    if run_dir is not None:
        path = Path(run_dir) / "config" / "iceoryx2.toml"
        if not path.is_file():
            raise FileNotFoundError(
                f"{path} is missing: is {run_dir} the run directory the launcher passed (--run-dir)?"
            )
        return iox2.config.from_file(iox2.FilePath.new(str(path)))
    config = iox2.config.default()
    prefix = domain_prefix(domain or DEFAULT_DOMAIN)
    if prefix is not None:
        config.global_cfg.prefix = iox2.FileName.new(prefix)
    return config


def open_node(config, name: str):
    """A node of ``ipc`` services. iceoryx2's own signal handling is off: :class:`Stop`
    handles SIGTERM / SIGINT in Python (the launcher stops a run with SIGTERM and expects exit
    status 0)."""
    return (
        iox2.NodeBuilder.new()
        .name(iox2.NodeName.new(name))
        .config(config)
        .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
        .create(iox2.ServiceType.Ipc)
    )


def open_topic(node, payload: type[ctypes.Structure], topic: Topic):
    """The publish-subscribe service of ``topic`` with the contract's settings."""
    return (
        node.service_builder(iox2.ServiceName.new(topic.service))
        .publish_subscribe(payload)
        .history_size(topic.history)
        .subscriber_max_buffer_size(topic.buffer)
        .max_publishers(topic.max_publishers)
        .max_subscribers(topic.max_subscribers)
        .open_or_create()
    )


def open_image_topic(node, topic: Topic):
    """The publish-subscribe service of an image topic (``topics.IMAGE``,
    ``topics.TARGET_IMAGE``): a dynamic slice of bytes (``[u8]`` in Rust, element type name
    ``u8``) with an :class:`msgs.ImageHeader` user header, with the contract's settings."""
    return (
        node.service_builder(iox2.ServiceName.new(topic.service))
        .publish_subscribe(iox2.Slice[ctypes.c_uint8])
        .user_header(msgs.ImageHeader)
        .history_size(topic.history)
        .subscriber_max_buffer_size(topic.buffer)
        .max_publishers(topic.max_publishers)
        .max_subscribers(topic.max_subscribers)
        .open_or_create()
    )


def open_event(node, topic: Topic):
    """The event service of ``topic`` (iceoryx2's default settings, as the Rust side)."""
    return node.service_builder(iox2.ServiceName.new(topic.event)).event().open_or_create()


class Stop:
    """SIGTERM / SIGINT as a flag: the loop ends, the ports are dropped, the process exits 0."""

    def __init__(self) -> None:
        self.requested = False
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._on_signal)

    def _on_signal(self, signum, frame) -> None:
        self.requested = True


T = TypeVar("T", bound=ctypes.Structure)


class Sender:
    """A publisher and the notifier of its event service: :meth:`loan` gives a zeroed sample
    in shared memory to fill in place; leaving the ``with`` block stamps ``publish_ns``,
    sends, and notifies (event id 1). An exception in the block sends nothing."""

    def __init__(self, node, payload: type[T], topic: Topic) -> None:
        self.payload = payload
        self.topic = topic
        self.publisher = open_topic(node, payload, topic).publisher_builder().create()
        self.notifier = open_event(node, topic).notifier_builder().create()
        self._sent = iox2.EventId.new(event_id.SENT)
        self.count = 0

    @contextlib.contextmanager
    def loan(self) -> Iterator[T]:
        sample = self.publisher.loan_uninit()
        # Zeroed in place: all-zero bytes are a valid value of every message, and `_pad`
        # fields and unused features must be 0.
        ctypes.memset(sample.payload_ptr, 0, ctypes.sizeof(self.payload))
        message = sample.payload().contents
        yield message
        message.header.stamp_publish()
        sample.assume_init().send()
        self.notifier.notify_with_custom_event_id(self._sent)
        self.count += 1

    def update_connections(self) -> None:
        """Delivers the history to subscribers that connected since (iceoryx2 issue #1641:
        only the publisher does it): call before each wake-up's data samples."""
        self.publisher.update_connections()


@dataclass
class ImageSample:
    """A loaned image in shared memory: its user header (width, height, stride and format
    already set) and its pixels, a writable ``memoryview`` of ``stride * height`` bytes, zeroed
    (``sample.pixels[:] = grey_bytes`` copies a frame in)."""

    header: msgs.ImageHeader
    pixels: memoryview


class ImageSender:
    """A publisher of ``width`` x ``height`` mono8 images (tight stride) on an image topic, and
    the notifier of its event service, as the Rust ``ImagePublisher``: its shared memory holds
    frames of exactly that size. :meth:`loan` gives an :class:`ImageSample` to fill in place;
    leaving the ``with`` block stamps ``publish_ns``, sends and notifies (event id 1)."""

    def __init__(self, node, topic: Topic, width: int, height: int) -> None:
        if not (1 <= width <= msgs.MAX_IMAGE_WIDTH and 1 <= height <= msgs.MAX_IMAGE_HEIGHT):
            raise ValueError(
                f"an image of {width} x {height} px: each side must be 1 to "
                f"{msgs.MAX_IMAGE_WIDTH} x {msgs.MAX_IMAGE_HEIGHT}"
            )
        self.topic = topic
        self.width, self.height = width, height
        self.service = open_image_topic(node, topic)
        self.publisher = (
            self.service.publisher_builder().initial_max_slice_len(width * height).create()
        )
        self.notifier = open_event(node, topic).notifier_builder().create()
        self._sent = iox2.EventId.new(event_id.SENT)
        self.count = 0

    @contextlib.contextmanager
    def loan(self, seq: int, capture_ns: int, source: int, time_s: float) -> Iterator[ImageSample]:
        """A zeroed frame whose header has ``seq``, ``capture_ns``, ``source`` and ``time_s``;
        the shape is the sender's (a block cannot announce another size). An exception in the
        block sends nothing."""
        n = self.width * self.height
        sample = self.publisher.loan_slice_uninit(n)
        ctypes.memset(sample.payload_ptr, 0, n)
        header = sample.user_header().contents
        ctypes.memset(ctypes.addressof(header), 0, ctypes.sizeof(msgs.ImageHeader))
        header.header.set(seq, capture_ns, source)
        header.time_s = time_s
        pixels = sample.payload().as_memory_view().cast("B")
        try:
            yield ImageSample(header, pixels)
        finally:
            pixels.release()
        header.width, header.height = self.width, self.height
        header.stride, header.format = self.width, msgs.PIXEL_FORMAT_MONO8
        header.header.stamp_publish()
        sample.assume_init().send()
        self.notifier.notify_with_custom_event_id(self._sent)
        self.count += 1

    def send(self, pixels: bytes, seq: int, capture_ns: int, source: int, time_s: float) -> None:
        """One frame of ``width * height`` grey bytes (rows top to bottom), copied in."""
        if len(pixels) != self.width * self.height:
            raise ValueError(
                f"{len(pixels)} B for a {self.width} x {self.height} image on {self.topic.service}"
            )
        with self.loan(seq, capture_ns, source, time_s) as image:
            image.pixels[:] = pixels

    def subscribers(self) -> int:
        """Subscribers connected to the topic now (every process's)."""
        return self.service.dynamic_config.number_of_subscribers

    def update_connections(self) -> None:
        """Delivers the history to late subscribers (see :meth:`Sender.update_connections`)."""
        self.publisher.update_connections()


class Receiver:
    """A subscriber and (optionally) a listener on its event service."""

    def __init__(self, node, payload: type[T], topic: Topic, buffer: int, listen: bool = True) -> None:
        self.payload = payload
        self.topic = topic
        # The listener first, so that no notification of a sample already queued is missed.
        self.listener = open_event(node, topic).listener_builder().create() if listen else None
        self.subscriber = (
            open_topic(node, payload, topic).subscriber_builder().buffer_size(buffer).create()
        )

    def wait(self, timeout_s: float) -> bool:
        """Sleeps until a notification or ``timeout_s``; True when woken by one. A signal
        (the launcher's SIGTERM) ends the wait early with False: check :class:`Stop` then."""
        assert self.listener is not None, "opened with listen=False"
        try:
            return len(self.listener.timed_wait(iox2.Duration.from_secs_f64(timeout_s))) > 0
        except iox2.ListenerWaitError as e:
            # iceoryx2 reports the interrupted wait (EINTR) as an error; anything else is one.
            if "Interrupt" in str(e):
                return False
            raise

    def drain(self) -> list[T]:
        """Every queued sample, oldest first, copied out (the samples are released at once)."""
        if self.listener is not None:
            self.listener.try_wait()
        out = []
        while True:
            sample = self.subscriber.receive()
            if sample is None:
                return out
            copy = self.payload()
            ctypes.memmove(ctypes.byref(copy), sample.payload_ptr, ctypes.sizeof(self.payload))
            out.append(copy)
            sample.delete()


@dataclass
class CameraPorts:
    """The ports of a feature camera (docs/CONTRACT.md, "Write your own camera process"):
    target view and frames (publisher + notifier each) and, for a simulated camera, the
    plant's ground truth (subscriber of buffer 4 + listener)."""

    node: object
    target_view: Sender
    frames: Sender
    poses: Receiver | None

    @classmethod
    def open(cls, node, ground_truth: bool = True) -> "CameraPorts":
        return cls(
            node=node,
            target_view=Sender(node, msgs.TargetView, TARGET_VIEW),
            frames=Sender(node, msgs.FeatureFrame, FEATURE_FRAME),
            poses=Receiver(node, msgs.GroundTruthPose, GROUND_TRUTH_POSE, buffer=4)
            if ground_truth
            else None,
        )


@dataclass
class ImageCameraPorts:
    """The ports of an image camera (``camera.output = "images"``, docs/CONTRACT.md, "Images"):
    ``target_image`` (the teach image, once) and ``frames`` (``image``, a frame per tick),
    publisher + notifier each, at the scenario's ``[camera]`` size. The built-in tracker does the
    rest."""

    node: object
    target_image: ImageSender
    frames: ImageSender

    @classmethod
    def open(cls, node, width: int, height: int) -> "ImageCameraPorts":
        return cls(
            node=node,
            target_image=ImageSender(node, TARGET_IMAGE, width, height),
            frames=ImageSender(node, IMAGE, width, height),
        )
