//! Following features from frame to frame without drift.
//!
//! Chaining frame-to-frame displacements (plain pyramidal Lucas-Kanade) adds every step's error
//! to the track: the prototype drifted 0.6 / 1.15 / 2.2 px after 25 / 50 / 100 frames. Here
//! every frame aligns each feature's *template*, cut from the image the track is anchored in
//! (the initial image), with an affine warp: Shi and Tomasi's scheme ("Good features to
//! track", 1994: translation to follow, affine against the first appearance to stay on the
//! point), by inverse-compositional Gauss-Newton (Baker and Matthews, 2004), coarse to fine over
//! an image pyramid. The error stays the alignment's own, frame after frame, until the
//! appearance changes beyond what an affine warp explains (the robot has come much nearer, or
//! sees the surface from another side): then the track is re-anchored in the current frame
//! (that one alignment's error is kept, once, not every frame) or, when even that fails, lost.
//!
//! Photometry: each comparison is normalised (zero mean, the template's contrast), so a gain
//! change between frames does not move a track; the zero-normalised cross-correlation (ZNCC)
//! of the aligned patch decides whether the track still sees its feature.
//!
//! Coarse to fine over the image pyramid of `crate::pyramid`.

use glam::{DVec2, Vec2};
use thiserror::Error;

use crate::image::{ImageError, ImageView};
use crate::pyramid::Pyramid;

/// How tracks are followed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackSettings {
    /// Half the template's side: the template is `(2 h + 1)^2` elements at every level.
    pub half_window: usize,
    /// Pyramid levels (1 = the image only). A level halves the resolution and doubles the
    /// displacement a frame may bring beyond the prediction.
    pub levels: usize,
    /// Gauss-Newton iterations per level, at most.
    pub max_iterations: usize,
    /// An update smaller than this (level pixels) ends a level's iterations.
    pub convergence_px: f32,
    /// Below this ZNCC of the aligned patch with its template, the track is re-anchored.
    pub reanchor_zncc: f32,
    /// Below this ZNCC even after re-anchoring, the feature is lost.
    pub min_zncc: f32,
    /// The warp's scale (or its ratio of axes) beyond this factor re-anchors the track.
    pub max_scale_change: f32,
    /// Re-anchorings a track may take; at the next one it is lost. Each keeps one
    /// alignment's error for good: a feature that keeps changing (the floor near the robot)
    /// would otherwise drift as a chain of frame-to-frame steps does.
    pub max_reanchors: u32,
    /// The smallest eigenvalue of the template's structure tensor (mean squared gradient,
    /// grey levels^2 per pixel^2) a track needs: below it the patch is flat or a single edge,
    /// along which no alignment is defined.
    pub min_eigenvalue: f32,
}

impl Default for TrackSettings {
    fn default() -> Self {
        Self {
            half_window: 7,
            levels: 3,
            max_iterations: 20,
            convergence_px: 0.02,
            reanchor_zncc: 0.9,
            min_zncc: 0.8,
            max_scale_change: 1.25,
            max_reanchors: 3,
            min_eigenvalue: 4.0,
        }
    }
}

/// Most pyramid levels (a 2048-pixel image is 16 pixels wide at level 7).
pub const MAX_LEVELS: usize = 7;
/// Largest template half side.
pub const MAX_HALF_WINDOW: usize = 31;

#[derive(Clone, Debug, PartialEq, Error)]
pub enum TrackError {
    #[error("track settings: {0}")]
    Settings(String),
    #[error(transparent)]
    Image(#[from] ImageError),
    #[error("no tracks have been started")]
    NotStarted,
    #[error("no reference image has been set")]
    NoReference,
    #[error(
        "the frame is flat (grey levels spread {spread:.1}, at least {MIN_SPREAD_GREY} needed): \
         black, saturated or covered; the tracks wait for the next frame"
    )]
    FlatImage { spread: f32 },
}

/// The smallest standard deviation of a frame's grey levels the tracker follows tracks into;
/// below it (a black, saturated or covered frame) every alignment would fail and end every
/// track, so the frame is refused instead and the tracks wait.
pub const MIN_SPREAD_GREY: f32 = 2.0;

