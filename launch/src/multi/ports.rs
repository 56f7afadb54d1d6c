//! The launcher's own ports (`trifocal_msgs::ports::LAUNCHER`): a subscriber on every topic it
//! records, the start order it publishes, and the start condition they let it count.

use std::cell::RefCell;
use trifocal_msgs::ports::LAUNCHER;
use trifocal_msgs::{self as msgs, Message, Topic};
use trifocal_runtime::assemble::RunAssembler;
use trifocal_runtime::graph::{Graph, Side};

use trifocal_runtime::ipc::{
    ImageTopicWatch, IpcError, IpcNode, Port, Publisher, Subscriber, Waker,
};

use super::LaunchError;

pub(super) struct Ports {
    pub(super) telemetry: Subscriber<msgs::Telemetry>,
    pub(super) commands: Subscriber<msgs::VelocityCommand>,
    pub(super) poses: Subscriber<msgs::GroundTruthPose>,
    pub(super) failures: Subscriber<msgs::RunFailure>,
    pub(super) references: Subscriber<msgs::ReferenceViews>,
    pub(super) target_view: Subscriber<msgs::TargetView>,
    pub(super) frames: Subscriber<msgs::FeatureFrame>,
    pub(super) estimates: Subscriber<msgs::TensorEstimate>,
    /// Read by nobody: only there to count the odometry topic's ports before the start.
    odometry: Subscriber<msgs::Odometry>,
    pub(super) run_control: Publisher<msgs::RunControl>,
    /// Control's checkpoints: the latest is what a restarted control goes on from.
    pub(super) checkpoints: Subscriber<msgs::ControlCheckpoint>,
    /// The latest reference views seen (drained into the assembler), for a restarted tensor
    /// service.
    pub(super) latest_references: RefCell<Option<Box<msgs::ReferenceViews>>>,
    /// What a restarted stage gets from the launcher (docs/CONTRACT.md, "Restarts").
    pub(super) references_out: Publisher<msgs::ReferenceViews>,
    pub(super) checkpoint_out: Publisher<msgs::ControlCheckpoint>,
    /// Wakes the plant (woken by commands only, once started) for a resume order.
    pub(super) plant_waker: Waker,
    /// The image topics the run uses (camera to tracker), counted for the start: the launcher
    /// has no port on them.
    images: Vec<ImageTopicWatch>,
    /// Woken by every per-frame sample (lockstep), or reading them on the supervision tick.
    pub(super) evented: bool,
}

impl Ports {
    /// `evented`: wake the launcher for every sample (lockstep, which runs too fast for a
    /// periodic drain); otherwise (realtime) the per-frame topics are read on the supervision
    /// tick, so that no service on the loop's critical path spends a wake-up on the launcher.
    pub(super) fn new(node: &IpcNode, graph: &Graph, evented: bool) -> Result<Self, LaunchError> {
        fn per_frame<M: Message>(
            node: &IpcNode,
            buffer: usize,
            evented: bool,
        ) -> Result<Subscriber<M>, IpcError> {
            if evented {
                Subscriber::new(node, buffer)
            } else {
                Subscriber::polled(node, buffer)
            }
        }
        let all = msgs::RECORDER_BUFFER;
        let ports = Self {
            telemetry: per_frame(node, all, evented)?,
            commands: per_frame(node, all, evented)?,
            poses: per_frame(node, all, evented)?,
            failures: Subscriber::new(node, msgs::RunFailure::TOPIC.buffer)?,
            references: Subscriber::new(node, msgs::ReferenceViews::TOPIC.buffer)?,
            target_view: Subscriber::new(node, 1)?,
            frames: per_frame(node, msgs::FeatureFrame::TOPIC.buffer, evented)?,
            estimates: per_frame(node, msgs::TensorEstimate::TOPIC.buffer, evented)?,
            odometry: Subscriber::polled(node, 1)?,
            run_control: Publisher::new(node)?,
            // Two: a second death between two drains must still find the newest.
            checkpoints: Subscriber::polled(node, 2)?,
            latest_references: RefCell::new(None),
            references_out: Publisher::new(node)?,
            checkpoint_out: Publisher::new(node)?,
            plant_waker: Waker::new(node, msgs::VelocityCommand::TOPIC)?,
            images: graph
                .topics()
                .filter(|t| msgs::IMAGE_TOPICS.contains(t))
                .map(|t| ImageTopicWatch::new(node, t))
                .collect::<Result<_, _>>()?,
            evented,
        };
        // The start condition counts the launcher's ports from the contract's table: these
        // must be the table's.
        let open: Vec<Topic> = ports.all().iter().map(|p| p.topic()).collect();
        let table = LAUNCHER.publishes.iter().chain(LAUNCHER.subscribes);
        if let Some(t) = table.clone().find(|t| !open.contains(t)) {
            return Err(LaunchError::Internal(format!(
                "the launcher opens no port on {}, which the contract's table gives it",
                t.name
            )));
        }
        if let Some(t) = open.iter().find(|t| !table.clone().any(|u| u == *t)) {
            return Err(LaunchError::Internal(format!(
                "the launcher opens a port on {}, which the contract's table does not give it",
                t.name
            )));
        }
        Ok(ports)
    }

