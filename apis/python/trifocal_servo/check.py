"""Checks this package against the Rust side: ``python -m trifocal_servo.check [--launcher
PATH | --json FILE]`` compares every size, alignment, field name, offset and size, type name
and topic setting with what ``trifocal-servo contract`` prints from the Rust types, and exits
1 with the list of differences."""

from __future__ import annotations

import argparse
import ctypes
import json
import sys
from pathlib import Path

from . import ipc, msgs, topics
from .scene import launcher_json


def _layout(cls: type[ctypes.Structure]) -> dict:
    return {
        "size": ctypes.sizeof(cls),
        "align": ctypes.alignment(cls),
        "fields": [
            {"name": name, "offset": getattr(cls, name).offset, "size": getattr(cls, name).size}
            for name, *_ in cls._fields_
        ],
    }


def _compare(what: str, ours: object, theirs: object, out: list[str]) -> None:
    if ours != theirs:
        out.append(f"{what}: Python {ours!r}, Rust {theirs!r}")


def _compare_struct(cls: type[ctypes.Structure], rust: dict, out: list[str]) -> None:
    ours = _layout(cls)
    name = cls.__name__
    _compare(f"{name} type name", cls.type_name(), rust["type_name"], out)
    _compare(f"{name} size", ours["size"], rust["size"], out)
    _compare(f"{name} alignment", ours["align"], rust["align"], out)
    _compare(f"{name} fields", [f["name"] for f in ours["fields"]], [f["name"] for f in rust["fields"]], out)
    for mine, theirs in zip(ours["fields"], rust["fields"]):
        for key in ("offset", "size"):
            _compare(f"{name}.{mine['name']} {key}", mine[key], theirs[key], out)


def _compare_topic(t: topics.Topic, rust: dict, out: list[str]) -> None:
    for key in ("name", "service", "event", "history", "buffer", "max_publishers", "max_subscribers"):
        _compare(f"topic {t.name} {key}", getattr(t, key), rust[key], out)


def differences(contract: dict) -> list[str]:
    """Every difference between this package and the contract JSON of the Rust side."""
    out: list[str] = []
    _compare("contract version", msgs.CONTRACT_VERSION, contract["contract_version"], out)
    _compare("MAX_FEATURES", msgs.MAX_FEATURES, contract["max_features"], out)
    rust_elements = {e["name"]: e for e in contract["elements"]}
    _compare("elements", [c.__name__ for c in msgs.ELEMENTS], list(rust_elements), out)
    for cls in msgs.ELEMENTS:
        if cls.__name__ in rust_elements:
            _compare_struct(cls, rust_elements[cls.__name__], out)
    rust_messages = {m["name"]: m for m in contract["messages"]}
    _compare("messages", [c.__name__ for c in msgs.MESSAGES], list(rust_messages), out)
    for cls in msgs.MESSAGES:
        rust = rust_messages.get(cls.__name__)
        if rust is not None:
            _compare_struct(cls, rust, out)
            _compare_topic(topics.TOPIC_OF[cls], rust["topic"], out)
    images = contract["images"]
    _compare_struct(msgs.ImageHeader, images["user_header"], out)
    _compare("image payload element type name", ipc.iox2.get_type_name(ctypes.c_uint8), images["payload_element_type_name"], out)
    _compare("image topics", [t.name for t in topics.IMAGE_TOPICS], [t["name"] for t in images["topics"]], out)
    for t, rust in zip(topics.IMAGE_TOPICS, images["topics"]):
        _compare_topic(t, rust, out)
    _compare("pixel format mono8", msgs.PIXEL_FORMAT_MONO8, images["pixel_format_mono8"], out)
    _compare("image limits (width, height, stride)", (msgs.MAX_IMAGE_WIDTH, msgs.MAX_IMAGE_HEIGHT, msgs.MAX_IMAGE_STRIDE), (images["max_width"], images["max_height"], images["max_stride"]), out)
    ids = contract["event_ids"]
    _compare("event ids", (topics.event_id.SENT, topics.event_id.NOTIFIER_DEAD, topics.event_id.MAX), (ids["sent"], ids["notifier_dead"], ids["max"]), out)
    s = msgs.source
    ours_sources = {
        "unknown": s.UNKNOWN, "synthetic_camera": s.SYNTHETIC_CAMERA, "tensor": s.TENSOR,
        "control": s.CONTROL, "plant": s.PLANT, "launcher": s.LAUNCHER, "tracker": s.TRACKER,
        "camera_base": s.CAMERA_BASE,
    }  # fmt: skip
    _compare("source codes", ours_sources, contract["source"], out)
    _compare("feature flag VALID", msgs.feature_flags.VALID, contract["feature_flags"]["valid"], out)
    d = contract["domain"]
    _compare("default domain", ipc.DEFAULT_DOMAIN, d["default_domain"], out)
    _compare("prefix of domain NAME", ipc.domain_prefix("NAME"), d["prefix_of_NAME"], out)
    # The default domain is iceoryx2's untouched default config: its prefix is iceoryx2's.
    default_prefix = str(ipc.run_config(domain=ipc.DEFAULT_DOMAIN).global_cfg.prefix.to_string())
    _compare("prefix of the default domain", default_prefix, d["default_prefix"], out)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--launcher", help="the trifocal-servo binary (default: found as scene.find_launcher)")
    p.add_argument("--json", type=Path, help="a saved `trifocal-servo contract` output instead")
    a = p.parse_args(argv)
    contract = json.loads(a.json.read_text()) if a.json else launcher_json(["contract"], a.launcher)
    found = differences(contract)
    for d in found:
        print(f"mismatch: {d}", file=sys.stderr)
    checked = len(contract["elements"]) + len(contract["messages"]) + 1
    if found:
        print(f"{len(found)} differences from the Rust contract", file=sys.stderr)
        return 1
    fields = sum(len(x["fields"]) for x in contract["elements"] + contract["messages"])
    print(f"ok: {checked} structures, {fields + len(contract['images']['user_header']['fields'])} fields, "
          f"{len(contract['messages']) + len(contract['images']['topics'])} topics match the Rust contract")
    return 0


if __name__ == "__main__":
    sys.exit(main())
