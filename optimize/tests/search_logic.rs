//! The search logic on closure objectives (no FMU needed): Brent inside the bracket,
//! penalties, the cache, the cache key, multi-fidelity, the sweep.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};

use capsim_opt::cache::cache_key;
use capsim_opt::search::{best_bracket, linspace, parallel_map};
use capsim_opt::{
    search, sweep, Cache, EvalStatus, Evaluator, FnSimulator, Phase, RunSettings, SearchConfig,
    SearchError, SimFailure, SimRequest, SimResult, SweepConfig,
};

/// The test FMU's model: r decays at rate k = 1 + 0.8 A exp(−((log10 f + 2)/0.5)²), so
/// T* = ln(r0/thr)/k, minimal at f* = 0.01 with ratio 1/(1 + 0.8 A).
fn bump(req: &SimRequest) -> Result<SimResult, SimFailure> {
    let r0 = req.params.get("r0_over_R").copied().unwrap_or(0.45);
    let thr = req
        .params
        .get("migration_threshold")
        .copied()
        .unwrap_or(0.024);
    let x = req.frequency.log10();
    let k = 1.0 + req.amplitude * 0.8 * (-((x + 2.0) / 0.5).powi(2)).exp();
    let t = (r0 / thr).ln() / k;
    Ok(SimResult {
        migration_time: (t <= req.t_max).then_some(t),
        path_length: Some(r0 - thr),
        peak_d12: None,
    })
}

fn run(
    sim: &FnSimulator<impl Fn(&SimRequest) -> Result<SimResult, SimFailure> + Sync>,
    cfg: &SearchConfig,
) -> capsim_opt::SearchResult {
    let cache = Cache::in_memory();
    let eval = Evaluator::new(sim, &cache, 0.05);
    search(&eval, cfg).unwrap()
}

/// Upper bound on evaluations of a default search (1 baseline + 12 scan + Brent).
const MAX_EVALUATIONS: usize = 30;

#[test]
fn brent_finds_the_bump_minimum_within_tolerance() {
    let sim = FnSimulator::new("bump", bump);
    for amplitude in [0.25, 1.0, 4.0] {
        let cfg = SearchConfig {
            amplitude,
            ..SearchConfig::default()
        };
        let r = run(&sim, &cfg);
        assert!(
            (r.log10_f_opt + 2.0).abs() <= cfg.tolerance_log10,
            "A = {amplitude}: log10 f_opt = {} (want −2 ± {})",
            r.log10_f_opt,
            cfg.tolerance_log10
        );
        let exact = 1.0 / (1.0 + 0.8 * amplitude);
        assert!(
            (r.ratio_at_opt - exact).abs() < 1e-3 * exact,
            "{} vs {exact}",
            r.ratio_at_opt
        );
        assert!(
            r.evaluations <= MAX_EVALUATIONS,
            "{} evaluations",
            r.evaluations
        );
        assert_eq!(r.simulations, r.evaluations);
        assert!(r.bracket[0] < 0.01 && 0.01 < r.bracket[1]);
        assert_eq!(r.scan_frequencies.len(), 12);
        assert_eq!(r.penalized_evaluations, 0);
    }
}

#[test]
fn brent_finds_an_off_grid_parabola_minimum() {
    // Ratio = 0.6 + 0.3 (x − x*)², x* between scan points.
    let x_star = -0.7317;
    let sim = FnSimulator::new("parabola", move |req: &SimRequest| {
        let x = req.frequency.log10();
        let ratio = if req.amplitude == 0.0 {
            1.0
        } else {
            0.6 + 0.3 * (x - x_star).powi(2)
        };
        Ok(SimResult {
            migration_time: Some(10.0 * ratio),
            path_length: None,
            peak_d12: None,
        })
    });
    for tol in [0.02, 0.005] {
        let cfg = SearchConfig {
            tolerance_log10: tol,
            ..SearchConfig::default()
        };
        let r = run(&sim, &cfg);
        assert!(
            (r.log10_f_opt - x_star).abs() <= tol,
            "tol {tol}: {}",
            r.log10_f_opt
        );
        assert!((r.ratio_at_opt - 0.6).abs() < 1e-3);
        assert!(r.evaluations <= MAX_EVALUATIONS);
    }
}