impl TrackSettings {
    pub fn validate(&self) -> Result<(), TrackError> {
        let bad = |m: String| Err(TrackError::Settings(m));
        if !(1..=MAX_HALF_WINDOW).contains(&self.half_window) {
            return bad(format!(
                "half_window = {} is outside 1 ..= {MAX_HALF_WINDOW}",
                self.half_window
            ));
        }
        if !(1..=MAX_LEVELS).contains(&self.levels) {
            return bad(format!(
                "levels = {} is outside 1 ..= {MAX_LEVELS}",
                self.levels
            ));
        }
        if self.max_iterations == 0 {
            return bad("max_iterations must be at least 1".into());
        }
        if !(self.convergence_px > 0.0) {
            return bad(format!(
                "convergence_px = {} must be > 0",
                self.convergence_px
            ));
        }
        if !(self.min_zncc > -1.0
            && self.min_zncc <= self.reanchor_zncc
            && self.reanchor_zncc < 1.0)
        {
            return bad(format!(
                "need -1 < min_zncc <= reanchor_zncc < 1, got {} and {}",
                self.min_zncc, self.reanchor_zncc
            ));
        }
        if !(self.max_scale_change > 1.0) {
            return bad(format!(
                "max_scale_change = {} must be > 1",
                self.max_scale_change
            ));
        }
        if !(self.min_eigenvalue >= 0.0) {
            return bad(format!(
                "min_eigenvalue = {} must be >= 0",
                self.min_eigenvalue
            ));
        }
        Ok(())
    }
}

/// Why a track ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Lost {
    /// Its window left the image.
    LeftImage,
    /// The aligned patch no longer looks like its template, even re-anchored.
    Appearance,
    /// The patch is flat or a single edge: no alignment is defined.
    Texture,
    /// The caller ended it (e.g. a geometric check found it wrong).
    Rejected,
}

/// Where a track is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrackState {
    Live,
    Lost(Lost),
}

/// One followed feature.
#[derive(Clone)]
pub struct Track {
    /// The caller's id (the teach id).
    pub id: u32,
    /// Where the feature is in the last frame tracked (continuous pixel).
    pub pixel: DVec2,
    pub state: TrackState,
    /// ZNCC of the last alignment.
    pub zncc: f32,
    /// How often the template was taken again from a later frame.
    pub reanchors: u32,
    /// Whether the templates are the reference image's (see [`FeatureTracker::recover`]):
    /// the track then measures where the reference's point is, with no error kept from an
    /// earlier anchor.
    pub in_reference: bool,
    /// The warp's linear part (template offsets to image offsets), row-major.
    linear: [f32; 4],
    /// Displacement over the last frame (the prediction of the next one), px.
    velocity: Vec2,
    /// One template per pyramid level.
    templates: Vec<Template>,
}

impl std::fmt::Debug for Track {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Track")
            .field("id", &self.id)
            .field("pixel", &self.pixel)
            .field("state", &self.state)
            .field("zncc", &self.zncc)
            .field("reanchors", &self.reanchors)
            .field("in_reference", &self.in_reference)
            .field("linear", &self.linear)
            .finish_non_exhaustive()
    }
}

impl Track {
    pub fn is_live(&self) -> bool {
        self.state == TrackState::Live
    }
}

/// A feature's appearance at one pyramid level, with what inverse-compositional alignment
/// precomputes from it.
#[derive(Clone, Debug)]
struct Template {
    /// Zero-mean grey values, row-major over the window.
    values: Vec<f32>,
    /// Steepest-descent images: per element, the derivative of the template with respect to
    /// the six affine parameters `(du/du, dv/du, du/dv, dv/dv, du, dv)`.
    descent: Vec<[f32; 6]>,
    /// Inverse Gauss-Newton Hessians: the affine one (level 0) and the translation block.
    affine_inverse: [[f32; 6]; 6],
    translation_inverse: [[f32; 2]; 2],
    /// Root-mean-square of the zero-mean values.
    contrast: f32,
}

/// Follows features over a sequence of images of one size.
pub struct FeatureTracker {
    settings: TrackSettings,
    pyramid: Pyramid,
    /// The reference image's pyramid (the teach image), where lost tracks are taken back from.
    reference: Option<Pyramid>,
    /// The templates of one recovery attempt, kept between calls.
    spare: Vec<Template>,
    tracks: Vec<Track>,
    /// The warped patch of one alignment.
    patch: Vec<f32>,
    size: Option<(u32, u32)>,
}

/// What one alignment found.
#[derive(Clone, Copy)]
enum Aligned {
    /// The warp (linear part, translation at level 0), the final ZNCC, and whether the image
    /// level's iterations converged.
    Found([f32; 4], Vec2, f32, bool),
    LeftImage,
    Diverged,
}

