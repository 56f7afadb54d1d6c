//! Domains: every run lives in one iceoryx2 domain (the config's `global.prefix`), so runs in
//! different domains never see each other. The `default` domain is iceoryx2's own default
//! configuration, so `iox2 service list` sees a default run with no configuration at all; a
//! named domain `NAME` uses the prefix `tfs_NAME.` (names cannot contain `.`, so no domain's
//! prefix is the beginning of another's: `tfs_lab.` and `tfs_lab_2.`).
//!
//! Dead nodes can only be found per domain, and iceoryx2 leaves one `global_mgmt` file per
//! prefix in /dev/shm, so the launcher keeps a small registry of the domains it has used (one
//! lock file each, held while a run is live): at start it cleans every registered domain no run
//! holds, and at the end it removes what its own run left.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, Write};
use std::os::fd::AsRawFd;
use std::os::unix::fs::MetadataExt;
use std::path::PathBuf;

use iceoryx2::node::NodeCleanupFailure;
use iceoryx2::prelude::*;

use crate::ipc::{IpcError, IpcFault, IpcNode};

/// iceoryx2 logs to stderr on its own; keep it to errors unless `IOX2_LOG_LEVEL` says
/// otherwise (e.g. `IOX2_LOG_LEVEL=Debug`), so a run's output stays ours.
pub fn quiet_iceoryx2_logs() {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
}

/// Installs the signal handlers of a service ([`crate::signals`]): SIGINT, SIGTERM and SIGHUP
/// are recorded as a request to stop, SIGCONT is counted, SIGTSTP stops the process. Call
/// first thing in every binary of the run: a signal during start-up is then recorded instead of
/// killing the process half-way.
pub fn install_signal_handler() {
    crate::signals::install(crate::signals::TerminalStop::Stop);
}

/// Whether SIGINT, SIGTERM or SIGHUP has arrived (the request stays: every reader sees it).
pub fn termination_requested() -> bool {
    crate::signals::termination_requested()
}

/// The domain a run uses unless told otherwise.
pub const DEFAULT_DOMAIN: &str = "default";

