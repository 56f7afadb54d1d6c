use super::*;

use core::mem::{MaybeUninit, align_of, size_of};

use std::sync::atomic::{AtomicU32, Ordering};

use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};

#[test]
fn sizes_and_alignment() {
    assert_eq!(size_of::<Header>(), 32);
    assert_eq!(size_of::<Feature>(), 48);
    assert_eq!(size_of::<IdBearing>(), 32);
    assert_eq!(size_of::<FeatureFrame>(), 12_336);
    assert_eq!(size_of::<TargetView>(), 12_328);
    assert_eq!(size_of::<ReferenceViews>(), 16_472);
    assert_eq!(size_of::<TensorEstimate>(), 296);
    assert_eq!(size_of::<VelocityCommand>(), 48);
    assert_eq!(size_of::<Odometry>(), 64);
    assert_eq!(size_of::<GroundTruthPose>(), 72);
    assert_eq!(size_of::<Telemetry>(), 88);
    assert_eq!(size_of::<RunControl>(), 40);
    assert_eq!(size_of::<RunFailure>(), 312);
    assert_eq!(size_of::<ControlCheckpoint>(), 8_856);
    assert_eq!(align_of::<FeatureFrame>(), 8);
    assert_eq!(align_of::<ReferenceViews>(), 8);
}

fn check_message<T: Message + Default + PartialEq>() {
    let zero = T::zeroed();
    assert_eq!(zero, T::default());
    assert!(zero.as_bytes().iter().all(|b| *b == 0));
    assert_eq!(zero.header(), &Header::default());
    assert_eq!(unsafe { <T as ZeroCopySend>::type_name() }, T::TYPE_NAME);
    assert!(T::TYPE_NAME.starts_with("trifocal_servo/"));
    assert!(T::TYPE_NAME.ends_with(&format!("/v{CONTRACT_VERSION}")));
    assert!(T::TOPIC.history <= T::TOPIC.buffer);

    let mut slot = MaybeUninit::<T>::uninit();
    let m = T::zero_in_place(&mut slot);
    m.header_mut().seq = 7;
    assert_eq!(m.header().seq, 7);
}

#[test]
fn zeroed_values_are_valid_and_named() {
    check_message::<FeatureFrame>();
    check_message::<TargetView>();
    check_message::<ReferenceViews>();
    check_message::<TensorEstimate>();
    check_message::<VelocityCommand>();
    check_message::<Odometry>();
    check_message::<GroundTruthPose>();
    check_message::<Telemetry>();
    check_message::<RunControl>();
    check_message::<RunFailure>();
    check_message::<ControlCheckpoint>();

    // The zero value means "nothing": empty views, no estimate.
    assert!(FeatureFrame::zeroed().features().is_empty());
    assert_eq!(FeatureFrame::zeroed().check(), Err(FrameFault::Empty));
    assert!(ReferenceViews::zeroed().target().is_empty());
    assert_eq!(ReferenceViews::zeroed().kind, reference_kind::REAL);
    assert_eq!(ReferenceViews::zeroed().normaliser, normaliser::NONE);
    assert!(TensorEstimate::zeroed().is_ok()); // status 0 = ok: set it explicitly.
    assert_eq!(Telemetry::zeroed().phase, phase::INITIAL_MOVE);
}

#[test]
fn names_are_unique_and_valid() {
    let mut names: Vec<&str> = ALL_TOPICS
        .iter()
        .flat_map(|t| [t.service, t.event])
        .collect();
    let n = names.len();
    names.sort();
    names.dedup();
    assert_eq!(names.len(), n);
    for name in names {
        ServiceName::new(name).expect("a valid iceoryx2 service name");
    }
}

#[test]
fn event_names_derive_from_topic_names() {
    for t in ALL_TOPICS {
        assert_eq!(t.service, format!("trifocal_servo/{}", t.name));
        assert_eq!(t.event, format!("{}/event", t.service));
        assert_eq!(Topic::by_name(t.name), Some(t));
    }
    assert_eq!(Topic::by_name("feature_frames"), None);
    assert_eq!(topic::ODOMETRY, "trifocal_servo/odometry");
    assert_eq!(event::ODOMETRY, "trifocal_servo/odometry/event");
}

