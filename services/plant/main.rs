//! `trifocal-plant`, the simulated robot: a unicycle that applies each `VelocityCommand`, with
//! wheel odometry, and the ground-truth pose the synthetic camera renders from. It starts when
//! the launcher says so (`RunControl`), and it is where end-to-end latency is measured: the
//! receive time of a command minus the `capture_ns` of the frame it was computed from (every
//! frame after frame 0, the start).
//!
//! Watchdog: in realtime, no command for 2 Ts stops the robot (v = w = 0) with a warning; in
//! lockstep, none for `timing.command_timeout_s` ends the run (`RunFailure` STALLED). A pause
//! of the run (the launcher stops every process on Ctrl-Z and continues them on `fg`) pauses
//! the simulated world: the robot moves on from where it stood, and the watchdog counts from
//! the resume.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::ipc;
use trifocal_msgs::{self as msgs, Header, monotonic_ns, run_command, source};
use trifocal_pipeline::frame::VelocityCommand;
use trifocal_pipeline::plant::{Plant, PlantFault};
use trifocal_pipeline::scenario::TimingMode;
use trifocal_runtime::convert::{
    command_from_msg, failure_to_msg, odometry_to_msg, pose_to_msg, stalled_to_msg,
};
use trifocal_runtime::graph::END_TO_END;
use trifocal_runtime::ipc::{Publisher, Subscriber};
use trifocal_runtime::service::{
    self, Service, ServiceContext, ServiceError, Wake, Work, record_ns,
};

/// Counts heap allocations, to prove the steady state makes none (`steady_<service>.txt`).
#[global_allocator]
static GLOBAL: alloc_count::CountingAllocator = alloc_count::CountingAllocator;

fn main() -> ExitCode {
    service::main::<PlantService>()
}

const STOP: VelocityCommand = VelocityCommand {
    frame_seq: 0,
    v: 0.0,
    w: 0.0,
};

/// Commands handled per wake-up (the subscriber's buffer).
const PENDING: usize = 4;

struct PlantService {
    ts: f64,
    lockstep: bool,
    commands: Subscriber<msgs::VelocityCommand>,
    orders: Subscriber<msgs::RunControl>,
    odometry: Publisher<msgs::Odometry>,
    poses: Publisher<msgs::GroundTruthPose>,
    failures: Publisher<msgs::RunFailure>,
    plant: Plant,
    applied: VelocityCommand,
    /// The launcher's start order has come.
    started: bool,
    /// Lockstep: the frame whose command comes next.
    expected: u64,
    /// Realtime: the instant the plant state holds at.
    last_ns: u64,
    /// The last resume after a pause: a frame captured before it waited out the pause, which
    /// is no latency of the pipeline's.
    resumed_ns: u64,
    last_command: Instant,
    /// No command for this long: the watchdog.
    silence: Duration,
    stalled: bool,
    /// Realtime: how often the watchdog stopped the robot. A period the machine cannot hold
    /// trips it at nearly every frame: one warning then, and the count at the end.
    watchdog_stops: u64,
    /// The plant refused a command or a pose (`guard`): the run has ended, the robot stands.
    failed: bool,
    pending: [Option<msgs::VelocityCommand>; PENDING],
}

impl PlantService {
    /// The state of frame `seq`: odometry (stamped with the command's capture) and the pose.
    fn publish(&self, seq: u64, cmd_capture_ns: u64, at_ns: u64) -> Result<(), ServiceError> {
        // A replaying plant is where the recording was: the commands move it nowhere, and a
        // pose moved on with them (`pose_at`) would not be the recording's.
        let applied = if self.plant.is_replaying() {
            STOP
        } else {
            self.applied
        };
        // Odometry reads the motion, recorded or commanded, as the in-process plant reports it.
        let reading = self.plant.odometry();
        self.odometry.send(|m| {
            odometry_to_msg(&reading, Header::new(seq, cmd_capture_ns, source::PLANT), m)
        })?;
        self.poses.send(|m| {
            pose_to_msg(
                &self.plant.pose(),
                &applied,
                Header::new(seq, at_ns, source::PLANT),
                m,
            )
        })?;
        Ok(())
    }

    /// Until the launcher's start order (history 1: it may be there already).
    fn await_start(&mut self) -> Result<(), ServiceError> {
        let mut start = false;
        self.orders
            .drain(|m| start |= m.command == run_command::START)?;
        if start {
            self.started = true;
            self.last_ns = monotonic_ns();
            tracing::info!("start");
            self.commands.drain(|_| {})?; // nothing before the start counts
            self.publish(0, 0, self.last_ns)?;
            self.last_command = Instant::now();
        }
        Ok(())
    }

