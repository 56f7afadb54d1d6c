//! Calibrations written by the tools robotics people calibrate with, read into a
//! [`Calibration`]:
//!
//! * **OpenCV FileStorage** (YAML, with its `%YAML:1.0` header and `!!opencv-matrix` tags, or
//!   JSON), as `cv2.FileStorage` writes it after `cv2.omnidir.calibrate` (`K`, `D`, `xi`),
//!   `cv2.calibrateCamera` or `cv2.fisheye.calibrate` (`K`, `D`). OpenCV stores matrices, not
//!   the names of its models, so: a file with `xi` is the unified model with omnidir's
//!   `D = (k1, k2, p1, p2)`; without it, a pinhole whose `D` of 4, 5 (or more, zero beyond k3)
//!   coefficients is radial-tangential, unless the file says `distortion_model: equidistant`
//!   (or `fisheye`), which a `cv2.fisheye` calibration should add; a `D` of 4 with neither is
//!   refused (`cv2.calibrateCamera` writes 5: it could be either), `distortion_model: radtan`
//!   settles it. The image size is
//!   `image_width` / `image_height` (also `width` / `height`, or `image_size: [w, h]`). Matrix
//!   names accepted: `K`, `camera_matrix`, `cameraMatrix`; `D`, `dist_coeffs`,
//!   `distortion_coefficients`, `distCoeffs`.
//! * **Kalibr** `camchain.yaml` (or a single camera's `camera.yaml`): `camera_model` `omni`
//!   (intrinsics `[xi, fu, fv, pu, pv]`) or `pinhole` (`[fu, fv, pu, pv]`), `distortion_model`
//!   `radtan` (`[k1, k2, r1, r2]`), `equidistant` (`[k1, k2, k3, k4]`) or `none`, `resolution`
//!   `[w, h]`; the first camera (`cam0`) unless another is named.
//!
//! How the camera is mounted on the robot (which camera axis is the mirror axis, or forward)
//! is not in these files: the camera models' own convention holds (docs/METHOD.md, "Camera
//! models").

use std::path::Path;

use yaml_rust2::{Yaml, YamlLoader};

use crate::camera::{Calibration, CalibrationError, ModelKind};
use crate::distortion::Distortion;

/// Reads the calibration file at `path` (OpenCV FileStorage or Kalibr), validated; every error
/// names the file. `camera` picks a Kalibr chain's camera (`cam0` when `None`).
pub fn import(path: &Path, camera: Option<&str>) -> Result<Calibration, CalibrationError> {
    let text = std::fs::read_to_string(path).map_err(|e| CalibrationError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    import_str(&text, camera).map_err(|e| CalibrationError::File {
        path: path.to_path_buf(),
        source: Box::new(e),
    })
}

/// [`import`] of a file's text.
pub fn import_str(text: &str, camera: Option<&str>) -> Result<Calibration, CalibrationError> {
    let bad = |m: String| CalibrationError::Import(m);
    // OpenCV writes `%YAML:1.0`, which is not a YAML 1.x directive; the rest is YAML.
    let body = match text.strip_prefix("%YAML") {
        Some(rest) => rest.split_once('\n').map_or("", |(_, body)| body),
        None => text,
    };
    let docs = YamlLoader::load_from_str(body)
        .map_err(|e| bad(format!("neither OpenCV FileStorage nor Kalibr YAML: {e}")))?;
    let root = docs
        .into_iter()
        .next()
        .ok_or_else(|| bad("the file is empty".into()))?;
    if root.as_hash().is_none() {
        return Err(bad("the file holds no mapping of names to values".into()));
    }
    let cal = if !root["camera_model"].is_badvalue() {
        kalibr(&root)?
    } else if camera.is_some() || root["cam0"].as_hash().is_some() {
        let name = camera.unwrap_or("cam0");
        let cam = &root[name];
        if cam.is_badvalue() {
            let names: Vec<String> = root
                .as_hash()
                .into_iter()
                .flat_map(|h| h.keys())
                .filter_map(|k| k.as_str().map(str::to_owned))
                .collect();
            return Err(bad(format!(
                "no camera {name:?} in the chain (it has {})",
                names.join(", ")
            )));
        }
        kalibr(cam)?
    } else {
        opencv(&root)?
    };
    cal.validate()?;
    Ok(cal)
}

fn number(y: &Yaml) -> Option<f64> {
    match y {
        Yaml::Real(_) => y.as_f64(),
        Yaml::Integer(i) => Some(*i as f64),
        // OpenCV writes `.Inf`, `.Nan` and numbers such as `1.` that YAML reads as reals; a
        // quoted number is taken too.
        Yaml::String(s) => s.trim().parse().ok(),
        _ => None,
    }
}

fn numbers(y: &Yaml, what: &str) -> Result<Vec<f64>, CalibrationError> {
    let list = y
        .as_vec()
        .ok_or_else(|| CalibrationError::Import(format!("{what} must be a list of numbers")))?;
    list.iter()
        .map(|v| {
            number(v)
                .ok_or_else(|| CalibrationError::Import(format!("{what}: {v:?} is not a number")))
        })
        .collect()
}

/// An OpenCV matrix (`rows`, `cols`, `data`), a plain list, or a number.
fn matrix(y: &Yaml, what: &str) -> Result<Vec<f64>, CalibrationError> {
    if let Some(v) = number(y) {
        return Ok(vec![v]);
    }
    if y.as_vec().is_some() {
        return numbers(y, what);
    }
    let data = numbers(&y["data"], &format!("{what}.data"))?;
    let dims = (y["rows"].as_i64(), y["cols"].as_i64());
    if let (Some(r), Some(c)) = dims
        && (r * c) as usize != data.len()
    {
        return Err(CalibrationError::Import(format!(
            "{what} is {r}x{c} but holds {} numbers",
            data.len()
        )));
    }
    Ok(data)
}

fn first<'a>(root: &'a Yaml, names: &[&str]) -> Option<(&'a Yaml, String)> {
    names
        .iter()
        .map(|n| (&root[*n], n.to_string()))
        .find(|(y, _)| !y.is_badvalue())
}

