//! A control task restarted from a checkpoint goes on as if it had never stopped: the tasks run
//! in a lockstep loop (camera, tensor, control, plant, as `task_loop.rs` wires them), and after
//! every step k a new task is restored from checkpoint k and fed the same inputs as the
//! original from then on. Its commands, telemetry, reference views and checkpoints must be the
//! original's, bit for bit, in every phase: the initial move, the wait for T(0), the law's
//! rotation and tracking, and the approach of a start beside the target.
//!
//! The scenarios take one frame per reference view (`references.still_frames = 1`): the still
//! frames being averaged are not in the checkpoint (the robot stands still meanwhile, so a
//! restored control takes them again, which shifts its later commands by those frames).

use trifocal_geometry::camera::Camera;
use trifocal_msgs::{self as msgs, Header, Message, source};
use trifocal_pipeline::camera::SyntheticCamera;
use trifocal_pipeline::control_stage::StepPhase;
use trifocal_pipeline::frame::FeatureFrame;
use trifocal_pipeline::plant::Plant;
use trifocal_pipeline::scenario::Scenario;
use trifocal_runtime::convert::{
    command_from_msg, frame_to_msg, odometry_to_msg, target_view_to_msg, telemetry_from_msg,
};
use trifocal_runtime::task::{ControlOutboxes, ControlTask, TensorTask};

fn scenario(name: &str, sets: &[&str]) -> Scenario {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(format!("../../launch/scenarios/{name}.toml"));
    let sets: Vec<String> = std::iter::once("references.still_frames=1")
        .chain(sets.iter().copied())
        .map(str::to_owned)
        .collect();
    Scenario::load_with_overrides(&path, &sets).unwrap_or_else(|e| panic!("{e}"))
}

/// Everything a control task sent, in `Vec` outboxes (nothing stamps them: comparable bytes).
#[derive(Default)]
struct Sent {
    references: Vec<msgs::ReferenceViews>,
    commands: Vec<msgs::VelocityCommand>,
    telemetry: Vec<msgs::Telemetry>,
    failures: Vec<msgs::RunFailure>,
    checkpoints: Vec<msgs::ControlCheckpoint>,
}

impl Sent {
    fn step(&mut self, task: &mut ControlTask) -> Option<u64> {
        task.step(&mut ControlOutboxes {
            references: &mut self.references,
            commands: &mut self.commands,
            telemetry: &mut self.telemetry,
            failures: &mut self.failures,
            checkpoints: &mut self.checkpoints,
        })
        .unwrap()
    }
}

/// A task restored from the checkpoint of step `k`, and what it sent from then on.
struct Restored {
    k: usize,
    task: ControlTask,
    sent: Sent,
}

fn bytes<M: Message>(list: &[M]) -> Vec<&[u8]> {
    list.iter().map(Message::as_bytes).collect()
}

