//! `trifocal-servo replay RUN_DIR/run.mcap` and `trifocal-servo info RUN_DIR/run.mcap`: a run
//! recorded by the recorder service, played again in this process
//! (`trifocal_runtime::replay`) or described.

use std::path::{Path, PathBuf};

use anyhow::Context;
use serde_json::json;
use trifocal_pipeline::output::Summary;
use trifocal_pipeline::report::write_run_dir;
use trifocal_pipeline::runner::RunRecord;
use trifocal_pipeline::scenario::Scenario;
use trifocal_record::{RUN_METADATA, RunLog, WRITTEN_METADATA};
use trifocal_runtime::replay::{FromStage, replay as play};

use crate::run::print_summary;

/// The recording and the scenario it was made with.
fn open(path: &Path) -> anyhow::Result<(RunLog, Scenario)> {
    let log = RunLog::open(path)?;
    if let Some(d) = &log.damage {
        eprintln!("warning: {}: {d}", path.display());
    }
    let text = log
        .metadata
        .get(RUN_METADATA)
        .and_then(|m| m.get("scenario"))
        .with_context(|| {
            format!(
                "{} holds no recorded scenario (metadata `{RUN_METADATA}`): not a recording of \
                 `trifocal-servo run --record`",
                path.display()
            )
        })?;
    let scenario = Scenario::from_toml_str(
        text,
        &format!("the scenario recorded in {}", path.display()),
    )?;
    Ok((log, scenario))
}

/// The folder holding the file, as the run's name.
fn run_name(path: &Path) -> String {
    std::path::absolute(path)
        .ok()
        .and_then(|p| {
            p.parent()?
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
        })
        .unwrap_or_else(|| "run".to_owned())
}

/// Replays `path` from `from` into `out` (default: `replay/` beside the file); `Ok(true)` when
/// every compared message is reproduced.
pub fn replay(path: &Path, from: FromStage, out: Option<PathBuf>) -> anyhow::Result<bool> {
    let (log, scenario) = open(path)?;
    let out = out.unwrap_or_else(|| path.parent().unwrap_or(Path::new(".")).join("replay"));
    let _claim = crate::rundir::claim_beside(&out, path)?;
    let name = run_name(path);
    eprintln!(
        "replaying {} from the {} stage ({} messages) ...",
        path.display(),
        match from {
            FromStage::Tensor => "tensor",
            FromStage::Control => "control",
        },
        log.messages.len()
    );
    let started = std::time::Instant::now();
    let replayed = play(&log, &scenario, from).with_context(|| path.display().to_string())?;
    let a = replayed.assembled;
    let record = RunRecord {
        steps: a.steps,
        final_pose: a.final_pose,
        failure: replayed.failure,
        images: a.images,
        latency: replayed.latency,
        virtual_target: a.virtual_target,
        wall_s: started.elapsed().as_secs_f64(),
        processes: None,
        rendered: None,
    };
    let summary = Summary::new(&name, &scenario, "replay", &record);
    write_run_dir(&out, &name, &scenario, &summary, &record)?;
    print_summary(&summary, &out);
    if replayed.ended_early {
        println!(
            "  the recording ends at step {} before the run did (cut short, or stopped)",
            record.steps.count()
        );
    }
    println!(
        "  replayed {} frames; per topic (recorded / replayed / identical):",
        replayed.frames
    );
    let mut identical = true;
    for c in &replayed.comparison {
        identical &= c.is_identical();
        let verdict = if c.is_identical() {
            "identical".to_owned()
        } else {
            format!(
                "{} differ, {} only recorded, {} only replayed; first: {}",
                c.differing,
                c.only_recorded,
                c.only_replayed,
                c.first_difference.as_deref().unwrap_or("?")
            )
        };
        println!(
            "    {:<17} {:>6} / {:>6} / {:>6}  {verdict}",
            c.topic, c.recorded, c.replayed, c.identical
        );
    }
    let report = json!({
        "recording": path.display().to_string(),
        "from_stage": match from { FromStage::Tensor => "tensor", FromStage::Control => "control" },
        "frames": replayed.frames,
        "ended_early": replayed.ended_early,
        "damage": log.damage,
        "identical": identical,
        "topics": replayed.comparison.iter().map(|c| json!({
            "topic": c.topic,
            "recorded": c.recorded,
            "replayed": c.replayed,
            "identical": c.identical,
            "differing": c.differing,
            "only_recorded": c.only_recorded,
            "only_replayed": c.only_replayed,
            "first_difference": c.first_difference,
        })).collect::<Vec<_>>(),
    });
    let file = out.join("replay.json");
    std::fs::write(&file, serde_json::to_string_pretty(&report)? + "\n")
        .with_context(|| format!("cannot write {}", file.display()))?;
    println!(
        "  {}: {}",
        if identical {
            "reproduced"
        } else {
            "NOT reproduced"
        },
        file.display()
    );
    Ok(identical)
}

