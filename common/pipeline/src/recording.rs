//! Recorded image sequences: what a simulated run writes with `images.record` (or
//! `trifocal-servo run --record-images`), and what a replay plays (`images.replay`,
//! `trifocal-servo replay FOLDER`). A recording is a folder of
//!
//! - `frames.csv`: one row per frame, `file,time_s[,x_m,y_m,phi_deg]`: the image (relative to
//!   the folder), its capture time since frame 0, s, and, when known, the ground-truth pose of
//!   the robot at the exposure (target frame, m and deg); lines starting with `#` are comments;
//! - the images, 8-bit PNG (grey or colour, read as grey);
//! - `teach/`: the teach directory of the run ([`crate::teach`]), its target image;
//! - `scenario.toml`: the scenario of the run that recorded it (timing, control, ...).
//!
//! A folder of `*.png` with no `frames.csv` plays its images in name order, one per
//! `timing.period_s`, with no ground truth.

use std::io::Write;
use std::path::{Path, PathBuf};

use thiserror::Error;
use trifocal_geometry::camera::Calibration;
use trifocal_geometry::tensor::PlanarPose;
use trifocal_vision::image::{Image, ImageView};
use trifocal_vision::png::{read_png, write_png};

use crate::teach::{Teach, TeachError};

/// The frame list of a recording.
pub const FRAMES_FILE: &str = "frames.csv";
/// A recording's teach directory.
pub const TEACH_DIR: &str = "teach";
/// The scenario of the run that recorded it.
pub const SCENARIO_FILE: &str = "scenario.toml";

const HEADER: &str = "file,time_s,x_m,y_m,phi_deg";

#[derive(Debug, Error)]
pub enum RecordingError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: {message}", path.display())]
    Format { path: PathBuf, message: String },
    #[error(transparent)]
    Image(#[from] trifocal_vision::png::PngError),
    #[error(transparent)]
    Teach(#[from] TeachError),
    #[error(
        "{}: frame {seq} is {got:?} px, the camera's calibration is for {want:?} px",
        path.display()
    )]
    Size {
        path: PathBuf,
        seq: u64,
        got: (u32, u32),
        want: (u32, u32),
    },
    #[error(
        "{}: the recording has {frames} frames and the run asks for frame {seq}: shorten the \
         run (t_end_s) or record longer",
        dir.display()
    )]
    Ended {
        dir: PathBuf,
        frames: usize,
        seq: u64,
    },
}

/// One frame of a recording.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedFrame {
    pub file: PathBuf,
    /// Capture time since frame 0, s (`None`: a folder of images without `frames.csv`).
    pub time_s: Option<f64>,
    /// The robot's pose at the exposure, when the recording knows it (phi in radians).
    pub pose: Option<PlanarPose>,
}

/// A recorded image sequence, opened for playing.
#[derive(Clone, Debug)]
pub struct Recording {
    pub dir: PathBuf,
    pub frames: Vec<RecordedFrame>,
}

impl Recording {
    /// Opens `dir`: its `frames.csv`, or its `*.png` in name order. Checks that every image
    /// exists and that the poses are given for every frame or for none.
    pub fn open(dir: &Path) -> Result<Recording, RecordingError> {
        let list = dir.join(FRAMES_FILE);
        let frames = if list.is_file() {
            read_frames(&list, dir)?
        } else {
            let entries = std::fs::read_dir(dir).map_err(|source| RecordingError::Io {
                path: dir.to_path_buf(),
                source,
            })?;
            let mut files: Vec<PathBuf> = entries
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    p.is_file() && p.extension().is_some_and(|e| e.eq_ignore_ascii_case("png"))
                })
                .collect();
            // In name order as a person reads it: frame2.png before frame10.png.
            files.sort_by_cached_key(|p| natural_key(&p.to_string_lossy()));
            files
                .into_iter()
                .map(|file| RecordedFrame {
                    file,
                    time_s: None,
                    pose: None,
                })
                .collect()
        };
        if frames.is_empty() {
            return Err(RecordingError::Format {
                path: dir.to_path_buf(),
                message: format!("no frames: neither {FRAMES_FILE} nor *.png images here"),
            });
        }
        Ok(Recording {
            dir: dir.to_path_buf(),
            frames,
        })
    }

    /// The ground-truth poses of every frame, when the recording has them.
    pub fn poses(&self) -> Option<Vec<PlanarPose>> {
        self.frames.iter().map(|f| f.pose).collect()
    }

    /// The recording's teach directory, if it has one.
    pub fn teach_dir(&self) -> Option<PathBuf> {
        let d = self.dir.join(TEACH_DIR);
        d.join(crate::teach::TEACH_FILE).is_file().then_some(d)
    }

    /// The period the frames were taken at (median of the time steps), when they have times.
    pub fn period_s(&self) -> Option<f64> {
        let times: Option<Vec<f64>> = self.frames.iter().map(|f| f.time_s).collect();
        let times = times?;
        let mut steps: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
        if steps.is_empty() {
            return None;
        }
        steps.sort_by(f64::total_cmp);
        Some(steps[steps.len() / 2])
    }

    /// How many of the time steps differ from the period by more than 10 % (dropped frames,
    /// jitter): a replay takes every frame as one period after the last.
    pub fn uneven_steps(&self, period_s: f64) -> usize {
        let times: Vec<f64> = self.frames.iter().filter_map(|f| f.time_s).collect();
        times
            .windows(2)
            .filter(|w| ((w[1] - w[0]) - period_s).abs() > 0.1 * period_s)
            .count()
    }

    /// Reads frame `seq` into `image` (of the camera's size).
    pub fn read(&self, seq: u64, image: &mut Image) -> Result<(), RecordingError> {
        let frame = self
            .frames
            .get(seq as usize)
            .ok_or_else(|| RecordingError::Ended {
                dir: self.dir.clone(),
                frames: self.frames.len(),
                seq,
            })?;
        let read = read_png(&frame.file)?;
        let got = (read.width(), read.height());
        let want = (image.width(), image.height());
        if got != want {
            return Err(RecordingError::Size {
                path: frame.file.clone(),
                seq,
                got,
                want,
            });
        }
        *image = read;
        Ok(())
    }
}