#[test]
fn failures_are_penalized_and_the_search_goes_on() {
    // Above f* = 1 the model fails, in (0.3, 1] it panics, below f* = 0.002 it never
    // crosses.
    let sim = FnSimulator::new("bump-failing", |req: &SimRequest| {
        if req.frequency > 1.0 {
            return Err(SimFailure("the FMU discarded the step (test)".into()));
        }
        if req.amplitude > 0.0 && req.frequency < 0.002 {
            return Ok(SimResult {
                migration_time: None,
                path_length: None,
                peak_d12: None,
            });
        }
        if req.frequency > 0.3 && req.frequency <= 1.0 {
            panic!("a panicking simulator is a failure too");
        }
        bump(req)
    });
    let cache = Cache::in_memory();
    let eval = Evaluator::new(&sim, &cache, 0.05);
    let r = search(&eval, &SearchConfig::default()).unwrap();
    assert!((r.log10_f_opt + 2.0).abs() <= 0.02, "{}", r.log10_f_opt);
    let evals = eval.evaluations();
    let failed: Vec<_> = evals
        .iter()
        .filter(|e| e.status == EvalStatus::Failed)
        .collect();
    let none: Vec<_> = evals
        .iter()
        .filter(|e| e.status == EvalStatus::NoCrossing)
        .collect();
    assert!(failed.len() >= 3, "scan points above f* = 0.3 fail");
    assert_eq!(none.len(), 1, "f* = 0.001 does not cross");
    let penalty = r.refine.penalty;
    assert_eq!(penalty, 2.0 * r.refine.t_max / r.refine.t_steady);
    assert!(penalty.is_finite() && penalty > 1.0);
    for e in failed.iter().chain(none.iter()) {
        assert_eq!(e.ratio, penalty);
        assert!(e.reason.as_deref().is_some_and(|s| !s.is_empty()));
    }
    assert!(failed
        .iter()
        .any(|e| e.reason.as_deref().unwrap().contains("discarded")));
    assert!(failed
        .iter()
        .any(|e| e.reason.as_deref().unwrap().contains("panicked")));
    assert_eq!(r.penalized_evaluations, failed.len() + none.len());
}

#[test]
fn a_rerun_with_the_cache_makes_no_new_simulation() {
    let calls = AtomicUsize::new(0);
    let sim = FnSimulator::new("bump", |req: &SimRequest| {
        calls.fetch_add(1, Ordering::SeqCst);
        bump(req)
    });
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cache.jsonl");
    let cfg = SearchConfig {
        run: RunSettings {
            jobs: 2,
            ..RunSettings::default()
        },
        ..SearchConfig::default()
    };
    let first = {
        let cache = Cache::open(&path, false).unwrap();
        let eval = Evaluator::new(&sim, &cache, 0.05);
        search(&eval, &cfg).unwrap()
    };
    let n = calls.load(Ordering::SeqCst);
    assert_eq!(first.simulations, n);
    assert_eq!(first.cached_evaluations, 0);
    let lines = std::fs::read_to_string(&path).unwrap().lines().count();
    assert_eq!(lines, n, "one cache line per simulation");

    let cache = Cache::open(&path, false).unwrap();
    let eval = Evaluator::new(&sim, &cache, 0.05);
    let second = search(&eval, &cfg).unwrap();
    assert_eq!(
        calls.load(Ordering::SeqCst),
        n,
        "the rerun called the simulator"
    );
    assert_eq!(second.simulations, 0);
    assert_eq!(second.cached_evaluations, second.evaluations);
    assert_eq!(second.f_opt, first.f_opt);
    assert_eq!(second.ratio_at_opt, first.ratio_at_opt);

    // --fresh ignores the entries.
    let cache = Cache::open(&path, true).unwrap();
    let eval = Evaluator::new(&sim, &cache, 0.05);
    let third = search(&eval, &cfg).unwrap();
    assert_eq!(third.simulations, n);
    assert_eq!(third.f_opt, first.f_opt);
}

