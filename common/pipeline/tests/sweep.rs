//! The sweep over starts: the starts are deterministic and per-index, respect their ranges and
//! cover the bearing circle; the outcomes do not depend on the number of threads; starts behind
//! the target converge; the report's counts add up.

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use trifocal_pipeline::scenario::Scenario;
use trifocal_pipeline::sweep::{
    OutcomeKind, StartDistribution, SweepOutcome, bearing_deg, distance_m, report, run_sweep,
    start, starts, sweep_csv,
};

fn hypercatadioptric(overrides: &[&str]) -> Scenario {
    let path = Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../launch/scenarios/l2-hypercatadioptric.toml"
    ));
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    Scenario::load_with_overrides(path, &overrides).unwrap_or_else(|e| panic!("{e}"))
}

fn behind() -> StartDistribution {
    StartDistribution {
        distance_m: (8.0, 12.0),
        bearing_deg: (-30.0, 30.0),
        heading_deg: (-20.0, 20.0),
    }
}

/// The parts of an outcome that must not depend on the scheduling (everything but the
/// summary's latency and wall time).
fn key(o: &SweepOutcome) -> String {
    let s = o.summary.as_ref().map(|s| {
        format!(
            "{:?} {:?} {} {:?} {:?} {} {} {:?}",
            s.final_pose,
            s.final_error,
            s.converged,
            s.failure,
            s.warning,
            s.steps,
            s.max_abs_v_mps,
            s.virtual_target
        )
    });
    format!(
        "{} {:?} {} {:?} {:?} {:?} {}",
        o.index,
        o.start,
        o.psi0_deg,
        o.kind,
        s,
        o.error,
        String::from_utf8_lossy(&o.steps_csv)
    )
}

#[test]
fn starts_are_deterministic_and_depend_only_on_seed_and_index() {
    let d = StartDistribution::default();
    let a = starts(&d, 50, 7);
    assert_eq!(a, starts(&d, 50, 7));
    // Adding starts does not change the earlier ones.
    assert_eq!(a[..20], starts(&d, 20, 7)[..]);
    for (i, s) in a.iter().enumerate() {
        assert_eq!(*s, start(&d, 7, i));
    }
    // Another seed gives other starts.
    let b = starts(&d, 50, 8);
    assert!(a.iter().zip(&b).all(|(p, q)| p != q));
    // All distinct.
    for i in 0..a.len() {
        for j in 0..i {
            assert_ne!(a[i], a[j], "{i} {j}");
        }
    }
}

#[test]
fn starts_respect_the_ranges_and_cover_the_bearing_circle() {
    let d = StartDistribution::default();
    let s = starts(&d, 2000, 1);
    let mut bins = [0usize; 12];
    for p in &s {
        let r = distance_m(*p);
        assert!((5.0 - 1e-9..15.0 + 1e-9).contains(&r), "{p:?}");
        assert!((-80.0..80.0).contains(&p[2]), "{p:?}");
        let b = bearing_deg(*p);
        bins[(((b + 180.0) / 30.0) as usize).min(11)] += 1;
    }
    // Uniform in bearing: about 167 per 30-deg bin.
    assert!(bins.iter().all(|&n| (110..230).contains(&n)), "{bins:?}");

    // The convention: bearing 0 is straight behind the target, +90 towards +x.
    let at = |beta: f64| StartDistribution {
        distance_m: (10.0, 10.0),
        bearing_deg: (beta, beta),
        heading_deg: (5.0, 5.0),
    };
    let p = start(&at(0.0), 3, 0);
    assert!(
        p[0].abs() < 1e-12 && (p[1] + 10.0).abs() < 1e-12 && p[2] == 5.0,
        "{p:?}"
    );
    let p = start(&at(90.0), 3, 0);
    assert!((p[0] - 10.0).abs() < 1e-12 && p[1].abs() < 1e-9, "{p:?}");
    let p = start(&at(30.0), 3, 0);
    assert!((bearing_deg(p) - 30.0).abs() < 1e-9, "{p:?}");
    // Behind the target psi0 = -bearing.
    assert!(((p[0] / p[1]).atan().to_degrees() + 30.0).abs() < 1e-9);

    // Narrow ranges are respected.
    for p in starts(&behind(), 500, 2) {
        assert!((8.0..12.0).contains(&distance_m(p)), "{p:?}");
        assert!((-30.0..30.0).contains(&bearing_deg(p)), "{p:?}");
        assert!((-20.0..20.0).contains(&p[2]), "{p:?}");
    }
    assert!(StartDistribution::default().validate().is_ok());
    let bad = StartDistribution {
        distance_m: (3.0, 2.0),
        ..StartDistribution::default()
    };
    assert!(bad.validate().is_err());
}

