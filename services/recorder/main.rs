//! `trifocal-recorder`: every message of the run into `run.mcap` in the run directory (docs:
//! README "Record a run"; the format: `trifocal_record`). A subscriber like the others, on every
//! topic of the run: no publisher waits for it and none is woken for it; it reads its queues on
//! its own tick (1 ms in lockstep, which runs as fast as the machine allows; in realtime every
//! 5 periods, or half a period in an image run, within 1-100 ms) and is stopped after every other process, so that it drains what
//! they sent (in lockstep, telemetry wakes it too: see `Recorder::woken_by_telemetry`). A drain
//! only copies the samples out of shared memory; `trifocal_record::BackgroundWriter` encodes and
//! compresses them on a thread of its own. At the end it writes what it recorded per topic (`recorded.txt`), which the
//! launcher checks against what each process says it sent (`sent_<service>.txt`).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::ipc;
use trifocal_msgs::{
    self as msgs, CONTRACT_VERSION, ControlCheckpoint, FeatureFrame, GroundTruthPose, Message,
    Odometry, ReferenceViews, RunControl, RunFailure, TargetView, Telemetry, TensorEstimate, Topic,
    VelocityCommand,
};
use trifocal_pipeline::scenario::TimingMode;
use trifocal_record::{BackgroundWriter, McapWriter};
use trifocal_runtime::graph::{Graph, RECORDER};
use trifocal_runtime::ipc::{ImageSubscriber, IpcNode, Subscriber};
use trifocal_runtime::service::files::{recorded_path, write_topic_counts};
use trifocal_runtime::service::{self, Service, ServiceContext, ServiceError, Wake, Work};

fn main() -> ExitCode {
    service::main::<Recorder>()
}

/// The file in the run directory.
const FILE: &str = "run.mcap";

/// One topic's queue in shared memory, copied out to the writer.
trait Tap {
    fn drain_into(&self, writer: &mut BackgroundWriter) -> Result<usize, ServiceError>;
}

impl<M: Message> Tap for Subscriber<M> {
    fn drain_into(&self, writer: &mut BackgroundWriter) -> Result<usize, ServiceError> {
        let mut stopped = None;
        let n = self.drain(|m| {
            if let Err(e) = writer.message(m) {
                stopped.get_or_insert(e);
            }
        })?;
        stopped.map_or(Ok(n), |e| Err(e.into()))
    }
}

/// An image topic's queue.
struct ImageTap(ImageSubscriber, Topic);

impl Tap for ImageTap {
    fn drain_into(&self, writer: &mut BackgroundWriter) -> Result<usize, ServiceError> {
        let mut stopped = None;
        let n = self.0.drain(|header, pixels| {
            if let Err(e) = writer.image(self.1, header, pixels) {
                stopped.get_or_insert(e);
            }
        })?;
        stopped.map_or(Ok(n), |e| Err(e.into()))
    }
}

/// A subscriber on `topic` taking as many samples as the topic lets a subscriber queue.
fn tap(node: &IpcNode, topic: Topic) -> Result<Box<dyn Tap>, ServiceError> {
    fn polled<M: Message>(node: &IpcNode) -> Result<Box<dyn Tap>, ServiceError> {
        Ok(Box::new(Subscriber::<M>::polled(node, M::TOPIC.buffer)?))
    }
    fn is<M: Message>(topic: Topic) -> bool {
        topic == M::TOPIC
    }
    match topic {
        t if is::<FeatureFrame>(t) => polled::<FeatureFrame>(node),
        t if is::<TargetView>(t) => polled::<TargetView>(node),
        t if is::<ReferenceViews>(t) => polled::<ReferenceViews>(node),
        t if is::<TensorEstimate>(t) => polled::<TensorEstimate>(node),
        t if is::<VelocityCommand>(t) => polled::<VelocityCommand>(node),
        t if is::<Odometry>(t) => polled::<Odometry>(node),
        t if is::<GroundTruthPose>(t) => polled::<GroundTruthPose>(node),
        t if is::<Telemetry>(t) => polled::<Telemetry>(node),
        t if is::<RunFailure>(t) => polled::<RunFailure>(node),
        t if is::<ControlCheckpoint>(t) => polled::<ControlCheckpoint>(node),
        t if msgs::IMAGE_TOPICS.contains(&t) => {
            Ok(Box::new(ImageTap(ImageSubscriber::new(node, t)?, t)))
        }
        t => Err(format!("internal: the recorder has no tap for {}", t.name).into()),
    }
}

struct Recorder {
    /// The start order, evented: what the harness waits on between ticks when nothing else
    /// wakes the recorder.
    run_control: Subscriber<RunControl>,
    /// Lockstep: telemetry wakes the recorder, once per step. Control sends it last, after
    /// the command, so the recorder drains while the plant and the camera work, off the
    /// loop's critical path; a lockstep run goes as fast as the machine allows and a recorder
    /// on a timer alone got the CPU too rarely (16 drains in a 0.25 s run on 2 cores).
    /// Realtime: `None`, the timer alone (no publisher on the loop wakes it).
    woken_by_telemetry: Option<Subscriber<Telemetry>>,
    taps: Vec<Box<dyn Tap>>,
    /// The file, written on a thread of its own (until stop).
    writer: Option<BackgroundWriter>,
    path: PathBuf,
    run_dir: PathBuf,
    tick: Duration,
    next: Instant,
    /// Drains so far (the log says how often the recorder got to run).
    drains: u64,
}

