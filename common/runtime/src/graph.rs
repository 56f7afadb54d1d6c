//! The run's process graph: the built-in services of the contract (`trifocal_msgs::ports`)
//! merged with the scenario's `[services.<name>]` declarations. The launcher derives everything
//! from it: what it spawns (program, arguments, environment, CPU), which ports must be connected
//! before the start, and which files of the run directory each process writes.
//!
//! [`Graph::new`] checks what the scenario alone cannot: topic names, a command for every
//! process of the user's own, no topic without a publisher or with too many, and the lockstep
//! rule for cameras (docs/CONTRACT.md, "Lockstep and the camera").

use trifocal_msgs::image::IMAGE;
use trifocal_msgs::ports::{BuiltinService, CameraOutput, LAUNCHER};
use trifocal_msgs::{FeatureFrame, GroundTruthPose, Message, Topic, every_topic};
use trifocal_pipeline::scenario::{
    self as scenario, InvalidValue, Restart, Scenario, ServiceSpec, TimingMode, closest,
};

/// One process of the run.
#[derive(Clone, Debug, PartialEq)]
pub struct ServiceNode {
    /// Its name: `[services.<name>]`, its log `logs/<name>.jsonl`, its latency file.
    pub name: String,
    /// The program and its arguments, before the launcher's own (`--domain NAME --scenario
    /// FILE --run-dir DIR`).
    pub argv: Vec<String>,
    /// Environment variables set for it.
    pub env: Vec<(String, String)>,
    /// The CPU it is pinned to.
    pub cpu: Option<usize>,
    pub publishes: Vec<Topic>,
    pub subscribes: Vec<Topic>,
    /// The built-in service of this name, whatever its command.
    pub builtin: Option<BuiltinService>,
    /// It runs the built-in binary (`trifocal-<name>`, no command of the scenario's): it opens
    /// the table's topics and writes our log, latency and steady-state files.
    pub builtin_binary: bool,
    /// Started again when it dies during the run (`restart = "on-failure"`), or not.
    pub restart: Option<Restart>,
}

/// The processes of a run, in start order: the built-in ones (plant first), then the user's in
/// name order.
#[derive(Clone, Debug, PartialEq)]
pub struct Graph {
    services: Vec<ServiceNode>,
    output: CameraOutput,
}

/// Which side of a topic.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    Publishes,
    Subscribes,
}

impl Side {
    fn key(self) -> &'static str {
        match self {
            Side::Publishes => "publishes",
            Side::Subscribes => "subscribes",
        }
    }
}

impl ServiceNode {
    /// The built-in recorder ([`RECORDER`]).
    pub fn is_recorder(&self) -> bool {
        self.builtin_binary && self.name == RECORDER
    }

    fn topics(&self, side: Side) -> &[Topic] {
        match side {
            Side::Publishes => &self.publishes,
            Side::Subscribes => &self.subscribes,
        }
    }
}

/// `services.<name>.<field>`.
fn key(name: &str, field: &str) -> String {
    format!("services.{name}.{field}")
}

/// The topics of a declared list, or the built-in ones when it is absent.
fn topics(
    name: &str,
    side: Side,
    declared: Option<&[String]>,
    builtin: &[Topic],
) -> Result<Vec<Topic>, InvalidValue> {
    let Some(names) = declared else {
        return Ok(builtin.to_vec());
    };
    let key = key(name, side.key());
    let mut out: Vec<Topic> = Vec::with_capacity(names.len());
    for topic_name in names {
        let Some(topic) = Topic::by_name(topic_name) else {
            let all: Vec<&str> = every_topic().map(|t| t.name).collect();
            let hint = closest(topic_name, all.iter().copied())
                .map(|t| format!("did you mean \"{t}\"? "))
                .unwrap_or_default();
            return Err(InvalidValue::new(
                &key,
                format!(
                    "{key}: \"{topic_name}\" is not a topic of the contract; {hint}(topics: {})",
                    all.join(", ")
                ),
            ));
        };
        if out.contains(&topic) {
            return Err(InvalidValue::new(
                &key,
                format!("{key}: \"{topic_name}\" is listed twice"),
            ));
        }
        out.push(topic);
    }
    Ok(out)
}

