//! Who uses which topic: the ports of the built-in processes and of the launcher, as
//! docs/CONTRACT.md's table of topics lists them. A run's process graph is this table plus what
//! its scenario declares (`[services.<name>]`); the launcher derives from it what to spawn and
//! which ports must be connected before the run starts.

use crate::image::{IMAGE, TARGET_IMAGE};
use crate::{
    ControlCheckpoint, FeatureFrame, GroundTruthPose, Message, Odometry, ReferenceViews,
    RunControl, RunFailure, TargetView, Telemetry, TensorEstimate, Topic, VelocityCommand,
};

/// The topics one process publishes and subscribes to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Ports {
    pub publishes: &'static [Topic],
    pub subscribes: &'static [Topic],
}

/// A built-in service: its name (the scenario's `[services.<name>]`, its log and latency
/// files) and its ports. Its binary is `trifocal-<name>`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BuiltinService {
    pub name: &'static str,
    pub ports: Ports,
}

const fn t<M: Message>() -> Topic {
    M::TOPIC
}

/// The camera with `camera.output = "features"`: the synthetic scene's ideal features, seen from
/// the plant's ground-truth pose.
pub const CAMERA: BuiltinService = BuiltinService {
    name: "camera",
    ports: Ports {
        publishes: &[t::<FeatureFrame>(), t::<TargetView>()],
        subscribes: &[t::<GroundTruthPose>()],
    },
};

/// The camera with `camera.output = "images"`: the scenario's world rendered from the plant's
/// ground-truth pose, as images (the tracker turns them into features).
pub const IMAGE_CAMERA: BuiltinService = BuiltinService {
    name: "camera",
    ports: Ports {
        publishes: &[IMAGE, TARGET_IMAGE],
        subscribes: &[t::<GroundTruthPose>()],
    },
};

/// The tracker (`camera.output = "images"`): teaches from the target image, associates frame 0
/// with it (the target view) and follows the features in every image.
pub const TRACKER: BuiltinService = BuiltinService {
    name: "tracker",
    ports: Ports {
        publishes: &[t::<FeatureFrame>(), t::<TargetView>(), t::<RunFailure>()],
        subscribes: &[IMAGE, TARGET_IMAGE],
    },
};

/// The tensor service: one estimate per frame against the reference views.
pub const TENSOR: BuiltinService = BuiltinService {
    name: "tensor",
    ports: Ports {
        publishes: &[t::<TensorEstimate>(), t::<RunFailure>()],
        subscribes: &[t::<FeatureFrame>(), t::<ReferenceViews>()],
    },
};

/// Control: the virtual target and the law.
pub const CONTROL: BuiltinService = BuiltinService {
    name: "control",
    ports: Ports {
        publishes: &[
            t::<ReferenceViews>(),
            t::<VelocityCommand>(),
            t::<Telemetry>(),
            t::<RunFailure>(),
            t::<ControlCheckpoint>(),
        ],
        subscribes: &[
            t::<TargetView>(),
            t::<FeatureFrame>(),
            t::<TensorEstimate>(),
            t::<Odometry>(),
            t::<ControlCheckpoint>(),
        ],
    },
};

/// The plant: the simulated robot.
pub const PLANT: BuiltinService = BuiltinService {
    name: "plant",
    ports: Ports {
        publishes: &[t::<Odometry>(), t::<GroundTruthPose>(), t::<RunFailure>()],
        subscribes: &[t::<VelocityCommand>(), t::<RunControl>()],
    },
};

/// What the built-in camera publishes (the scenario's `camera.output`), which decides the
/// built-in processes of a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraOutput {
    /// Features: the camera publishes `FeatureFrame` and `TargetView` itself.
    Features,
    /// Images: the camera publishes images, the tracker the features.
    Images,
}

/// The built-in services of a feature run, in the order the launcher starts them (the plant
/// first: it waits for the start order; the camera last).
pub const FEATURE_SERVICES: [BuiltinService; 4] = [PLANT, CONTROL, TENSOR, CAMERA];

/// The built-in services of an image run, in start order: the tracker before the camera (it
/// waits for the teach image, which the camera renders once its world is built).
pub const IMAGE_SERVICES: [BuiltinService; 5] = [PLANT, CONTROL, TENSOR, TRACKER, IMAGE_CAMERA];

impl CameraOutput {
    /// The built-in services, in start order.
    pub fn builtin_services(self) -> &'static [BuiltinService] {
        match self {
            CameraOutput::Features => &FEATURE_SERVICES,
            CameraOutput::Images => &IMAGE_SERVICES,
        }
    }

    /// The built-in service of that name.
    pub fn builtin(self, name: &str) -> Option<BuiltinService> {
        self.builtin_services()
            .iter()
            .copied()
            .find(|s| s.name == name)
    }
}

/// The launcher: it records the run from every topic but the one it publishes, the start
/// order (it subscribes to odometry only to count its ports before the start). It also
/// publishes the latest reference views and control checkpoint it has seen, to a tensor or
/// control service it restarted.
pub const LAUNCHER: Ports = Ports {
    publishes: &[
        t::<RunControl>(),
        t::<ReferenceViews>(),
        t::<ControlCheckpoint>(),
    ],
    subscribes: &[
        t::<FeatureFrame>(),
        t::<TargetView>(),
        t::<ReferenceViews>(),
        t::<TensorEstimate>(),
        t::<VelocityCommand>(),
        t::<Odometry>(),
        t::<GroundTruthPose>(),
        t::<Telemetry>(),
        t::<RunFailure>(),
        t::<ControlCheckpoint>(),
    ],
};