/// Why a domain cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum DomainError {
    #[error("invalid domain name `{0}`: use 1 to 40 characters among letters, digits, `_` and `-`")]
    InvalidName(String),
    #[error(
        "domain `{name}` is in use by another run (launcher pid {pid}); pass --domain NAME to run beside it"
    )]
    InUse { name: String, pid: String },
    #[error("domain registry {path}: {source}")]
    Registry {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

/// An iceoryx2 domain: a name and the config every process of the run uses.
#[derive(Clone, Debug)]
pub struct Domain {
    name: String,
    config: Config,
}

impl Domain {
    pub fn new(name: &str) -> Result<Self, DomainError> {
        let valid = !name.is_empty()
            && name.len() <= 40
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if !valid {
            return Err(DomainError::InvalidName(name.to_string()));
        }
        let mut config = Config::default();
        if name != DEFAULT_DOMAIN {
            config.global.prefix = FileName::new(format!("tfs_{name}.").as_bytes())
                .map_err(|_| DomainError::InvalidName(name.to_string()))?;
        }
        Ok(Self {
            name: name.to_string(),
            config,
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The file prefix of the domain's shared-memory files (`iox2_` for the default one).
    pub fn prefix(&self) -> String {
        self.config.global.prefix.to_string()
    }

    /// A node of this domain. It handles SIGINT and SIGTERM: WaitSets of the process return
    /// `TerminationRequest` / `Interrupt` instead of the process dying mid-write.
    pub fn node(&self, name: &str) -> Result<IpcNode, IpcError> {
        let on =
            |what| move |e: &dyn std::fmt::Debug| IpcError::new(what, name, e, IpcFault::Other);
        let node_name = NodeName::new(name).map_err(|e| on("invalid node name")(&e))?;
        NodeBuilder::new()
            .name(&node_name)
            .config(&self.config)
            .create::<ipc::Service>()
            .map_err(|e| on("cannot create node")(&e))
    }

    /// Removes the resources of every dead node of the domain (processes killed without
    /// cleaning up); returns how many nodes were removed.
    pub fn remove_dead_nodes(&self) -> Result<usize, IpcError> {
        let mut removed = 0;
        let mut failures = Vec::new();
        Node::<ipc::Service>::list(&self.config, |state| {
            if let NodeState::Dead(view) = state {
                match view.try_remove_stale_resources() {
                    Ok(_) => removed += 1,
                    // Another process cleaned it in the meantime: fine.
                    Err(NodeCleanupFailure::ResourcesAlreadyCleanedUp) => {}
                    Err(e) => failures.push(e),
                }
            }
            CallbackProgression::Continue
        })
        .map_err(|e| {
            IpcError::new(
                "cannot list the nodes of domain",
                &self.name,
                &e,
                IpcFault::Other,
            )
        })?;
        if let Some(first) = failures.first() {
            return Err(IpcError::new(
                "cannot remove the stale resources of a dead node in domain",
                &self.name,
                first,
                IpcFault::Other,
            ));
        }
        Ok(removed)
    }

    /// Nodes of the domain: (alive, all) as `iox2 node list` counts them; `None` when they
    /// cannot be listed (then nothing may be assumed about them).
    pub fn node_count(&self) -> Option<(usize, usize)> {
        let (mut alive, mut all) = (0, 0);
        Node::<ipc::Service>::list(&self.config, |state| {
            all += 1;
            alive += usize::from(matches!(state, NodeState::Alive(_)));
            CallbackProgression::Continue
        })
        .ok()?;
        Some((alive, all))
    }

    /// Once no live process uses the domain, removes what is left of it and returns `true`:
    /// - a named domain (its prefix is ours alone): every file carrying the prefix in /dev/shm
    ///   and in iceoryx2's directory, which also covers a node whose cleanup was interrupted;
    /// - the default domain (shared with any iceoryx2 program): only its `global_mgmt` segment,
    ///   and only when no node at all is left.
    pub fn release_if_unused(&self) -> bool {
        let Some((alive, all)) = self.node_count() else {
            return false;
        };
        if alive > 0 || (self.name == DEFAULT_DOMAIN && all > 0) {
            return false;
        }
        // SAFETY: no live node of this domain exists (checked just above); a process that
        // joins it in this instant recreates the segment.
        let _ =
            unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&self.config) };
        if self.name != DEFAULT_DOMAIN {
            let prefix = self.prefix();
            let root = PathBuf::from(self.config.global.root_path().to_string());
            for dir in [PathBuf::from("/dev/shm"), root] {
                let _ = remove_prefixed(&dir, &prefix);
            }
        }
        true
    }

    /// `config/iceoryx2.toml` for a run directory: `iox2` (which has no config flag) loads it
    /// from its working directory, so `cd RUN_DIR && iox2 service list` sees this domain.
    pub fn iox2_config(&self) -> String {
        format!(
            "# Written by trifocal-servo: iox2 run from this folder sees the run's domain.\n\
             [global]\nprefix = \"{}\"\n",
            self.prefix()
        )
    }
}

/// Removes the files under `dir` (recursively) whose names start with `prefix`, and every
/// folder that held such files and is empty once they are gone: a node's details folder
/// (`nodes/<node id>/`) is named after the node, not the prefix, and belongs to that one node,
/// so once its files are removed nothing of the domain may stay behind in it. A folder that
/// held none of the domain's files is left alone (another domain's node being created), and so
/// are the folders directly under `dir` (iceoryx2's shared `nodes/` and `services/`).
/// Returns whether `dir` held any of the domain's files.
fn remove_prefixed(dir: &std::path::Path, prefix: &str) -> bool {
    remove_prefixed_below(dir, prefix, 0)
}

fn remove_prefixed_below(dir: &std::path::Path, prefix: &str, depth: usize) -> bool {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return false;
    };
    let mut held = false;
    for e in entries.flatten() {
        let path = e.path();
        if e.file_type().is_ok_and(|t| t.is_dir()) {
            if remove_prefixed_below(&path, prefix, depth + 1) {
                held = true;
                if depth > 0 {
                    // Fails, as it should, when anything else is in it.
                    let _ = std::fs::remove_dir(&path);
                }
            }
        } else if e.file_name().to_string_lossy().starts_with(prefix) {
            held = true;
            let _ = std::fs::remove_file(&path);
        }
    }
    held
}

/// The registry folder: one lock file per domain the launcher has used.
pub fn registry_dir() -> PathBuf {
    // SAFETY: getuid has no preconditions.
    let uid = unsafe { libc::getuid() };
    std::env::temp_dir()
        .join(format!("trifocal-servo-{uid}"))
        .join("domains")
}

/// A live run's claim on its domain: an exclusive lock on the domain's registry file, released
/// when dropped (or when the process dies, so a crashed run never blocks the next).
#[derive(Debug)]
pub struct DomainLock {
    file: File,
    path: PathBuf,
}

fn registry_err(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> DomainError + '_ {
    move |source| DomainError::Registry {
        path: path.to_path_buf(),
        source,
    }
}

/// How long a launcher waits for a domain's lock before calling the domain in use. Another
/// launcher cleaning stale domains holds each registered domain's lock for milliseconds; a
/// live run holds it until it ends.
const CLAIM_WAIT: std::time::Duration = std::time::Duration::from_secs(3);

impl DomainLock {
    /// Claims `domain` for this run and records this process's pid in the registry file;
    /// [`DomainError::InUse`] when a live run holds it. A lock held only briefly (a launcher
    /// of another domain cleaning this one at start) is waited for, up to [`CLAIM_WAIT`].
    pub fn acquire(domain: &Domain) -> Result<Self, DomainError> {
        Self::acquire_within(domain, CLAIM_WAIT)
    }

    fn acquire_within(domain: &Domain, wait: std::time::Duration) -> Result<Self, DomainError> {
        let deadline = std::time::Instant::now() + wait;
        loop {
            if let Some(mut lock) = Self::try_lock(domain)? {
                lock.file.set_len(0).map_err(registry_err(&lock.path))?;
                lock.file.rewind().map_err(registry_err(&lock.path))?;
                writeln!(lock.file, "{}", std::process::id()).map_err(registry_err(&lock.path))?;
                return Ok(lock);
            }
            if std::time::Instant::now() >= deadline {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        let path = registry_dir().join(domain.name());
        let mut pid = String::new();
        let _ = File::open(&path).and_then(|mut f| f.read_to_string(&mut pid));
        Err(DomainError::InUse {
            name: domain.name().to_string(),
            pid: pid.trim().to_string(),
        })
    }

    /// The lock, or `None` when another process holds it. The registry file is left as it is
    /// (the pid of the last run that claimed the domain).
    pub fn try_lock(domain: &Domain) -> Result<Option<Self>, DomainError> {
        let dir = registry_dir();
        std::fs::create_dir_all(&dir).map_err(registry_err(&dir))?;
        let path = dir.join(domain.name());
        // `forget` unlinks a locked file: a lock taken on a file that has meanwhile been
        // unlinked (or replaced) guards nothing, so take it again on what the path names now.
        loop {
            let file = OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .map_err(registry_err(&path))?;
            // SAFETY: a valid open descriptor; flock has no other preconditions.
            if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
                return Ok(None);
            }
            let locked = file.metadata().map_err(registry_err(&path))?.ino();
            if std::fs::metadata(&path).is_ok_and(|m| m.ino() == locked) {
                return Ok(Some(Self { file, path }));
            }
        }
    }

    /// Ends the claim and forgets the domain (it is clean: nothing to look at next time).
    pub fn forget(self) {
        let _ = std::fs::remove_file(&self.path);
        drop(self.file);
    }
}

/// Domains in the registry (names of the lock files).
pub fn registered_domains() -> Vec<String> {
    let Ok(entries) = std::fs::read_dir(registry_dir()) else {
        return Vec::new();
    };
    let mut names: Vec<String> = entries
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .collect();
    names.sort();
    names
}

/// What [`clean_stale_domains`] did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Cleanup {
    /// Dead nodes removed, over all domains.
    pub dead_nodes: usize,
    /// Domains left clean and forgotten.
    pub released: Vec<String>,
    /// Domains other than the one in use that could not be cleaned (they do not stop a run).
    pub warnings: Vec<String>,
}

/// Cleans every registered domain no live run holds, plus `also` (the domain about to be used,
/// which a process outside the launcher may have left dirty): dead nodes' resources, then the
/// `global_mgmt` file of a domain nobody uses any more.
pub fn clean_stale_domains(also: &Domain) -> Result<Cleanup, DomainError> {
    let mut cleanup = Cleanup::default();
    let mut names = registered_domains();
    if !names.iter().any(|n| n == also.name()) {
        names.push(also.name().to_string());
    }
    for name in names {
        let Ok(domain) = Domain::new(&name) else {
            continue; // not ours
        };
        let Some(lock) = DomainLock::try_lock(&domain)? else {
            continue; // a live run: not stale
        };
        match domain.remove_dead_nodes() {
            Ok(n) => cleanup.dead_nodes += n,
            Err(e) => {
                // A node killed while it was still creating its ports can leave state that
                // iceoryx2 cannot clean up (InternalError). A named domain's files are ours
                // alone: once no node of it is alive, removing them all covers that node too.
                let dead = domain.node_count().map_or(0, |(alive, all)| all - alive);
                if name != DEFAULT_DOMAIN && domain.release_if_unused() {
                    cleanup.dead_nodes += dead;
                    cleanup.released.push(name);
                    lock.forget();
                    continue;
                }
                if name == also.name() {
                    return Err(e.into());
                }
                cleanup.warnings.push(e.to_string());
                continue;
            }
        }
        if domain.release_if_unused() {
            cleanup.released.push(name);
            lock.forget();
        }
    }
    Ok(cleanup)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn unique(tag: &str) -> Domain {
        Domain::new(&format!("unit_{tag}_{}", std::process::id())).unwrap()
    }

    fn recorded_pid(domain: &Domain) -> String {
        std::fs::read_to_string(registry_dir().join(domain.name()))
            .unwrap()
            .trim()
            .to_string()
    }

    /// What a named domain's release removes from iceoryx2's folder: its files, and a node's
    /// details folder (named after the node id, not the prefix) once they empty it, even when
    /// iceoryx2 itself could not remove the node; never the shared folders, nor a folder with
    /// another domain's files, nor an empty one that held none of ours.
    #[test]
    fn releasing_a_domain_removes_the_node_folders_it_empties() {
        let root =
            std::env::temp_dir().join(format!("trifocal-unit-release-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let ours = root.join("nodes/111");
        let theirs = root.join("nodes/222");
        let forming = root.join("nodes/333");
        for dir in [&ours, &theirs, &forming, &root.join("services")] {
            std::fs::create_dir_all(dir).unwrap();
        }
        std::fs::write(ours.join("tfs_a.1.port_tag"), "").unwrap();
        std::fs::write(ours.join("tfs_a.2.service_tag"), "").unwrap();
        std::fs::write(theirs.join("tfs_b.1.port_tag"), "").unwrap();
        std::fs::write(root.join("nodes/tfs_a.111.node_monitor"), "").unwrap();
        std::fs::write(root.join("services/tfs_a.x.service"), "").unwrap();
        assert!(remove_prefixed(&root, "tfs_a."));
        assert!(!ours.exists(), "the emptied node folder is left");
        assert!(theirs.join("tfs_b.1.port_tag").exists());
        assert!(
            forming.exists(),
            "an empty folder that held none of ours is removed"
        );
        assert!(root.join("nodes").is_dir() && root.join("services").is_dir());
        assert!(!root.join("services/tfs_a.x.service").exists());
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn a_claim_waits_out_another_launchers_cleanup_of_the_domain() {
        let domain = unique("cleaned");
        // Another launcher cleaning stale domains holds the lock for a moment.
        let cleaner = DomainLock::try_lock(&domain).unwrap().expect("free domain");
        let release = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(150));
            drop(cleaner);
        });
        let lock = DomainLock::acquire_within(&domain, Duration::from_secs(5)).unwrap();
        release.join().unwrap();
        assert_eq!(recorded_pid(&domain), std::process::id().to_string());
        // A cleaner finding the domain held leaves the claim and its pid alone.
        assert!(DomainLock::try_lock(&domain).unwrap().is_none());
        assert_eq!(recorded_pid(&domain), std::process::id().to_string());
        lock.forget();
        assert!(!registry_dir().join(domain.name()).exists());
    }

    #[test]
    fn a_domain_held_by_a_live_run_is_refused_with_the_runs_pid() {
        let domain = unique("held");
        let run = DomainLock::acquire(&domain).unwrap();
        let err = DomainLock::acquire_within(&domain, Duration::from_millis(50)).unwrap_err();
        let DomainError::InUse { name, pid } = &err else {
            panic!("expected InUse, got {err}");
        };
        assert_eq!(name, domain.name());
        assert_eq!(pid, &std::process::id().to_string());
        run.forget();
        // Free again once the run has ended.
        DomainLock::acquire_within(&domain, Duration::ZERO)
            .unwrap()
            .forget();
    }
}