#[test]
fn outcomes_do_not_depend_on_the_thread_count() {
    let base = hypercatadioptric(&[]);
    let mut s = starts(&StartDistribution::default(), 6, 11);
    // An invalid start (|phi| >= 90 deg) becomes an outcome with an error.
    s.push([1.0, -10.0, 95.0]);
    let calls = AtomicUsize::new(0);
    let one = run_sweep(&base, &s, 1, |done, total| {
        assert!(done >= 1 && done <= total && total == 7);
        calls.fetch_add(1, Ordering::Relaxed);
    });
    assert_eq!(calls.load(Ordering::Relaxed), 7);
    let two = run_sweep(&base, &s, 2, |_, _| {});
    let many = run_sweep(&base, &s, 16, |_, _| {});
    assert_eq!(one.len(), 7);
    for (i, o) in one.iter().enumerate() {
        assert_eq!(o.index, i);
        assert_eq!(o.start, s[i]);
        assert_eq!(key(o), key(&two[i]), "start {i}");
        assert_eq!(key(o), key(&many[i]), "start {i}");
    }
    let last = &one[6];
    assert_eq!(last.kind, OutcomeKind::Error);
    assert!(last.summary.is_none() && last.steps_csv.is_empty());
    assert!(
        last.error.as_deref().unwrap().contains("phi"),
        "{:?}",
        last.error
    );
    for o in &one[..6] {
        assert!(o.summary.is_some() && o.error.is_none(), "{:?}", o.error);
        assert!(o.steps_csv.starts_with(b"seq,t_s,"));
        // The scenario's own seed is kept: the same scene for every start.
        assert_eq!(o.summary.as_ref().unwrap().seed, base.seed);
    }

    let r = report(&one);
    assert_eq!(r.total, 7);
    assert_eq!(r.errors, 1);
    assert_eq!(r.converged + r.failed + r.errors, r.total);
    let c = r.by_outcome;
    assert_eq!(
        c.converged
            + c.outside_tolerance
            + c.features_lost
            + c.heading_limit
            + c.estimation_failed
            + c.control_failed
            + c.camera_failed
            + c.error,
        r.total
    );
    assert_eq!(r.by_bearing.len(), 12);
    assert_eq!(r.by_bearing.iter().map(|b| b.total).sum::<usize>(), 7);
    assert_eq!(
        r.by_bearing.iter().map(|b| b.converged).sum::<usize>(),
        r.converged
    );
    assert_eq!(r.by_psi0.iter().map(|b| b.total).sum::<usize>(), 7);
    assert_eq!(r.by_heading.iter().map(|b| b.total).sum::<usize>(), 6); // phi = 95 is outside
    assert_eq!(r.inside_domain.total + r.outside_domain.total, 7);
    assert!((r.success_rate - r.converged as f64 / 7.0).abs() < 1e-15);
    serde_json::to_string(&r).unwrap();

    let csv = sweep_csv(&one);
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 8);
    assert!(lines[0].starts_with("index,x_m,y_m,phi_deg,"));
    assert!(lines[7].starts_with("6,1,-10,95,"), "{}", lines[7]);
    assert!(lines[7].contains(",error,false,,,"), "{}", lines[7]);
}

#[test]
fn starts_behind_the_target_converge() {
    let base = hypercatadioptric(&[]);
    let s = starts(&behind(), 6, 5);
    let out = run_sweep(&base, &s, 2, |_, _| {});
    let r = report(&out);
    for o in &out {
        let s = o.summary.as_ref().unwrap();
        eprintln!(
            "{:?} psi0 {:.1}: {:?} {:.4} m {:.3} deg {:?}",
            o.start,
            o.psi0_deg,
            o.kind,
            s.final_error.position_m,
            s.final_error.orientation_deg,
            s.failure
        );
    }
    assert!(r.converged >= 5, "{r:?}");
    assert_eq!(r.inside_domain.total, 6);
    assert!(r.median_position_error_m_converged.unwrap() < base.tolerance.position_m);
}

/// The measured domain of the default distribution (100 starts, hypercatadioptric, 0.5 px).
/// About 1 s in release: `cargo test --release -p trifocal-pipeline --test sweep -- --ignored
/// --nocapture`.
#[test]
#[ignore = "measurement: prints the success rate of 100 default starts"]
fn measure_default_distribution() {
    let base = hypercatadioptric(&[]);
    let s = starts(&StartDistribution::default(), 100, 1);
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let t = std::time::Instant::now();
    let out = run_sweep(&base, &s, threads, |_, _| {});
    let wall = t.elapsed().as_secs_f64();
    let r = report(&out);
    println!("{}", serde_json::to_string_pretty(&r).unwrap());
    for o in out.iter().filter(|o| !o.converged()) {
        let e = o.summary.as_ref().map(|s| &s.final_error);
        println!(
            "not converged: #{} start {:.2?} bearing {:.1} psi0 {:.1}: {} {e:?} {:?}",
            o.index,
            o.start,
            bearing_deg(o.start),
            o.psi0_deg,
            o.kind.label(),
            o.failure()
        );
    }
    println!(
        "100 starts in {wall:.2} s on {threads} threads: success {:.0}% (inside |psi0| < 50: \
         {}/{}; outside: {}/{})",
        100.0 * r.success_rate,
        r.inside_domain.converged,
        r.inside_domain.total,
        r.outside_domain.converged,
        r.outside_domain.total
    );
}
