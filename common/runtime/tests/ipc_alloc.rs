//! The per-frame iceoryx2 calls of the services, under a counting allocator: receiving,
//! waiting on a listener and updating connections allocate nothing; a send allocates exactly
//! one block inside iceoryx2 0.10 (its loaned sample's shared state), which is what the
//! services' steady-state check (`heap_allocations == samples_sent`) relies on.

use std::time::{Duration, Instant};

use trifocal_msgs as msgs;
use trifocal_runtime::domain::Domain;
use trifocal_runtime::ipc::{Publisher, Subscriber, samples_sent};
use trifocal_runtime::service::{Wake, wait_on};

#[global_allocator]
static GLOBAL: alloc_count::CountingAllocator = alloc_count::CountingAllocator;

use alloc_count::allocations_during;

/// The test's own domain, released even when an assertion fails.
struct TestDomain(Domain);

impl Drop for TestDomain {
    fn drop(&mut self) {
        let _ = self.0.remove_dead_nodes();
        self.0.release_if_unused();
    }
}

#[test]
fn per_frame_ipc_allocates_only_iceoryx2s_block_per_loan() {
    let guard = TestDomain(Domain::new(&format!("alloc{}", std::process::id())).unwrap());
    let domain = &guard.0;
    {
        let node = domain.node("probe").unwrap();
        let publisher = Publisher::<msgs::FeatureFrame>::new(&node).unwrap();
        let subscriber = Subscriber::<msgs::FeatureFrame>::new(&node, 2).unwrap();
        // Warm-up: connections are made on the first send, and iceoryx2's signal handler
        // (which `wait_on` asks about termination) is set up lazily on the first wait.
        for _ in 0..3 {
            publisher.send(|m| m.time_s = 1.0).unwrap();
            wait_on(subscriber.listener(), Some(Instant::now())).unwrap();
            subscriber.drain(|_| {}).unwrap();
        }
        let sent_before = samples_sent();
        let send = allocations_during(|| publisher.send(|m| m.time_s = 2.0).unwrap());
        assert_eq!(samples_sent() - sent_before, 1);
        let wait = allocations_during(|| {
            let soon = Some(Instant::now() + Duration::from_secs(5));
            assert_eq!(wait_on(subscriber.listener(), soon).unwrap(), Wake::Events);
        });
        let mut got = 0.0;
        let drain = allocations_during(|| {
            subscriber.drain(|m| got = m.time_s).unwrap();
        });
        assert_eq!(got, 2.0);
        let update = allocations_during(|| publisher.update_connections().unwrap());
        let timeout = allocations_during(|| {
            let now = Some(Instant::now() + Duration::from_millis(5));
            assert_eq!(wait_on(subscriber.listener(), now).unwrap(), Wake::Deadline);
        });
        assert_eq!(
            (send, wait, drain, update, timeout),
            (1, 0, 0, 0, 0),
            "allocations of (send, wait, drain, update_connections, timed-out wait)"
        );
    }
}