/// Runs `scenario` with the tasks and checks a task restored after every step; returns the
/// phases the steps went through.
fn restored_tasks_continue_bit_for_bit(scenario: &Scenario) -> Vec<StepPhase> {
    let ts = scenario.timing.period_s;
    let mut camera = SyntheticCamera::new(scenario, Camera::new(&scenario.camera).unwrap());
    let mut plant = Plant::for_scenario(scenario).unwrap();
    let mut tensor = TensorTask::new(scenario).unwrap();
    let mut control = ControlTask::new(scenario);

    let mut frame = FeatureFrame::new(0, 0.0);
    camera.render_target(&mut frame);
    let mut target = msgs::TargetView::zeroed();
    let teach = Header::new(0, 0, source::SYNTHETIC_CAMERA);
    target_view_to_msg(frame.features(), teach, &mut target).unwrap();
    control.target_view(&target).unwrap();

    let mut frame_msg = Box::new(msgs::FeatureFrame::zeroed());
    let mut odometry = msgs::Odometry::zeroed();
    let (mut estimates, mut tensor_failures) = (Vec::new(), Vec::<msgs::RunFailure>::new());
    let mut sent = Sent::default();
    let mut restored: Vec<Restored> = Vec::new();
    let mut phases = Vec::new();
    let mut references_given = 0;
    let mut t_s = f64::NAN;
    // The run ends once the law has run for t_end_s (or at a failure).
    for seq in 0..1000u64 {
        if t_s >= scenario.t_end_s {
            break;
        }
        let reading = plant.odometry();
        odometry_to_msg(&reading, Header::new(seq, 0, source::PLANT), &mut odometry);
        camera.render(plant.pose(), seq, seq as f64 * ts, &mut frame);
        let header = Header::new(seq, 1_000 + seq, source::SYNTHETIC_CAMERA);
        frame_to_msg(&frame, header, &mut frame_msg);
        for refs in &sent.references[references_given..] {
            tensor.references(refs).unwrap();
        }
        references_given = sent.references.len();
        tensor
            .frame(&frame_msg, &mut estimates, &mut tensor_failures)
            .unwrap();
        let estimate = *estimates.last().unwrap();

        for task in std::iter::once(&mut control).chain(restored.iter_mut().map(|r| &mut r.task)) {
            task.odometry(&odometry);
            task.frame(&frame_msg);
            task.estimate(&estimate);
        }
        if sent.step(&mut control).is_none() {
            break;
        }
        for r in restored.iter_mut() {
            assert_eq!(
                r.sent.step(&mut r.task),
                Some(seq),
                "restored after step {}",
                r.k
            );
        }
        if !sent.failures.is_empty() {
            break;
        }
        let command = command_from_msg(sent.commands.last().unwrap());
        let (telemetry, phase) = telemetry_from_msg(sent.telemetry.last().unwrap()).unwrap();
        phases.push(phase);
        t_s = telemetry.t_s;
        // A control started again now: the checkpoint before the target view, or after it.
        let checkpoint = sent.checkpoints.last().unwrap();
        assert_eq!(checkpoint.header.seq, seq);
        assert_eq!(checkpoint.steps, seq + 1);
        let mut task = ControlTask::restarted(scenario);
        assert!(task.restoring());
        if seq % 2 == 0 {
            task.checkpoint(checkpoint).unwrap();
            assert!(task.restoring(), "no stage without the target view");
            task.target_view(&target).unwrap();
        } else {
            task.target_view(&target).unwrap();
            task.checkpoint(checkpoint).unwrap();
        }
        assert!(!task.restoring());
        assert_eq!(task.steps(), seq + 1);
        // Lockstep: the checkpointed step's command and telemetry again, exactly as sent.
        let mut again = Sent::default();
        assert!(
            task.resend(&mut ControlOutboxes {
                references: &mut again.references,
                commands: &mut again.commands,
                telemetry: &mut again.telemetry,
                failures: &mut again.failures,
                checkpoints: &mut again.checkpoints,
            })
            .unwrap()
        );
        assert_eq!(
            bytes(&again.commands),
            bytes(&sent.commands[seq as usize..])
        );
        assert_eq!(
            bytes(&again.telemetry),
            bytes(&sent.telemetry[seq as usize..])
        );
        assert!(again.references.is_empty() && again.checkpoints.is_empty());
        // The frame it restored after, exposed again (a lockstep resume): not stepped twice.
        task.odometry(&odometry);
        task.frame(&frame_msg);
        task.estimate(&estimate);
        assert_eq!(task.ready(), None, "frame {seq} again");
        restored.push(Restored {
            k: seq as usize,
            task,
            sent: Sent::default(),
        });
        plant
            .step(&command, ts)
            .expect("the plant takes every command of a converging run");
    }
    assert!(sent.failures.is_empty(), "the run failed");
    assert!(phases.len() > 20, "{} steps", phases.len());
    let n = sent.commands.len();
    for r in &restored {
        let from = r.k + 1;
        assert_eq!(
            r.sent.commands.len(),
            n - from,
            "restored after step {}",
            r.k
        );
        assert_eq!(
            bytes(&r.sent.commands),
            bytes(&sent.commands[from..]),
            "commands, restored after step {}",
            r.k
        );
        assert_eq!(
            bytes(&r.sent.telemetry),
            bytes(&sent.telemetry[from..]),
            "telemetry, restored after step {}",
            r.k
        );
        assert_eq!(
            bytes(&r.sent.checkpoints),
            bytes(&sent.checkpoints[from..]),
            "checkpoints, restored after step {}",
            r.k
        );
        let later: Vec<_> = sent
            .references
            .iter()
            .filter(|v| v.header.seq > r.k as u64)
            .copied()
            .collect();
        assert_eq!(
            bytes(&r.sent.references),
            bytes(&later),
            "reference views, restored after step {}",
            r.k
        );
        assert!(r.sent.failures.is_empty());
    }
    phases
}

#[test]
fn a_restored_control_sends_the_commands_of_an_uninterrupted_one_through_move_and_law() {
    // L2: the initial move, T(0), then the law tracking.
    let phases =
        restored_tasks_continue_bit_for_bit(&scenario("l2-hypercatadioptric", &["t_end_s=6"]));
    for phase in [
        StepPhase::InitialMove,
        StepPhase::VirtualTarget,
        StepPhase::Track,
    ] {
        assert!(phases.contains(&phase), "no {phase:?} step: {phases:?}");
    }
}

#[test]
fn a_restored_control_with_the_pose_filter_sends_the_commands_of_an_uninterrupted_one() {
    // The filter's state (pose, covariance, noise estimate) is in the checkpoint too.
    let phases = restored_tasks_continue_bit_for_bit(&scenario(
        "l2-hypercatadioptric",
        &["t_end_s=6", "estimator.kind=\"ekf\""],
    ));
    assert!(phases.contains(&StepPhase::Track), "{phases:?}");
}

#[test]
fn a_restored_control_sends_the_commands_of_an_uninterrupted_one_through_a_rotation() {
    // L3 starts with the in-place rotation (cut short), then tracks.
    let phases = restored_tasks_continue_bit_for_bit(&scenario(
        "l3-hypercatadioptric",
        &["t_end_s=8", "control.tau1_s=4"],
    ));
    for phase in [StepPhase::Rotate, StepPhase::Track] {
        assert!(phases.contains(&phase), "no {phase:?} step: {phases:?}");
    }
}

#[test]
fn a_restored_control_sends_the_commands_of_an_uninterrupted_one_through_the_approach() {
    let phases = restored_tasks_continue_bit_for_bit(&scenario(
        "l2-perspective",
        &["start=[10, 0, 0]", "t_end_s=20"],
    ));
    assert!(
        phases.contains(&StepPhase::ApproachGo),
        "no approach: {phases:?}"
    );
}
