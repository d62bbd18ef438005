//! capsim-opt against the analytic test FMU (`capsim_test`, packaged by
//! `cargo xtask fmu --test --dev` if needed): T*(A, f*) = ln(r0/thr)/k with
//! k = 1 + 0.8 A exp(−((log10 f* + 2)/0.5)²), so the optimum is f* = 0.01 exactly with
//! T*/T*_steady = 1/(1 + 0.8 A).

mod common;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::Command;
use std::sync::OnceLock;

use capsim_opt::fmu_sim::FmuSimulator;
use capsim_opt::{search, Cache, EvalStatus, Evaluator, RunSettings, SearchConfig, SweepConfig};

/// At most this many evaluations (baseline + 12-point scan + Brent to 0.02 in log10 f*).
const MAX_EVALUATIONS: usize = 30;

fn fmu_path() -> &'static PathBuf {
    static P: OnceLock<PathBuf> = OnceLock::new();
    P.get_or_init(|| common::package_fmu(true))
}

fn simulator(params: &BTreeMap<String, f64>) -> FmuSimulator {
    let fmu = fmi2_host::Fmu::open(fmu_path()).expect("open the test FMU");
    FmuSimulator::new(fmu, params, None, false).expect("usable FMU")
}

fn config(amplitude: f64, params: BTreeMap<String, f64>) -> SearchConfig {
    SearchConfig {
        amplitude,
        params,
        run: RunSettings {
            jobs: 2,
            ..RunSettings::default()
        },
        ..SearchConfig::default()
    }
}

#[test]
fn finds_the_known_optimum_in_a_bounded_number_of_evaluations() {
    let sim = simulator(&BTreeMap::new());
    for amplitude in [1.0, 4.0] {
        let cache = Cache::in_memory();
        let eval = Evaluator::new(&sim, &cache, 0.05);
        let r = search(&eval, &config(amplitude, BTreeMap::new())).unwrap();
        assert!(
            (r.log10_f_opt + 2.0).abs() <= 0.02,
            "A = {amplitude}: log10 f_opt = {}",
            r.log10_f_opt
        );
        let exact = 1.0 / (1.0 + 0.8 * amplitude);
        assert!(
            (r.ratio_at_opt - exact).abs() < 2e-3,
            "A = {amplitude}: ratio {} vs {exact}",
            r.ratio_at_opt
        );
        assert!(
            r.evaluations <= MAX_EVALUATIONS,
            "{} evaluations",
            r.evaluations
        );
        assert_eq!(r.simulations, r.evaluations);
        // T*_steady = ln(0.45/0.024) (the host's crossing is the FMU's migration_time).
        assert!((r.refine.t_steady - (0.45f64 / 0.024).ln()).abs() < 1e-6);
    }
}

#[test]
fn a_rerun_with_the_cache_makes_zero_new_simulations() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cache.jsonl");
    let sim = simulator(&BTreeMap::new());
    let cfg = config(1.0, BTreeMap::new());
    let first = {
        let cache = Cache::open(&path, false).unwrap();
        search(&Evaluator::new(&sim, &cache, 0.05), &cfg).unwrap()
    };
    assert!(first.simulations > 0);
    // A new process would open the file again: so do we, with a new FMU load.
    let sim2 = simulator(&BTreeMap::new());
    let cache = Cache::open(&path, false).unwrap();
    let second = search(&Evaluator::new(&sim2, &cache, 0.05), &cfg).unwrap();
    assert_eq!(second.simulations, 0);
    assert_eq!(second.cached_evaluations, second.evaluations);
    assert_eq!(second.f_opt, first.f_opt);
    assert_eq!(second.ratio_at_opt, first.ratio_at_opt);
    // A changed parameter is a new key: it simulates again.
    let mut p = BTreeMap::new();
    p.insert("r0_over_R".to_string(), 0.4);
    let sim3 = simulator(&p);
    let third = search(&Evaluator::new(&sim3, &cache, 0.05), &config(1.0, p)).unwrap();
    assert_eq!(third.simulations, third.evaluations);
}

#[test]
fn a_failing_evaluation_is_penalized_and_the_search_ends() {
    let mut p = BTreeMap::new();
    p.insert("fail_above_frequency".to_string(), 1.0);
    let sim = simulator(&p);
    let cache = Cache::in_memory();
    let eval = Evaluator::new(&sim, &cache, 0.05);
    let r = search(&eval, &config(1.0, p)).unwrap();
    assert!((r.log10_f_opt + 2.0).abs() <= 0.02, "{}", r.log10_f_opt);
    let evals = eval.evaluations();
    let failed: Vec<_> = evals
        .iter()
        .filter(|e| e.status == EvalStatus::Failed)
        .collect();
    // Scan points 1.06, 2.31 and 5 are above 1.
    assert_eq!(failed.len(), 3, "{failed:#?}");
    for e in &failed {
        assert!(e.frequency > 1.0);
        assert_eq!(e.ratio, r.refine.penalty);
        let reason = e.reason.as_deref().unwrap();
        assert!(reason.contains("discarded"), "{reason}");
        assert!(
            reason.contains("fail_above_frequency"),
            "the FMU's log is in the reason: {reason}"
        );
    }
    assert_eq!(r.penalized_evaluations, 3);
}

