//! The launcher's child processes: each process of the graph started in its own process group,
//! tied to the launcher's life, optionally pinned to a CPU; reaped with its CPU time; paused
//! and continued with the run (SIGSTOP / SIGCONT to its group); stopped with SIGTERM, then
//! SIGKILL after a grace period.
//!
//! A dead child: [`check`] reaps every child that exited on its own and returns the first as
//! [`LaunchError::ServiceDied`]; the supervisor ends the run with it (the run directory keeps
//! the steps so far), and [`stop`] stops the others.

use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use trifocal_runtime::domain::Domain;
use trifocal_runtime::graph::ServiceNode;
use trifocal_runtime::service::SERVICE_NAME_ENV;

use super::LaunchError;

/// How long a service gets between SIGTERM and SIGKILL.
const STOP_GRACE: Duration = Duration::from_secs(5);

/// One running process of the graph.
pub(super) struct Child {
    pub(super) name: String,
    child: std::process::Child,
    /// Set once it exited (on its own or stopped): its status and CPU time, s.
    pub(super) status: Option<(ExitStatus, f64)>,
    /// Where its standard output goes (removed after the run if it stayed empty).
    stdout: PathBuf,
}

impl Child {
    pub(super) fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Signals the process and whatever it started: it leads a process group of its own (a
    /// script's helpers stop with it). Only for a process not reaped yet, whose group id
    /// cannot have been reused.
    fn signal(&self, sig: libc::c_int) {
        // SAFETY: kill(2) on the group our own, not yet reaped, child leads.
        unsafe {
            libc::kill(-(self.child.id() as libc::pid_t), sig);
        }
    }

    /// Reaps the process if it has exited (`block`: wait for it), with its CPU time from
    /// wait4's resource usage (microsecond resolution; /proc's ticks are 10 ms).
    fn reap(&mut self, block: bool) -> Option<(ExitStatus, f64)> {
        if self.status.is_some() {
            return self.status;
        }
        self.status = trifocal_runtime::process::reap(self.child.id(), block);
        self.status
    }
}

/// An exit status in words.
pub(super) fn describe(status: ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exit status {code}"),
        (None, Some(sig)) => format!("killed by signal {sig}{}", signal_name(sig)),
        _ => status.to_string(),
    }
}

fn signal_name(sig: i32) -> &'static str {
    match sig {
        libc::SIGKILL => " (SIGKILL)",
        libc::SIGTERM => " (SIGTERM)",
        libc::SIGSEGV => " (SIGSEGV)",
        libc::SIGABRT => " (SIGABRT)",
        libc::SIGINT => " (SIGINT)",
        _ => "",
    }
}

/// Where a program is: a path as given, else next to the launcher (where the built-in
/// services are), else on PATH.
fn locate(program: &str) -> PathBuf {
    let given = Path::new(program);
    if given.components().count() > 1 {
        return given.to_path_buf();
    }
    if let Some(dir) = std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
    {
        let next_to_us = dir.join(program);
        if next_to_us.is_file() {
            return next_to_us;
        }
    }
    given.to_path_buf()
}