#[test]
fn failures_are_cached_too() {
    let calls = AtomicUsize::new(0);
    let sim = FnSimulator::new("failing", |req: &SimRequest| {
        calls.fetch_add(1, Ordering::SeqCst);
        if req.frequency > 1.0 {
            return Err(SimFailure("boom".into()));
        }
        bump(req)
    });
    let cache = Cache::in_memory();
    let cfg = SearchConfig::default();
    let eval = Evaluator::new(&sim, &cache, 0.05);
    search(&eval, &cfg).unwrap();
    let n = calls.load(Ordering::SeqCst);
    let eval = Evaluator::new(&sim, &cache, 0.05);
    let again = search(&eval, &cfg).unwrap();
    assert_eq!((calls.load(Ordering::SeqCst), again.simulations), (n, 0));
    assert!(again.penalized_evaluations > 0);
}

#[test]
fn the_cache_key_depends_on_every_input() {
    let mut p = BTreeMap::new();
    p.insert("resolution".to_string(), 12.0);
    p.insert("Ca".to_string(), 0.1);
    let base = cache_key("capsim {guid}", 1.0, 0.01, &p, 0.05);
    assert_eq!(
        base,
        cache_key("capsim {guid}", 1.0, 0.01, &p.clone(), 0.05)
    );
    let mut variants = vec![
        cache_key("capsim {other-guid}", 1.0, 0.01, &p, 0.05),
        cache_key("capsim {guid}", 1.0 + 1e-15, 0.01, &p, 0.05),
        cache_key("capsim {guid}", 1.0, 0.010000000000000002, &p, 0.05),
        cache_key("capsim {guid}", 1.0, 0.01, &p, 0.025),
    ];
    for name in p.keys() {
        let mut q = p.clone();
        *q.get_mut(name).unwrap() += 1e-9;
        variants.push(cache_key("capsim {guid}", 1.0, 0.01, &q, 0.05));
    }
    let mut extra = p.clone();
    extra.insert("threads".into(), 2.0);
    variants.push(cache_key("capsim {guid}", 1.0, 0.01, &extra, 0.05));
    for (i, v) in variants.iter().enumerate() {
        assert_ne!(*v, base, "variant {i} has the same key");
        for w in &variants[i + 1..] {
            assert_ne!(v, w);
        }
    }
}

#[test]
fn a_longer_t_max_reruns_only_runs_that_did_not_cross() {
    let calls = AtomicUsize::new(0);
    let sim = FnSimulator::new("bump", |req: &SimRequest| {
        calls.fetch_add(1, Ordering::SeqCst);
        bump(req)
    });
    let cache = Cache::in_memory();
    let t_cross = bump(&SimRequest {
        amplitude: 1.0,
        frequency: 1.0,
        params: BTreeMap::new(),
        t_max: 100.0,
        step: 0.05,
        threads: None,
    })
    .unwrap()
    .migration_time
    .unwrap();
    let fid = |t_max: f64| capsim_opt::search::Fidelity {
        params: BTreeMap::new(),
        t_steady: 3.0,
        t_max,
        penalty: 10.0,
    };
    let eval = Evaluator::new(&sim, &cache, 0.05);
    let short = eval.evaluate(Phase::Scan, 1.0, 1.0, &fid(t_cross * 0.5));
    assert_eq!(short.status, EvalStatus::NoCrossing);
    let same = eval.evaluate(Phase::Scan, 1.0, 1.0, &fid(t_cross * 0.4));
    assert!(
        same.cached,
        "a shorter t_max is answered by the no-crossing entry"
    );
    let long = eval.evaluate(Phase::Scan, 1.0, 1.0, &fid(t_cross * 2.0));
    assert!(!long.cached && long.status == EvalStatus::Ok);
    let longer = eval.evaluate(Phase::Scan, 1.0, 1.0, &fid(t_cross * 3.0));
    assert!(longer.cached, "a crossing answers every t_max beyond it");
    assert_eq!(calls.load(Ordering::SeqCst), 2);
}