/// The table of ports is the contract's table of topics: in either kind of run every topic the
/// run uses has one publisher among the built-in processes (the launcher included), within its
/// `max_publishers`, and whatever a built-in process subscribes to, another publishes.
#[test]
fn the_ports_table_matches_the_topics() {
    use ports::{CameraOutput, LAUNCHER};
    for output in [CameraOutput::Features, CameraOutput::Images] {
        let services = output.builtin_services();
        let all_ports = || services.iter().map(|s| s.ports).chain([LAUNCHER]);
        for t in every_topic() {
            let publishers = all_ports().filter(|p| p.publishes.contains(&t)).count();
            let subscribers = all_ports().filter(|p| p.subscribes.contains(&t)).count();
            // Images travel only in an image run.
            let used = output == CameraOutput::Images || !IMAGE_TOPICS.contains(&t);
            if !used {
                assert_eq!((publishers, subscribers), (0, 0), "{output:?} {}", t.name);
                continue;
            }
            assert!(
                publishers >= 1 && publishers <= t.max_publishers,
                "{output:?} {}",
                t.name
            );
            assert!(
                subscribers >= 1 && subscribers <= t.max_subscribers,
                "{output:?} {}",
                t.name
            );
        }
        for s in services {
            assert_eq!(output.builtin(s.name), Some(*s));
            // Control reads its checkpoint topic only for the launcher's copy after a restart.
            for t in s
                .ports
                .publishes
                .iter()
                .filter(|t| **t != ControlCheckpoint::TOPIC)
            {
                assert!(
                    !s.ports.subscribes.contains(t),
                    "{} loops {}",
                    s.name,
                    t.name
                );
            }
        }
        // The camera starts last, the plant first.
        assert_eq!(services.first().unwrap().name, "plant");
        assert_eq!(services.last().unwrap().name, "camera");
    }
    assert_eq!(CameraOutput::Features.builtin("tracker"), None);
    // The launcher reads every message topic but the start order, which it sends; no image.
    // It sends the latest reference views and checkpoint to a restarted stage.
    assert_eq!(
        LAUNCHER.publishes,
        &[
            RunControl::TOPIC,
            ReferenceViews::TOPIC,
            ControlCheckpoint::TOPIC
        ]
    );
    assert_eq!(LAUNCHER.subscribes.len(), ALL_TOPICS.len() - 1);
}

#[test]
fn helpers() {
    assert_eq!(tensor_index(2, 2, 1), 25); // the paper's T_332
    assert_eq!(normaliser::index(normaliser::T313), Some(20));
    assert_eq!(normaliser::index(normaliser::T323), Some(23));
    assert_eq!(normaliser::index(normaliser::NONE), None);
    assert_eq!(phase::label(phase::HOLD), Some("hold"));
    assert_eq!(phase::label(phase::SKIPPED), Some("skipped"));
    assert_eq!(phase::label(phase::APPROACH_GO), Some("approach-go"));
    assert_eq!(phase::label(phase::APPROACH_TURN), Some("approach-turn"));
    assert_eq!(phase::label(phase::STILL), Some("still"));
    assert_eq!(phase::label(9), None);

    let mut failure = RunFailure::zeroed();
    failure.set_text("é".repeat(200).as_str()); // 400 bytes: cut at a char boundary
    assert_eq!(failure.text_len, 256);
    assert_eq!(failure.text(), "é".repeat(128));
    failure.set_text("short");
    assert_eq!(failure.text(), "short");
    assert!(failure.text[5..].iter().all(|&b| b == 0));
    assert_eq!(
        tensor_status::name(tensor_status::NO_CONSENSUS),
        "no-consensus"
    );

    let mut frame = FeatureFrame::zeroed();
    for id in 0..MAX_FEATURES as u32 {
        assert!(frame.push(Feature::new(id, [1.0, 2.0], [0.0, 1.0, 0.0])));
    }
    assert!(!frame.push(Feature::new(999, [1.0, 2.0], [0.0, 1.0, 0.0])));
    assert_eq!(frame.features().len(), MAX_FEATURES);
    assert_eq!(frame.check(), Ok(()));
    frame.features[3].bearing[1] = f64::NAN;
    assert_eq!(frame.check(), Err(FrameFault::Unusable { index: 3 }));
    frame.features[3].bearing[1] = 1.0;
    frame.features[4].flags = 0;
    assert_eq!(frame.check(), Err(FrameFault::Unusable { index: 4 }));
    frame.len = 300; // a hostile publisher: accessors clamp, check reports it
    assert_eq!(frame.features().len(), MAX_FEATURES);
    assert_eq!(frame.check(), Err(FrameFault::LenTooLarge { len: 300 }));

    let a = monotonic_ns();
    let b = monotonic_ns();
    assert!(a > 0 && b >= a);
}