    /// The last check before the wheels refused `fault` (at frame `frame_seq`): the robot
    /// stops where it is, the run ends with the failure, and no command moves it any more.
    fn refuse(&mut self, fault: PlantFault, frame_seq: u64) -> Result<(), ServiceError> {
        self.failed = true;
        self.applied = STOP;
        let failure = fault.into_failure(frame_seq);
        tracing::error!(frame = frame_seq, "the run ends: {failure}");
        let header = Header::new(frame_seq, 0, source::PLANT);
        self.failures
            .send(|m| failure_to_msg(&failure, header, m))?;
        Ok(())
    }

    /// Realtime: the plant state moved on to `now` under the applied command, checked when it
    /// came (a replaying plant: the recording's clock moved on to it). A pause is not in it:
    /// [`Self::resumed`] moves `last_ns` to the resume.
    fn advance_to(&mut self, now: u64) -> Result<(), ServiceError> {
        let dt = now.saturating_sub(self.last_ns) as f64 * 1e-9;
        self.last_ns = now;
        if let Err(fault) = self.plant.step(&self.applied, dt) {
            self.refuse(fault, self.applied.frame_seq)?;
        }
        Ok(())
    }

    /// The launcher's resume order after it restarted a stage: the current state once more.
    /// Lockstep: the state of the frame whose command is awaited, so the camera exposes that
    /// frame again (the restarted stage never saw it); realtime: a reading for a restarted
    /// control. Read on every wake-up: the launcher wakes the plant through the commands'
    /// event service.
    fn resume_if_asked(&mut self) -> Result<(), ServiceError> {
        let mut resume = None;
        self.orders.drain(|m| {
            if m.command == run_command::RESUME {
                resume = Some(m.header.seq);
            }
        })?;
        let Some(n) = resume else {
            return Ok(());
        };
        tracing::warn!(
            resume = n,
            frame = self.expected,
            "a stage was restarted: the current state is published again"
        );
        let now = monotonic_ns();
        if self.lockstep {
            // The wait for the command starts again.
            self.last_command = Instant::now();
        } else {
            // A restarted control has no reading yet (odometry has no history), and the plant
            // publishes one only per command: the state now.
            self.advance_to(now)?;
            if self.failed {
                return Ok(());
            }
        }
        self.publish(self.expected, 0, now)
    }

    /// No command within the watchdog's silence.
    fn silent(&mut self) -> Result<(), ServiceError> {
        self.last_command = Instant::now(); // the next warning after another silence
        if self.failed {
            return Ok(());
        }
        if self.lockstep {
            if !self.stalled {
                self.stalled = true;
                let (frame, silence) = (self.expected, self.silence);
                tracing::error!(frame, "no command within {silence:?}: the run is stalled");
                let header = Header::new(frame, 0, source::PLANT);
                self.failures
                    .send(|m| stalled_to_msg(frame, silence.as_secs_f64(), header, m))?;
            }
        } else if self.applied != STOP {
            let now = monotonic_ns();
            self.advance_to(now)?;
            if self.failed {
                return Ok(());
            }
            self.watchdog_stops += 1;
            if self.watchdog_stops == 1 {
                tracing::warn!(
                    "no command for {:?} (2 Ts): robot stopped (further stops are counted)",
                    self.silence
                );
            }
            self.applied = STOP;
            self.publish(self.expected, 0, now)?;
        }
        Ok(())
    }

