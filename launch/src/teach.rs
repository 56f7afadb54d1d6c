//! `trifocal-servo teach IMAGE... --calibration FILE`: the teach step of a real camera. The
//! tracker's detector on the image taken at the target pose (the pixel mean of several taken
//! standing still there), written as a teach directory
//! (`trifocal_pipeline::teach`: teach.toml, target.png, keypoints.bin, teach.png) that a
//! scenario's `images.teach` or `trifocal-servo replay --teach` reads.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use trifocal_geometry::camera::Calibration;
use trifocal_pipeline::teach::{PREVIEW_FILE, Teach};
use trifocal_vision::image::Image;
use trifocal_vision::png::read_png;

use crate::run::load_scenario;

/// Writes the teach directory of `images` (one, or the pixel mean of several) into `out`
/// (default `runs/teach-<first image's stem>`); returns it.
pub fn teach(
    images: &[PathBuf],
    calibration: &Path,
    camera: Option<&str>,
    description: &str,
    out: Option<PathBuf>,
) -> anyhow::Result<PathBuf> {
    let first = images.first().context("no teach image given")?;
    let calibration = load_calibration(calibration, camera)?;
    let out = out.unwrap_or_else(|| {
        let stem = first
            .file_stem()
            .map_or("image".into(), |s| s.to_string_lossy().into_owned());
        PathBuf::from("runs").join(format!("teach-{stem}"))
    });
    // Each PNG error names its file.
    let mut frames = images
        .iter()
        .map(|path| read_png(path))
        .collect::<Result<Vec<_>, _>>()?;
    let pixels = match frames.len() {
        1 => frames.pop().expect("one image"),
        _ => Image::mean(&frames).with_context(|| {
            let sizes: Vec<String> = images
                .iter()
                .zip(&frames)
                .map(|(p, i)| format!("{} is {}x{}", p.display(), i.width(), i.height()))
                .collect();
            format!(
                "the teach images must all have one size to be averaged: {}",
                sizes.join(", ")
            )
        })?,
    };
    let started = Instant::now();
    let teach = Teach::from_image(pixels, calibration, description, first)?;
    let detect_s = started.elapsed().as_secs_f64();
    let file = teach.write(&out)?;
    let keypoints = teach.keypoints.as_ref().map_or(0, |k| k.len());
    let source = match images.len() {
        1 => first.display().to_string(),
        n => format!("the mean of {n} images from {}", first.display()),
    };
    println!(
        "{source}: {keypoints} keypoints (detected in {detect_s:.2} s), the {} strongest are \
         the target view",
        teach.points.len()
    );
    println!("  teach file: {}", file.display());
    println!("  what was kept: {}", out.join(PREVIEW_FILE).display());
    Ok(out)
}

/// A camera's calibration from any file the project reads: a scenario or a teach file
/// (their `[camera]`), a calibration TOML (the `[camera]` keys at the top), an OpenCV
/// FileStorage YAML/JSON or a Kalibr camchain.yaml (`camera`: which camera of a chain).
pub fn load_calibration(path: &Path, camera: Option<&str>) -> anyhow::Result<Calibration> {
    let is_toml = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("toml"));
    if !is_toml {
        return Ok(trifocal_geometry::calibration_file::import(path, camera)?);
    }
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let table: toml::Table = text
        .parse()
        .with_context(|| format!("{}: not TOML", path.display()))?;
    Ok(match (table.get("camera"), table.contains_key("start")) {
        (Some(_), true) => load_scenario(path, &[])?.camera.calibration,
        (Some(_), false) => Teach::load(path)?.calibration,
        (None, _) => Calibration::load(path)?,
    })
}
