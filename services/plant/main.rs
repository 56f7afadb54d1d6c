//! `trifocal-plant`, the simulated robot: a unicycle that applies each `VelocityCommand`, with
//! wheel odometry, and the ground-truth pose the synthetic camera renders from. It starts when
//! the launcher says so (`RunControl`), and it is where end-to-end latency is measured: the
//! receive time of a command minus the `capture_ns` of the frame it was computed from.
//!
//! Watchdog: in realtime, no command for 2 Ts stops the robot (v = w = 0) with a warning; in
//! lockstep, none for `timing.command_timeout_s` ends the run (`RunFailure` STALLED).

use std::process::ExitCode;
use std::time::{Duration, Instant};

use trifocal_msgs::{self as msgs, Header, monotonic_ns, run_command, source};
use trifocal_pipeline::frame::VelocityCommand;
use trifocal_pipeline::plant::Plant;
use trifocal_pipeline::scenario::TimingMode;
use trifocal_runtime::convert::{
    OdometryReading, command_from_msg, odometry_to_msg, pose_to_msg, stalled_to_msg,
};
use trifocal_runtime::ipc::{Publisher, Subscriber};
use trifocal_runtime::service::{
    self, ServiceContext, ServiceError, SteadyState, Wake, latency_histogram, record_ns,
};

/// Counts heap allocations, to prove the steady state makes none (`steady_<service>.txt`).
#[global_allocator]
static GLOBAL: alloc_count::CountingAllocator = alloc_count::CountingAllocator;

fn main() -> ExitCode {
    service::main("plant", run)
}

const STOP: VelocityCommand = VelocityCommand {
    frame_seq: 0,
    v: 0.0,
    w: 0.0,
};

fn run(ctx: &ServiceContext) -> Result<(), ServiceError> {
    let scenario = &ctx.scenario;
    let ts = scenario.timing.period_s;
    let lockstep = scenario.timing.mode == TimingMode::Lockstep;
    let node = ctx.domain.node("plant")?;
    let commands = Subscriber::<msgs::VelocityCommand>::new(&node, 4)?;
    let orders = Subscriber::<msgs::RunControl>::new(&node, 1)?;
    let odometry = Publisher::<msgs::Odometry>::new(&node)?;
    let poses = Publisher::<msgs::GroundTruthPose>::new(&node)?;
    let failures = Publisher::<msgs::RunFailure>::new(&node)?;

    let mut plant = Plant::new(scenario.start_pose());
    let mut applied = STOP;
    let mut started = false;
    let mut expected = 0u64; // lockstep: the frame whose command comes next
    let mut last_ns = 0u64; // realtime: the instant the plant state holds at
    let mut stalled = false;
    let mut stage = latency_histogram();
    let mut end_to_end = latency_histogram();
    let mut steady = SteadyState::new(scenario);

    // The state of frame `seq`: odometry (stamped with the command's capture) and the pose.
    let publish = |plant: &Plant, applied: &VelocityCommand, seq: u64, cmd_capture_ns, at_ns| {
        let reading = OdometryReading {
            distance_m: plant.odometry_m(),
            v_mps: applied.v,
            w_radps: applied.w,
        };
        odometry.send(|m| {
            odometry_to_msg(&reading, Header::new(seq, cmd_capture_ns, source::PLANT), m)
        })?;
        poses.send(|m| {
            pose_to_msg(
                &plant.pose(),
                applied,
                Header::new(seq, at_ns, source::PLANT),
                m,
            )
        })
    };

    let silence = if lockstep {
        Duration::from_secs_f64(scenario.timing.command_timeout_s)
    } else {
        Duration::from_secs_f64(2.0 * ts)
    };
    // Until the launcher's start order (history 1: it may be there already).
    let mut start = false;
    while !start {
        orders.drain(|m| start |= m.command == run_command::START)?;
        if !start && service::wait_on(orders.listener(), None)? == Wake::Stop {
            break;
        }
    }
    if start {
        started = true;
        last_ns = monotonic_ns();
        tracing::info!("start");
        commands.drain(|_| {})?; // nothing before the start counts
        publish(&plant, &applied, 0, 0, last_ns)?;
    }
    let mut last_command = Instant::now();
    let mut pending = [None; 4];
    // Started: commands until SIGTERM.
    if started {
        loop {
            match service::wait_on(commands.listener(), Some(last_command + silence))? {
                Wake::Stop => break,
                Wake::Deadline => {
                    last_command = Instant::now(); // the next warning after another silence
                    if lockstep {
                        if !stalled {
                            stalled = true;
                            tracing::error!(
                                frame = expected,
                                "no command within {silence:?}: the run is stalled"
                            );
                            let header = Header::new(expected, 0, source::PLANT);
                            failures.send(|m| {
                                stalled_to_msg(expected, silence.as_secs_f64(), header, m)
                            })?;
                        }
                    } else if applied != STOP {
                        let now = monotonic_ns();
                        plant.step(&applied, (now - last_ns) as f64 * 1e-9);
                        last_ns = now;
                        tracing::warn!("no command for {silence:?}: robot stopped");
                        applied = STOP;
                        publish(&plant, &applied, expected, 0, now)?;
                    }
                    continue;
                }
                Wake::Events => {}
            }
            let mut n = 0;
            commands.drain(|m| {
                if n < pending.len() {
                    pending[n] = Some(*m);
                    n += 1;
                }
            })?;
            for m in pending[..n].iter().flatten() {
                steady.frame(m.header.seq);
                let received = monotonic_ns();
                last_command = Instant::now();
                let command = command_from_msg(m);
                if lockstep {
                    if command.frame_seq != expected {
                        tracing::warn!(
                            got = command.frame_seq,
                            expected,
                            "unexpected command ignored"
                        );
                        continue;
                    }
                    plant.step(&command, ts);
                    applied = command;
                    expected += 1;
                    publish(&plant, &applied, expected, m.header.capture_ns, received)?;
                } else {
                    plant.step(&applied, (received - last_ns) as f64 * 1e-9);
                    last_ns = received;
                    applied = command;
                    expected = command.frame_seq + 1;
                    publish(&plant, &applied, expected, m.header.capture_ns, received)?;
                }
                // Every frame's age is measured: the camera ticks on its own clock, never
                // waiting for the loop, so a slow frame hides none behind it (no coordinated
                // omission to correct for).
                record_ns(
                    &mut end_to_end,
                    received.saturating_sub(m.header.capture_ns),
                );
                record_ns(&mut stage, monotonic_ns() - received);
            }
        }
    }

    // Leaving: the robot stops.
    if started && !lockstep {
        let now = monotonic_ns();
        plant.step(&applied, (now - last_ns) as f64 * 1e-9);
        publish(&plant, &STOP, expected, 0, now)?;
    }
    tracing::info!(commands = expected, "robot stopped, plant stopping");
    steady.save(ctx.run_dir.as_deref(), "plant")?;
    service::save_histogram(ctx.run_dir.as_deref(), "plant", &stage)?;
    service::save_histogram(ctx.run_dir.as_deref(), "end_to_end", &end_to_end)
}
