//! The range checks of every key ([`Scenario::validate`]): each error starts with the dotted key
//! and says what the range is, e.g. `camera.zeta = 1.5 is outside [0, 1]`.

use super::{InvalidValue, MAX_POINTS, MAX_STILL_FRAMES, MIN_POINTS, Scenario};

pub(super) fn fmt_list(values: &[f64]) -> String {
    let items: Vec<String> = values.iter().map(f64::to_string).collect();
    format!("[{}]", items.join(", "))
}

fn finite(key: &str, v: f64) -> Result<(), InvalidValue> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(InvalidValue::new(
            key,
            format!("{key} = {v} must be a finite number"),
        ))
    }
}

/// `lo <= v <= hi`.
fn closed(key: &str, v: f64, lo: f64, hi: f64) -> Result<(), InvalidValue> {
    finite(key, v)?;
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(InvalidValue::new(
            key,
            format!("{key} = {v} is outside [{lo}, {hi}]"),
        ))
    }
}

/// `lo < v <= hi`.
fn left_open(key: &str, v: f64, lo: f64, hi: f64) -> Result<(), InvalidValue> {
    finite(key, v)?;
    if v > lo && v <= hi {
        Ok(())
    } else {
        Err(InvalidValue::new(
            key,
            format!("{key} = {v} is outside ({lo}, {hi}]"),
        ))
    }
}

fn positive(key: &str, v: f64) -> Result<(), InvalidValue> {
    finite(key, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(InvalidValue::new(key, format!("{key} = {v} must be > 0")))
    }
}

fn non_negative(key: &str, v: f64) -> Result<(), InvalidValue> {
    finite(key, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(InvalidValue::new(key, format!("{key} = {v} must be >= 0")))
    }
}

/// `a < b` (or `a <= b` when `or_equal`); both finite. The error names `a`, with `b` related.
fn ordered((ka, a): (&str, f64), (kb, b): (&str, f64), or_equal: bool) -> Result<(), InvalidValue> {
    finite(ka, a)?;
    finite(kb, b)?;
    let ok = if or_equal { a <= b } else { a < b };
    if ok {
        Ok(())
    } else {
        let op = if or_equal { "<=" } else { "<" };
        Err(InvalidValue::new(ka, format!("{ka} = {a} must be {op} {kb} = {b}")).with_related(kb))
    }
}