#[test]
fn the_scan_is_the_same_with_one_or_two_jobs() {
    let sim = FnSimulator::new("bump", bump);
    let one = run(&sim, &SearchConfig::default());
    let two = run(
        &sim,
        &SearchConfig {
            run: RunSettings {
                jobs: 2,
                ..RunSettings::default()
            },
            ..SearchConfig::default()
        },
    );
    assert_eq!(one.f_opt, two.f_opt);
    assert_eq!(one.evaluations, two.evaluations);
}

#[test]
fn multi_fidelity_scans_coarse_and_refines_fine() {
    // The coarse model's minimum is off by 0.15 decades (less than half the scan spacing,
    // 0.34); the fine one's is at −2.
    let sim = FnSimulator::new("mf", two_fidelities);
    let mut fine = BTreeMap::new();
    fine.insert("resolution".to_string(), 12.0);
    let mut coarse = BTreeMap::new();
    coarse.insert("resolution".to_string(), 6.0);
    let cache = Cache::in_memory();
    let eval = Evaluator::new(&sim, &cache, 0.05);
    let cfg = SearchConfig {
        params: fine,
        scan_params: Some(coarse),
        ..SearchConfig::default()
    };
    let r = search(&eval, &cfg).unwrap();
    assert_eq!(r.scan.t_steady, 1.5);
    assert_eq!(r.refine.t_steady, 3.0);
    let baselines = eval
        .evaluations()
        .iter()
        .filter(|e| e.phase == Phase::Baseline)
        .count();
    assert_eq!(baselines, 2);
    // The coarse scan's bracket contains the fine minimum, so Brent finds it.
    assert!((r.log10_f_opt + 2.0).abs() <= 0.02, "{}", r.log10_f_opt);
}

/// The multi-fidelity test model: the coarse minimum is 0.15 decades off the fine one.
fn two_fidelities(req: &SimRequest) -> Result<SimResult, SimFailure> {
    let res = req.params.get("resolution").copied().unwrap_or(12.0);
    let shift = if res < 12.0 { 0.15 } else { 0.0 };
    let x = req.frequency.log10();
    let k = 1.0 + req.amplitude * 0.8 * (-((x + 2.0 - shift) / 0.5).powi(2)).exp();
    Ok(SimResult {
        migration_time: Some((res / 4.0) / k),
        path_length: None,
        peak_d12: None,
    })
}

