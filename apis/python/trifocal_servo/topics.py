"""The topics of the contract: service names, event services and the settings every
participant must open them with (iceoryx2 treats them as requirements: another history or
buffer than the run's is an error when opening). ``trifocal_msgs::topics`` in Rust."""

from __future__ import annotations

import ctypes
from dataclasses import dataclass

from . import msgs


@dataclass(frozen=True)
class Topic:
    name: str  # short name, as a scenario's publishes / subscribes lists write it
    history: int  # history_size
    buffer: int  # subscriber_max_buffer_size (and each subscriber's largest buffer_size)
    max_publishers: int
    max_subscribers: int

    @property
    def service(self) -> str:
        """Publish-subscribe service name: ``trifocal_servo/<name>``."""
        return f"trifocal_servo/{self.name}"

    @property
    def event(self) -> str:
        """Event service the publisher notifies after each send: the service + ``/event``."""
        return f"{self.service}/event"


class event_id:
    """Event ids on the event services."""

    SENT = 1  # a sample was sent on the paired topic
    NOTIFIER_DEAD = 2  # reserved
    MAX = 2


#: Buffer of the small per-frame topics (the launcher and the recorder take them all).
RECORDER_BUFFER = 1024
#: Buffer of the feature frames (12 KiB each).
FRAME_RECORDER_BUFFER = 64

FEATURE_FRAME = Topic("feature_frame", 0, FRAME_RECORDER_BUFFER, 1, 8)
TARGET_VIEW = Topic("target_view", 1, 1, 1, 8)
REFERENCE_VIEWS = Topic("reference_views", 1, 4, 2, 8)
TENSOR_ESTIMATE = Topic("tensor_estimate", 0, RECORDER_BUFFER, 1, 8)
VELOCITY_COMMAND = Topic("velocity_command", 0, RECORDER_BUFFER, 1, 8)
ODOMETRY = Topic("odometry", 0, RECORDER_BUFFER, 1, 8)
GROUND_TRUTH_POSE = Topic("ground_truth_pose", 0, RECORDER_BUFFER, 1, 8)
TELEMETRY = Topic("telemetry", 0, RECORDER_BUFFER, 1, 8)
RUN_CONTROL = Topic("run_control", 1, 1, 1, 8)
RUN_FAILURE = Topic("run_failure", 0, 8, 8, 8)
CONTROL_CHECKPOINT = Topic("control_checkpoint", 0, FRAME_RECORDER_BUFFER, 2, 8)

# Images: a [u8] slice with an ImageHeader user header.
IMAGE = Topic("image", 0, 2, 1, 4)
TARGET_IMAGE = Topic("target_image", 1, 1, 1, 4)
IMAGE_TOPICS = (IMAGE, TARGET_IMAGE)

#: The topic of each message type.
TOPIC_OF: dict[type[ctypes.Structure], Topic] = {
    msgs.FeatureFrame: FEATURE_FRAME,
    msgs.TargetView: TARGET_VIEW,
    msgs.ReferenceViews: REFERENCE_VIEWS,
    msgs.TensorEstimate: TENSOR_ESTIMATE,
    msgs.VelocityCommand: VELOCITY_COMMAND,
    msgs.Odometry: ODOMETRY,
    msgs.GroundTruthPose: GROUND_TRUTH_POSE,
    msgs.Telemetry: TELEMETRY,
    msgs.RunControl: RUN_CONTROL,
    msgs.RunFailure: RUN_FAILURE,
    msgs.ControlCheckpoint: CONTROL_CHECKPOINT,
}
ALL_TOPICS = tuple(TOPIC_OF.values())