impl Scenario {
    /// Checks every range; the first problem found is returned, its message naming the dotted
    /// key (`camera.zeta = 1.5 is outside [0, 1]`). See `docs/SCENARIOS.md` for the ranges.
    pub fn validate(&self) -> Result<(), InvalidValue> {
        // Top level.
        let [x, y, phi] = self.start;
        let start = fmt_list(&self.start);
        if !self.start.iter().all(|v| v.is_finite()) {
            return Err(InvalidValue::new(
                "start",
                format!("start = {start} must be finite"),
            ));
        }
        if x.abs() < 1e-6 && y.abs() < 1e-6 {
            return Err(InvalidValue::new(
                "start",
                format!("start = {start} is at the target: nothing to do"),
            ));
        }
        if phi.abs() >= 90.0 {
            return Err(InvalidValue::new(
                "start",
                format!(
                    "start = {start}: the heading phi = {phi} deg must be within (-90, 90) deg \
                     (the control law is singular at |phi| = 90 deg)"
                ),
            ));
        }
        closed("noise_px", self.noise_px, 0.0, 10.0)?;
        left_open("t_end_s", self.t_end_s, 0.0, 3600.0)?;

        // Camera: the calibration's own checks, keyed `camera.<field>`.
        self.camera.validate().map_err(|e| {
            let key = match e.field() {
                Some(field) => format!("camera.{field}"),
                None => "camera".to_owned(),
            };
            InvalidValue::new(&key, format!("camera.{e}"))
        })?;

        // Scene.
        let p = &self.points;
        if !(MIN_POINTS..=MAX_POINTS).contains(&p.count) {
            return Err(InvalidValue::new(
                "points.count",
                format!(
                    "points.count = {} is outside [{MIN_POINTS}, {MAX_POINTS}] (the run needs \
                     at least {MIN_POINTS} visible points)",
                    p.count
                ),
            ));
        }
        positive("points.r_min_m", p.r_min_m)?;
        ordered(
            ("points.r_min_m", p.r_min_m),
            ("points.r_max_m", p.r_max_m),
            false,
        )?;
        ordered(
            ("points.y_min_m", p.y_min_m),
            ("points.y_max_m", p.y_max_m),
            false,
        )?;
        positive("points.half_width_m", p.half_width_m)?;
        ordered(
            ("points.z_min_m", p.z_min_m),
            ("points.z_max_m", p.z_max_m),
            false,
        )?;

        // Tracking.
        let t = &self.tracking;
        closed("tracking.dropout", t.dropout, 0.0, 0.5)?;
        closed("tracking.wrong_match_rate", t.wrong_match_rate, 0.0, 0.5)?;
        if self.camera.output == super::CameraOutput::Images {
            // The tracker's own losses and wrong matches are real: nothing to inject.
            for (key, value) in [
                ("tracking.dropout", t.dropout),
                ("tracking.wrong_match_rate", t.wrong_match_rate),
            ] {
                if value != 0.0 {
                    return Err(InvalidValue::new(
                        key,
                        format!(
                            "{key} = {value} is injected into ideal features only; with \
                             camera.output = \"images\" the tracker loses and mismatches \
                             features by itself: remove it or set camera.output = \"features\""
                        ),
                    ));
                }
            }
        }
        positive("tracking.robust_threshold_sigma", t.robust_threshold_sigma)?;

        // Faults: frame 0 is the initial image, which every later frame is compared with (the
        // run's reference view, taken once); it cannot be skipped as a later bad frame is.
        for (key, frames) in [
            ("faults.nan_frames", &self.faults.nan_frames),
            ("faults.empty_frames", &self.faults.empty_frames),
        ] {
            if frames.contains(&0) {
                return Err(InvalidValue::new(
                    key,
                    format!(
                        "{key} contains frame 0, the initial image every later frame is \
                         compared with: a run cannot start without it; fault frames from 1 on"
                    ),
                ));
            }
        }

        // Images: teach, replay, record.
        let i = &self.images;
        for (key, path) in [
            ("images.teach", &i.teach),
            ("images.replay", &i.replay),
            ("images.record", &i.record),
        ] {
            let Some(path) = path else { continue };
            if self.camera.output != super::CameraOutput::Images {
                return Err(InvalidValue::new(
                    key,
                    format!(
                        "{key} = {:?} is for image runs: set camera.output = \"images\"",
                        path.display().to_string()
                    ),
                ));
            }
            if key != "images.record" && !path.is_dir() {
                return Err(InvalidValue::new(
                    key,
                    format!("{key} = {:?} is not a folder", path.display().to_string()),
                ));
            }
        }
        let whole =
            |p: &std::path::Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
        if let (Some(r), Some(w)) = (&i.replay, &i.record)
            && whole(w).starts_with(whole(r))
        {
            return Err(InvalidValue::new(
                "images.record",
                "images.record is (inside) the folder images.replay plays: record elsewhere",
            ));
        }

        // Initial move.
        left_open("initial_move.d0_m", self.initial_move.d0_m, 0.0, 10.0)?;
        left_open(
            "initial_move.speed_mps",
            self.initial_move.speed_mps,
            0.0,
            2.0,
        )?;

        // Reference views.
        let n = self.references.still_frames;
        if !(1..=MAX_STILL_FRAMES).contains(&n) {
            return Err(InvalidValue::new(
                "references.still_frames",
                format!(
                    "references.still_frames = {n} is outside [1, {MAX_STILL_FRAMES}] (each \
                     reference view is averaged over this many still frames; 1 takes one)"
                ),
            ));
        }

        // Odometry errors.
        let o = &self.odometry;
        for (key, v, bound) in [
            ("odometry.scale_error", o.scale_error, 0.2),
            ("odometry.turn_scale_error", o.turn_scale_error, 0.2),
            ("odometry.drift_deg_per_m", o.drift_deg_per_m, 10.0),
        ] {
            closed(key, v, -bound, bound)?;
        }
        closed("odometry.distance_noise_m", o.distance_noise_m, 0.0, 0.1)?;
        closed("odometry.heading_noise_deg", o.heading_noise_deg, 0.0, 10.0)?;

        // Estimator.
        left_open("estimator.gate", self.estimator.gate, 0.0, 1e6)?;

        // Virtual target.
        let tz = self.virtual_target.tz_norm;
        finite("virtual_target.tz_norm", tz)?;
        if tz == 0.0 {
            return Err(InvalidValue::new(
                "virtual_target.tz_norm",
                "virtual_target.tz_norm = 0 must be non-zero (the virtual camera would be the \
                 real target)"
                    .to_owned(),
            ));
        }
        if !(super::MIN_TZ_NORM..=super::MAX_TZ_NORM).contains(&tz.abs()) {
            return Err(InvalidValue::new(
                "virtual_target.tz_norm",
                format!(
                    "virtual_target.tz_norm = {tz}: |tz_norm| must be within [{}, {}] (the \
                     virtual camera {} the real ones: its heading is lost in the noise below, \
                     its view of the scene degenerates above; docs/SCENARIOS.md)",
                    super::MIN_TZ_NORM,
                    super::MAX_TZ_NORM,
                    if tz.abs() < super::MIN_TZ_NORM {
                        "would nearly coincide with"
                    } else {
                        "would be too far from"
                    },
                ),
            ));
        }

        // Control.
        let c = &self.control;
        non_negative("control.tau1_s", c.tau1_s)?;
        ordered(
            ("control.tau1_s", c.tau1_s),
            ("control.tau_s", c.tau_s),
            false,
        )?;
        positive("control.k_star", c.k_star)?;
        positive("control.k0_min", c.k0_min)?;
        ordered(
            ("control.k0_min", c.k0_min),
            ("control.k0_max", c.k0_max),
            true,
        )?;
        closed("control.psi0_min_deg", c.psi0_min_deg, 0.0, 45.0)?;
        closed("control.min_rotation_deg", c.min_rotation_deg, 0.0, 45.0)?;
        for (key, gains) in [("control.k1", c.k1), ("control.k2", c.k2)] {
            if !gains.iter().all(|g| g.is_finite() && *g >= 0.0) {
                return Err(InvalidValue::new(
                    key,
                    format!("{key} = {} must be finite and >= 0", fmt_list(&gains)),
                ));
            }
        }
        positive("control.psi_filter_s", c.psi_filter_s)?;
        non_negative("control.fade_lo", c.fade_lo)?;
        ordered(
            ("control.fade_lo", c.fade_lo),
            ("control.fade_hi", c.fade_hi),
            false,
        )?;
        closed("control.fade_hi", c.fade_hi, 0.0, 1.0)?;

        // Approach.
        let a = &self.approach;
        closed("approach.trigger_psi_deg", a.trigger_psi_deg, 0.0, 90.0)?;
        left_open("approach.waypoint_psi_deg", a.waypoint_psi_deg, 0.0, 45.0)?;
        positive("approach.waypoint_distance_m", a.waypoint_distance_m)?;
        positive("approach.v_max_mps", a.v_max_mps)?;
        positive("approach.w_max_dps", a.w_max_dps)?;
        positive("approach.kv", a.kv)?;
        positive("approach.kw", a.kw)?;
        positive("approach.waypoint_tolerance_m", a.waypoint_tolerance_m)?;
        left_open("approach.enter_psi_deg", a.enter_psi_deg, 0.0, 45.0)?;
        positive("approach.stall_s", a.stall_s)?;
        positive("approach.a_max_mps2", a.a_max_mps2)?;
        positive("approach.alpha_max_dps2", a.alpha_max_dps2)?;
        left_open(
            "approach.turn_tolerance_deg",
            a.turn_tolerance_deg,
            0.0,
            10.0,
        )?;
        ordered(
            ("control.tau1_s", c.tau1_s),
            ("approach.min_law_s", a.min_law_s),
            false,
        )?;
        left_open(
            "approach.heading_limit_deg",
            a.heading_limit_deg,
            0.0,
            180.0,
        )?;

        // Limits.
        let l = &self.limits;
        positive("limits.v_max_mps", l.v_max_mps)?;
        positive("limits.w_max_dps", l.w_max_dps)?;
        positive("limits.a_max_mps2", l.a_max_mps2)?;
        positive("limits.alpha_max_dps2", l.alpha_max_dps2)?;

        // Timing and tolerance.
        left_open("timing.period_s", self.timing.period_s, 0.0, 10.0)?;
        left_open(
            "timing.command_timeout_s",
            self.timing.command_timeout_s,
            0.0,
            3600.0,
        )?;
        left_open(
            "timing.stall_timeout_s",
            self.timing.stall_timeout_s,
            0.0,
            3600.0,
        )?;
        // Only now are all the keys a run's length depends on in range.
        self.check_run_length()?;
        self.services.validate()?;
        positive("tolerance.position_m", self.tolerance.position_m)?;
        positive("tolerance.orientation_deg", self.tolerance.orientation_deg)?;

        // World and rendering.
        let w = &self.world;
        ordered(
            ("world.x_min_m", w.x_min_m),
            ("world.x_max_m", w.x_max_m),
            false,
        )?;
        ordered(
            ("world.y_min_m", w.y_min_m),
            ("world.y_max_m", w.y_max_m),
            false,
        )?;
        closed("world.floor_z_m", w.floor_z_m, -100.0, -0.01)?;
        closed("world.top_z_m", w.top_z_m, 0.01, 100.0)?;
        left_open("world.texel_m", w.texel_m, 0.0, 1.0)?;
        let room = w.room();
        if w.blocks.len() > trifocal_vision::render::MAX_BLOCKS {
            return Err(InvalidValue::new(
                "world.blocks",
                format!(
                    "world.blocks: {} blocks, at most {}",
                    w.blocks.len(),
                    trifocal_vision::render::MAX_BLOCKS
                ),
            ));
        }
        for (k, b) in w.blocks.iter().enumerate() {
            let key = format!("world.blocks[{k}]");
            b.validate(&room)
                .map_err(|e| InvalidValue::new(&key, format!("{key}: {e}")))?;
            let margin = trifocal_vision::render::WALL_MARGIN_M;
            let [x, y, _] = self.start;
            if b.near(x, y, margin) {
                return Err(InvalidValue::new(
                    &key,
                    format!(
                        "{key}: the start ({x} m, {y} m) is inside the block or within \
                         {margin} m of it"
                    ),
                )
                .with_related("start"));
            }
            if b.near(0.0, 0.0, margin) {
                return Err(InvalidValue::new(
                    &key,
                    format!(
                        "{key}: the target (the origin) is inside the block or within {margin} m of it"
                    ),
                ));
            }
        }
        let texels: u64 = room
            .surface_size_m()
            .into_iter()
            .chain(w.blocks.iter().map(|b| b.surface_size_m(&room)))
            .map(|size| trifocal_vision::render::Texture::texels(size, w.texel_m))
            // Saturating: a huge room's count must compare as huge, not overflow.
            .fold(0, u64::saturating_add);
        if texels > trifocal_vision::render::MAX_WORLD_TEXELS {
            return Err(InvalidValue::new(
                "world.texel_m",
                format!(
                    "world.texel_m = {} m: the room's surfaces would need {texels} texels, more \
                     than the {} allowed; use a larger texel, a smaller room or fewer blocks",
                    w.texel_m,
                    trifocal_vision::render::MAX_WORLD_TEXELS
                ),
            ));
        }
        use trifocal_vision::render::{MAX_BLUR_PX, MAX_GAIN, MAX_NOISE_GREY, MAX_SUPERSAMPLING};
        let r = &self.render;
        if !(1..=MAX_SUPERSAMPLING).contains(&r.supersampling) {
            return Err(InvalidValue::new(
                "render.supersampling",
                format!(
                    "render.supersampling = {} is outside [1, {MAX_SUPERSAMPLING}]",
                    r.supersampling
                ),
            ));
        }
        closed("render.noise_grey", r.noise_grey, 0.0, MAX_NOISE_GREY)?;
        left_open("render.gain", r.gain, 0.0, MAX_GAIN)?;
        closed("render.blur_px", r.blur_px, 0.0, MAX_BLUR_PX)?;
        Ok(())
    }
}