fn node(
    name: &str,
    spec: Option<&ServiceSpec>,
    output: CameraOutput,
) -> Result<ServiceNode, InvalidValue> {
    if RESERVED.contains(&name) {
        let key = format!("services.{name}");
        return Err(InvalidValue::new(
            &key,
            format!("{key}: \"{name}\" is taken (the launcher's files use it), name it otherwise"),
        ));
    }
    let builtin = output.builtin(name);
    let builtin_binary = builtin.is_some() && spec.is_none_or(|s| s.command.is_none());
    let argv = match (spec.and_then(|s| s.command.clone()), builtin) {
        (Some(argv), _) => argv,
        (None, Some(_)) => vec![format!("trifocal-{name}")],
        (None, None) => {
            let key = key(name, "command");
            let names: Vec<&str> = output.builtin_services().iter().map(|s| s.name).collect();
            let tracker = if CameraOutput::Images.builtin(name).is_some() {
                format!(" (`{name}` is built in with camera.output = \"images\")")
            } else {
                String::new()
            };
            return Err(InvalidValue::new(
                &key,
                format!(
                    "{key} is missing: a process of your own needs a command (the built-in \
                     services, which have one, are {}){tracker}",
                    names.join(", ")
                ),
            )
            .with_related(format!("services.{name}")));
        }
    };
    let ports = builtin.map(|b| b.ports);
    let declared = |side: Side| {
        let list = spec.and_then(|s| match side {
            Side::Publishes => s.publishes.as_deref(),
            Side::Subscribes => s.subscribes.as_deref(),
        });
        let default = ports.map_or(&[][..], |p| match side {
            Side::Publishes => p.publishes,
            Side::Subscribes => p.subscribes,
        });
        let topics = topics(name, side, list, default)?;
        let same = topics.len() == default.len() && topics.iter().all(|t| default.contains(t));
        if builtin_binary && !same {
            let key = key(name, side.key());
            let names: Vec<&str> = default.iter().map(|t| t.name).collect();
            return Err(InvalidValue::new(
                &key,
                format!(
                    "{key}: trifocal-{name} opens the contract's topics ([{}]), whatever the \
                     scenario says; a list of its own is for a process with a command of its own",
                    names.join(", ")
                ),
            ));
        }
        Ok(topics)
    };
    Ok(ServiceNode {
        name: name.to_owned(),
        argv: [argv, spec.map(|s| s.args.clone()).unwrap_or_default()].concat(),
        env: spec
            .map(|s| s.env.iter().map(|(k, v)| (k.clone(), v.clone())).collect())
            .unwrap_or_default(),
        cpu: spec.and_then(|s| s.cpu),
        publishes: declared(Side::Publishes)?,
        subscribes: declared(Side::Subscribes)?,
        builtin,
        builtin_binary,
        restart: spec.and_then(ServiceSpec::restart),
    })
}

impl Graph {
    /// The graph of a (validated) scenario, checked.
    pub fn new(scenario: &Scenario) -> Result<Graph, InvalidValue> {
        let declared = &scenario.services;
        let output = match scenario.camera.output {
            scenario::CameraOutput::Features => CameraOutput::Features,
            scenario::CameraOutput::Images => CameraOutput::Images,
        };
        let mut services = Vec::new();
        for b in output.builtin_services() {
            services.push(node(b.name, declared.get(b.name), output)?);
        }
        for (name, spec) in declared.iter() {
            if output.builtin(name).is_none() && !is_builtin_recorder(name, spec) {
                services.push(node(name, Some(spec), output)?);
            }
        }
        if let Some(spec) = declared.get(RECORDER)
            && is_builtin_recorder(RECORDER, spec)
        {
            services.push(recorder(spec, &services)?);
        }
        let graph = Graph { services, output };
        graph.check(scenario.timing.mode)?;
        Ok(graph)
    }

    /// For [`Scenario::load_checked`]: the scenario's graph must be sound.
    pub fn check_scenario(scenario: &Scenario) -> Result<(), InvalidValue> {
        Graph::new(scenario).map(drop)
    }

    pub fn services(&self) -> &[ServiceNode] {
        &self.services
    }

