//! The renderer against ground truth: the camera model's projection of known world points (a
//! checkerboard room, whose squares' greys are known), determinism, noise statistics, the
//! texture's structure across scales, and bad input.

use glam::{DVec2, DVec3};
use trifocal_geometry::camera::{Calibration, Camera};
use trifocal_geometry::synthetic::{SeededRng, bearing};
use trifocal_geometry::tensor::PlanarPose;
use trifocal_vision::image::Image;
use trifocal_vision::render::{
    Block, CHECKER_GREYS, CHECKER_SQUARE_M, RenderError, Renderer, Room, SensorSettings, Surface,
    TextureKind, World, WorldSettings,
};

fn cameras() -> [(&'static str, Camera); 3] {
    [
        ("perspective", Calibration::paper_perspective()),
        ("paracatadioptric", Calibration::paper_paracatadioptric()),
        ("hypercatadioptric", Calibration::paper_hypercatadioptric()),
    ]
    .map(|(n, c)| (n, Camera::new(&c).unwrap()))
}

/// A smaller room than the default (quick to texture) with the checker: 12 x 14 m.
fn checker_world() -> World {
    let settings = WorldSettings {
        room: Room {
            x_min_m: -6.0,
            x_max_m: 6.0,
            y_min_m: -10.0,
            y_max_m: 4.0,
            floor_z_m: -0.5,
            top_z_m: 2.5,
        },
        blocks: Vec::new(),
        texture: TextureKind::Checker,
        texel_m: 0.01,
    };
    World::new(&settings, 1).unwrap()
}

fn noise_free() -> SensorSettings {
    SensorSettings {
        noise_grey: 0.0,
        ..SensorSettings::default()
    }
}

fn render(r: &mut Renderer, world: &World, pose: PlanarPose, frame: u64) -> Image {
    let mut img = Image::new(r.camera().width(), r.camera().height()).unwrap();
    r.render(world, pose, frame, &mut img.view_mut()).unwrap();
    img
}

/// Every world point of a surface, projected by the camera model, is rendered with the grey of
/// its checker square, wherever the square is large in the image compared with the element.
#[test]
fn rendered_pixels_show_the_world_point_the_model_projects_there() {
    let world = checker_world();
    let room = *world.room();
    let poses = [
        PlanarPose::new(0.0, 0.0, 0.0),
        PlanarPose::new(2.0, -5.0, 40f64.to_radians()),
        PlanarPose::new(-1.5, -7.0, -25f64.to_radians()),
    ];
    for (name, camera) in cameras() {
        let mut r = Renderer::new(camera, noise_free(), 1).unwrap();
        for pose in poses {
            let img = render(&mut r, &world, pose, 0);
            let mut rng = SeededRng::new(7);
            let (mut tested, mut matched) = (0, 0);
            while tested < 400 {
                let surface = Surface::TEXTURED[rng.below(5)];
                let (w, h) = room.surface_size_m()[surface.index().unwrap()];
                let uv = [rng.uniform() * w, rng.uniform() * h];
                let p = DVec3::from(room.point(surface, uv).unwrap());
                let Some(b) = bearing(pose, 0.0, p) else {
                    continue;
                };
                let Some(px) = camera.project(b) else {
                    continue;
                };
                let (i, j) = (px.x.round(), px.y.round());
                if i < 0.0
                    || j < 0.0
                    || i >= f64::from(camera.width())
                    || j >= f64::from(camera.height())
                {
                    continue;
                }
                // The element's footprint on the surface: its angular size times the distance,
                // stretched by the slant. Keep points whose square covers the footprint many
                // times over, so the filtered texture is the square's own grey.
                let dist = (p - DVec3::new(pose.x, pose.y, 0.0)).length();
                let normal = match surface {
                    Surface::Floor => DVec3::Z,
                    Surface::WallXMin | Surface::WallXMax => DVec3::X,
                    _ => DVec3::Y,
                };
                let cos = ((p - DVec3::new(pose.x, pose.y, 0.0))
                    .normalize()
                    .dot(normal))
                .abs();
                let px_rad = {
                    let a = camera.lift(px).unwrap();
                    let b = camera.lift(px + DVec2::X).unwrap();
                    a.angle_between(b)
                };
                let footprint = dist * px_rad / cos.max(1e-3);
                let (su, sv) = (uv[0] / CHECKER_SQUARE_M, uv[1] / CHECKER_SQUARE_M);
                let edge = (su - su.round()).abs().min((sv - sv.round()).abs()) * CHECKER_SQUARE_M;
                if cos < 0.2 || edge < 4.0 * footprint + 0.02 {
                    continue;
                }
                tested += 1;
                let want = CHECKER_GREYS[((su.floor() as i64 + sv.floor() as i64) & 1) as usize];
                let got = img.view().get(i as u32, j as u32);
                if (i32::from(got) - i32::from(want)).abs() <= 3 {
                    matched += 1;
                }
            }
            // Elements whose centre projects a little off the point (rounding to the element)
            // still lie inside the square: every tested point matches.
            assert_eq!(matched, tested, "{name} at {pose:?}: {matched} of {tested}");
        }
    }
}

/// The renderer's own ground truth (which world point an element shows) agrees with the camera
/// model's projection of that point, to a thousandth of a pixel.
#[test]
fn surface_points_project_back_to_their_pixel() {
    let world = checker_world();
    let pose = PlanarPose::new(1.0, -4.0, 0.3);
    for (name, camera) in cameras() {
        let r = Renderer::new(camera, noise_free(), 1).unwrap();
        let mut rng = SeededRng::new(3);
        let mut checked = 0;
        for _ in 0..500 {
            let px = DVec2::new(
                rng.uniform() * f64::from(camera.width()),
                rng.uniform() * f64::from(camera.height()),
            );
            let Some((_, p)) = r.surface_point(&world, pose, px) else {
                continue;
            };
            let back = camera.project(bearing(pose, 0.0, DVec3::from(p)).unwrap());
            let back = back.unwrap_or_else(|| panic!("{name}: {px} -> {p:?} not visible"));
            assert!((back - px).length() < 1e-3, "{name}: {px} -> {back}");
            checked += 1;
        }
        assert!(checked > 300, "{name}: only {checked} pixels see a surface");
    }
}

/// Reprojection is the identity for the same pose and follows a sideways move of a
/// perspective camera facing a wall square on: a shift of `f dx / D` pixels.
/// The checker room with one block, 2 x 1 m, from 2 m ahead of the target to 3 m, 1 m tall.
fn block_world() -> World {
    let mut settings = checker_world().settings().clone();
    settings.blocks = vec![Block {
        x_m: [-1.0, 1.0],
        y_m: [2.0, 3.0],
        top_z_m: 1.0,
    }];
    World::new(&settings, 1).unwrap()
}

#[test]
fn blocks_stand_before_the_walls_and_hide_what_is_behind_them() {
    use glam::{Vec2, Vec3};
    let world = block_world();
    let o = Vec2::new(0.0, -2.0);
    // Straight ahead, level: the block's near side (y = 2), 4 m away, 1 m along its texture
    // (x = 0), 0.5 m above the floor.
    let h = world.cast(o, Vec3::Y);
    assert_eq!(h.surface, Surface::Block(0));
    assert!((h.distance_m - 4.0).abs() < 1e-5, "{h:?}");
    assert!((h.uv_m - Vec2::new(1.0, 0.5)).length() < 1e-5, "{h:?}");
    assert!((h.edge_m - 0.5).abs() < 1e-5, "{h:?}");
    // Beside it: the wall behind (y = 4), 6 m; over its top (rising 1.2 m in 4 m): not it.
    assert_eq!(
        world.cast(Vec2::new(2.0, -2.0), Vec3::Y).surface,
        Surface::WallYMax
    );
    assert_ne!(
        world.cast(o, Vec3::new(0.0, 4.0, 1.2)).surface,
        Surface::Block(0)
    );
    // Steeply down: the floor before the block.
    assert_eq!(
        world.cast(o, Vec3::new(0.0, 1.0, -0.5)).surface,
        Surface::Floor
    );
    // Every side, from every direction: the hit's world point is the ray's point.
    for (origin, dir) in [
        (o, Vec3::new(0.2, 1.0, 0.05)),
        (Vec2::new(3.0, 2.5), Vec3::new(-1.0, 0.05, -0.1)),
        (Vec2::new(-3.0, 2.2), Vec3::new(1.0, 0.1, 0.02)),
        (Vec2::new(0.5, 3.8), Vec3::new(-0.1, -1.0, 0.0)),
    ] {
        let h = world.cast(origin, dir);
        assert_eq!(h.surface, Surface::Block(0), "{origin} {dir}");
        let p = world
            .point(h.surface, [f64::from(h.uv_m.x), f64::from(h.uv_m.y)])
            .unwrap();
        let q = origin.extend(0.0) + dir.normalize() * h.distance_m;
        let p = Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32);
        assert!((p - q).length() < 1e-4, "{origin} {dir}: {p} vs {q}");
    }
    // A wall point seen from close to the wall is hidden by the block from behind it, and seen
    // again in a room without the block.
    let camera = cameras()[0].1;
    let r = Renderer::new(camera, noise_free(), 1).unwrap();
    let near_wall = PlanarPose::new(0.5, 3.5, 0.0);
    let centre = camera.project(DVec3::Y).unwrap();
    let behind = PlanarPose::new(0.0, -2.0, 0.0);
    assert_eq!(r.reproject(&world, near_wall, centre, behind), None);
    assert!(
        r.reproject(&checker_world(), near_wall, centre, behind)
            .is_some()
    );
    // A camera inside a block, or too close to one, is refused.
    let mut image = Image::new(camera.width(), camera.height()).unwrap();
    let e = Renderer::new(camera, noise_free(), 1)
        .unwrap()
        .render(
            &world,
            PlanarPose::new(0.0, 2.5, 0.0),
            0,
            &mut image.view_mut(),
        )
        .unwrap_err();
    assert!(e.to_string().contains("inside block 0"), "{e}");
}