impl FeatureTracker {
    pub fn new(settings: TrackSettings) -> Result<Self, TrackError> {
        settings.validate()?;
        Ok(Self {
            settings,
            pyramid: Pyramid::default(),
            reference: None,
            spare: blank_templates(&settings),
            tracks: Vec::new(),
            patch: vec![0.0; (2 * settings.half_window + 1).pow(2)],
            size: None,
        })
    }

    pub fn settings(&self) -> &TrackSettings {
        &self.settings
    }

    /// Starts one track per seed `(id, pixel)` in `image` (the anchor: the initial image),
    /// replacing any earlier tracks. A seed too near the border, or on a patch with too little
    /// texture, starts lost. Returns how many started live.
    pub fn start(
        &mut self,
        image: &ImageView<'_>,
        seeds: impl IntoIterator<Item = (u32, DVec2)>,
    ) -> Result<usize, TrackError> {
        self.size = Some((image.width(), image.height()));
        self.pyramid.build(image, self.settings.levels);
        self.tracks.clear();
        for (id, pixel) in seeds {
            let mut track = Track {
                id,
                pixel,
                state: TrackState::Live,
                zncc: 1.0,
                reanchors: 0,
                in_reference: false,
                linear: [1.0, 0.0, 0.0, 1.0],
                velocity: Vec2::ZERO,
                templates: blank_templates(&self.settings),
            };
            if !pixel.is_finite() {
                track.state = TrackState::Lost(Lost::LeftImage);
            } else if let Err(lost) = self.anchor(&mut track) {
                track.state = TrackState::Lost(lost);
            }
            self.tracks.push(track);
        }
        Ok(self.live().count())
    }

    /// Follows every live track into `image`, which must have the anchor's size. Returns how
    /// many are still live.
    pub fn track(&mut self, image: &ImageView<'_>) -> Result<usize, TrackError> {
        let (w, h) = self.size.ok_or(TrackError::NotStarted)?;
        image.expect_size(w, h)?;
        self.pyramid.build(image, self.settings.levels);
        // The smallest level stands for the frame: a few thousand elements.
        let coarse = &self.pyramid.levels[self.settings.levels - 1].data;
        let n = coarse.len() as f32;
        let mean = coarse.iter().sum::<f32>() / n;
        let spread = (coarse.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / n).sqrt();
        if !(spread >= MIN_SPREAD_GREY) {
            return Err(TrackError::FlatImage { spread });
        }
        let mut tracks = std::mem::take(&mut self.tracks);
        for track in tracks.iter_mut().filter(|t| t.is_live()) {
            self.follow(track);
        }
        self.tracks = tracks;
        Ok(self.live().count())
    }

    /// Ends every track (a new start follows).
    pub fn clear(&mut self) {
        self.tracks.clear();
    }

    /// Every track started, live or lost, in start order.
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    pub fn live(&self) -> impl Iterator<Item = &Track> {
        self.tracks.iter().filter(|t| t.is_live())
    }

    /// Ends the track of `id` (the caller found it wrong); `false` if none is live.
    pub fn reject(&mut self, id: u32) -> bool {
        match self.tracks.iter_mut().find(|t| t.id == id && t.is_live()) {
            Some(t) => {
                t.state = TrackState::Lost(Lost::Rejected);
                true
            }
            None => false,
        }
    }

    /// Sets the reference image that [`FeatureTracker::recover`] takes templates from (the
    /// teach image), of the tracks' image size.
    pub fn set_reference(&mut self, image: &ImageView<'_>) -> Result<(), TrackError> {
        if let Some((w, h)) = self.size {
            image.expect_size(w, h)?;
        }
        let mut reference = self.reference.take().unwrap_or_default();
        reference.build(image, self.settings.levels);
        self.reference = Some(reference);
        Ok(())
    }

