//! Images over iceoryx2: a frame rendered straight into a loaned slice arrives, in place, byte
//! for byte as rendered into an owned image; the teach image reaches a late subscriber; the
//! publisher's size is the only one it sends; a bad image is an error, not a panic.

use trifocal_geometry::camera::{Calibration, Camera};
use trifocal_geometry::tensor::PlanarPose;
use trifocal_msgs::Header;
use trifocal_msgs::image::{IMAGE, TARGET_IMAGE};
use trifocal_runtime::convert::image_from_msg;
use trifocal_runtime::domain::Domain;
use trifocal_runtime::ipc::{ImagePublisher, ImageSubscriber, Port};
use trifocal_vision::image::{Image, ImageViewMut};
use trifocal_vision::render::{Renderer, Room, SensorSettings, TextureKind, World, WorldSettings};

/// The test's own domain, released even when an assertion fails.
struct TestDomain(Domain);

impl Drop for TestDomain {
    fn drop(&mut self) {
        let _ = self.0.remove_dead_nodes();
        self.0.release_if_unused();
    }
}

fn small_world() -> World {
    let settings = WorldSettings {
        room: Room {
            x_min_m: -5.0,
            x_max_m: 5.0,
            y_min_m: -8.0,
            y_max_m: 4.0,
            floor_z_m: -0.5,
            top_z_m: 2.0,
        },
        blocks: Vec::new(),
        texture: TextureKind::DeadLeaves,
        texel_m: 0.02,
    };
    World::new(&settings, 3).unwrap()
}

#[test]
fn a_frame_rendered_into_a_loaned_slice_arrives_as_rendered() {
    let guard = TestDomain(Domain::new(&format!("image{}", std::process::id())).unwrap());
    let node = guard.0.node("probe").unwrap();
    let camera = Camera::new(&Calibration::paper_hypercatadioptric()).unwrap();
    let (w, h) = (camera.width(), camera.height());
    let world = small_world();
    let mut renderer = Renderer::new(camera, SensorSettings::default(), 5).unwrap();
    let pose = PlanarPose::new(1.0, -3.0, 0.4);

    // The teach image first, before anyone listens: history 1 keeps it.
    let target = ImagePublisher::new(&node, TARGET_IMAGE, w, h).unwrap();
    target
        .send(|header, pixels| {
            header.header = Header::new(0, 1, 1);
            let mut out = ImageViewMut::new(w, h, w as usize, pixels)?;
            renderer.render(&world, PlanarPose::default(), 0, &mut out)
        })
        .unwrap()
        .unwrap();
    let frames = ImagePublisher::new(&node, IMAGE, w, h).unwrap();
    let frames_in = ImageSubscriber::new(&node, IMAGE).unwrap();
    let target_in = ImageSubscriber::new(&node, TARGET_IMAGE).unwrap();
    target.update_connections().unwrap();
    assert_eq!(frames.connections(), (1, 1));

    for seq in 1..=3u64 {
        frames
            .send(|header, pixels| {
                header.header = Header::new(seq, 100 + seq, 1);
                header.time_s = seq as f64 * 0.3;
                let mut out = ImageViewMut::new(w, h, w as usize, pixels)?;
                renderer.render(&world, pose, seq, &mut out)
            })
            .unwrap()
            .unwrap();
    }
    // The subscriber's queue holds two; it reads the newest, in place.
    let mut expected = Image::new(w, h).unwrap();
    renderer
        .render(&world, pose, 3, &mut expected.view_mut())
        .unwrap();
    let got = frames_in
        .latest(|header, pixels| {
            assert_eq!(header.header.seq, 3);
            assert_eq!(header.time_s, 3.0 * 0.3);
            assert!(header.header.publish_ns >= header.header.capture_ns);
            image_from_msg(header, pixels).map(|v| v.to_image())
        })
        .unwrap()
        .expect("a frame was queued")
        .unwrap();
    assert_eq!(got, expected);
    assert!(frames_in.latest(|_, _| ()).unwrap().is_none(), "drained");

    let mut teach = Image::new(w, h).unwrap();
    renderer
        .render(&world, PlanarPose::default(), 0, &mut teach.view_mut())
        .unwrap();
    let got = target_in
        .latest(|header, pixels| image_from_msg(header, pixels).map(|v| v.to_image()))
        .unwrap()
        .expect("the teach image from the history")
        .unwrap();
    assert_eq!(got, teach);

    // A fill that fails sends nothing; a fill cannot change the announced size.
    let refused: Result<(), &str> = frames.send(|_, _| Err("no light")).unwrap();
    assert_eq!(refused, Err("no light"));
    assert!(frames_in.latest(|_, _| ()).unwrap().is_none());
    frames
        .send(|header, _| {
            header.width = 4000;
            Ok::<_, ()>(())
        })
        .unwrap()
        .unwrap();
    let size = frames_in
        .latest(|header, pixels| (header.width, header.height, pixels.len()))
        .unwrap();
    assert_eq!(size, Some((w, h, (w * h) as usize)));
}

#[test]
fn an_image_larger_than_the_contract_is_refused() {
    let guard = TestDomain(Domain::new(&format!("imagebig{}", std::process::id())).unwrap());
    let node = guard.0.node("probe").unwrap();
    let e = ImagePublisher::new(&node, IMAGE, 4096, 4096).err().unwrap();
    assert!(e.to_string().contains("4096 x 4096 px"), "{e}");
    let e = ImagePublisher::new(&node, IMAGE, 0, 10).err().unwrap();
    assert!(e.to_string().contains("0 x 10"), "{e}");
    // The largest one is accepted.
    assert!(ImagePublisher::new(&node, IMAGE, 4096, 2048).is_ok());
}
