//! Supervised restart (`[services.<name>] restart = "on-failure"`): a tensor or control service
//! that dies during the run is started again after its backoff, given what it needs to go on
//! (the latest reference views, control's latest checkpoint), and a lockstep run is resumed
//! (the plant publishes the state of the frame in flight again: the camera exposes it again).
//! Past `max_restarts` a death ends the run as it does without a policy (docs/CONTRACT.md,
//! "Restarts").

use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use trifocal_msgs::{Header, monotonic_ns, run_command, source};
use trifocal_runtime::assemble::RunAssembler;
use trifocal_runtime::domain::Domain;
use trifocal_runtime::graph::{Graph, ServiceNode};
use trifocal_runtime::service::{RESTART_ENV, RESTORE_ENV};

use super::LaunchError;
use super::children::{self, Child};
use super::ports::Ports;

/// How long a restarted service gets to connect every port.
const RECONNECT_TIMEOUT: Duration = Duration::from_secs(30);
/// How often the launcher drains the topics while it waits out a backoff or a reconnection.
const POLL: Duration = Duration::from_millis(5);

/// Where a restarted process is started: the run's domain and directory.
pub(super) struct Respawn<'a> {
    pub(super) domain: &'a Domain,
    pub(super) run_dir: &'a Path,
    pub(super) lockstep: bool,
}

/// The restarts of a run so far.
pub(super) struct Restarts {
    /// Every service that may restart, with its restarts so far.
    counts: BTreeMap<String, u32>,
    frames_lost: u64,
    /// Realtime: the dropped count when a stage died, and the steps recorded by the time it
    /// was back; the frames lost are known at the first step after it.
    outage: Option<(u64, usize)>,
    resumes: u64,
}

impl Restarts {
    pub(super) fn new(graph: &Graph) -> Self {
        Self {
            counts: graph
                .services()
                .iter()
                .filter(|s| s.restart.is_some())
                .map(|s| (s.name.clone(), 0))
                .collect(),
            frames_lost: 0,
            outage: None,
            resumes: 0,
        }
    }

    /// Restarts per service that may restart, and the frames lost: the summary's.
    pub(super) fn finish(mut self, run: &RunAssembler) -> (Vec<(String, u32)>, u64) {
        self.count_outage(run, true);
        (self.counts.into_iter().collect(), self.frames_lost)
    }

    /// Realtime: once a step follows an outage (or at the end), the frames that went by
    /// without one.
    fn count_outage(&mut self, run: &RunAssembler, end: bool) {
        if let Some((dropped, steps)) = self.outage
            && (end || run.steps_recorded() > steps)
        {
            self.frames_lost += run.dropped() - dropped;
            self.outage = None;
        }
    }