    /// Tries to anchor the track of `id` in the reference image, after the last frame
    /// tracked: the template cut at `reference_pixel` of the reference image is aligned with
    /// the last frame from `predicted` with the warp `linear` (reference offsets to image
    /// offsets). The track takes it, and is live from there, when the alignment converges
    /// within `max_offset_px` of `predicted`, with a ZNCC of at least `reanchor_zncc` and a
    /// warp within `max_scale_change`: so a lost track comes back, and a live one sheds the
    /// error its earlier anchors kept. Returns whether it did; a rejected track stays lost.
    pub fn recover(
        &mut self,
        id: u32,
        reference_pixel: DVec2,
        predicted: DVec2,
        linear: [f32; 4],
        max_offset_px: f64,
    ) -> Result<bool, TrackError> {
        let reference = self.reference.as_ref().ok_or(TrackError::NoReference)?;
        let Some(index) = self.tracks.iter().position(|t| t.id == id) else {
            return Ok(false);
        };
        if self.tracks[index].state == TrackState::Lost(Lost::Rejected)
            || !(reference_pixel.is_finite() && predicted.is_finite())
        {
            return Ok(false);
        }
        let s = self.settings;
        let mut spare = std::mem::take(&mut self.spare);
        let accepted = cut(reference, &s, reference_pixel.as_vec2(), &mut spare).is_ok()
            && match align(
                &self.pyramid,
                &s,
                &mut self.patch,
                &spare,
                linear,
                predicted.as_vec2(),
                s.levels - 1,
            ) {
                Aligned::Found(linear, at, zncc, true) => {
                    let ok = zncc >= s.reanchor_zncc
                        && scale_within(linear, s.max_scale_change)
                        && at.as_dvec2().distance(predicted) <= max_offset_px;
                    if ok {
                        let track = &mut self.tracks[index];
                        if !track.is_live() {
                            track.velocity = Vec2::ZERO;
                        }
                        std::mem::swap(&mut track.templates, &mut spare);
                        track.state = TrackState::Live;
                        track.pixel = at.as_dvec2();
                        track.linear = linear;
                        track.zncc = zncc;
                        track.reanchors = 0;
                        track.in_reference = true;
                    }
                    ok
                }
                _ => false,
            };
        self.spare = spare;
        Ok(accepted)
    }

    fn follow(&mut self, track: &mut Track) {
        let s = self.settings;
        let before = track.pixel.as_vec2();
        let predicted = before + track.velocity;
        // The image level alone first: from a good prediction (smooth motion) it converges in a
        // few iterations; the pyramid only when it does not (a jump, a fast turn).
        let found = match self.align(&track.templates, track.linear, predicted, 0) {
            direct @ Aligned::Found(_, _, zncc, true) if zncc >= s.reanchor_zncc => direct,
            _ => self.align(&track.templates, track.linear, predicted, s.levels - 1),
        };
        let (linear, at, zncc) = match found {
            Aligned::Found(linear, at, zncc, _) => (linear, at, zncc),
            Aligned::LeftImage => {
                track.state = TrackState::Lost(Lost::LeftImage);
                return;
            }
            Aligned::Diverged => {
                track.state = TrackState::Lost(Lost::Appearance);
                return;
            }
        };
        if !(zncc >= s.min_zncc) {
            track.state = TrackState::Lost(Lost::Appearance);
            track.zncc = zncc;
            return;
        }
        track.linear = linear;
        track.velocity = at - before;
        track.pixel = at.as_dvec2();
        track.zncc = zncc;
        if zncc < s.reanchor_zncc || !scale_within(linear, s.max_scale_change) {
            // The feature now looks different from its template: take it again from here.
            if track.reanchors == s.max_reanchors {
                track.state = TrackState::Lost(Lost::Appearance);
                return;
            }
            // The templates are about to be the current frame's, not the reference's.
            track.in_reference = false;
            if let Err(lost) = self.anchor(track) {
                track.state = TrackState::Lost(lost);
                return;
            }
            track.linear = [1.0, 0.0, 0.0, 1.0];
            track.reanchors += 1;
        }
    }

    /// Cuts the templates of `track` at its pixel from the current pyramid.
    fn anchor(&self, track: &mut Track) -> Result<(), Lost> {
        cut(
            &self.pyramid,
            &self.settings,
            track.pixel.as_vec2(),
            &mut track.templates,
        )
    }

    /// Aligns the templates of `track` with the current pyramid, coarse to fine from level
    /// `coarsest`, from the warp `(linear, at)`: the translation alone at the reduced levels
    /// (their windows cover more of the scene, where an affine warp fits less well), the full
    /// affine warp at the image's.
    fn align(
        &mut self,
        templates: &[Template],
        linear: [f32; 4],
        at: Vec2,
        coarsest: usize,
    ) -> Aligned {
        align(
            &self.pyramid,
            &self.settings,
            &mut self.patch,
            templates,
            linear,
            at,
            coarsest,
        )
    }
}

/// Templates of the settings' window at each level, zero until cut.
fn blank_templates(settings: &TrackSettings) -> Vec<Template> {
    let n = (2 * settings.half_window + 1).pow(2);
    (0..settings.levels)
        .map(|_| Template {
            values: vec![0.0; n],
            descent: vec![[0.0; 6]; n],
            affine_inverse: [[0.0; 6]; 6],
            translation_inverse: [[0.0; 2]; 2],
            contrast: 0.0,
        })
        .collect()
}