    /// What the built-in camera publishes: features, or images for the tracker.
    pub fn camera_output(&self) -> CameraOutput {
        self.output
    }

    /// The topics some process of the run (the launcher included) publishes or subscribes to.
    pub fn topics(&self) -> impl Iterator<Item = Topic> + '_ {
        every_topic().filter(|&t| self.expected(t) != (0, 0))
    }

    /// The service of that name.
    pub fn service(&self, name: &str) -> Option<&ServiceNode> {
        self.services.iter().find(|s| s.name == name)
    }

    /// The processes on one side of a topic, the launcher included (as `launcher`).
    pub fn users(&self, topic: Topic, side: Side) -> Vec<&str> {
        let launcher = match side {
            Side::Publishes => LAUNCHER.publishes,
            Side::Subscribes => LAUNCHER.subscribes,
        };
        self.services
            .iter()
            .filter(|s| s.topics(side).contains(&topic))
            .map(|s| s.name.as_str())
            .chain(launcher.contains(&topic).then_some("launcher"))
            .collect()
    }

    /// (publishers, subscribers) of a topic once every process of the run has connected, the
    /// launcher's ports included: the start condition.
    pub fn expected(&self, topic: Topic) -> (usize, usize) {
        (
            self.users(topic, Side::Publishes).len(),
            self.users(topic, Side::Subscribes).len(),
        )
    }

    fn check(&self, mode: TimingMode) -> Result<(), InvalidValue> {
        for topic in every_topic() {
            let publishers = self.users(topic, Side::Publishes);
            let subscribers = self.users(topic, Side::Subscribes);
            // Blame the declaration that changed the topic's usual publisher.
            let builtin_publisher = self
                .output
                .builtin_services()
                .iter()
                .find(|b| b.ports.publishes.contains(&topic))
                .map(|b| b.name);
            let usual = builtin_publisher.unwrap_or("camera");
            if publishers.is_empty() && !subscribers.is_empty() {
                let err = match builtin_publisher {
                    Some(usual) => {
                        let key = key(usual, "publishes");
                        let text = format!(
                            "{key}: nothing publishes {}, which {} subscribe(s) to (the {usual} \
                             service publishes it unless its publishes list leaves it out)",
                            topic.name,
                            subscribers.join(", ")
                        );
                        InvalidValue::new(&key, text)
                    }
                    // No built-in process of this kind of run publishes it (images in a
                    // feature run): blame the subscription.
                    None => {
                        let key = key(subscribers[0], "subscribes");
                        let text = format!(
                            "{key}: nothing publishes {}, which {} subscribe(s) to (the \
                             built-in camera publishes images only with camera.output = \
                             \"images\")",
                            topic.name,
                            subscribers.join(", ")
                        );
                        InvalidValue::new(&key, text)
                    }
                };
                return Err(err);
            }
            for (side, users, max) in [
                (Side::Publishes, &publishers, topic.max_publishers),
                (Side::Subscribes, &subscribers, topic.max_subscribers),
            ] {
                if users.len() > max {
                    let last = users.iter().rfind(|u| **u != "launcher").unwrap_or(&usual);
                    let key = key(last, side.key());
                    return Err(InvalidValue::new(
                        &key,
                        format!(
                            "{key}: {} allows {max} {}, the graph has {} ({})",
                            topic.name,
                            match side {
                                Side::Publishes => "publisher(s)",
                                Side::Subscribes => "subscriber(s)",
                            },
                            users.len(),
                            users.join(", ")
                        ),
                    ));
                }
            }
        }
        if mode == TimingMode::Lockstep
            && let Some(camera) = self.unclocked_cameras().first()
        {
            let key = key(&camera.name, "subscribes");
            return Err(InvalidValue::new(
                &key,
                format!(
                    "timing.mode = \"lockstep\" needs a camera woken by the plant: \
                         {key} leaves out ground_truth_pose, so `{}` cannot render frame n \
                         from GroundTruthPose n (docs/CONTRACT.md, \"Lockstep and the \
                         camera\"); set timing.mode = \"realtime\" for a camera that ticks \
                         on its own clock, or subscribe it to ground_truth_pose",
                    camera.name
                ),
            )
            .with_related("timing.mode"));
        }
        Ok(())
    }

    /// The cameras that lockstep cannot drive: a publisher of frames that the plant's poses do
    /// not wake, directly or through the images it tracks (a tracker woken by a camera that
    /// subscribes to `ground_truth_pose` is clocked by the plant).
    fn unclocked_cameras(&self) -> Vec<&ServiceNode> {
        let poses = GroundTruthPose::TOPIC;
        let mut out = Vec::new();
        for s in &self.services {
            if !s.publishes.contains(&FeatureFrame::TOPIC) || s.subscribes.contains(&poses) {
                continue;
            }
            let image_sources: Vec<&ServiceNode> = if s.subscribes.contains(&IMAGE) {
                self.services
                    .iter()
                    .filter(|c| c.publishes.contains(&IMAGE))
                    .collect()
            } else {
                Vec::new()
            };
            if image_sources.is_empty() {
                out.push(s);
            }
            out.extend(
                image_sources
                    .into_iter()
                    .filter(|c| !c.subscribes.contains(&poses)),
            );
        }
        out
    }

    /// The latency files of the run: every service's own (`latency_<name>.hdr`, written by
    /// the service harness) and the end-to-end latency the plant measures.
    pub fn histograms(&self) -> impl Iterator<Item = &str> {
        self.services
            .iter()
            .filter(|s| !s.is_recorder())
            .map(|s| s.name.as_str())
            .chain([END_TO_END])
    }
}