/// Prints what `path` holds.
pub fn info(path: &Path) -> anyhow::Result<()> {
    use std::fmt::Write as _;
    let log = RunLog::open(path)?;
    let mut o = String::new();
    let _ = writeln!(
        o,
        "{}: {:.2} MB",
        path.display(),
        log.file_bytes as f64 / 1e6
    );
    if let Some(d) = &log.damage {
        let _ = writeln!(o, "  {d}");
    }
    if let Some((first, last)) = log.span_ns() {
        let _ = writeln!(
            o,
            "  time span: {:.3} s (log times {first} .. {last} ns since the Unix epoch)",
            (last - first) as f64 / 1e9
        );
    }
    let written = log.metadata.get(WRITTEN_METADATA);
    let _ = writeln!(
        o,
        "  {:<21} {:>8} {:>10}  schema",
        "topic", "messages", "MB"
    );
    for c in log.channels.values() {
        let said = written
            .and_then(|w| w.get(c.topic.trim_start_matches('/')))
            .filter(|n| **n != c.messages.to_string())
            .map(|n| format!(" (the recorder says it wrote {n})"))
            .unwrap_or_default();
        let _ = writeln!(
            o,
            "  {:<21} {:>8} {:>10.3}  {}{said}",
            c.topic,
            c.messages,
            c.bytes as f64 / 1e6,
            c.schema
        );
    }
    if let Some(run) = log.metadata.get(RUN_METADATA) {
        let get = |k: &str| run.get(k).map_or("?", String::as_str);
        let _ = writeln!(
            o,
            "  recorded: {} mode, contract v{}, domain `{}`",
            get("timing_mode"),
            get("contract_version"),
            get("domain")
        );
        if let Some(text) = run.get("scenario")
            && let Ok(s) = Scenario::from_toml_str(text, "the recorded scenario")
        {
            let _ = writeln!(
                o,
                "  scenario: {} (seed {}, {} px noise)",
                s.description, s.seed, s.noise_px
            );
        }
    }
    let summary = path.parent().unwrap_or(Path::new(".")).join("summary.json");
    match std::fs::read_to_string(&summary)
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
    {
        Some(s) => {
            let _ = writeln!(
                o,
                "  summary ({}): {} steps, final error {:.4} m, {:.3} deg, converged: {}{}",
                summary.display(),
                s["steps"],
                s["final_error"]["position_m"].as_f64().unwrap_or(f64::NAN),
                s["final_error"]["orientation_deg"]
                    .as_f64()
                    .unwrap_or(f64::NAN),
                s["converged"],
                s["failure"]
                    .as_str()
                    .map(|f| format!(", failure: {f}"))
                    .unwrap_or_default()
            );
            if let Some(r) = s.get("recording").filter(|r| !r.is_null()) {
                let _ = writeln!(
                    o,
                    "  recording check: {} messages, {} sent not in the file, complete: {}",
                    r["messages"], r["lost"], r["complete"]
                );
            }
        }
        None => {
            let _ = writeln!(
                o,
                "  no summary.json beside the file (replay it to get one: trifocal-servo \
                 replay {})",
                path.display()
            );
        }
    }
    // One write: a reader that stops early (`| head`) ends the output, not the program.
    let _ = std::io::Write::write_all(&mut std::io::stdout(), o.as_bytes());
    Ok(())
}