fn opencv(root: &Yaml) -> Result<Calibration, CalibrationError> {
    let bad = |m: String| CalibrationError::Import(m);
    let (k, k_name) = first(root, &["K", "camera_matrix", "cameraMatrix"])
        .ok_or_else(|| bad("no camera matrix (K, camera_matrix or cameraMatrix)".into()))?;
    let k = matrix(k, &k_name)?;
    if k.len() != 9 {
        return Err(bad(format!(
            "{k_name} must be 3x3, it holds {} numbers",
            k.len()
        )));
    }
    let d = match first(
        root,
        &["D", "dist_coeffs", "distortion_coefficients", "distCoeffs"],
    ) {
        Some((d, name)) => matrix(d, &name)?,
        None => Vec::new(),
    };
    let xi = match first(root, &["xi", "Xi"]) {
        Some((x, name)) => {
            let v = matrix(x, &name)?;
            if v.len() != 1 {
                return Err(bad(format!("{name} must be one number")));
            }
            Some(v[0])
        }
        None => None,
    };
    let (width, height) = image_size(root)?;
    let model_name = root["distortion_model"].as_str().unwrap_or("");
    let coefficient = |i: usize| d.get(i).copied().unwrap_or(0.0);
    let distortion = if d.iter().all(|&c| c == 0.0) {
        Distortion::None
    } else if xi.is_none() && d.len() == 4 && model_name.is_empty() {
        // cv2.calibrateCamera writes 5 coefficients (k1 k2 p1 p2 k3), cv2.fisheye 4: a D of 4
        // with no xi and no model named is either.
        return Err(bad(
            "D has 4 coefficients and there is no xi: a pinhole's radial-tangential k1 k2 p1 p2 or \
             a fisheye's equidistant k1 k2 k3 k4? Add distortion_model: radtan or \
             distortion_model: equidistant to the file"
                .into(),
        ));
    } else if matches!(model_name, "equidistant" | "fisheye") {
        if xi.is_some() || d.len() != 4 {
            return Err(bad(format!(
                "an equidistant (fisheye) D has 4 coefficients and no xi, got {} and {}",
                d.len(),
                if xi.is_some() { "xi" } else { "no xi" }
            )));
        }
        Distortion::Equidistant {
            k1: d[0],
            k2: d[1],
            k3: d[2],
            k4: d[3],
        }
    } else if !matches!(model_name, "" | "radtan" | "plumb_bob") {
        return Err(bad(format!(
            "distortion_model {model_name:?} is not supported (radtan or equidistant)"
        )));
    } else {
        if xi.is_some() && d.len() != 4 {
            return Err(bad(format!(
                "omnidir's D has 4 coefficients (k1, k2, p1, p2), got {}",
                d.len()
            )));
        }
        if d.len() < 4 || d[5.min(d.len())..].iter().any(|&c| c != 0.0) {
            return Err(bad(format!(
                "D has {} coefficients; the radial-tangential model takes k1, k2, p1, p2 and \
                 optionally k3 (OpenCV's rational and thin-prism terms are not supported)",
                d.len()
            )));
        }
        Distortion::Radtan {
            k1: coefficient(0),
            k2: coefficient(1),
            p1: coefficient(2),
            p2: coefficient(3),
            k3: coefficient(4),
        }
    };
    if k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
        return Err(bad(format!(
            "{k_name} must be [fx s cx; 0 fy cy; 0 0 1], got {k:?}"
        )));
    }
    Ok(calibration(
        xi,
        [k[0], k[4], k[1], k[2], k[5]],
        (width, height),
        distortion,
    ))
}