impl Service for Recorder {
    const NAME: &'static str = RECORDER;

    fn new(ctx: &ServiceContext) -> Result<Self, ServiceError> {
        let scenario = &ctx.scenario;
        let run_dir = ctx
            .run_dir
            .clone()
            .ok_or("the recorder writes into the run directory: pass --run-dir DIR")?;
        let graph = Graph::new(scenario)?;
        let topics = graph
            .service(&ctx.name)
            .filter(|s| s.is_recorder())
            .map(|s| s.subscribes.clone())
            .ok_or("the recorder runs only as [services.recorder] of the run's scenario")?;
        let node = ctx.node()?;
        let lockstep = scenario.timing.mode == TimingMode::Lockstep;
        let woken_by_telemetry = (lockstep && topics.contains(&Telemetry::TOPIC))
            .then(|| Subscriber::new(&node, Telemetry::TOPIC.buffer))
            .transpose()?;
        let taps = topics
            .iter()
            .filter(|t| **t != RunControl::TOPIC)
            .filter(|t| woken_by_telemetry.is_none() || **t != Telemetry::TOPIC)
            .map(|&t| tap(&node, t))
            .collect::<Result<_, _>>()?;
        let path = run_dir.join(FILE);
        let mut run = BTreeMap::from([
            ("contract_version".to_string(), CONTRACT_VERSION.to_string()),
            ("domain".to_string(), ctx.domain.name().to_string()),
            (
                "timing_mode".to_string(),
                format!("{:?}", scenario.timing.mode).to_lowercase(),
            ),
        ]);
        // What `replay` runs the recording with: a recording without it cannot be replayed.
        let text = scenario
            .to_toml_string()
            .map_err(|e| format!("cannot serialise the scenario for the recording: {e}"))?;
        run.insert("scenario".to_string(), text);
        let file = McapWriter::create(&path, &topics, &run).map_err(|e| e.to_string())?;
        let writer = BackgroundWriter::start(file)?;
        let tick = match scenario.timing.mode {
            TimingMode::Lockstep => Duration::from_millis(1),
            // Every 5 frames, at most 100 ms: each wake-up of its own costs the loop a
            // little when it lands beside a step (2 cores), and the queues hold 64 frames;
            // the image topics hold 2 images, so twice a frame in an image run.
            TimingMode::Realtime => {
                let images = topics.iter().any(|t| msgs::IMAGE_TOPICS.contains(t));
                let frames = if images { 0.5 } else { 5.0 };
                Duration::from_secs_f64(frames * scenario.timing.period_s)
                    .clamp(Duration::from_millis(1), Duration::from_millis(100))
            }
        };
        Ok(Self {
            // Last: the launcher's start condition counts this port, so once it is connected
            // every tap and the file exist.
            run_control: Subscriber::new(&node, 1)?,
            woken_by_telemetry,
            taps,
            writer: Some(writer),
            path,
            run_dir,
            tick,
            next: Instant::now(),
            drains: 0,
        })
    }

    fn listener(&self) -> &Listener<ipc::Service> {
        match &self.woken_by_telemetry {
            Some(t) => t.listener(),
            None => self.run_control.listener(),
        }
    }

    fn deadline(&self) -> Option<Instant> {
        Some(self.next)
    }

    fn wake(&mut self, _: Wake, _: &mut Work) -> Result<(), ServiceError> {
        self.next = Instant::now() + self.tick;
        self.drain()
    }

    fn stop(&mut self, _: &mut Work) -> Result<(), ServiceError> {
        // Every other process has stopped (the launcher stops the recorder last): what they
        // sent is queued here.
        self.drain()?;
        // The writer writes what is left and finishes the file.
        let writer = self.writer.take().expect("stopped once");
        let counts = writer.finish()?;
        let total: u64 = counts.values().map(|c| c.messages).sum();
        let listed: Vec<(&str, u64)> = counts.iter().map(|(t, c)| (*t, c.messages)).collect();
        write_topic_counts(&recorded_path(&self.run_dir), &listed)?;
        tracing::info!(
            messages = total,
            drains = self.drains,
            file = %self.path.display(),
            "recording written"
        );
        Ok(())
    }
}

impl Recorder {
    fn drain(&mut self) -> Result<(), ServiceError> {
        self.drains += 1;
        let writer = self.writer.as_mut().expect("open until stop");
        // A writer that stopped on an error (a full disk...) ends the recorder.
        writer.check()?;
        self.run_control.drain_into(writer)?;
        if let Some(t) = &self.woken_by_telemetry {
            t.drain_into(writer)?;
        }
        for tap in &self.taps {
            tap.drain_into(writer)?;
        }
        Ok(())
    }
}