    /// One port on every topic of the contract.
    fn all(&self) -> [&dyn Port; 11] {
        [
            &self.frames,
            &self.target_view,
            &self.references,
            &self.estimates,
            &self.commands,
            &self.odometry,
            &self.poses,
            &self.telemetry,
            &self.run_control,
            &self.failures,
            &self.checkpoints,
        ]
    }

    /// The topics whose ports are not all connected yet, in words: every publisher and
    /// subscriber of the graph (the launcher's included), foreign processes' too.
    pub(super) fn missing(&self, graph: &Graph) -> Vec<String> {
        self.all()
            .into_iter()
            .chain(self.images.iter().map(|w| w as &dyn Port))
            .filter_map(|port| {
                let topic = port.topic();
                let (p, s) = port.connections();
                let (wp, ws) = graph.expected(topic);
                // A process running a command of the user's own is marked: it is the likely one
                // to open fewer topics than it is declared for.
                let users = |side| {
                    let names: Vec<String> = graph
                        .users(topic, side)
                        .into_iter()
                        .map(|u| match graph.service(u) {
                            Some(s) if !s.builtin_binary => format!("{u} [your command]"),
                            _ => u.to_owned(),
                        })
                        .collect();
                    names.join(", ")
                };
                (p < wp || s < ws).then(|| {
                    format!(
                        "{}: {p}/{wp} publishers ({}), {s}/{ws} subscribers ({})",
                        topic.name,
                        users(Side::Publishes),
                        users(Side::Subscribes),
                    )
                })
            })
            .collect()
    }

    /// Hands every queued sample to the assembler, failures first (whatever a stage sent
    /// before its failure is then queued already), and lets it record the steps.
    pub(super) fn drain_into(&self, run: &mut RunAssembler) -> Result<(), IpcError> {
        self.failures.drain(|m| run.failure(m))?;
        self.telemetry.drain(|m| run.telemetry(m))?;
        self.commands.drain(|m| run.command(m))?;
        self.poses.drain(|m| run.pose(m))?;
        let mut latest = self.latest_references.borrow_mut();
        self.references.drain(|m| {
            // Ours, handed to a restarted tensor service, is a copy of one seen already.
            if m.header.source != msgs::source::LAUNCHER {
                **latest.get_or_insert_with(|| Box::new(msgs::ReferenceViews::zeroed())) = *m;
            }
            run.reference_views(m)
        })?;
        self.target_view.drain(|m| run.target_view(m))?;
        self.frames.drain(|m| run.frame(m))?;
        self.estimates.drain(|m| run.estimate(m))?;
        Ok(())
    }
}