/// The calibration of a camera with mirror parameter `zeta` (the unified model) or none (a
/// pinhole), intrinsics `[fx, fy, skew, cx, cy]`, image size and distortion.
fn calibration(
    zeta: Option<f64>,
    [fx, fy, skew, cx, cy]: [f64; 5],
    (width, height): (u32, u32),
    distortion: Distortion,
) -> Calibration {
    Calibration {
        model: if zeta.is_some() {
            ModelKind::Unified
        } else {
            ModelKind::Perspective
        },
        zeta,
        f_px: fx,
        fy_px: Some(fy),
        skew_px: skew,
        cx,
        cy,
        width,
        height,
        distortion,
    }
}

fn image_size(root: &Yaml) -> Result<(u32, u32), CalibrationError> {
    let bad = |m: String| CalibrationError::Import(m);
    let dimension = |y: &Yaml, name: &str| -> Result<u32, CalibrationError> {
        size(
            number(y).ok_or_else(|| bad(format!("{name} must be a number")))?,
            name,
        )
    };
    for (w, h) in [("image_width", "image_height"), ("width", "height")] {
        if !root[w].is_badvalue() || !root[h].is_badvalue() {
            return Ok((dimension(&root[w], w)?, dimension(&root[h], h)?));
        }
    }
    for name in ["image_size", "imageSize", "resolution"] {
        if !root[name].is_badvalue() {
            let v = matrix(&root[name], name)?;
            if v.len() != 2 {
                return Err(bad(format!("{name} must be [width, height]")));
            }
            return Ok((size(v[0], name)?, size(v[1], name)?));
        }
    }
    Err(bad(
        "no image size (image_width and image_height, width and height, or image_size)".into(),
    ))
}

/// An image dimension, px.
fn size(v: f64, name: &str) -> Result<u32, CalibrationError> {
    if !(v >= 1.0 && v <= f64::from(u32::MAX) && v.fract() == 0.0) {
        return Err(CalibrationError::Import(format!(
            "{name}: {v} is not an image size"
        )));
    }
    Ok(v as u32)
}

fn kalibr(cam: &Yaml) -> Result<Calibration, CalibrationError> {
    let bad = |m: String| CalibrationError::Import(m);
    let model = cam["camera_model"]
        .as_str()
        .ok_or_else(|| bad("camera_model must be a name (omni or pinhole)".into()))?;
    let intrinsics = numbers(&cam["intrinsics"], "intrinsics")?;
    let (zeta, f) = match (model, intrinsics.len()) {
        ("omni", 5) => (Some(intrinsics[0]), &intrinsics[1..]),
        ("pinhole", 4) => (None, &intrinsics[..]),
        ("omni" | "pinhole", n) => {
            return Err(bad(format!(
                "intrinsics of camera_model {model} are {} numbers, got {n}",
                if model == "omni" { 5 } else { 4 }
            )));
        }
        (other, _) => {
            return Err(bad(format!(
                "camera_model {other:?} is not supported (omni or pinhole)"
            )));
        }
    };
    let resolution = numbers(&cam["resolution"], "resolution")?;
    if resolution.len() != 2 {
        return Err(bad(format!(
            "resolution must be [width, height], got {resolution:?}"
        )));
    }
    let (width, height) = (
        size(resolution[0], "resolution")?,
        size(resolution[1], "resolution")?,
    );
    let distortion_model = cam["distortion_model"].as_str().unwrap_or("none");
    let coeffs = if cam["distortion_coeffs"].is_badvalue() {
        Vec::new()
    } else {
        numbers(&cam["distortion_coeffs"], "distortion_coeffs")?
    };
    let distortion = match (distortion_model, coeffs.len()) {
        ("none", _) => Distortion::None,
        ("radtan", 4) => Distortion::Radtan {
            k1: coeffs[0],
            k2: coeffs[1],
            p1: coeffs[2],
            p2: coeffs[3],
            k3: 0.0,
        },
        ("equidistant", 4) => Distortion::Equidistant {
            k1: coeffs[0],
            k2: coeffs[1],
            k3: coeffs[2],
            k4: coeffs[3],
        },
        ("radtan" | "equidistant", n) => {
            return Err(bad(format!(
                "distortion_coeffs of {distortion_model} are 4 numbers, got {n}"
            )));
        }
        (other, _) => {
            return Err(bad(format!(
                "distortion_model {other:?} is not supported (radtan, equidistant or none)"
            )));
        }
    };
    // Kalibr has no skew.
    Ok(calibration(
        zeta,
        [f[0], f[1], 0.0, f[2], f[3]],
        (width, height),
        distortion,
    ))
}