#[test]
fn with_two_jobs_the_fine_baseline_runs_beside_the_coarse_scan() {
    // Each call is logged as (fine?, A, threads asked for), in the order the calls start.
    let log = std::sync::Mutex::new(Vec::new());
    let sim = FnSimulator::new("mf", |req: &SimRequest| {
        let fine = req.params.get("resolution") == Some(&12.0);
        log.lock().unwrap().push((fine, req.amplitude, req.threads));
        two_fidelities(req)
    });
    let params = |r: f64| BTreeMap::from([("resolution".to_string(), r)]);
    let cfg = |jobs: usize| SearchConfig {
        params: params(12.0),
        scan_params: Some(params(6.0)),
        run: RunSettings {
            jobs,
            ..RunSettings::default()
        },
        ..SearchConfig::default()
    };
    let mut results = Vec::new();
    for jobs in [1, 2] {
        log.lock().unwrap().clear();
        let cache = Cache::in_memory();
        let eval = Evaluator::new(&sim, &cache, 0.05).with_serial_threads(Some(2));
        results.push(search(&eval, &cfg(jobs)).unwrap());
        let calls = log.lock().unwrap().clone();
        let fine_baseline = calls
            .iter()
            .position(|&(fine, a, _)| fine && a == 0.0)
            .expect("a fine baseline");
        let coarse_baseline = calls
            .iter()
            .position(|&(fine, a, _)| !fine && a == 0.0)
            .expect("a coarse baseline");
        // Brent's serial runs (fine, pulsatile, the serial phases' threads).
        let first_brent = calls
            .iter()
            .position(|&(fine, a, t)| fine && a > 0.0 && t == Some(2))
            .expect("Brent's runs");
        if jobs == 1 {
            // One job: the fine baseline first, on the serial phases' threads.
            assert_eq!(fine_baseline, 0, "{calls:?}");
            assert_eq!(calls[fine_baseline].2, Some(2));
        } else {
            // Two jobs: the coarse baseline first; the fine one on its own job beside the
            // scan (the model's default threads, as the scan points), before Brent. Where
            // among the scan points it starts is up to the thread scheduler (the model here
            // answers at once).
            assert_eq!(coarse_baseline, 0, "{calls:?}");
            assert!(fine_baseline < first_brent, "{calls:?}");
            assert_eq!(calls[fine_baseline].2, None);
        }
        // Brent's runs come after the whole scan, at the fine fidelity, serial threads.
        // With two jobs its first two points (known from the bracket alone) run first, on
        // the free job while the fine baseline runs, with the model's default threads; Brent
        // then finds them in the cache.
        let last_scan = calls
            .iter()
            .rposition(|&(fine, a, _)| !fine && a > 0.0)
            .unwrap();
        let opening = if jobs == 1 { 0 } else { 2 };
        let after: Vec<_> = calls[last_scan + 1..]
            .iter()
            .copied()
            .filter(|&(_, a, _)| a > 0.0)
            .collect();
        assert!(after[..opening]
            .iter()
            .all(|&(fine, a, t)| fine && a > 0.0 && t.is_none()));
        assert!(after[opening..]
            .iter()
            .all(|&(fine, a, t)| fine && a > 0.0 && t == Some(2)));
        // Every refinement point ran in this search (none is reported as a cache hit) and
        // no run is wasted: as many fine pulsatile runs as Brent evaluates.
        let refine: Vec<bool> = eval
            .evaluations()
            .iter()
            .filter(|e| e.phase == capsim_opt::search::Phase::Refine)
            .map(|e| e.cached)
            .collect();
        assert!(refine.len() > 3, "{refine:?}");
        assert!(refine.iter().all(|&c| !c), "{refine:?}");
        assert_eq!(after.len(), refine.len(), "{calls:?}");
    }
    // The same answer either way.
    assert_eq!(results[0].f_opt, results[1].f_opt);
    assert_eq!(results[0].refine, results[1].refine);
    assert_eq!(results[0].scan, results[1].scan);
    assert_eq!(results[0].evaluations, results[1].evaluations);
    assert!((results[1].log10_f_opt + 2.0).abs() <= 0.02);
}

#[test]
fn a_failing_baseline_or_scan_stops_with_a_clear_error() {
    let sim = FnSimulator::new("never", |_req: &SimRequest| {
        Ok(SimResult {
            migration_time: None,
            path_length: None,
            peak_d12: None,
        })
    });
    let cache = Cache::in_memory();
    let eval = Evaluator::new(&sim, &cache, 0.05);
    let e = search(&eval, &SearchConfig::default()).unwrap_err();
    assert!(matches!(e, SearchError::Baseline { .. }), "{e}");
    assert!(e.to_string().contains("--t-max"), "{e}");

    let sim = FnSimulator::new("scan-fails", |req: &SimRequest| {
        if req.amplitude > 0.0 {
            Err(SimFailure("always".into()))
        } else {
            bump(req)
        }
    });
    let eval = Evaluator::new(&sim, &cache, 0.05);
    let e = search(&eval, &SearchConfig::default()).unwrap_err();
    assert!(
        matches!(e, SearchError::AllFailed { ref reasons } if reasons.len() == 12),
        "{e}"
    );

    let eval = Evaluator::new(&sim, &cache, 0.05);
    let bad = SearchConfig {
        f_min: 1.0,
        f_max: 0.1,
        ..SearchConfig::default()
    };
    assert!(matches!(search(&eval, &bad), Err(SearchError::Config(_))));
}

