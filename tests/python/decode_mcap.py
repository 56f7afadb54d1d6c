"""Decodes a run.mcap with generic tools only and prints what it holds as JSON.

    decode_mcap.py RUN_DIR/run.mcap [--images DIR]

Used by tests/python_api.rs as an independent decoder of the recorder's files: the `mcap`
package reads the file (chunk CRCs checked), `mcap_ros2.decoder.DecoderFactory` decodes every
message from the schema text stored in the file (`ros2msg` definitions, CDR), and nothing of
this project is imported. Each decoded message is also encoded again from the same schema text
(`mcap_ros2.writer.Writer`): getting the recorded bytes back shows that the definition accounts
for every byte of the message, which the decoder alone does not (it ignores trailing bytes).

The output: per topic the schema, encodings, message count, the distinct sizes of the messages
(with the CDR header) and how many re-encoded to the same bytes; then, per topic of the
pipeline, the decoded fields the test compares with the run's own outputs. NaN becomes null.
With --images, the pixels of each image message go to DIR/TOPIC-SEQUENCE.gray (SEQUENCE: the
MCAP message's sequence, which the recorder sets to the frame number), as decoded.
"""

import io
import json
import math
import os
import sys

from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer


def num(x):
    """A float as JSON can carry it (NaN as null; repr is exact)."""
    return None if isinstance(x, float) and math.isnan(x) else x


def header(m):
    h = m.header
    return {
        "seq": h.seq,
        "capture_ns": h.capture_ns,
        "publish_ns": h.publish_ns,
        "source": h.source,
    }


def features(items, n):
    return [
        {"track_id": f.track_id, "bearing": [num(b) for b in f.bearing]} for f in items[:n]
    ]


def fields(topic, m):
    """The fields the test checks, by topic (None: only counted)."""
    if topic == "/velocity_command":
        return {"header": header(m), "v_mps": num(m.v_mps), "w_radps": num(m.w_radps)}
    if topic == "/ground_truth_pose":
        return {
            "header": header(m),
            "x_m": num(m.x_m),
            "y_m": num(m.y_m),
            "phi_rad": num(m.phi_rad),
            "v_mps": num(m.v_mps),
            "w_radps": num(m.w_radps),
        }
    if topic == "/telemetry":
        return {
            "header": header(m),
            "t_s": num(m.t_s),
            "xi1": num(m.xi1),
            "xi2": num(m.xi2),
            "xi1d": num(m.xi1d),
            "xi2d": num(m.xi2d),
            "psi_rad": num(m.psi_rad),
            "features_used": m.features_used,
            "phase": m.phase,
        }
    if topic == "/feature_frame":
        return {
            "header": header(m),
            "time_s": num(m.time_s),
            "len": m.len,
            "slots": len(m.features),
            "features": features(m.features, m.len),
        }
    if topic == "/target_view":
        return {"header": header(m), "len": m.len, "slots": len(m.features)}
    if topic == "/reference_views":
        return {
            "header": header(m),
            "refs_seq": m.refs_seq,
            "target_len": m.target_len,
            "initial_len": m.initial_len,
            "target": features(m.target, m.target_len),
            "initial": features(m.initial, m.initial_len),
        }
    if topic == "/tensor_estimate":
        return {
            "header": header(m),
            "status": m.status,
            "tensor_len": len(m.tensor),
            "used": m.used,
        }
    if topic == "/odometry":
        return {"header": header(m), "distance_m": num(m.distance_m)}
    if topic == "/run_control":
        return {"header": header(m), "command": m.command}
    if topic == "/run_failure":
        return {"header": header(m), "kind": m.kind, "text": bytes(m.text[: m.text_len]).decode()}
    if topic in ("/image", "/target_image"):
        return {
            "encoding": m.encoding,
            "width": m.width,
            "height": m.height,
            "step": m.step,
            "is_bigendian": m.is_bigendian,
            "data_len": len(m.data),
            "frame_id": m.header.frame_id,
            "stamp_ns": m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
        }
    return None


def main(path, images=None):
    topics = {}
    decoded = {}
    originals = []
    again = io.BytesIO()
    writer = Writer(again, compression=CompressionType.NONE)
    writer_schemas = {}
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        header_record = reader.get_header()
        for schema, channel, message, m in reader.iter_decoded_messages(log_time_order=False):
            t = topics.setdefault(
                channel.topic,
                {
                    "schema": schema.name,
                    "schema_encoding": schema.encoding,
                    "message_encoding": channel.message_encoding,
                    "count": 0,
                    "sizes": set(),
                    "reencoded_equal": 0,
                },
            )
            t["count"] += 1
            t["sizes"].add(len(message.data))
            item = fields(channel.topic, m)
            if item is not None:
                decoded.setdefault(channel.topic, []).append(item)
            if channel.topic in ("/image", "/target_image"):
                item["sequence"] = message.sequence
                if images is not None:
                    name = f"{channel.topic[1:]}-{message.sequence:06}.gray"
                    with open(os.path.join(images, name), "wb") as out:
                        out.write(m.data)
            if schema.id not in writer_schemas:
                writer_schemas[schema.id] = writer.register_msgdef(
                    schema.name, schema.data.decode()
                )
            writer.write_message(
                channel.topic,
                writer_schemas[schema.id],
                m,
                log_time=message.log_time,
                sequence=message.sequence,
            )
            originals.append((channel.topic, message.data))
        metadata = {md.name: dict(md.metadata) for md in reader.iter_metadata()}
    writer.finish()
    again.seek(0)
    n = 0
    for (_, channel, message), (topic, data) in zip(
        make_reader(again).iter_messages(log_time_order=False), originals
    ):
        assert channel.topic == topic, (channel.topic, topic)
        if message.data == data:
            topics[topic]["reencoded_equal"] += 1
        n += 1
    assert n == len(originals), (n, len(originals))
    for t in topics.values():
        t["sizes"] = sorted(t["sizes"])
    out = {
        "profile": header_record.profile,
        "library": header_record.library,
        "summary_counts": {
            summary.channels[cid].topic: count
            for cid, count in summary.statistics.channel_message_counts.items()
        },
        "metadata": metadata,
        "topics": topics,
        "decoded": decoded,
    }
    json.dump(out, sys.stdout, allow_nan=False)
    print()


if __name__ == "__main__":
    args = sys.argv[1:]
    if len(args) == 3 and args[1] == "--images":
        main(args[0], args[2])
    elif len(args) == 1:
        main(args[0])
    else:
        sys.exit(__doc__)