#[test]
fn sweep_reproduces_the_analytic_ratios() {
    let sim = simulator(&BTreeMap::new());
    let cache = Cache::in_memory();
    let eval = Evaluator::new(&sim, &cache, 0.05);
    let cfg = SweepConfig {
        amplitudes: vec![0.25, 1.0, 4.0],
        frequencies: vec![0.001, 0.01, 0.1],
        params: BTreeMap::new(),
        run: RunSettings {
            jobs: 2,
            ..RunSettings::default()
        },
    };
    let r = capsim_opt::sweep(&eval, &cfg).unwrap();
    assert_eq!(r.points.len(), 9);
    for p in &r.points {
        let x: f64 = p.frequency.log10();
        let k = 1.0 + 0.8 * p.amplitude * (-((x + 2.0) / 0.5).powi(2)).exp();
        assert!((p.ratio - 1.0 / k).abs() < 1e-6, "{p:?}");
    }
}

fn run_cli(args: &[&str]) -> (serde_json::Value, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_capsim-opt"))
        .args(args)
        .output()
        .expect("run capsim-opt");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        out.status.success(),
        "capsim-opt {args:?} failed:\n{stderr}"
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let json = serde_json::from_str(stdout.trim())
        .unwrap_or_else(|e| panic!("--json must print one JSON object ({e}):\n{stdout}"));
    (json, stderr)
}

#[test]
fn the_command_line_writes_the_report_and_reuses_its_cache() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("report");
    let fmu = fmu_path().to_str().unwrap().to_string();
    let report_s = report.to_str().unwrap().to_string();
    let args = [
        "--fmu", &fmu, "--report", &report_s, "--json", "--jobs", "2",
    ];
    let (first, stderr) = run_cli(&args);
    for key in ["f_opt", "ratio_at_opt", "simulations", "wall_time_s"] {
        assert!(first.get(key).is_some(), "key {key} missing: {first}");
    }
    let f_opt = first["f_opt"].as_f64().unwrap();
    assert!((f_opt.log10() + 2.0).abs() <= 0.02, "{f_opt}");
    assert!(first["simulations"].as_u64().unwrap() as usize <= MAX_EVALUATIONS);
    assert!(
        stderr.contains("baseline"),
        "the table goes to stderr with --json:\n{stderr}"
    );
    for f in [
        "evaluations.csv",
        "result.json",
        "ratio_vs_frequency.svg",
        "cache.jsonl",
    ] {
        assert!(report.join(f).is_file(), "{f} missing");
    }
    let csv = std::fs::read_to_string(report.join("evaluations.csv")).unwrap();
    assert_eq!(
        csv.lines().count(),
        1 + first["evaluations"].as_u64().unwrap() as usize
    );
    let svg = std::fs::read_to_string(report.join("ratio_vs_frequency.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("optimum"));

    let (second, _) = run_cli(&args);
    assert_eq!(second["simulations"].as_u64(), Some(0));
    assert_eq!(second["f_opt"].as_f64(), Some(f_opt));
    let (fresh, _) = run_cli(&[&args[..], &["--fresh"]].concat());
    assert_eq!(fresh["simulations"], first["simulations"]);

    // The sweep subcommand.
    let (sweep, _) = run_cli(&[
        "sweep",
        "--fmu",
        &fmu,
        "--report",
        &report_s,
        "--json",
        "--amplitudes",
        "0.25,1,4",
        "--frequencies",
        "0.001,0.01,0.1",
    ]);
    assert_eq!(sweep["points"].as_array().unwrap().len(), 9);
    assert!(report.join("sweep.svg").is_file());
}

#[test]
fn the_command_line_explains_bad_input() {
    let fmu = fmu_path().to_str().unwrap().to_string();
    let bad = |args: &[&str], want: &str| {
        let out = Command::new(env!("CARGO_BIN_EXE_capsim-opt"))
            .args(args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} should fail");
        assert!(err.contains(want), "{args:?}: expected {want:?} in:\n{err}");
    };
    let dir = tempfile::tempdir().unwrap();
    let rep = dir.path().to_str().unwrap();
    bad(
        &["--fmu", &fmu, "--report", rep, "--set", "amplitud=2"],
        "close names: amplitude",
    );
    bad(
        &["--fmu", &fmu, "--report", rep, "--set", "r0_over_R"],
        "NAME=VALUE",
    );
    bad(
        &["--fmu", &fmu, "--report", rep, "--set", "r0_over_R=abc"],
        "must be a number",
    );
    bad(
        &["--fmu", "/nonexistent.fmu", "--report", rep],
        "/nonexistent.fmu",
    );
    bad(
        &[
            "--fmu", &fmu, "--report", rep, "--f-min", "1", "--f-max", "0.1",
        ],
        "f_min < f_max",
    );
}
