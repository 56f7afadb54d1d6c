//! What the services (camera, tensor, control, plant) and the launcher share around the
//! pipeline's stages:
//! - [`assemble`], a multi-process run's record from the samples of its topics;
//! - [`convert`], the one place where the stages' plain types meet the message contract;
//! - [`ipc`], the contract's topics as iceoryx2 publishers and subscribers with wake-ups;
//! - [`domain`], iceoryx2 domains, their registry and the cleanup of stale resources;
//! - [`graph`], the run's process graph: the contract's services and the scenario's own;
//! - [`service`], the service harness: a service binary's command line, logging, loop, latency
//!   and steady-state files, written once;
//! - [`camera`], the camera harness on top: a camera is its capture code;
//! - [`task`], the tensor and control services' message-level logic without IPC: the services
//!   and an offline replay of recorded messages run the same code;
//! - [`signals`], SIGINT / SIGTERM / SIGHUP as a clean stop, SIGTSTP / SIGCONT as a pause;
//! - [`process`], child processes, CPU time and CPU pinning for the launcher and the bench.

pub mod assemble;
pub mod camera;
pub mod convert;
pub mod domain;
pub mod graph;
pub mod ipc;
pub mod process;
pub mod replay;
pub mod service;
pub mod signals;
pub mod task;
