//! `trifocal-servo render`: what the simulated camera sees. The scenario's world (`[world]`)
//! through its camera (`[camera]`, `[render]`): the teach image at the target and the image at
//! the start, as PNG files, with the cost of each.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use trifocal_geometry::tensor::PlanarPose;
use trifocal_vision::image::Image;
use trifocal_vision::png::write_png;
use trifocal_vision::render::{Renderer, WALL_MARGIN_M, World};

use crate::run::{load_scenario, scenario_name};

/// Renders the target and start views of `scenario` into `out` (default
/// `runs/render-<scenario name>`); returns the files written.
pub fn render(
    scenario_path: &Path,
    overrides: &[String],
    out: Option<PathBuf>,
) -> anyhow::Result<Vec<PathBuf>> {
    let scenario = load_scenario(scenario_path, overrides)?;
    let camera = scenario.camera_model()?;
    let room = scenario.world.room();
    let start = scenario.start_pose();
    if !room.contains(start.x, start.y, WALL_MARGIN_M) {
        bail!(
            "start = [{}, {}, ...] is not inside the room (world.x_min_m .. x_max_m = {} .. {}, \
             world.y_min_m .. y_max_m = {} .. {}, {WALL_MARGIN_M} m from its walls): move the \
             start or the walls",
            start.x,
            start.y,
            room.x_min_m,
            room.x_max_m,
            room.y_min_m,
            room.y_max_m
        );
    }
    let out = out.unwrap_or_else(|| {
        PathBuf::from("runs").join(format!("render-{}", scenario_name(scenario_path)))
    });
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let started = Instant::now();
    let world = World::new(&scenario.world.settings(), scenario.seed)?;
    println!(
        "world: {:.1} MB of texture, generated in {:.2} s",
        world.bytes() as f64 / 1e6,
        started.elapsed().as_secs_f64()
    );
    let mut renderer = Renderer::new(camera, scenario.render.settings(), scenario.seed)?;
    let mut image = Image::new(camera.width(), camera.height())?;
    let mut written = Vec::new();
    for (name, pose, frame) in [
        ("target", PlanarPose::default(), 0),
        ("start", scenario.start_pose(), 1),
    ] {
        let started = Instant::now();
        renderer
            .render(&world, pose, frame, &mut image.view_mut())
            .with_context(|| format!("the {name} view"))?;
        let ms = started.elapsed().as_secs_f64() * 1e3;
        let path = out.join(format!("{name}.png"));
        write_png(&image.view(), &path)?;
        println!(
            "{name}: {} ({} x {}, rendered in {ms:.1} ms)",
            path.display(),
            camera.width(),
            camera.height()
        );
        written.push(path);
    }
    Ok(written)
}
