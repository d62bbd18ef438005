//! End to end against the real capsim FMU (packaged with `cargo xtask fmu --dev` if
//! needed) at the coarsest resolution that runs (4 nodes per capsule diameter), with the
//! capsule started near the axis and a high threshold so every run is short
//! (T*_steady ≈ 0.57 γ̇m t, about 0.3 s per run): the whole path — FMU load, baseline,
//! parallel scan, Brent, report, cache — in a few seconds. Not a physics check.

mod common;

use std::process::Command;

#[test]
fn the_real_fmu_runs_end_to_end_at_the_coarsest_resolution() {
    let fmu = common::package_fmu(false);
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("report");
    let fmu_s = fmu.to_str().unwrap();
    let report_s = report.to_str().unwrap();
    let args = [
        "--fmu",
        fmu_s,
        "--resolution",
        "4",
        "--set",
        "r0_over_R=0.12",
        "--set",
        "migration_threshold=0.08",
        "--scan-points",
        "4",
        "--f-min",
        "0.01",
        "--f-max",
        "1",
        "--tolerance",
        "0.1",
        "--jobs",
        "2",
        "--report",
        report_s,
        "--json",
    ];
    let run = || {
        let out = Command::new(env!("CARGO_BIN_EXE_capsim-opt"))
            .args(args)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(out.status.success(), "capsim-opt failed:\n{stderr}");
        let v: serde_json::Value =
            serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
        (v, stderr)
    };
    let (first, stderr) = run();
    eprintln!("{stderr}");
    let f_opt = first["f_opt"].as_f64().unwrap();
    let ratio = first["ratio_at_opt"].as_f64().unwrap();
    let t_steady = first["refine"]["t_steady"].as_f64().unwrap();
    assert!((0.01..=1.0).contains(&f_opt), "{first}");
    assert!(
        ratio.is_finite() && ratio > 0.0 && ratio < first["refine"]["penalty"].as_f64().unwrap()
    );
    assert!(t_steady > 0.0 && t_steady < 5.0, "T*_steady = {t_steady}");
    assert_eq!(first["resolution"].as_f64(), Some(4.0));
    assert!(first["simulations"].as_u64().unwrap() >= 5);
    for f in ["evaluations.csv", "result.json", "ratio_vs_frequency.svg"] {
        assert!(report.join(f).is_file(), "{f} missing");
    }
    // The capsule deforms as it moves: every finished run reports a positive peak D12.
    let csv = std::fs::read_to_string(report.join("evaluations.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = header
        .iter()
        .position(|h| *h == "peak_d12")
        .expect("peak_d12 column");
    let status = header.iter().position(|h| *h == "status").unwrap();
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        if f[status] == "ok" {
            let d: f64 = f[col].parse().unwrap();
            assert!(d > 0.0 && d < 1.0, "peak D12 {d} in {l}");
        }
    }
    let (second, _) = run();
    assert_eq!(second["simulations"].as_u64(), Some(0));
    assert_eq!(second["f_opt"].as_f64(), Some(f_opt));
}

/// With no numerics on the command line the search takes the `fine` preset after a `fast`
/// scan (the README's main job); any numerics given keep the search as asked. Checked from
/// the header and the error of a run whose t_max is too short for any crossing (so the
/// test does not run the ten-minute search).
#[test]
fn with_no_numerics_the_search_is_fine_after_a_fast_scan() {
    let fmu = common::package_fmu(false);
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("report");
    let run = |extra: &[&str]| {
        let mut args = vec![
            "--fmu",
            fmu.to_str().unwrap(),
            "--report",
            report.to_str().unwrap(),
            "--t-max",
            "0.01",
            "--fresh",
        ];
        args.extend_from_slice(extra);
        let out = Command::new(env!("CARGO_BIN_EXE_capsim-opt"))
            .args(&args)
            .output()
            .unwrap();
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr)
    };
    let default = run(&[]);
    // The header names the refinement's preset (3 = fine); the first run is the scan's
    // baseline at preset 1 (fast), which cannot cross by t_max.
    assert!(default.contains("preset=3"), "{default}");
    assert!(default.contains("(A = 0, preset=1)"), "{default}");
    let given = run(&["--resolution", "4"]);
    assert!(!given.contains("preset="), "{given}");
}