#[test]
fn sweep_evaluates_every_pair_with_v_star() {
    let sim = FnSimulator::new("bump", bump);
    let cache = Cache::in_memory();
    let eval = Evaluator::new(&sim, &cache, 0.05);
    let cfg = SweepConfig {
        amplitudes: vec![0.25, 1.0, 4.0],
        frequencies: vec![0.001, 0.01, 0.1, 1.0],
        params: BTreeMap::new(),
        run: RunSettings {
            jobs: 2,
            ..RunSettings::default()
        },
    };
    let r = sweep(&eval, &cfg).unwrap();
    assert_eq!(r.points.len(), 12);
    assert_eq!(r.simulations, 13);
    for p in &r.points {
        let t = p.migration_time.unwrap();
        let l = p.path_length.unwrap();
        assert!((p.v_star.unwrap() - l / (4.0 * t)).abs() < 1e-12);
    }
    let at = |a: f64, f: f64| {
        r.points
            .iter()
            .find(|p| p.amplitude == a && p.frequency == f)
            .unwrap()
            .ratio
    };
    assert!((at(4.0, 0.01) - 1.0 / 4.2).abs() < 1e-12);
    assert!(at(4.0, 0.01) < at(1.0, 0.01) && at(1.0, 0.01) < at(0.25, 0.01));
}

#[test]
fn helpers() {
    assert_eq!(linspace(0.0, 1.0, 3), vec![0.0, 0.5, 1.0]);
    assert_eq!(
        best_bracket(&[0.0, 1.0, 2.0, 3.0], &[3.0, 1.0, 2.0, 5.0]),
        (1, 0.0, 2.0)
    );
    assert_eq!(
        best_bracket(&[0.0, 1.0, 2.0], &[0.5, 1.0, 2.0]),
        (0, 0.0, 1.0)
    );
    assert_eq!(
        best_bracket(&[0.0, 1.0, 2.0], &[3.0, 1.0, 0.0]),
        (2, 1.0, 2.0)
    );
    let out = parallel_map(3, &[1, 2, 3, 4, 5], |x| x * 10);
    assert_eq!(out, vec![10, 20, 30, 40, 50]);
}

#[test]
fn a_minimum_beyond_the_range_is_reported_at_the_edge() {
    // Decreasing in f*: the best point is f_max itself, which only the scan evaluates.
    let sim = FnSimulator::new("monotone", |req: &SimRequest| {
        let x = req.frequency.log10();
        let ratio = if req.amplitude == 0.0 {
            1.0
        } else {
            0.9 - 0.05 * x
        };
        Ok(SimResult {
            migration_time: Some(2.0 * ratio),
            path_length: None,
            peak_d12: None,
        })
    });
    let cfg = SearchConfig {
        f_min: 0.01,
        f_max: 1.0,
        ..SearchConfig::default()
    };
    let r = run(&sim, &cfg);
    assert!(r.at_range_edge && r.from_scan, "{r:?}");
    assert_eq!(r.f_opt, 1.0);
    assert!((r.ratio_at_opt - 0.9).abs() < 1e-12);
    assert_eq!(r.t_star_at_opt, Some(1.8));
    // An interior minimum is neither.
    let r = run(&FnSimulator::new("bump", bump), &SearchConfig::default());
    assert!(!r.at_range_edge && !r.from_scan);
}