/// Name of the end-to-end latency histogram (the plant's, beside its own).
pub const END_TO_END: &str = "end_to_end";

/// The recorder: an optional built-in service (`[services.recorder]`, or `run --record`) that
/// subscribes to every topic of the run, publishes none, and writes `run.mcap`. Its ports are
/// the run's topics, so they are not in the contract's table; it is stopped last, so that it
/// drains what every other process sent.
pub const RECORDER: &str = "recorder";

/// `[services.recorder]` without a command of its own: the built-in recorder.
fn is_builtin_recorder(name: &str, spec: &ServiceSpec) -> bool {
    name == RECORDER && spec.command.is_none()
}

/// The built-in recorder's node: a subscriber on every topic the other processes (and the
/// launcher) use.
fn recorder(spec: &ServiceSpec, others: &[ServiceNode]) -> Result<ServiceNode, InvalidValue> {
    for (field, list) in [
        ("publishes", &spec.publishes),
        ("subscribes", &spec.subscribes),
    ] {
        if list.is_some() {
            let key = key(RECORDER, field);
            return Err(InvalidValue::new(
                &key,
                format!(
                    "{key}: trifocal-recorder subscribes to every topic of the run and \
                     publishes none, whatever the scenario says; a list of its own is for a \
                     process with a command of its own"
                ),
            ));
        }
    }
    let launcher = LAUNCHER.publishes.iter().chain(LAUNCHER.subscribes);
    let subscribes = every_topic()
        .filter(|t| {
            launcher.clone().any(|u| u == t)
                || others
                    .iter()
                    .any(|s| s.publishes.contains(t) || s.subscribes.contains(t))
        })
        .collect();
    Ok(ServiceNode {
        name: RECORDER.to_owned(),
        argv: [vec![format!("trifocal-{RECORDER}")], spec.args.clone()].concat(),
        env: spec
            .env
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect(),
        cpu: spec.cpu,
        publishes: Vec::new(),
        subscribes,
        builtin: None,
        builtin_binary: true,
        restart: None,
    })
}