    /// The children's check of the supervision loop: a dead child whose policy allows it is
    /// started again (`Ok(true)`: the run goes on, its watchdog restarts); any other death is
    /// the error that ends the run.
    pub(super) fn check(
        &mut self,
        children: &mut [Child],
        graph: &Graph,
        ports: &Ports,
        run: &mut RunAssembler,
        respawn: &Respawn<'_>,
    ) -> Result<bool, LaunchError> {
        self.count_outage(run, false);
        let mut restarted = false;
        loop {
            let Err(died) = children::check(children) else {
                return Ok(restarted);
            };
            let LaunchError::ServiceDied { name, status, .. } = &died else {
                return Err(died);
            };
            let Some((node, policy)) = graph.service(name).and_then(|s| Some((s, s.restart?)))
            else {
                return Err(died);
            };
            let done = self.counts.get(name).copied().unwrap_or(0);
            if done >= policy.max_restarts {
                return Err(LaunchError::RestartsExhausted {
                    name: name.clone(),
                    restarts: done,
                    status: status.clone(),
                });
            }
            self.restart(
                node,
                done + 1,
                policy.backoff_s,
                status,
                children,
                graph,
                ports,
                run,
                respawn,
            )?;
            restarted = true;
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn restart(
        &mut self,
        node: &ServiceNode,
        number: u32,
        backoff_s: f64,
        status: &str,
        children: &mut [Child],
        graph: &Graph,
        ports: &Ports,
        run: &mut RunAssembler,
        respawn: &Respawn<'_>,
    ) -> Result<(), LaunchError> {
        let name = &node.name;
        // What the dead process sent is still in the queues: read it before its node goes.
        ports.drain_into(run)?;
        let mut checkpoint = None;
        ports
            .checkpoints
            .drain(|m| checkpoint = Some(Box::new(*m)))?;
        let checkpoint = checkpoint.filter(|_| node.builtin.is_some_and(|b| b.name == "control"));
        if let (Some(cp), Some(command)) = (&checkpoint, run.last_command())
            && command > cp.header.seq
        {
            // It died between the command and the checkpoint of that step.
            eprintln!(
                "warning: the dead control's last step (frame {command}) was not checkpointed: \
                 the restarted one goes on from the step of frame {}",
                cp.header.seq
            );
        }
        if respawn.lockstep {
            // The frames exposed that no command answered: the one in flight, exposed again.
            let exposed = run.last_frame().map_or(0, |f| f + 1);
            let answered = run.last_command().map_or(0, |c| c + 1);
            self.frames_lost += exposed.saturating_sub(answered);
        } else if self.outage.is_none() {
            self.outage = Some((run.dropped(), usize::MAX));
        }
        eprintln!(
            "warning: service `{name}` died during the run ({status}); starting it again \
             (restart {number}) in {backoff_s} s"
        );
        let until = Instant::now() + Duration::from_secs_f64(backoff_s);
        while Instant::now() < until {
            if trifocal_runtime::domain::termination_requested() {
                return Err(LaunchError::Interrupted);
            }
            ports.drain_into(run)?;
            std::thread::sleep(POLL.min(until.saturating_duration_since(Instant::now())));
        }
        // The dead node's ports still count as connected (and hold the topics' publisher
        // slots) until its resources are removed.
        respawn.domain.remove_dead_nodes()?;
        let mut again = node.clone();
        again.env.push((RESTART_ENV.to_owned(), number.to_string()));
        if checkpoint.is_some() {
            again.env.push((RESTORE_ENV.to_owned(), number.to_string()));
        }
        let child = children::spawn(&again, respawn.domain, respawn.run_dir)?;
        let slot = children
            .iter_mut()
            .find(|c| c.name == *name)
            .expect("the dead child is one of the children");
        *slot = child;
        *self.counts.entry(name.clone()).or_default() += 1;

        let deadline = Instant::now() + RECONNECT_TIMEOUT;
        loop {
            if trifocal_runtime::domain::termination_requested() {
                return Err(LaunchError::Interrupted);
            }
            children::check(children)?;
            ports.drain_into(run)?;
            let missing = ports.missing(graph);
            if missing.is_empty() {
                break;
            }
            if Instant::now() > deadline {
                return Err(LaunchError::NotConnected {
                    timeout: RECONNECT_TIMEOUT,
                    missing,
                });
            }
            std::thread::sleep(POLL);
        }
        // Its subscribers are connected: a plain send reaches them (no history needed).
        if let Some(cp) = checkpoint {
            ports.checkpoint_out.send(|m| {
                *m = *cp;
                m.header.source = source::LAUNCHER;
            })?;
        }
        let is_tensor = node.builtin.is_some_and(|b| b.name == "tensor");
        if let Some(refs) = ports
            .latest_references
            .borrow()
            .as_ref()
            .filter(|_| is_tensor)
        {
            ports.references_out.send(|m| {
                *m = **refs;
                m.header.source = source::LAUNCHER;
            })?;
        }
        // Lockstep: the frame in flight again; realtime: a reading for a restarted control.
        self.resumes += 1;
        ports.run_control.send(|m| {
            m.header = Header::new(self.resumes, monotonic_ns(), source::LAUNCHER);
            m.command = run_command::RESUME;
        })?;
        ports.plant_waker.wake()?;
        if let Some((dropped, _)) = self.outage {
            self.outage = Some((dropped, run.steps_recorded()));
        }
        eprintln!("service `{name}` started again, the run goes on");
        Ok(())
    }
}
