//! Who uses which topic: the ports of the built-in processes and of the launcher, as
//! docs/CONTRACT.md's table of topics lists them. A run's process graph is this table plus what
//! its scenario declares (`[services.<name>]`); the launcher derives from it what to spawn and
//! which ports must be connected before the run starts.

use crate::{
    FeatureFrame, GroundTruthPose, Message, Odometry, ReferenceViews, RunControl, RunFailure,
    TargetView, Telemetry, TensorEstimate, Topic, VelocityCommand,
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

/// The camera: the synthetic scene (ideal features, or rendered images and the tracker) seen from
/// the plant's ground-truth pose.
pub const CAMERA: BuiltinService = BuiltinService {
    name: "camera",
    ports: Ports {
        publishes: &[t::<FeatureFrame>(), t::<TargetView>()],
        subscribes: &[t::<GroundTruthPose>()],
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
        ],
        subscribes: &[
            t::<TargetView>(),
            t::<FeatureFrame>(),
            t::<TensorEstimate>(),
            t::<Odometry>(),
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

/// The built-in services, in the order the launcher starts them (the plant first: it waits
/// for the start order; the camera last).
pub const BUILTIN_SERVICES: [BuiltinService; 4] = [PLANT, CONTROL, TENSOR, CAMERA];

/// The launcher: it records the run from every topic but the one it publishes, the start
/// order (it subscribes to odometry only to count its ports before the start).
pub const LAUNCHER: Ports = Ports {
    publishes: &[t::<RunControl>()],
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
    ],
};

impl BuiltinService {
    /// The built-in service of that name.
    pub fn by_name(name: &str) -> Option<BuiltinService> {
        BUILTIN_SERVICES.iter().copied().find(|s| s.name == name)
    }
}
