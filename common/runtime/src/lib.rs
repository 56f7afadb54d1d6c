//! What the services (camera, tensor, control, plant) and the launcher share around the
//! pipeline's stages:
//! - [`assemble`], a multi-process run's record from the samples of its topics;
//! - [`convert`], the one place where the stages' plain types meet the message contract;
//! - [`ipc`], the contract's topics as iceoryx2 publishers and subscribers with wake-ups;
//! - [`domain`], iceoryx2 domains, their registry and the cleanup of stale resources;
//! - [`graph`], the run's process graph: the contract's services and the scenario's own;
//! - [`service`], a service binary's command line, logging and latency files;
//! - [`process`], child processes and CPU time for the launcher and the bench.

pub mod assemble;
pub mod convert;
pub mod domain;
pub mod graph;
pub mod ipc;
pub mod process;
pub mod service;