/// A file name split into text and numbers, so that numbers sort by value.
fn natural_key(name: &str) -> Vec<(String, u128)> {
    let mut key = Vec::new();
    let mut text = String::new();
    let mut digits = String::new();
    for c in name.chars() {
        if c.is_ascii_digit() {
            digits.push(c);
        } else {
            if !digits.is_empty() {
                key.push((
                    std::mem::take(&mut text),
                    digits.parse().unwrap_or(u128::MAX),
                ));
                digits.clear();
            }
            text.push(c);
        }
    }
    key.push((text, digits.parse().unwrap_or(0)));
    key
}

fn read_frames(list: &Path, dir: &Path) -> Result<Vec<RecordedFrame>, RecordingError> {
    let text = std::fs::read_to_string(list).map_err(|source| RecordingError::Io {
        path: list.to_path_buf(),
        source,
    })?;
    let mut frames = Vec::new();
    let mut header_seen = false;
    // The header's columns, when there is one: every row has as many.
    let mut columns: Option<usize> = None;
    let mut last_time = f64::NEG_INFINITY;
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let bad = |message: String| RecordingError::Format {
            path: list.to_path_buf(),
            message: format!("line {}: {message}", n + 1),
        };
        if !header_seen {
            header_seen = true;
            let given: Vec<&str> = line.split(',').map(str::trim).collect();
            if given[0] == "file" {
                let known: Vec<&str> = HEADER.split(',').collect();
                if given.len() != 2 && given.len() != 5 || given[..] != known[..given.len()] {
                    return Err(bad(format!(
                        "the header must be `file,time_s` or `{HEADER}`, got `{line}`"
                    )));
                }
                columns = Some(given.len());
                continue;
            }
        }
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if let Some(n) = columns
            && cells.len() != n
        {
            return Err(bad(format!("{} columns, the header has {n}", cells.len())));
        }
        if cells.len() != 2 && cells.len() != 5 {
            return Err(bad(format!(
                "{} columns, expected 2 (file, time_s) or 5 (and x_m, y_m, phi_deg)",
                cells.len()
            )));
        }
        let number = |i: usize| -> Result<f64, RecordingError> {
            let v: f64 = cells[i]
                .parse()
                .map_err(|_| bad(format!("{:?} is not a number", cells[i])))?;
            if !v.is_finite() {
                return Err(bad(format!("{v} is not finite")));
            }
            Ok(v)
        };
        let time_s = number(1)?;
        if time_s <= last_time {
            return Err(bad(format!(
                "time_s = {time_s} does not come after the previous frame's {last_time}"
            )));
        }
        last_time = time_s;
        let pose = if cells.len() == 5 {
            Some(PlanarPose::new(
                number(2)?,
                number(3)?,
                number(4)?.to_radians(),
            ))
        } else {
            None
        };
        let file = dir.join(cells[0]);
        if !file.is_file() {
            return Err(bad(format!("{} does not exist", file.display())));
        }
        frames.push(RecordedFrame {
            file,
            time_s: Some(time_s),
            pose,
        });
    }
    let with_pose = frames.iter().filter(|f| f.pose.is_some()).count();
    if with_pose != 0 && with_pose != frames.len() {
        return Err(RecordingError::Format {
            path: list.to_path_buf(),
            message: format!(
                "{with_pose} of {} frames have a pose: give it for every frame or for none",
                frames.len()
            ),
        });
    }
    Ok(frames)
}

/// Writes a recording as a run goes: every row is flushed, so a run that dies leaves the
/// frames recorded so far.
pub struct Recorder {
    dir: PathBuf,
    list: std::fs::File,
}

