//! The tensor and control tasks wired in a lockstep loop with the synthetic camera and the
//! plant, as the processes are (messages in, messages out; reference views from control to the
//! tensor task before the next frame): the run is the in-process runner's to the last bit, and
//! the tasks' per-frame calls allocate nothing through a non-allocating outbox (a service's
//! publisher is one).

use trifocal_geometry::camera::Camera;
use trifocal_msgs::{self as msgs, Header, Message, source, tensor_status};
use trifocal_pipeline::camera::SyntheticCamera;
use trifocal_pipeline::frame::FeatureFrame;
use trifocal_pipeline::plant::Plant;
use trifocal_pipeline::runner::run_in_process;
use trifocal_pipeline::scenario::Scenario;
use trifocal_runtime::convert::{
    command_from_msg, frame_to_msg, odometry_to_msg, target_view_to_msg, telemetry_to_msg,
};
use trifocal_runtime::task::{ControlOutboxes, ControlTask, Outbox, TaskError, TensorTask};

#[global_allocator]
static GLOBAL: alloc_count::CountingAllocator = alloc_count::CountingAllocator;

use alloc_count::allocations_during;

/// An outbox that keeps the last message only, in a buffer allocated once: like a publisher's
/// loaned sample, a send allocates nothing.
struct Slot<M> {
    last: Box<M>,
    sent: usize,
}

impl<M: Message> Slot<M> {
    fn new() -> Self {
        Self {
            last: Box::new(M::zeroed()),
            sent: 0,
        }
    }
}

impl<M: Message> Outbox<M> for Slot<M> {
    fn send_with(&mut self, fill: &mut dyn FnMut(&mut M)) -> Result<(), TaskError> {
        *self.last = M::zeroed();
        fill(&mut self.last);
        self.sent += 1;
        Ok(())
    }
}

fn scenario(sets: &[&str]) -> Scenario {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../launch/scenarios/l2-hypercatadioptric.toml");
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    Scenario::load_with_overrides(&path, &sets).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn the_tasks_in_a_lockstep_loop_are_the_in_process_run_bit_for_bit_and_allocate_nothing() {
    // A short run: the initial move, t = 0 and a few seconds of the law.
    let scenario = scenario(&["t_end_s=6"]);
    let record = run_in_process(&scenario).unwrap();
    assert!(record.failure.is_none(), "{:?}", record.failure);
    let ts = scenario.timing.period_s;

    let mut camera = SyntheticCamera::new(&scenario, Camera::new(&scenario.camera).unwrap());
    let mut plant = Plant::for_scenario(&scenario).unwrap();
    let mut tensor = TensorTask::new(&scenario).unwrap();
    let mut control = ControlTask::new(&scenario);

    let mut frame = FeatureFrame::new(0, 0.0);
    camera.render_target(&mut frame);
    let mut target = msgs::TargetView::zeroed();
    let teach = Header::new(0, 0, source::SYNTHETIC_CAMERA);
    target_view_to_msg(frame.features(), teach, &mut target).unwrap();
    control.target_view(&target).unwrap();

    let mut frame_msg = Box::new(msgs::FeatureFrame::zeroed());
    let mut odometry = msgs::Odometry::zeroed();
    let mut expected = msgs::Telemetry::zeroed();
    let (mut estimates, mut tensor_failures) = (Slot::new(), Slot::<msgs::RunFailure>::new());
    let (mut references, mut commands) = (Slot::<msgs::ReferenceViews>::new(), Slot::new());
    let (mut telemetry, mut failures) = (Slot::new(), Slot::<msgs::RunFailure>::new());
    let mut checkpoints = Slot::<msgs::ControlCheckpoint>::new();
    let mut references_seen = 0;
    // The law after its first step (which builds the virtual target and its views): the
    // steady state a service measures (`steady_<service>.txt`, the second half of a full run).
    let first_law = record.steps.iter().find(|s| s.phase.is_law()).unwrap().seq;
    let steady_from = first_law + 1;
    let mut steady_allocations = 0;

    for step in &record.steps {
        let seq = step.seq;
        // The plant's reading of the pose the camera sees frame `seq` from.
        let reading = plant.odometry();
        odometry_to_msg(&reading, Header::new(seq, 0, source::PLANT), &mut odometry);
        camera.render(plant.pose(), seq, seq as f64 * ts, &mut frame);
        let capture_ns = 1_000 + seq;
        let camera_header = Header::new(seq, capture_ns, source::SYNTHETIC_CAMERA);
        frame_to_msg(&frame, camera_header, &mut frame_msg);
        // Reference views control announced are in the tensor's queue before this frame.
        if references.sent > references_seen {
            references_seen = references.sent;
            tensor.references(&references.last).unwrap();
        }

        let allocations = allocations_during(|| {
            tensor
                .frame(&frame_msg, &mut estimates, &mut tensor_failures)
                .unwrap();
            control.odometry(&odometry);
            control.frame(&frame_msg);
            control.estimate(&estimates.last);
            let mut out = ControlOutboxes {
                references: &mut references,
                commands: &mut commands,
                telemetry: &mut telemetry,
                failures: &mut failures,
                checkpoints: &mut checkpoints,
            };
            assert_eq!(control.step(&mut out).unwrap(), Some(seq));
        });
        if seq >= steady_from {
            steady_allocations += allocations;
        }

        assert_eq!(commands.sent as u64, seq + 1, "one command per frame");
        let command = command_from_msg(&commands.last);
        assert_eq!(
            [command.v, command.w].map(f64::to_bits),
            [step.command.v, step.command.w].map(f64::to_bits),
            "frame {seq}"
        );
        let out_header = Header::new(seq, capture_ns, source::CONTROL);
        telemetry_to_msg(&step.telemetry, step.phase, out_header, &mut expected);
        assert_eq!(
            telemetry.last.as_bytes(),
            expected.as_bytes(),
            "frame {seq}"
        );
        let estimate = &estimates.last;
        match step.tensor {
            Some(quality) => {
                assert_eq!(estimate.status, tensor_status::OK, "frame {seq}");
                assert_eq!(
                    [estimate.rms_residual, estimate.singular_ratio].map(f64::to_bits),
                    [quality.rms_residual, quality.singular_ratio].map(f64::to_bits)
                );
            }
            None => assert_ne!(estimate.status, tensor_status::OK, "frame {seq}"),
        }
        plant.step(&command, ts).unwrap();
    }
    assert!(
        record.steps.len() as u64 > steady_from + 10,
        "{} steps",
        record.steps.len()
    );
    // The real reference views after the move, the virtual ones at t = 0.
    assert_eq!(references.sent, 2);
    assert_eq!((tensor_failures.sent, failures.sent), (0, 0));
    assert_eq!(control.steps(), record.steps.len() as u64);
    assert_eq!(
        checkpoints.sent,
        record.steps.len(),
        "one checkpoint per step"
    );
    assert_eq!(tensor.counts().answered, record.steps.len() as u64);
    assert_eq!(steady_allocations, 0, "the steady state allocates");
}