#[test]
fn reprojection_follows_the_camera() {
    let world = checker_world();
    let camera = cameras()[0].1;
    let r = Renderer::new(camera, noise_free(), 1).unwrap();
    let a = PlanarPose::new(0.3, 0.0, 0.0);
    let px = DVec2::new(350.0, 280.0);
    let same = r.reproject(&world, a, px, a).unwrap();
    assert!((same - px).length() < 1e-3, "{same}");
    let b = PlanarPose::new(0.5, 0.0, 0.0);
    let moved = r.reproject(&world, a, px, b).unwrap();
    let want = px.x - camera.f_px() * 0.2 / world.room().y_max_m;
    assert!(
        (moved.x - want).abs() < 1e-3 && (moved.y - px.y).abs() < 1e-3,
        "{moved}"
    );
    // Above the walls: the sky has no point to follow.
    assert_eq!(r.reproject(&world, a, DVec2::new(400.0, 5.0), b), None);
}

#[test]
fn the_same_seed_gives_the_same_image_and_frames_differ_by_the_noise_alone() {
    let world = checker_world();
    let camera = cameras()[2].1;
    let sensor = SensorSettings::default();
    let pose = PlanarPose::new(0.5, -3.0, 0.2);
    let mut a = Renderer::new(camera, sensor, 9).unwrap();
    let mut b = Renderer::new(camera, sensor, 9).unwrap();
    let f0 = render(&mut a, &world, pose, 0);
    assert_eq!(f0, render(&mut b, &world, pose, 0));
    let f1 = render(&mut a, &world, pose, 1);
    assert_ne!(f0, f1);
    // The difference of two frames is the difference of two noises: std sqrt(2) sigma.
    let d: Vec<f64> = f0
        .data()
        .iter()
        .zip(f1.data())
        .map(|(&x, &y)| f64::from(x) - f64::from(y))
        .collect();
    let n = d.len() as f64;
    let mean = d.iter().sum::<f64>() / n;
    let std = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
    let want = 2f64.sqrt() * sensor.noise_grey;
    // Quantisation adds 1/12 grey level² to each frame.
    let want = (want * want + 2.0 / 12.0).sqrt();
    assert!((std - want).abs() < 0.1, "{std} vs {want}");
    assert!(mean.abs() < 0.02, "{mean}");
    let mut c = Renderer::new(camera, noise_free(), 9).unwrap();
    assert_eq!(
        render(&mut c, &world, pose, 0),
        render(&mut c, &world, pose, 5)
    );
}

