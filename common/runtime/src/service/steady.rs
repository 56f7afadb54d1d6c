//! The steady state's heap allocations, counted by `alloc_count` (a service binary installs
//! `alloc_count::CountingAllocator` as its global allocator).

use trifocal_pipeline::scenario::Scenario;

/// Heap allocations of a service in its steady state, counted by `alloc_count` (install
/// `alloc_count::CountingAllocator` as the binary's global allocator): from the frame at half
/// the run's length (the law has long started) to the end, with the samples the service sent
/// meanwhile (iceoryx2 allocates once per loan). Saved as `steady_<service>.txt`:
/// `frames allocations samples_sent`.
pub(super) struct SteadyState {
    from_seq: u64,
    /// (allocations, samples sent) when the window opened.
    start: Option<(u64, u64)>,
    /// The counts when the latest frame began: the window ends there, so that the shutdown's
    /// own allocations (logging, files) are not counted.
    latest: (u64, u64),
    frames: u64,
}

impl SteadyState {
    pub(super) fn new(scenario: &Scenario) -> Self {
        Self {
            from_seq: trifocal_pipeline::runner::RunLength::new(scenario).max_steps() / 2,
            start: None,
            latest: (0, 0),
            frames: 0,
        }
    }

    /// Call once per frame handled, before handling it.
    pub(super) fn frame(&mut self, seq: u64) {
        let now = (
            alloc_count::process_allocations(),
            crate::ipc::samples_sent(),
        );
        if self.start.is_none() && seq >= self.from_seq {
            self.start = Some(now);
        }
        if self.start.is_some() {
            self.latest = now;
            self.frames += 1;
        }
    }

    /// (frames handled in full, heap allocations, samples sent) of the steady state: from the
    /// start of its first frame to the start of the latest one.
    pub(super) fn counts(&self) -> (u64, u64, u64) {
        match self.start {
            Some((a, s)) => (self.frames - 1, self.latest.0 - a, self.latest.1 - s),
            None => (0, 0, 0),
        }
    }
}