#[test]
fn one_at_a_time_phases_ask_for_all_threads() {
    use std::sync::Mutex;
    let seen: Mutex<Vec<(f64, Option<usize>)>> = Mutex::new(Vec::new());
    let sim = FnSimulator::new("bump", |req: &SimRequest| {
        seen.lock().unwrap().push((req.amplitude, req.threads));
        bump(req)
    });
    let cache = Cache::in_memory();
    let eval = Evaluator::new(&sim, &cache, 0.05).with_serial_threads(Some(2));
    let r = search(&eval, &SearchConfig::default()).unwrap();
    let phases: Vec<_> = eval.evaluations().iter().map(|e| e.phase).collect();
    drop(eval);
    drop(sim);
    let seen = seen.into_inner().unwrap();
    assert_eq!(seen.len(), r.simulations);
    let serial = seen.iter().filter(|(_, t)| *t == Some(2)).count();
    let parallel = seen.iter().filter(|(_, t)| t.is_none()).count();
    assert_eq!(
        parallel,
        phases.iter().filter(|p| **p == Phase::Scan).count()
    );
    assert_eq!(serial, r.simulations - parallel);
    assert_eq!(seen[0], (0.0, Some(2)), "the baseline runs alone");
}

/// `brent_opening` is where argmin's BrentOpt evaluates first and second, bit for bit.
#[test]
fn brent_opening_is_where_brent_starts() {
    use argmin::core::{CostFunction, Executor};
    use argmin::solver::brent::BrentOpt;
    struct Record<'a>(&'a std::sync::Mutex<Vec<f64>>);
    impl CostFunction for Record<'_> {
        type Param = f64;
        type Output = f64;
        fn cost(&self, x: &f64) -> Result<f64, argmin::core::Error> {
            self.0.lock().unwrap().push(*x);
            Ok((x + 1.3).powi(2) + 0.1 * (5.0 * x).sin())
        }
    }
    for (lo, hi) in [(-1.6549, -0.98238), (-3.0, -2.3), (0.1, 0.7)] {
        let seen = std::sync::Mutex::new(Vec::new());
        let solver = BrentOpt::new(lo, hi).set_tolerance(f64::EPSILON.sqrt(), 0.01);
        Executor::new(Record(&seen), solver)
            .configure(|s| s.max_iters(40))
            .run()
            .unwrap();
        let seen = seen.into_inner().unwrap();
        let [u1, u2] = capsim_opt::search::brent_opening(lo, hi);
        assert_eq!(seen[0].to_bits(), u1.to_bits(), "[{lo}, {hi}]: {seen:?}");
        assert_eq!(seen[1].to_bits(), u2.to_bits(), "[{lo}, {hi}]: {seen:?}");
    }
}

/// A scan whose minimum lies a decade away from the refinement's brackets the wrong place:
/// Brent's answer sits at the bracket's end and the result says so; a scan at the
/// refinement's own minimum does not.
#[test]
fn a_misplaced_scan_bracket_is_flagged() {
    for (shift, flagged) in [(1.0, true), (0.15, false)] {
        let sim = FnSimulator::new("mf-far", move |req: &SimRequest| {
            let res = req.params.get("resolution").copied().unwrap_or(12.0);
            let s = if res < 12.0 { shift } else { 0.0 };
            let x = req.frequency.log10();
            let k = 1.0 + req.amplitude * 0.8 * (-((x + 2.0 - s) / 0.3).powi(2)).exp();
            Ok(SimResult {
                migration_time: Some((res / 4.0) / k),
                path_length: None,
                peak_d12: None,
            })
        });
        let params = |r: f64| BTreeMap::from([("resolution".to_string(), r)]);
        let cfg = SearchConfig {
            params: params(12.0),
            scan_params: Some(params(6.0)),
            run: RunSettings {
                jobs: 2,
                ..RunSettings::default()
            },
            ..SearchConfig::default()
        };
        let cache = Cache::in_memory();
        let eval = Evaluator::new(&sim, &cache, 0.05);
        let r = search(&eval, &cfg).unwrap();
        assert_eq!(r.at_bracket_edge, flagged, "shift {shift}: {r:?}");
        assert!(!r.at_range_edge);
    }
}