/// Names no service may take: the launcher's own, and the end-to-end histogram's.
const RESERVED: [&str; 2] = ["launcher", END_TO_END];

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario(sets: &[&str]) -> Result<Scenario, String> {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../launch/scenarios/l2-hypercatadioptric.toml"
        ))
        .unwrap();
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        Scenario::from_toml_str_checked(&text, "l2.toml", &sets, &Graph::check_scenario)
            .map_err(|e| e.to_string())
    }

    fn graph(sets: &[&str]) -> Graph {
        Graph::new(&scenario(sets).unwrap()).unwrap()
    }

    #[test]
    fn the_default_graph_is_the_contracts() {
        let g = graph(&[]);
        let names: Vec<&str> = g.services().iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["plant", "control", "tensor", "camera"]);
        for s in g.services() {
            assert_eq!(s.argv, [format!("trifocal-{}", s.name)]);
            let b = s.builtin.unwrap();
            assert_eq!(
                (&s.publishes[..], &s.subscribes[..]),
                (b.ports.publishes, b.ports.subscribes)
            );
        }
        // The start condition of the four services, as CONTRACT.md's table has it.
        let expected = |name: &str| g.expected(Topic::by_name(name).unwrap());
        assert_eq!(expected("feature_frame"), (1, 3));
        assert_eq!(expected("target_view"), (1, 2));
        // Control, and the launcher for a restarted tensor service.
        assert_eq!(expected("reference_views"), (2, 2));
        assert_eq!(expected("tensor_estimate"), (1, 2));
        assert_eq!(expected("velocity_command"), (1, 2));
        assert_eq!(expected("odometry"), (1, 2));
        assert_eq!(expected("ground_truth_pose"), (1, 2));
        assert_eq!(expected("telemetry"), (1, 1));
        assert_eq!(expected("run_control"), (1, 1));
        assert_eq!(expected("run_failure"), (3, 1));
        // Control and the launcher publish, both read (control only after a restart).
        assert_eq!(expected("control_checkpoint"), (2, 2));
        let files: Vec<&str> = g.histograms().collect();
        assert_eq!(
            files,
            ["plant", "control", "tensor", "camera", "end_to_end"]
        );
    }

    #[test]
    fn declarations_change_and_add_processes() {
        let g = graph(&[
            "services.camera.command=[\"python3\", \"cam.py\"]",
            "services.camera.args=[\"--gain\", \"2\"]",
            "services.camera.cpu=1",
            "services.observer={ command = \"watch-it\", subscribes = [\"telemetry\", \"odometry\"], env = { A = \"1\" } }",
        ]);
        let camera = g.service("camera").unwrap();
        assert_eq!(camera.argv, ["python3", "cam.py", "--gain", "2"]);
        assert_eq!(camera.cpu, Some(1));
        // Its ports stay the built-in camera's, whatever its command.
        assert_eq!(camera.subscribes, [GroundTruthPose::TOPIC]);
        let observer = g.service("observer").unwrap();
        assert_eq!(observer.builtin, None);
        assert_eq!(observer.env, [("A".to_owned(), "1".to_owned())]);
        assert_eq!(g.services().last().unwrap().name, "observer");
        let telemetry = Topic::by_name("telemetry").unwrap();
        assert_eq!(g.expected(telemetry), (1, 2));
        assert_eq!(
            g.users(telemetry, Side::Subscribes),
            ["observer", "launcher"]
        );
        assert_eq!(g.expected(Topic::by_name("odometry").unwrap()), (1, 3));
        // A realtime camera of one's own that reads no pose: nobody waits for its subscription.
        let g = graph(&[
            "timing.mode=realtime",
            "services.camera={ command = \"my-camera\", subscribes = [] }",
        ]);
        assert_eq!(g.expected(GroundTruthPose::TOPIC), (1, 1));
        assert!(!g.service("camera").unwrap().builtin_binary);
        assert!(graph(&[]).services().iter().all(|s| s.builtin_binary));
        // A built-in binary's own topics, in another order, are its topics.
        graph(&["services.tensor.subscribes=[\"reference_views\", \"feature_frame\"]"]);
    }

    #[test]
    fn an_image_run_adds_the_tracker_between_camera_and_tensor() {
        let g = graph(&["camera.output=images"]);
        let names: Vec<&str> = g.services().iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["plant", "control", "tensor", "tracker", "camera"]);
        assert_eq!(g.camera_output(), CameraOutput::Images);
        let camera = g.service("camera").unwrap();
        let tracker = g.service("tracker").unwrap();
        assert_eq!(tracker.argv, ["trifocal-tracker"]);
        let image = Topic::by_name("image").unwrap();
        let target_image = Topic::by_name("target_image").unwrap();
        assert_eq!(camera.publishes, [image, target_image]);
        assert_eq!(camera.subscribes, [GroundTruthPose::TOPIC]);
        assert_eq!(
            tracker.publishes,
            [
                FeatureFrame::TOPIC,
                trifocal_msgs::TargetView::TOPIC,
                trifocal_msgs::RunFailure::TOPIC
            ]
        );
        assert_eq!(tracker.subscribes, [image, target_image]);
        assert_eq!(g.expected(image), (1, 1));
        assert_eq!(g.expected(target_image), (1, 1));
        assert_eq!(g.expected(FeatureFrame::TOPIC), (1, 3));
        assert_eq!(g.topics().count(), 13);
        // A feature run uses no image topic.
        assert_eq!(graph(&[]).topics().count(), 11);
        assert!(g.histograms().any(|h| h == "tracker"));
        // A camera of one's own that only publishes images (a real one) runs in realtime.
        let g = graph(&[
            "camera.output=images",
            "timing.mode=realtime",
            "services.camera={ command = \"my-camera\", subscribes = [] }",
        ]);
        assert_eq!(
            g.service("camera").unwrap().publishes,
            [image, target_image]
        );
        assert_eq!(g.expected(GroundTruthPose::TOPIC), (1, 1));
    }

    #[test]
    fn bad_graphs_are_refused_with_the_key() {
        for (sets, needle) in [
            (
                &["services.camera.subscribes=[\"ground_truth_poses\"]"][..],
                "services.camera.subscribes: \"ground_truth_poses\" is not a topic of the \
                 contract; did you mean \"ground_truth_pose\"?",
            ),
            (
                &["services.camera.publishes=[\"feature_frame\", \"feature_frame\"]"],
                "listed twice",
            ),
            (
                &["services.watch.subscribes=[\"telemetry\"]"],
                "services.watch.command is missing",
            ),
            (
                &["services.camera={ command = \"x\", publishes = [\"feature_frame\"] }"],
                "services.camera.publishes: nothing publishes target_view, which control, \
                 launcher subscribe(s) to",
            ),
            (
                &["services.camera.publishes=[\"feature_frame\"]"],
                "services.camera.publishes: trifocal-camera opens the contract's topics \
                 ([feature_frame, target_view])",
            ),
            (
                &["services.end_to_end={ command = \"x\" }"],
                "services.end_to_end: \"end_to_end\" is taken",
            ),
            (
                &["services.launcher.cpu=0"],
                "services.launcher: \"launcher\" is taken",
            ),
            (
                &[
                    "services.cam2={ command = \"x\", publishes = [\"feature_frame\"], subscribes = [\"ground_truth_pose\"] }",
                ],
                "services.cam2.publishes: feature_frame allows 1 publisher(s), the graph has 2 (camera, cam2)",
            ),
            (
                &["services.camera={ command = \"x\", subscribes = [] }"],
                "timing.mode = \"lockstep\" needs a camera woken by the plant: \
                 services.camera.subscribes leaves out ground_truth_pose",
            ),
            // Images: the tracker is clocked through the camera, which must follow the plant.
            (
                &[
                    "camera.output=images",
                    "services.camera={ command = \"x\", subscribes = [] }",
                ],
                "timing.mode = \"lockstep\" needs a camera woken by the plant: \
                 services.camera.subscribes leaves out ground_truth_pose",
            ),
            (
                &["services.tracker.cpu=1"],
                "services.tracker.command is missing: a process of your own needs a command \
                 (the built-in services, which have one, are plant, control, tensor, camera) \
                 (`tracker` is built in with camera.output = \"images\")",
            ),
            (
                &[
                    "camera.output=images",
                    "services.tracker={ command = \"x\", subscribes = [\"target_image\"] }",
                ],
                "timing.mode = \"lockstep\" needs a camera woken by the plant: \
                 services.tracker.subscribes leaves out ground_truth_pose",
            ),
            (
                &["services.watch={ command = \"x\", subscribes = [\"image\"] }"],
                "services.watch.subscribes: nothing publishes image, which watch subscribe(s) to",
            ),
        ] {
            let e = scenario(sets).unwrap_err();
            assert!(e.contains(needle), "{sets:?}: {e}");
            assert!(e.starts_with("l2.toml: --set "), "{e}");
        }
    }
}