/// Cuts `templates` at `pixel` from `pyramid`, with what alignment precomputes from them.
fn cut(
    pyramid: &Pyramid,
    settings: &TrackSettings,
    pixel: Vec2,
    templates: &mut [Template],
) -> Result<(), Lost> {
    let hw = settings.half_window as isize;
    let side = 2 * hw + 1;
    for (l, (plane, t)) in pyramid.levels.iter().zip(templates).enumerate() {
        let scale = (1u32 << l) as f32;
        let c = pixel / scale;
        if !plane.contains(c.x, c.y, hw as f32 + 1.0) {
            return Err(Lost::LeftImage);
        }
        let mut sum = 0.0;
        let (mut gxx, mut gxy, mut gyy) = (0.0f64, 0.0f64, 0.0f64);
        let mut k = 0;
        for v in -hw..=hw {
            for u in -hw..=hw {
                let (x, y) = (c.x + u as f32, c.y + v as f32);
                let value = plane.sample(x, y);
                let gx = 0.5 * (plane.sample(x + 1.0, y) - plane.sample(x - 1.0, y));
                let gy = 0.5 * (plane.sample(x, y + 1.0) - plane.sample(x, y - 1.0));
                let (uf, vf) = (u as f32, v as f32);
                t.values[k] = value;
                t.descent[k] = [gx * uf, gy * uf, gx * vf, gy * vf, gx, gy];
                sum += value;
                gxx += f64::from(gx * gx);
                gxy += f64::from(gx * gy);
                gyy += f64::from(gy * gy);
                k += 1;
            }
        }
        let n = (side * side) as f32;
        let mean = sum / n;
        let mut energy = 0.0;
        for value in &mut t.values {
            *value -= mean;
            energy += *value * *value;
        }
        t.contrast = (energy / n).sqrt();
        // The residual is compared after removing its mean and scaling its contrast to
        // the template's: the descent images must not move either, or Gauss-Newton
        // overestimates the curvature and creeps (the linear part most). Remove each one's
        // mean, then its component along the (zero-mean) template.
        if energy > 0.0 {
            for r in 0..6 {
                let mean_r = t.descent.iter().map(|d| d[r]).sum::<f32>() / n;
                let along = t
                    .descent
                    .iter()
                    .zip(&t.values)
                    .map(|(d, v)| (d[r] - mean_r) * v)
                    .sum::<f32>()
                    / energy;
                for (d, v) in t.descent.iter_mut().zip(&t.values) {
                    d[r] -= mean_r + along * v;
                }
            }
        }
        // Shi-Tomasi: the structure tensor's smaller eigenvalue, per element.
        let (a, b, d) = (gxx / n as f64, gxy / n as f64, gyy / n as f64);
        let min_eigen = 0.5 * (a + d - ((a - d).powi(2) + 4.0 * b * b).sqrt());
        if l == 0 && min_eigen < f64::from(settings.min_eigenvalue) {
            return Err(Lost::Texture);
        }
        let mut hessian = nalgebra::Matrix6::<f64>::zeros();
        for sd in &t.descent {
            for r in 0..6 {
                for q in r..6 {
                    hessian[(r, q)] += f64::from(sd[r] * sd[q]);
                }
            }
        }
        for r in 0..6 {
            for q in 0..r {
                hessian[(r, q)] = hessian[(q, r)];
            }
        }
        let translation = nalgebra::Matrix2::new(
            hessian[(4, 4)],
            hessian[(4, 5)],
            hessian[(5, 4)],
            hessian[(5, 5)],
        );
        let (Some(affine), Some(trans)) = (hessian.try_inverse(), translation.try_inverse()) else {
            return Err(Lost::Texture);
        };
        for r in 0..6 {
            for q in 0..6 {
                t.affine_inverse[r][q] = affine[(r, q)] as f32;
            }
        }
        for r in 0..2 {
            for q in 0..2 {
                t.translation_inverse[r][q] = trans[(r, q)] as f32;
            }
        }
    }
    Ok(())
}