    fn apply_commands(&mut self, work: &mut Work) -> Result<(), ServiceError> {
        let mut n = 0;
        let pending = &mut self.pending;
        self.commands.drain(|m| {
            if n < pending.len() {
                pending[n] = Some(*m);
                n += 1;
            }
        })?;
        for i in 0..n {
            let Some(m) = self.pending[i] else { continue };
            if self.failed {
                continue;
            }
            let begun = work.begin(m.header.seq);
            let received = monotonic_ns();
            self.last_command = Instant::now();
            let command = command_from_msg(&m);
            if self.lockstep {
                if command.frame_seq != self.expected {
                    tracing::warn!(
                        got = command.frame_seq,
                        expected = self.expected,
                        "unexpected command ignored"
                    );
                    continue;
                }
                if let Err(fault) = self.plant.step(&command, self.ts) {
                    self.refuse(fault, command.frame_seq)?;
                    continue;
                }
                self.applied = command;
                self.expected += 1;
            } else {
                // Checked before it is applied from now on; the previous one up to now.
                if let Err(fault) = self.plant.check(&command) {
                    self.advance_to(received)?;
                    if !self.failed {
                        self.refuse(fault.into(), command.frame_seq)?;
                    }
                    continue;
                }
                self.advance_to(received)?;
                if self.failed {
                    continue;
                }
                self.applied = command;
                self.expected = command.frame_seq + 1;
            }
            self.publish(self.expected, m.header.capture_ns, received)?;
            // Every loop frame's age is measured: the camera ticks on its own clock, never
            // waiting for the loop, so a slow frame hides none behind it (no coordinated
            // omission to correct for). Frame 0 is the start, not a loop frame: in an image
            // run it carries the tracker's association with the teach image (seconds), which
            // the robot waits out standing still.
            if command.frame_seq > 0 && m.header.capture_ns >= self.resumed_ns {
                record_ns(
                    work.histogram(END_TO_END),
                    received.saturating_sub(m.header.capture_ns),
                );
            }
            work.end(begun);
        }
        Ok(())
    }
}

impl Service for PlantService {
    const NAME: &'static str = "plant";

    fn new(ctx: &ServiceContext) -> Result<Self, ServiceError> {
        let scenario = &ctx.scenario;
        let ts = scenario.timing.period_s;
        let lockstep = scenario.timing.mode == TimingMode::Lockstep;
        let node = ctx.node()?;
        Ok(Self {
            ts,
            lockstep,
            commands: Subscriber::new(&node, PENDING)?,
            orders: Subscriber::new(&node, 1)?,
            odometry: Publisher::new(&node)?,
            poses: Publisher::new(&node)?,
            failures: Publisher::new(&node)?,
            plant: Plant::for_scenario(scenario)?,
            applied: STOP,
            started: false,
            expected: 0,
            last_ns: 0,
            resumed_ns: 0,
            last_command: Instant::now(),
            silence: if lockstep {
                Duration::from_secs_f64(scenario.timing.command_timeout_s)
            } else {
                Duration::from_secs_f64(2.0 * ts)
            },
            stalled: false,
            watchdog_stops: 0,
            failed: false,
            pending: [None; PENDING],
        })
    }

    /// The start order until it comes, then commands.
    fn listener(&self) -> &Listener<ipc::Service> {
        if self.started {
            self.commands.listener()
        } else {
            self.orders.listener()
        }
    }

    /// Started: the watchdog.
    fn deadline(&self) -> Option<Instant> {
        self.started.then(|| self.last_command + self.silence)
    }

    fn wake(&mut self, wake: Wake, work: &mut Work) -> Result<(), ServiceError> {
        match (self.started, wake) {
            (false, _) => self.await_start(),
            (true, Wake::Deadline) => self.silent(),
            (true, _) => {
                self.resume_if_asked()?;
                self.apply_commands(work)
            }
        }
    }

    /// After a pause: the world paused with the run. The watchdog counts from now; in realtime
    /// the state holds at now (the pause is no motion) and is published, which the camera,
    /// waiting for a pose after the pause, starts its ticks from again.
    fn resumed(&mut self) -> Result<(), ServiceError> {
        let now = monotonic_ns();
        self.resumed_ns = now;
        self.last_command = Instant::now();
        if self.started && !self.lockstep {
            self.last_ns = now;
            self.publish(self.expected, 0, now)?;
        }
        tracing::info!("resumed after a pause");
        Ok(())
    }

    /// Leaving: the robot stops.
    fn stop(&mut self, _: &mut Work) -> Result<(), ServiceError> {
        if self.started && !self.lockstep && !self.failed {
            let now = monotonic_ns();
            self.advance_to(now)?;
            self.applied = STOP;
            self.publish(self.expected, 0, now)?;
        }
        if self.watchdog_stops > 1 {
            tracing::warn!(
                stops = self.watchdog_stops,
                "the watchdog stopped the robot {} times, for no command within 2 Ts = {:?}: \
                 the loop cannot keep up with timing.period_s = {} s on this machine",
                self.watchdog_stops,
                self.silence,
                self.ts
            );
        }
        tracing::info!(commands = self.expected, "robot stopped, plant stopping");
        Ok(())
    }
}