/// A domain of its own for each test: unique prefix, removed again on drop (including the
/// per-prefix `global_mgmt` segment iceoryx2 otherwise leaves in /dev/shm).
struct TestDomain {
    config: Config,
    prefix: String,
}

impl TestDomain {
    fn new() -> Self {
        static N: AtomicU32 = AtomicU32::new(0);
        let prefix = format!(
            "tfs_test_{}_{}_",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        );
        let mut config = Config::default();
        config.global.prefix = FileName::new(prefix.as_bytes()).unwrap();
        Self { config, prefix }
    }

    fn node(&self) -> Node<ipc::Service> {
        NodeBuilder::new()
            .config(&self.config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .unwrap()
    }

    fn leftovers(&self) -> Vec<String> {
        let mut found = Vec::new();
        for dir in ["/dev/shm", "/tmp/iceoryx2"] {
            let Ok(walk) = walk(std::path::Path::new(dir)) else {
                continue;
            };
            found.extend(walk.into_iter().filter(|p| p.contains(&self.prefix)));
        }
        found
    }
}

fn walk(dir: &std::path::Path) -> std::io::Result<Vec<String>> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir)? {
        let entry = entry?;
        let path = entry.path();
        if entry.file_type()?.is_dir() {
            out.extend(walk(&path)?);
        }
        out.push(path.display().to_string());
    }
    Ok(out)
}

impl TestDomain {
    /// Removes the domain's `global_mgmt` segment (call once every node is dropped) and returns
    /// the files still carrying the prefix: none is expected.
    fn close(self) -> Vec<String> {
        self.remove_global_mgmt();
        self.leftovers()
    }

    fn remove_global_mgmt(&self) {
        // SAFETY: nothing else uses this test's unique domain, and all its nodes are dropped.
        let _ =
            unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&self.config) };
    }
}

/// Also on a failed test (the segment is gone already after `close`).
impl Drop for TestDomain {
    fn drop(&mut self) {
        self.remove_global_mgmt();
    }
}

fn sample_frame() -> FeatureFrame {
    let mut frame = FeatureFrame::zeroed();
    frame.header = Header::new(42, monotonic_ns(), source::SYNTHETIC_CAMERA);
    frame.time_s = 12.6;
    for id in 0..60u32 {
        let a = id as f64 * 0.1;
        frame.push(Feature::new(
            id * 3 + 1,
            [100.0 + a, 200.0 - a],
            [a.cos() * 0.6, a.sin() * 0.6, 0.8],
        ));
    }
    frame.header.stamp_publish();
    frame
}