/// The default texture has structure at every scale, like a natural image: each pyramid level
/// adds detail (band-pass contrast) to the one above, from 1 cm to ~1 m.
#[test]
fn the_texture_is_rich_at_every_scale() {
    let settings = WorldSettings {
        room: Room {
            x_min_m: -4.0,
            x_max_m: 4.0,
            y_min_m: -4.0,
            y_max_m: 4.0,
            floor_z_m: -0.5,
            top_z_m: 2.0,
        },
        ..WorldSettings::default()
    };
    let world = World::new(&settings, 5).unwrap();
    let floor = world.texture(Surface::Floor).unwrap();
    for level in 0..7 {
        let fine = floor.level(level);
        let coarse = floor.level(level + 1);
        // Band-pass: a level minus its coarser level upsampled (nearest).
        let (mut sum, mut sum2, mut n) = (0.0f64, 0.0f64, 0.0f64);
        for j in 0..fine.height() {
            for i in 0..fine.width() {
                let d = f64::from(fine.get(i, j)) - f64::from(coarse.get(i / 2, j / 2));
                sum += d;
                sum2 += d * d;
                n += 1.0;
            }
        }
        let std = (sum2 / n - (sum / n).powi(2)).sqrt();
        assert!(
            std > 3.0,
            "level {level} ({} cm) adds no detail: {std}",
            1 << level
        );
    }
    let (mean, std) = floor.level_stats(0);
    assert!((80.0..180.0).contains(&mean) && std > 40.0, "{mean} {std}");
    // No two surfaces share their texture.
    let w1 = world.texture(Surface::WallXMin).unwrap().level(0);
    let w2 = world.texture(Surface::WallXMax).unwrap().level(0);
    assert_ne!(w1.row(100), w2.row(100));
}