impl Recorder {
    /// Creates the recording folder `dir` (the frames of an earlier recording there are
    /// replaced) and writes the scenario of the run into it.
    pub fn create(dir: &Path, scenario_toml: &str) -> Result<Recorder, RecordingError> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| RecordingError::Io { path, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        // An earlier recording's frames and teach directory would pass for this one's.
        for entry in std::fs::read_dir(dir).map_err(io(dir))?.flatten() {
            let path = entry.path();
            let name = entry.file_name().to_string_lossy().into_owned();
            let frame = name.len() == 10
                && name.ends_with(".png")
                && name[..6].bytes().all(|b| b.is_ascii_digit());
            if frame {
                std::fs::remove_file(&path).map_err(io(&path))?;
            } else if name == TEACH_DIR && path.is_dir() {
                std::fs::remove_dir_all(&path).map_err(io(&path))?;
            }
        }
        let path = dir.join(FRAMES_FILE);
        let mut list = std::fs::File::create(&path).map_err(io(&path))?;
        writeln!(
            list,
            "# trifocal-servo recording: one frame per row (src/recording.rs)\n{HEADER}"
        )
        .map_err(io(&path))?;
        let scenario = dir.join(SCENARIO_FILE);
        std::fs::write(&scenario, scenario_toml).map_err(io(&scenario))?;
        Ok(Recorder {
            dir: dir.to_path_buf(),
            list,
        })
    }

    /// The teach directory of the recording, from the teach image.
    pub fn teach(
        &self,
        image: &ImageView<'_>,
        calibration: &Calibration,
    ) -> Result<(), RecordingError> {
        let origin = self.dir.join(TEACH_DIR).join(crate::teach::TEACH_IMAGE);
        let teach = Teach::from_image(
            image.to_image(),
            calibration.clone(),
            "recorded by a simulated run at the target pose",
            &origin,
        )?;
        teach.write(&self.dir.join(TEACH_DIR))?;
        Ok(())
    }

    /// Frame `seq`, exposed at `time_s` from `pose`.
    pub fn frame(
        &mut self,
        seq: u64,
        time_s: f64,
        pose: PlanarPose,
        image: &ImageView<'_>,
    ) -> Result<(), RecordingError> {
        let name = format!("{seq:06}.png");
        write_png(image, &self.dir.join(&name))?;
        let path = self.dir.join(FRAMES_FILE);
        // Shortest round-trip formatting: a replay reads back the very poses.
        writeln!(
            self.list,
            "{name},{time_s},{},{},{}",
            pose.x,
            pose.y,
            pose.phi.to_degrees()
        )
        .and_then(|()| self.list.flush())
        .map_err(|source| RecordingError::Io { path, source })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_csv_rules_are_checked_with_the_line() {
        let dir = std::env::temp_dir().join(format!("tfs-recording-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let image = Image::new(8, 6).unwrap();
        for f in ["a.png", "b.png"] {
            write_png(&image.view(), &dir.join(f)).unwrap();
        }
        let list = dir.join(FRAMES_FILE);
        let expect = |text: &str, words: &str| {
            std::fs::write(&list, text).unwrap();
            let e = Recording::open(&dir).unwrap_err().to_string();
            assert!(e.contains(words), "{e}");
        };
        expect(
            "file,time_s\na.png,0\nb.png,0\n",
            "line 3: time_s = 0 does not come after",
        );
        expect("file,time_s\na.png,0\nc.png,1\n", "c.png does not exist");
        expect("file,time_s\na.png,x\n", "line 2: \"x\" is not a number");
        expect(
            "file,time_s,x_m,y_m,phi_deg\na.png,0,1,2,3\nb.png,1\n",
            "line 3: 2 columns, the header has 5",
        );
        expect("a.png,0,1,2,3\nb.png,1\n", "1 of 2 frames");
        expect("file,when\n", "the header must be");
        expect("a.png,0,NaN,1,2\n", "NaN is not finite");
        expect(
            "file,time_s\na.png,0,1,2,3\n",
            "5 columns, the header has 2",
        );

        std::fs::write(
            &list,
            "# c\nfile,time_s,x_m,y_m,phi_deg\na.png,0,1,2,90\nb.png,0.3,1,3,90\n",
        )
        .unwrap();
        let r = Recording::open(&dir).unwrap();
        let poses = r.poses().unwrap();
        assert_eq!(poses[1].y, 3.0);
        assert!((poses[0].phi - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
        assert!((r.period_s().unwrap() - 0.3).abs() < 1e-12);
        let mut wrong = Image::new(4, 4).unwrap();
        let e = r.read(0, &mut wrong).unwrap_err().to_string();
        assert!(e.contains("(8, 6)"), "{e}");
        let e = r.read(2, &mut wrong).unwrap_err().to_string();
        assert!(e.contains("has 2 frames"), "{e}");

        // No header: rows from the first line.
        std::fs::write(&list, "a.png,0\nb.png,0.5\n").unwrap();
        assert_eq!(Recording::open(&dir).unwrap().frames.len(), 2);

        // No list: the images in name order (numbers by value), no time, no pose.
        std::fs::remove_file(&list).unwrap();
        for f in ["f2.png", "f10.png"] {
            write_png(&image.view(), &dir.join(f)).unwrap();
        }
        let r = Recording::open(&dir).unwrap();
        let names: Vec<String> = r
            .frames
            .iter()
            .map(|f| f.file.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["a.png", "b.png", "f2.png", "f10.png"]);
        assert!(r.poses().is_none() && r.period_s().is_none());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