fn open<T: Message>(
    node: &Node<ipc::Service>,
    topic: &Topic,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    PublishSubscribeOpenOrCreateError,
> {
    node.service_builder(&ServiceName::new(topic.service).unwrap())
        .publish_subscribe::<T>()
        .history_size(topic.history)
        .subscriber_max_buffer_size(topic.buffer)
        .max_publishers(topic.max_publishers)
        .max_subscribers(topic.max_subscribers)
        .open_or_create()
}

#[test]
fn iceoryx2_round_trip_and_type_mismatch() {
    let domain = TestDomain::new();
    {
        let node = domain.node();
        let topic = FeatureFrame::TOPIC;
        let service = open::<FeatureFrame>(&node, &topic).unwrap();
        let publisher = service.publisher_builder().create().unwrap();
        let subscriber = service
            .subscriber_builder()
            .buffer_size(topic.buffer)
            .create()
            .unwrap();

        // Zero-copy path: zero the loaned slot in place, fill it, send.
        let expected = sample_frame();
        let mut sample = publisher.loan_uninit().unwrap();
        let m = FeatureFrame::zero_in_place(sample.payload_mut());
        *m = expected;
        let sample = unsafe { sample.assume_init() };
        assert_eq!(sample.send().unwrap(), 1);
        // Copy path.
        let mut second = expected;
        second.header.seq = 43;
        publisher
            .loan_uninit()
            .unwrap()
            .write_payload(second)
            .send()
            .unwrap();

        let got = subscriber.receive().unwrap().expect("a sample");
        assert_eq!(got.payload().as_bytes(), expected.as_bytes());
        assert_eq!(*got.payload(), expected);
        assert_eq!(got.payload().features().len(), 60);
        drop(got);
        assert_eq!(subscriber.receive().unwrap().unwrap().header.seq, 43);
        assert!(subscriber.receive().unwrap().is_none());

        // Another payload type on the same name: a clear error, no panic.
        let wrong = open::<TargetView>(&node, &topic);
        assert!(
            matches!(
                wrong,
                Err(
                    PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                        PublishSubscribeOpenError::IncompatibleTypes
                    )
                )
            ),
            "{:?}",
            wrong.err()
        );
        // Same type, other settings: also an error (buffer below what is requested).
        let bigger = node
            .service_builder(&ServiceName::new(topic.service).unwrap())
            .publish_subscribe::<FeatureFrame>()
            .subscriber_max_buffer_size(topic.buffer + 10)
            .open_or_create();
        assert!(bigger.is_err());
    }
    assert_eq!(domain.close(), Vec::<String>::new());
}

/// iceoryx2 #1641: history reaches a subscriber that connects after the send only when the
/// publisher sends again or calls `update_connections()`; the subscriber cannot pull it.
#[test]
fn history_reaches_late_subscriber_after_publisher_update_connections() {
    let domain = TestDomain::new();
    {
        let node = domain.node();
        let topic = TargetView::TOPIC;
        let service = open::<TargetView>(&node, &topic).unwrap();
        let publisher = service.publisher_builder().create().unwrap();

        let mut view = TargetView::zeroed();
        view.header = Header::new(0, monotonic_ns(), source::SYNTHETIC_CAMERA);
        view.push(Feature::new(5, [400.0, 300.0], [0.0, 1.0, 0.0]));
        view.header.stamp_publish();
        assert_eq!(publisher.send_copy(view).unwrap(), 0); // nobody yet

        let late = service
            .subscriber_builder()
            .buffer_size(topic.buffer)
            .create()
            .unwrap();
        late.update_connections().unwrap(); // the subscriber's own update does not deliver it
        assert!(late.receive().unwrap().is_none());
        publisher.update_connections().unwrap();
        let got = late
            .receive()
            .unwrap()
            .expect("history after update_connections");
        assert_eq!(*got.payload(), view);
        drop(got);
        // Once per connection: a second update delivers nothing new.
        publisher.update_connections().unwrap();
        assert!(late.receive().unwrap().is_none());
    }
    assert_eq!(domain.close(), Vec::<String>::new());
}

