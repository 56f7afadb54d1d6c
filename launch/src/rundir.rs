//! A run directory belongs to one run: every file in it belongs to the summary beside it.
//!
//! [`claim`] takes the directory for the run's life: an exclusive `flock` on the directory
//! itself (no lock file to go stale: the kernel drops the lock when the process ends, however
//! it ends), so a second run into a live one is refused; a directory an earlier run left is
//! emptied of that run's files first; a non-empty directory holding anything trifocal-servo does
//! not write, or nothing that shows a run wrote it, is refused, and nothing in it is touched.

use std::fs::File;
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

/// A run's hold on its directory, released when dropped (or when the process ends).
#[derive(Debug)]
pub struct RunDir {
    _lock: File,
}

/// Written by every claim: what shows a directory is a run's, besides the files a run writes.
/// `config/` and `logs/` alone are common names in any project: they are never removed from a
/// directory no run marked.
const MARKER: &str = ".trifocal-run";

/// The files any run of any version leaves, one of which marks a directory as a run's.
const EVIDENCE: &[&str] = &[MARKER, "summary.json", "steps.csv", "scenario.toml"];

/// What a run writes at the top of its directory. Directories: the services' logs, the iceoryx2
/// config, a recording (`--record-images`), a replay of `run.mcap`.
fn written_by_a_run(name: &str, is_dir: bool) -> bool {
    if is_dir {
        return matches!(name, "logs" | "config" | "recording" | "replay");
    }
    let ends = |prefix: &str, suffixes: &[&str]| {
        name.starts_with(prefix) && suffixes.iter().any(|s| name.ends_with(s))
    };
    let figure = name
        .rsplit_once('.')
        .is_some_and(|(stem, ext)| matches!(ext, "png" | "svg") && FIGURES.contains(&stem));
    matches!(
        name,
        MARKER
            | "summary.json"
            | "steps.csv"
            | "scenario.toml"
            | "run.mcap"
            | "recorded.txt"
            | "replay.json"
            | "replay.csv"
    ) || ends("latency_", &[".hgrm", ".hdr"])
        || ends("steady_", &[".txt"])
        || ends("sent_", &[".txt"])
        || figure
}

/// The plots of a run and the images of an image run (`*.png`, `*.svg`).
const FIGURES: &[&str] = &[
    "path",
    "pose",
    "velocities",
    "outputs",
    "image",
    "estimate",
    "image_target",
    "image_initial",
    "image_last",
    "tracks_initial",
    "tracks_last",
];

/// [`claim`] for a run that reads `input` (a replay's recording): refused when `input` is inside
/// `dir`, which the claim would empty.
pub fn claim_beside(dir: &Path, input: &Path) -> anyhow::Result<RunDir> {
    let resolve = |p: &Path| std::fs::canonicalize(p).or_else(|_| std::path::absolute(p));
    if let (Ok(d), Ok(i)) = (resolve(dir), resolve(input))
        && i.starts_with(&d)
    {
        bail!(
            "--out {} holds {}, which a run into it would replace: choose another --out",
            dir.display(),
            input.display()
        );
    }
    claim(dir)
}