/// Aligns `templates` with `pyramid` (see [`FeatureTracker::align`]); `patch` holds the warped
/// window.
fn align(
    pyramid: &Pyramid,
    settings: &TrackSettings,
    patch: &mut [f32],
    templates: &[Template],
    linear: [f32; 4],
    at: Vec2,
    coarsest: usize,
) -> Aligned {
    let s = *settings;
    let hw = s.half_window as isize;
    let mut m = [linear[0], linear[1], at.x, linear[2], linear[3], at.y];
    let mut zncc = 0.0;
    let mut converged = false;
    for l in (0..=coarsest).rev() {
        let plane = &pyramid.levels[l];
        let t = &templates[l];
        let scale = (1u32 << l) as f32;
        m[2] /= scale;
        m[5] /= scale;
        let affine = l == 0;
        for iteration in 0..=s.max_iterations {
            // A warp that shrinks or stretches the window far beyond what re-anchoring
            // allows has diverged.
            if !scale_within([m[0], m[1], m[3], m[4]], 2.0 * s.max_scale_change) {
                return Aligned::Diverged;
            }
            // Every element of the window stays inside while its corners do.
            let reach = (hw as f32) * (m[0].abs() + m[1].abs()).max(m[3].abs() + m[4].abs()) + 1.0;
            if !(m.iter().all(|v| v.is_finite()) && plane.contains(m[2], m[5], reach)) {
                return Aligned::LeftImage;
            }
            // The warped patch and its mean and contrast.
            let mut k = 0;
            let mut sum = 0.0;
            for v in -hw..=hw {
                for u in -hw..=hw {
                    let (uf, vf) = (u as f32, v as f32);
                    let x = m[0] * uf + m[1] * vf + m[2];
                    let y = m[3] * uf + m[4] * vf + m[5];
                    let value = plane.sample(x, y);
                    patch[k] = value;
                    sum += value;
                    k += 1;
                }
            }
            let n = k as f32;
            let mean = sum / n;
            let mut energy = 0.0;
            let mut cross = 0.0;
            for (p, tv) in patch.iter_mut().zip(&t.values) {
                *p -= mean;
                energy += *p * *p;
                cross += *p * tv;
            }
            let contrast = (energy / n).sqrt();
            zncc = if contrast > 0.0 && t.contrast > 0.0 {
                cross / (n * contrast * t.contrast)
            } else {
                0.0
            };
            if iteration == s.max_iterations || contrast <= 0.0 {
                break;
            }
            let gain = t.contrast / contrast;
            let mut b = [0.0f32; 6];
            for ((p, tv), sd) in patch.iter().zip(&t.values).zip(&t.descent) {
                let e = gain * p - tv;
                for r in 0..6 {
                    b[r] += sd[r] * e;
                }
            }
            // The update of the template's warp, composed inversely into the image's.
            let dp = if affine {
                let h = &t.affine_inverse;
                let mut dp = [0.0f32; 6];
                for r in 0..6 {
                    dp[r] = (0..6).map(|q| h[r][q] * b[q]).sum();
                }
                dp
            } else {
                let h = &t.translation_inverse;
                [
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    h[0][0] * b[4] + h[0][1] * b[5],
                    h[1][0] * b[4] + h[1][1] * b[5],
                ]
            };
            let Some(inverse) =
                invert_affine([1.0 + dp[0], dp[2], dp[4], dp[1], 1.0 + dp[3], dp[5]])
            else {
                return Aligned::LeftImage;
            };
            m = compose(m, inverse);

            let step = (dp[4] * dp[4] + dp[5] * dp[5]).sqrt()
                + hw as f32 * dp[..4].iter().map(|d| d.abs()).sum::<f32>();
            // The ZNCC is that of the warp before this last update: below
            // `convergence_px` apart, close enough to decide on.
            if step < s.convergence_px {
                converged = l == 0;
                break;
            }
        }
        m[2] *= scale;
        m[5] *= scale;
    }
    Aligned::Found(
        [m[0], m[1], m[3], m[4]],
        Vec2::new(m[2], m[5]),
        zncc,
        converged,
    )
}

/// `a` after `b` for affine maps stored row-major as `[a11, a12, tx, a21, a22, ty]`.
fn compose(a: [f32; 6], b: [f32; 6]) -> [f32; 6] {
    [
        a[0] * b[0] + a[1] * b[3],
        a[0] * b[1] + a[1] * b[4],
        a[0] * b[2] + a[1] * b[5] + a[2],
        a[3] * b[0] + a[4] * b[3],
        a[3] * b[1] + a[4] * b[4],
        a[3] * b[2] + a[4] * b[5] + a[5],
    ]
}

fn invert_affine(m: [f32; 6]) -> Option<[f32; 6]> {
    let det = m[0] * m[4] - m[1] * m[3];
    if !(det.abs() > 1e-6) {
        return None;
    }
    let (a, b, c, d) = (m[4] / det, -m[1] / det, -m[3] / det, m[0] / det);
    Some([a, b, -(a * m[2] + b * m[5]), c, d, -(c * m[2] + d * m[5])])
}