/// The byte offsets docs/CONTRACT.md gives for a C declaration.
#[test]
fn offsets_match_the_contract() {
    use core::mem::offset_of;
    assert_eq!(offset_of!(Header, capture_ns), 8);
    assert_eq!(offset_of!(Header, publish_ns), 16);
    assert_eq!(offset_of!(Header, source), 24);
    assert_eq!(offset_of!(Feature, flags), 4);
    assert_eq!(offset_of!(Feature, pixel), 8);
    assert_eq!(offset_of!(Feature, bearing), 24);
    assert_eq!(offset_of!(FeatureFrame, time_s), 32);
    assert_eq!(offset_of!(FeatureFrame, len), 40);
    assert_eq!(offset_of!(FeatureFrame, features), 48);
    assert_eq!(offset_of!(TargetView, len), 32);
    assert_eq!(offset_of!(TargetView, features), 40);
    assert_eq!(offset_of!(ReferenceViews, refs_seq), 32);
    assert_eq!(offset_of!(ReferenceViews, kind), 40);
    assert_eq!(offset_of!(ReferenceViews, normaliser), 44);
    assert_eq!(offset_of!(ReferenceViews, tz_norm), 48);
    assert_eq!(offset_of!(ReferenceViews, alpha), 56);
    assert_eq!(offset_of!(ReferenceViews, phi1_rad), 64);
    assert_eq!(offset_of!(ReferenceViews, phi2_0_rad), 72);
    assert_eq!(offset_of!(ReferenceViews, target_len), 80);
    assert_eq!(offset_of!(ReferenceViews, initial_len), 84);
    assert_eq!(offset_of!(ReferenceViews, target), 88);
    assert_eq!(offset_of!(ReferenceViews, initial), 8280);
    assert_eq!(offset_of!(TensorEstimate, refs_seq), 32);
    assert_eq!(offset_of!(TensorEstimate, status), 44);
    assert_eq!(offset_of!(TensorEstimate, tensor), 48);
    assert_eq!(offset_of!(TensorEstimate, matched), 264);
    assert_eq!(offset_of!(TensorEstimate, singular_ratio), 280);
    assert_eq!(offset_of!(TensorEstimate, rms_residual), 288);
    assert_eq!(offset_of!(VelocityCommand, v_mps), 32);
    assert_eq!(offset_of!(Odometry, distance_m), 32);
    assert_eq!(offset_of!(Odometry, heading_rad), 56);
    assert_eq!(offset_of!(GroundTruthPose, x_m), 32);
    assert_eq!(offset_of!(GroundTruthPose, v_mps), 56);
    assert_eq!(offset_of!(GroundTruthPose, w_radps), 64);
    assert_eq!(offset_of!(RunControl, command), 32);
    assert_eq!(offset_of!(RunFailure, kind), 32);
    assert_eq!(offset_of!(RunFailure, text_len), 44);
    assert_eq!(offset_of!(RunFailure, value), 48);
    assert_eq!(offset_of!(RunFailure, text), 56);
    assert_eq!(offset_of!(ControlCheckpoint, steps), 32);
    assert_eq!(offset_of!(ControlCheckpoint, refs_seq), 40);
    assert_eq!(offset_of!(ControlCheckpoint, next_refs_seq), 48);
    assert_eq!(offset_of!(ControlCheckpoint, stage), 56);
    assert_eq!(offset_of!(ControlCheckpoint, controller_len), 60);
    assert_eq!(offset_of!(ControlCheckpoint, t0_s), 64);
    assert_eq!(offset_of!(ControlCheckpoint, last_v_mps), 72);
    assert_eq!(offset_of!(ControlCheckpoint, last_w_radps), 80);
    assert_eq!(offset_of!(ControlCheckpoint, t_s), 88);
    assert_eq!(offset_of!(ControlCheckpoint, psi_rad), 128);
    assert_eq!(offset_of!(ControlCheckpoint, features_used), 136);
    assert_eq!(offset_of!(ControlCheckpoint, phase), 140);
    assert_eq!(offset_of!(ControlCheckpoint, controller), 144);
    assert_eq!(offset_of!(ControlCheckpoint, initial_len), 656);
    assert_eq!(offset_of!(ControlCheckpoint, initial), 664);
    assert_eq!(offset_of!(Telemetry, t_s), 32);
    assert_eq!(offset_of!(Telemetry, psi_rad), 72);
    assert_eq!(offset_of!(Telemetry, features_used), 80);
    assert_eq!(offset_of!(Telemetry, phase), 84);
    assert_eq!(offset_of!(ImageHeader, time_s), 32);
    assert_eq!(offset_of!(ImageHeader, width), 40);
    assert_eq!(offset_of!(ImageHeader, height), 44);
    assert_eq!(offset_of!(ImageHeader, stride), 48);
    assert_eq!(offset_of!(ImageHeader, format), 52);
}