/// What an omnidirectional camera sees of the default room: sky at the centre, walls in a
/// ring, the floor outside; textured, with contrast.
#[test]
fn an_omnidirectional_image_has_sky_walls_and_floor() {
    let world = World::new(&WorldSettings::default(), 1).unwrap();
    let camera = cameras()[2].1;
    let mut r = Renderer::new(camera, SensorSettings::default(), 1).unwrap();
    let pose = PlanarPose::new(4.0, -9.0, 40f64.to_radians());
    let img = render(&mut r, &world, pose, 0);
    let (mut sky, mut wall, mut floor) = (0, 0, 0);
    for j in (0..600).step_by(10) {
        for i in (0..800).step_by(10) {
            match r
                .surface_point(&world, pose, DVec2::new(f64::from(i), f64::from(j)))
                .map(|(s, _)| s)
            {
                None => sky += 1,
                Some(Surface::Floor) => floor += 1,
                Some(_) => wall += 1,
            }
        }
    }
    assert!(sky > 0 && wall > 0 && floor > 0, "{sky} {wall} {floor}");
    assert_eq!(
        r.surface_point(&world, pose, DVec2::new(400.0, 300.0)),
        None,
        "the zenith is sky"
    );
    let data = img.data();
    let mean = data.iter().map(|&x| f64::from(x)).sum::<f64>() / data.len() as f64;
    let std = (data
        .iter()
        .map(|&x| (f64::from(x) - mean).powi(2))
        .sum::<f64>()
        / data.len() as f64)
        .sqrt();
    assert!(std > 20.0, "{std}");
}

#[test]
fn bad_input_is_an_error() {
    let world = checker_world();
    let camera = cameras()[0].1;
    let mut r = Renderer::new(camera, noise_free(), 1).unwrap();
    let mut img = Image::new(800, 600).unwrap();
    let outside = r.render(
        &world,
        PlanarPose::new(7.0, 0.0, 0.0),
        0,
        &mut img.view_mut(),
    );
    assert_eq!(outside, Err(RenderError::OutsideRoom { x: 7.0, y: 0.0 }));
    let nan = r.render(
        &world,
        PlanarPose::new(f64::NAN, 0.0, 0.0),
        0,
        &mut img.view_mut(),
    );
    assert_eq!(nan, Err(RenderError::BadPose));
    let mut small = Image::new(640, 480).unwrap();
    let e = r
        .render(&world, PlanarPose::default(), 0, &mut small.view_mut())
        .unwrap_err();
    assert!(e.to_string().contains("expected a 800 x 600 image"), "{e}");
    // An absurd but finite texel: terabytes of texture, refused before allocating.
    let tiny = WorldSettings {
        texel_m: 1e-5,
        ..WorldSettings::default()
    };
    let e = World::new(&tiny, 1).err().unwrap();
    assert!(e.to_string().contains("use a larger texel"), "{e}");
    let zero = WorldSettings {
        texel_m: 0.0,
        ..WorldSettings::default()
    };
    assert!(World::new(&zero, 1).is_err());
}

/// Sub-pixel truth: a perspective camera facing a checkered wall square on. The wall's vertical
/// checker edges project to image columns `u = f (X - x) / D + cx`; the rendered row crosses
/// mid-grey there (anti-aliasing makes the crossing sub-pixel), within a twentieth of a pixel.
#[test]
fn checker_edges_are_rendered_where_the_model_puts_them() {
    let world = checker_world();
    let camera = cameras()[0].1;
    let mut r = Renderer::new(camera, noise_free(), 1).unwrap();
    let x0 = 0.3;
    let pose = PlanarPose::new(x0, 0.0, 0.0);
    let img = render(&mut r, &world, pose, 0);
    // Row 300 looks at the cameras' height, the middle of the wall's lowest row of squares.
    let row = img.view().row(300);
    let depth = world.room().y_max_m;
    let mid = f64::from(u32::from(CHECKER_GREYS[0]) + u32::from(CHECKER_GREYS[1])) / 2.0;
    for x_edge in [-1.0, 0.0, 1.0, 2.0] {
        let want = camera.f_px() * (x_edge - x0) / depth + camera.principal_point().x;
        // The crossing of mid-grey between the two elements around it.
        let i = want.floor() as usize;
        let (a, b) = (f64::from(row[i]), f64::from(row[i + 1]));
        assert!((a - mid) * (b - mid) <= 0.0, "no edge at {want}: {a} {b}");
        let got = i as f64 + (mid - a) / (b - a);
        assert!(
            (got - want).abs() < 0.05,
            "edge at X = {x_edge}: {got} vs {want}"
        );
    }
}