/// Claims `dir` for one run: creates it if needed; refuses it when another run holds it, or
/// when it holds files no run writes; removes what an earlier run left in it.
pub fn claim(dir: &Path) -> anyhow::Result<RunDir> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let lock = File::open(dir).with_context(|| format!("cannot open {}", dir.display()))?;
    // SAFETY: a valid open descriptor; flock has no other preconditions.
    if unsafe { libc::flock(lock.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        let e = std::io::Error::last_os_error();
        if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
            bail!(
                "run directory {} is in use by another run (a live launcher holds it): wait \
                 for it to end or choose another --out",
                dir.display()
            );
        }
        return Err(e).with_context(|| format!("cannot lock {}", dir.display()));
    }
    let mut earlier: Vec<(PathBuf, bool)> = Vec::new();
    let mut foreign = Vec::new();
    let entries =
        std::fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))?;
    for entry in entries {
        let entry = entry.with_context(|| format!("cannot read {}", dir.display()))?;
        let is_dir = entry.file_type().is_ok_and(|t| t.is_dir());
        let name = entry.file_name().to_string_lossy().into_owned();
        if written_by_a_run(&name, is_dir) {
            earlier.push((entry.path(), is_dir));
        } else {
            foreign.push(name);
        }
    }
    if !foreign.is_empty() {
        foreign.sort();
        let shown = foreign.len().min(5);
        let more = match foreign.len() - shown {
            0 => String::new(),
            n => format!(" and {n} more"),
        };
        bail!(
            "{} is not empty and not a run directory: it holds {}{more}, which trifocal-servo \
             does not write; choose another --out (a run empties a run directory it reuses, \
             and deletes nothing else)",
            dir.display(),
            foreign[..shown].join(", ")
        );
    }
    let marked = earlier.iter().any(|(path, _)| {
        path.file_name()
            .is_some_and(|n| EVIDENCE.iter().any(|e| n == *e))
    });
    if !earlier.is_empty() && !marked {
        let mut names: Vec<String> = earlier
            .iter()
            .filter_map(|(p, _)| Some(p.file_name()?.to_string_lossy().into_owned()))
            .collect();
        names.sort();
        bail!(
            "{} is not empty and nothing in it shows a run wrote it (it holds {}, but no {}): \
             choose another --out (a run empties only a run directory it reuses)",
            dir.display(),
            names.join(", "),
            EVIDENCE.join(", ")
        );
    }
    for (path, is_dir) in earlier {
        let removed = if is_dir {
            std::fs::remove_dir_all(&path)
        } else {
            std::fs::remove_file(&path)
        };
        removed.with_context(|| format!("cannot remove {} (an earlier run's)", path.display()))?;
    }
    let marker = dir.join(MARKER);
    std::fs::write(
        &marker,
        "A trifocal-servo run directory: a run into it replaces every file runs write here.\n",
    )
    .with_context(|| format!("cannot write {}", marker.display()))?;
    Ok(RunDir { _lock: lock })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("tfs-rundir-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn an_earlier_runs_files_go_and_a_foreign_directory_is_left_alone() {
        let dir = scratch("reuse");
        std::fs::create_dir_all(dir.join("logs")).unwrap();
        for f in [
            "summary.json",
            "steps.csv",
            "latency_tensor.hdr",
            "path.png",
            "logs/x.jsonl",
        ] {
            std::fs::write(dir.join(f), "old").unwrap();
        }
        let held = claim(&dir).unwrap();
        let left: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(left, [MARKER], "only the new run's marker");
        // Held: a second claim is refused while the first lives, then granted.
        let err = claim(&dir).unwrap_err().to_string();
        assert!(err.contains("in use by another run"), "{err}");
        drop(held);
        drop(claim(&dir).unwrap());

        std::fs::write(dir.join("steps.csv"), "old").unwrap();
        std::fs::write(dir.join("notes.txt"), "mine").unwrap();
        let err = format!("{:#}", claim(&dir).unwrap_err());
        assert!(
            err.contains("not a run directory") && err.contains("notes.txt"),
            "{err}"
        );
        // Nothing touched.
        assert!(dir.join("steps.csv").is_file() && dir.join("notes.txt").is_file());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_project_directory_with_only_config_and_logs_is_not_emptied() {
        let dir = scratch("project");
        std::fs::create_dir_all(dir.join("config")).unwrap();
        std::fs::create_dir_all(dir.join("logs")).unwrap();
        std::fs::write(dir.join("config/robot.yaml"), "mine").unwrap();
        let err = format!("{:#}", claim(&dir).unwrap_err());
        assert!(
            err.contains("nothing in it shows a run wrote it") && err.contains("config, logs"),
            "{err}"
        );
        assert!(dir.join("config/robot.yaml").is_file());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_replay_into_the_directory_of_its_recording_is_refused() {
        let dir = scratch("beside");
        std::fs::create_dir_all(dir.join("recording")).unwrap();
        std::fs::write(dir.join("run.mcap"), "recorded").unwrap();
        for input in [dir.join("run.mcap"), dir.join("recording")] {
            let err = claim_beside(&dir, &input).unwrap_err().to_string();
            assert!(err.contains("choose another --out"), "{err}");
        }
        assert_eq!(
            std::fs::read_to_string(dir.join("run.mcap")).unwrap(),
            "recorded"
        );
        // Beside it (the default `replay/`): fine.
        drop(claim_beside(&dir.join("replay"), &dir.join("run.mcap")).unwrap());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