/// Starts one process of the graph: its command and arguments, then `--domain NAME --scenario
/// RUN_DIR/scenario.toml --run-dir RUN_DIR`; its standard output into `logs/<name>.out`.
pub(super) fn spawn(
    node: &ServiceNode,
    domain: &Domain,
    run_dir: &Path,
) -> Result<Child, LaunchError> {
    let (program, args) = node
        .argv
        .split_first()
        .expect("the graph gives every process a command");
    let path = locate(program);
    let logs = run_dir.join("logs");
    std::fs::create_dir_all(&logs).map_err(|e| LaunchError::io("cannot create", &logs, e))?;
    let stdout_path = logs.join(format!("{}.out", node.name));
    let stdout = std::fs::File::create(&stdout_path)
        .map_err(|e| LaunchError::io("cannot create", &stdout_path, e))?;
    let mut command = Command::new(&path);
    command
        .args(args)
        .arg("--domain")
        .arg(domain.name())
        .arg("--scenario")
        .arg(run_dir.join("scenario.toml"))
        .arg("--run-dir")
        .arg(run_dir)
        .env(SERVICE_NAME_ENV, &node.name)
        .envs(node.env.iter().map(|(k, v)| (k, v)))
        .stdin(Stdio::null())
        .stdout(stdout);
    let cpu = node.cpu;
    // SAFETY: only async-signal-safe calls between fork and exec (setpgid, prctl, getppid,
    // sched_setaffinity).
    let launcher = std::process::id() as libc::pid_t;
    unsafe {
        command.pre_exec(move || {
            // Its own process group: Ctrl-C in the terminal reaches only the launcher, which
            // stops the services in order (SIGTERM, then SIGKILL after a grace period).
            if libc::setpgid(0, 0) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // A launcher that dies (even by SIGKILL) takes its services with it.
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The launcher died before the line above: nobody would ever stop this service.
            if libc::getppid() != launcher {
                return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
            }
            if let Some(cpu) = cpu {
                trifocal_runtime::process::pin_to_cpu(cpu)?;
            }
            Ok(())
        });
    }
    let child = command.spawn().map_err(|e| {
        let _ = std::fs::remove_file(&stdout_path);
        LaunchError::Spawn {
            name: node.name.clone(),
            program: path.display().to_string(),
            source: e,
        }
    })?;
    Ok(Child {
        name: node.name.clone(),
        child,
        status: None,
        stdout: stdout_path,
    })
}

/// SIGSTOP to every running child's group (the launcher pauses the run before stopping itself).
pub(super) fn pause(children: &[Child]) {
    for c in children.iter().filter(|c| c.status.is_none()) {
        c.signal(libc::SIGSTOP);
    }
}

/// SIGCONT to every running child's group (the launcher was continued), in start order:
/// downstream first (the plant), so each stage is looking again when the first sample after the
/// pause reaches it.
pub(super) fn resume(children: &[Child]) {
    for c in children.iter().filter(|c| c.status.is_none()) {
        c.signal(libc::SIGCONT);
    }
}

/// The first process found dead, as the error that ends the run.
pub(super) fn check(children: &mut [Child]) -> Result<(), LaunchError> {
    for c in children.iter_mut() {
        if c.status.is_some() {
            continue;
        }
        if let Some((status, _)) = c.reap(false) {
            return Err(LaunchError::ServiceDied {
                name: c.name.clone(),
                pid: c.pid(),
                status: describe(status),
            });
        }
    }
    Ok(())
}

/// SIGTERM to every process still running, SIGKILL after the grace period; empty stdout files
/// are removed. The recorder last: it drains what the others sent before they stopped.
pub(super) fn stop(children: &mut [Child]) {
    let (recorder, others): (Vec<&mut Child>, Vec<&mut Child>) = children
        .iter_mut()
        .partition(|c| c.name == trifocal_runtime::graph::RECORDER);
    stop_group(others);
    stop_group(recorder);
    for c in children.iter() {
        if std::fs::metadata(&c.stdout).is_ok_and(|m| m.len() == 0) {
            let _ = std::fs::remove_file(&c.stdout);
        }
    }
}

fn stop_group(mut children: Vec<&mut Child>) {
    for c in children.iter_mut().filter(|c| c.status.is_none()) {
        c.signal(libc::SIGTERM);
        // A stopped process (paused, or frozen by someone's SIGSTOP) acts on SIGTERM only
        // once continued: it then saves its histograms and leaves as any other.
        c.signal(libc::SIGCONT);
    }
    let deadline = Instant::now() + STOP_GRACE;
    for c in children.iter_mut().filter(|c| c.status.is_none()) {
        loop {
            if let Some((status, _)) = c.reap(false) {
                if !status.success() {
                    eprintln!(
                        "warning: service `{}` ended with {}",
                        c.name,
                        describe(status)
                    );
                }
                break;
            }
            if Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(5));
            } else {
                eprintln!("warning: service `{}` ignored SIGTERM: killed", c.name);
                c.signal(libc::SIGKILL);
                c.reap(true);
                break;
            }
        }
    }
}