/// Whether the linear part's singular values both stay within `1/k ..= k`.
pub(crate) fn scale_within(l: [f32; 4], k: f32) -> bool {
    // Singular values of [[a, b], [c, d]] from the invariants of A^T A.
    let (a, b, c, d) = (l[0], l[1], l[2], l[3]);
    let s = a * a + b * b + c * c + d * d;
    let det = (a * d - b * c).abs();
    let root = (s * s - 4.0 * det * det).max(0.0).sqrt();
    let largest = ((s + root) * 0.5).sqrt();
    let smallest = ((s - root) * 0.5).max(0.0).sqrt();
    largest <= k && smallest >= 1.0 / k
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::Image;

    /// A smooth, rich pattern: a sum of oriented waves, shifted by `(dx, dy)` and seen through
    /// the linear map `a` about `centre` (image pixel `p` shows the pattern at `a^-1 (p - c) + c - d`).
    fn pattern(w: u32, h: u32, d: Vec2, a: [f32; 4], centre: Vec2) -> Image {
        let mut image = Image::new(w, h).unwrap();
        let det = a[0] * a[3] - a[1] * a[2];
        let inv = [a[3] / det, -a[1] / det, -a[2] / det, a[0] / det];
        let waves = [
            (0.11f32, 0.05f32, 0.0f32, 30.0f32),
            (-0.06, 0.13, 1.0, 25.0),
            (0.23, -0.17, 2.0, 15.0),
            (0.31, 0.27, 0.5, 10.0),
        ];
        let mut view = image.view_mut();
        for j in 0..h {
            let row = view.row_mut(j);
            for i in 0..w {
                let p = Vec2::new(i as f32, j as f32) - centre;
                let q = Vec2::new(inv[0] * p.x + inv[1] * p.y, inv[2] * p.x + inv[3] * p.y)
                    + centre
                    - d;
                let v: f32 = waves
                    .iter()
                    .map(|&(kx, ky, ph, amp)| amp * (kx * q.x + ky * q.y + ph).sin())
                    .sum();
                row[i as usize] = (128.0 + v).round().clamp(0.0, 255.0) as u8;
            }
        }
        image
    }

    const ID: [f32; 4] = [1.0, 0.0, 0.0, 1.0];

    fn seeds() -> Vec<(u32, DVec2)> {
        (0..5)
            .flat_map(|j| {
                (0..5).map(move |i| {
                    (
                        j * 5 + i,
                        DVec2::new(60.0 + 30.0 * i as f64, 50.0 + 25.0 * j as f64),
                    )
                })
            })
            .collect()
    }

    #[test]
    fn the_same_image_keeps_every_track_in_place() {
        let image = pattern(240, 200, Vec2::ZERO, ID, Vec2::ZERO);
        let mut t = FeatureTracker::new(TrackSettings::default()).unwrap();
        // A few seeds sit where the waves cancel (too little texture): they start lost.
        let started = t.start(&image.view(), seeds()).unwrap();
        assert!(started >= 20, "{started}");
        assert_eq!(t.track(&image.view()).unwrap(), started);
        for track in t.live() {
            let seed = seeds()[track.id as usize].1;
            assert!((track.pixel - seed).length() < 1e-3, "{track:?}");
            assert!(
                track
                    .linear
                    .iter()
                    .zip(ID)
                    .all(|(a, b)| (a - b).abs() < 1e-3),
                "{track:?}"
            );
            assert_eq!(track.reanchors, 0);
        }
    }

    #[test]
    fn a_shift_a_rotation_and_a_scale_are_followed_to_a_tenth_of_a_pixel() {
        let image = pattern(240, 200, Vec2::ZERO, ID, Vec2::ZERO);
        let mut t = FeatureTracker::new(TrackSettings::default()).unwrap();
        t.start(&image.view(), seeds()).unwrap();
        let d = Vec2::new(2.3, -1.7);
        let (c, s) = (0.03f32.cos(), 0.03f32.sin());
        let centre = Vec2::new(120.0, 100.0);
        let a = [c * 1.02, -s * 1.02, s * 1.02, c * 1.02];
        let moved = pattern(240, 200, d, a, centre);
        t.track(&moved.view()).unwrap();
        for track in t
            .tracks()
            .iter()
            .filter(|t| t.state != TrackState::Lost(Lost::Texture))
        {
            let seed = seeds()[track.id as usize].1.as_vec2();
            // The pattern's point at `seed` is shown at a (seed + d - c) + c.
            let q = seed + d - centre;
            let truth = Vec2::new(a[0] * q.x + a[1] * q.y, a[2] * q.x + a[3] * q.y) + centre;
            assert!(track.is_live(), "{track:?}");
            let err = (track.pixel.as_vec2() - truth).length();
            // A 2 % zoom and a 1.7 deg turn in one frame (more than a run's frame brings). Up to
            // ~0.07 px even fully converged: in a 15-px window these smooth waves fix the
            // warp's linear part only loosely (rendered drives track to 0.065 px median).
            assert!(err < 0.1, "{err} {track:?} vs {truth}");
            // The linear part converges more slowly than the position, which is what counts.
            assert!(
                track
                    .linear
                    .iter()
                    .zip(a)
                    .all(|(x, y)| (x - y).abs() < 0.03),
                "{track:?}"
            );
        }
    }

    /// The tracks start in one image and follow into a shifted one; the reference image is
    /// the pattern shifted another way, so its templates are not the tracks' own. Taken back
    /// there, each track lands where its reference point is in the frame (a lost one from a
    /// wrong last position); a wrong prediction (beyond the offset allowed) leaves a lost track
    /// lost; a rejected track and a tracker with no reference image are refused.
    #[test]
    fn lost_and_live_tracks_are_taken_back_from_the_reference_image() {
        let start = pattern(240, 200, Vec2::ZERO, ID, Vec2::ZERO);
        let r = Vec2::new(-2.4, 1.9);
        let reference = pattern(240, 200, r, ID, Vec2::ZERO);
        let d = Vec2::new(4.6, -3.1);
        let frame = pattern(240, 200, d, ID, Vec2::ZERO);
        let mut t = FeatureTracker::new(TrackSettings::default()).unwrap();
        t.start(&start.view(), seeds()).unwrap();
        t.track(&frame.view()).unwrap();
        assert!(matches!(
            t.recover(0, DVec2::new(60.0, 50.0), DVec2::new(60.0, 50.0), ID, 3.0),
            Err(TrackError::NoReference)
        ));
        t.set_reference(&reference.view()).unwrap();
        let live: Vec<u32> = t.live().map(|t| t.id).collect();
        assert!(live.len() >= 20);
        // Three lost ones (one with a wrong last position, one for a wrong prediction), one
        // rejected, the rest live.
        let (lost, far, rejected) = (live[0], live[1], live[2]);
        for id in [lost, far] {
            let track = t.tracks.iter_mut().find(|t| t.id == id).unwrap();
            track.state = TrackState::Lost(Lost::Appearance);
            track.pixel += DVec2::new(7.0, -5.0);
        }
        assert!(t.reject(rejected));
        // A point at `q` in the reference is the pattern's `q - r`, at `q - r + d` in the frame.
        let seed = |id: u32| seeds()[id as usize].1;
        let shift = (d - r).as_dvec2();
        for &id in &live {
            if id == far {
                // Predicted 6 px off, 3 px allowed.
                let predicted = seed(id) + shift + DVec2::new(6.0, 0.0);
                assert!(!t.recover(id, seed(id), predicted, ID, 3.0).unwrap());
                continue;
            }
            // Predicted 1.5 px off: the alignment finds the point.
            let predicted = seed(id) + shift + DVec2::new(1.0, -1.1);
            let taken = t.recover(id, seed(id), predicted, ID, 3.0).unwrap();
            assert_eq!(taken, id != rejected, "track {id}");
        }
        for track in t.tracks().iter().filter(|t| live.contains(&t.id)) {
            match track.id {
                id if id == rejected => {
                    assert_eq!(track.state, TrackState::Lost(Lost::Rejected))
                }
                id if id == far => {
                    assert_eq!(track.state, TrackState::Lost(Lost::Appearance));
                    assert!(!track.in_reference);
                }
                id => {
                    assert!(track.is_live() && track.in_reference, "{track:?}");
                    assert_eq!(track.reanchors, 0);
                    // As in the test above: these smooth waves fix the warp loosely (~0.06 px).
                    let err = (track.pixel - (seed(id) + shift)).length();
                    assert!(err < 0.1, "{err} {track:?}");
                }
            }
        }
        // The templates are the reference's: a frame shifted as the reference is puts every
        // recovered track back on its reference pixel.
        assert_eq!(t.track(&reference.view()).unwrap(), live.len() - 2);
        for track in t.live() {
            let err = (track.pixel - seed(track.id)).length();
            assert!(err < 0.1, "{err} {track:?}");
        }
        // A reference of another size is refused.
        let small = Image::new(120, 100).unwrap();
        assert!(t.set_reference(&small.view()).is_err());
    }
}
