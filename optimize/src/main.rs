//! `capsim-opt`: the command line. See `docs/optimizer.md`.

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use capsim_opt::fmu_sim::FmuSimulator;
use capsim_opt::report;
use capsim_opt::search::{self, Evaluation};
use capsim_opt::{Cache, Evaluator, RunSettings, SearchConfig, Simulator, SweepConfig};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// Find the pulsation frequency f* that minimizes the capsule's migration time T*, by
/// driving the capsim FMU (or any FMI 2.0 co-simulation FMU with the inputs `amplitude`,
/// `frequency` and the output `r_over_R`).
///
/// With no subcommand it runs the search (`capsim-opt search`) with these options.
#[derive(Parser, Debug)]
#[command(version, args_conflicts_with_subcommands = true)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    search: SearchArgs,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Scan log10 f* in [f_min, f_max], then refine the best bracket with Brent's method.
    Search(SearchArgs),
    /// T*/T*_steady, V* and L* against f* for several amplitudes (the paper's Fig. 4a).
    Sweep(SweepArgs),
}

#[derive(Args, Debug, Clone)]
struct Common {
    /// The FMU (default: $CARGO_TARGET_DIR/fmu/capsim.fmu, else target/fmu/capsim.fmu in
    /// the current directory or the workspace).
    #[arg(long, value_name = "PATH")]
    fmu: Option<PathBuf>,
    /// Set an FMU parameter by name (repeatable), e.g. --set Ca=0.1.
    #[arg(long = "set", value_name = "NAME=VALUE", value_parser = parse_set)]
    set: Vec<(String, f64)>,
    /// Shorthand for --set resolution=N (lattice nodes per capsule diameter).
    #[arg(long, value_name = "N")]
    resolution: Option<u32>,
    /// Accuracy preset of the capsim FMU: fast (resolution 8, Euler), balanced (12, RK4: the
    /// FMU's defaults) or fine (16, RK4, u = 0.01: f_opt = 0.048 at A = 1, in the paper's
    /// range); shorthand for --set preset=1|2|3. Each preset's measured error and cost:
    /// docs/accuracy.md. A search given no numerics at all (no preset, resolution, scan
    /// options, nor --set of preset, resolution, lattice_velocity, rk4, double_precision)
    /// runs --preset fine --scan-preset fast with a capsim FMU (about 10 minutes on 2
    /// cores, docs/optimizer.md).
    #[arg(long, value_name = "NAME", value_parser = ["fast", "balanced", "fine"])]
    preset: Option<String>,
    /// Shorthand for --set threads=N (solver threads inside one simulation).
    #[arg(long, value_name = "N")]
    threads: Option<u32>,
    /// Simulations run in parallel (default: cores / FMU threads, at least 1).
    #[arg(long, value_name = "N")]
    jobs: Option<usize>,
    /// End of every run if the threshold is not crossed (γ̇m t). Default: the baseline
    /// runs to --t-max-cap, evaluations to min(3 T*_steady, cap).
    #[arg(long, value_name = "T")]
    t_max: Option<f64>,
    /// Upper limit of the automatic t_max (γ̇m t).
    #[arg(long, value_name = "T", default_value_t = 100.0)]
    t_max_cap: f64,
    /// Automatic t_max = FACTOR × T*_steady.
    #[arg(long, value_name = "FACTOR", default_value_t = 3.0)]
    t_max_factor: f64,
    /// Communication step (γ̇m t); the crossing is interpolated between steps.
    #[arg(long, value_name = "H", default_value_t = 0.05)]
    step: f64,
    /// Ratio given to a failed or non-crossing run (default 2 · t_max/T*_steady).
    #[arg(long, value_name = "RATIO")]
    penalty: Option<f64>,
    /// Threshold on r/R for the host-side crossing (default: the FMU's
    /// migration_threshold).
    #[arg(long, value_name = "R")]
    threshold: Option<f64>,
    /// Report directory (evaluations.csv, result.json, the SVG plot, the cache).
    #[arg(long, value_name = "DIR", default_value = "out/capsim-opt")]
    report: PathBuf,
    /// Cache file (default: REPORT/cache.jsonl).
    #[arg(long, value_name = "PATH")]
    cache: Option<PathBuf>,
    /// Reuse finished simulations from the cache (the default).
    #[arg(long, conflicts_with = "fresh")]
    resume: bool,
    /// Ignore the cache's entries (new ones are still appended).
    #[arg(long)]
    fresh: bool,
    /// Print the result as one JSON object on stdout (the table goes to stderr).
    #[arg(long)]
    json: bool,
    /// Turn on the FMU's debug logging and print its messages.
    #[arg(long)]
    fmu_log: bool,
}

#[derive(Args, Debug, Clone)]
struct SearchArgs {
    #[command(flatten)]
    common: Common,
    /// Pulsation amplitude A.
    #[arg(long, value_name = "A", default_value_t = 1.0)]
    amplitude: f64,
    /// Lower end of the frequency range.
    #[arg(long, value_name = "F", default_value_t = 1e-3)]
    f_min: f64,
    /// Upper end of the frequency range.
    #[arg(long, value_name = "F", default_value_t = 5.0)]
    f_max: f64,
    /// Points of the log-spaced scan (ends included).
    #[arg(long, value_name = "N", default_value_t = 12)]
    scan_points: usize,
    /// Brent's tolerance in log10 f*.
    #[arg(long, value_name = "DLOG10F", default_value_t = 0.02)]
    tolerance: f64,
    /// Most evaluations in the Brent refinement.
    #[arg(long, value_name = "N", default_value_t = 40)]
    max_refine: u64,
    /// Resolution of the scan (multi-fidelity; --resolution is used for the refinement).
    #[arg(long, value_name = "N", conflicts_with = "scan_preset")]
    scan_resolution: Option<u32>,
    /// Accuracy preset of the scan (multi-fidelity; --preset or the FMU's settings are used
    /// for the refinement), e.g. --preset fine --scan-preset balanced: the paper's range at
    /// about half the cost of --preset fine alone (docs/optimizer.md).
    #[arg(long, value_name = "NAME", value_parser = ["fast", "balanced", "fine"])]
    scan_preset: Option<String>,
}

#[derive(Args, Debug, Clone)]
struct SweepArgs {
    #[command(flatten)]
    common: Common,
    /// Amplitudes A, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "0.25,1,4")]
    amplitudes: Vec<f64>,
    /// Frequencies f*, comma separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0.001,0.003,0.01,0.03,0.1,0.3,1,3"
    )]
    frequencies: Vec<f64>,
}

fn parse_set(s: &str) -> Result<(String, f64), String> {
    let (k, v) = s
        .split_once('=')
        .ok_or_else(|| format!("expected NAME=VALUE, got \"{s}\""))?;
    let v = match v.trim() {
        "true" => 1.0,
        "false" => 0.0,
        t => t
            .parse::<f64>()
            .map_err(|_| format!("the value of {k} must be a number, got \"{v}\""))?,
    };
    Ok((k.trim().to_string(), v))
}

fn default_fmu() -> Result<PathBuf> {
    let mut tried = Vec::new();
    if let Some(t) = std::env::var_os("CARGO_TARGET_DIR") {
        tried.push(PathBuf::from(t).join("fmu/capsim.fmu"));
    }
    tried.push(PathBuf::from("target/fmu/capsim.fmu"));
    let ws = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    tried.push(ws.join("target/fmu/capsim.fmu"));
    for p in &tried {
        if p.is_file() {
            return Ok(p.clone());
        }
    }
    bail!(
        "no FMU found (looked at {}); build it with `cargo xtask fmu` in the workspace, or pass --fmu PATH",
        tried
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    )
}

struct Setup {
    sim: FmuSimulator,
    /// Solver threads for the one-at-a-time phases (all cores, unless the user fixed
    /// `threads`).
    serial_threads: Option<usize>,
    cache: Cache,
    params: BTreeMap<String, f64>,
    run: RunSettings,
    fmu_path: PathBuf,
    /// The default numerics were taken (see [`setup`]): `params` has the `fine` preset and
    /// the search scans with `fast`.
    default_numerics: bool,
}

/// Opens the FMU and gathers the parameters, threads, jobs, cache and run settings.
///
/// With `allow_default_numerics` (a search given no scan options), no numerics on the
/// command line (no `--preset`, `--resolution`, nor `--set` of a [`NUMERICS`] parameter) and
/// an FMU with capsim's `preset` parameter, the search takes the `fine` preset (resolution
/// 16, u = 0.01) for Brent after a `fast` scan (resolution 8). At A = 1 the `fast` scan picks
/// the same bracket as the `balanced` and the `fine` scans ([2.2e-2, 1.0e-1]), so the answer
/// is the `fine` one, f_opt = 0.0481, in about 9–10 minutes on 2 cores (docs/optimizer.md,
/// session 9). `--preset balanced` gives the FMU's own defaults (resolution 12, one
/// fidelity, about 5 minutes). Any other FMU keeps its own settings.
fn setup(c: &Common, allow_default_numerics: bool) -> Result<Setup> {
    let fmu_path = match &c.fmu {
        Some(p) => p.clone(),
        None => default_fmu()?,
    };
    let fmu = fmi2_host::Fmu::open(&fmu_path)
        .with_context(|| format!("cannot open the FMU {}", fmu_path.display()))?;
    let mut params: BTreeMap<String, f64> = c.set.iter().cloned().collect();
    if let Some(r) = c.resolution {
        params.insert("resolution".into(), r as f64);
    }
    if let Some(t) = c.threads {
        params.insert("threads".into(), t as f64);
    }
    if let Some(p) = &c.preset {
        if c.resolution.is_some() {
            bail!("--preset {p} sets the resolution: drop --resolution or the preset");
        }
        params.insert("preset".into(), preset_number(p));
    }
    let has_presets = fmu
        .model_description()
        .variable("preset")
        .and_then(|v| v.max.as_deref()?.parse::<f64>().ok())
        .is_some_and(|max| max >= 3.0);
    let default_numerics =
        allow_default_numerics && has_presets && !NUMERICS.iter().any(|k| params.contains_key(*k));
    if default_numerics {
        params.insert("preset".into(), preset_number("fine"));
    }
    let sim = FmuSimulator::new(fmu, &params, c.threshold, c.fmu_log)
        .with_context(|| format!("the FMU {} cannot be optimized", fmu_path.display()))?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let serial_threads = (sim.has_threads() && !params.contains_key("threads")).then_some(cores);
    let jobs = match c.jobs {
        Some(0) => bail!("--jobs must be at least 1"),
        Some(j) => j,
        None => (cores / sim.threads_per_run(&params).max(1)).max(1),
    };
    let cache_path = c
        .cache
        .clone()
        .unwrap_or_else(|| c.report.join("cache.jsonl"));
    let cache = Cache::open(&cache_path, c.fresh)?;
    if cache.skipped_lines > 0 {
        eprintln!(
            "warning: {} unreadable line(s) in {} skipped",
            cache.skipped_lines,
            cache_path.display()
        );
    }
    let run = RunSettings {
        t_max: c.t_max,
        t_max_factor: c.t_max_factor,
        t_max_cap: c.t_max_cap,
        penalty: c.penalty,
        baseline_frequency: sim.start_frequency().filter(|f| *f > 0.0).unwrap_or(0.01),
        jobs,
    };
    Ok(Setup {
        sim,
        serial_threads,
        cache,
        params,
        run,
        fmu_path,
        default_numerics,
    })
}

/// The table of evaluations, printed as they finish.
struct Table {
    to_stderr: bool,
    bar: ProgressBar,
}

impl Table {
    fn new(json: bool, planned: u64) -> Self {
        let bar = if std::io::stdout().is_terminal() && std::io::stderr().is_terminal() {
            let b = ProgressBar::with_draw_target(Some(planned), ProgressDrawTarget::stderr());
            b.set_style(
                ProgressStyle::with_template(
                    "{spinner} [{elapsed_precise}] {pos}/{len} evaluations  {msg}",
                )
                .expect("valid template"),
            );
            b
        } else {
            ProgressBar::hidden()
        };
        let t = Self {
            to_stderr: json,
            bar,
        };
        t.line(format!(
            "{:<8} {:>6} {:>11} {:>10} {:>8} {:>9}  status",
            "phase", "A", "f*", "T*", "ratio", "wall_s"
        ));
        t
    }

    fn line(&self, s: String) {
        if self.bar.is_hidden() {
            if self.to_stderr {
                eprintln!("{s}");
            } else {
                println!("{s}");
            }
        } else {
            self.bar.println(s);
        }
    }

    fn row(&self, e: &Evaluation) {
        let t = e
            .migration_time
            .map_or("-".to_string(), |t| format!("{t:.4}"));
        let mut status = e.status.as_str().to_string();
        if e.cached {
            status.push_str(" (cached)");
        }
        if let Some(r) = &e.reason {
            status.push_str(": ");
            status.push_str(&r.replace('\n', " | "));
        }
        self.line(format!(
            "{:<8} {:>6} {:>11.4e} {:>10} {:>8.4} {:>9.2}  {}",
            e.phase.as_str(),
            e.amplitude,
            e.frequency,
            t,
            e.ratio,
            e.wall_s,
            status
        ));
        if self.bar.position() >= self.bar.length().unwrap_or(0) {
            self.bar.inc_length(1);
        }
        self.bar.set_message(format!(
            "last: {} f* = {:.3e}",
            e.phase.as_str(),
            e.frequency
        ));
        self.bar.inc(1);
    }
}

/// The FMU's `preset` value of a preset name (1 = fast, 2 = balanced, 3 = fine).
fn preset_number(name: &str) -> f64 {
    match name {
        "fast" => 1.0,
        "balanced" => 2.0,
        _ => 3.0,
    }
}

/// The scan's parameters of a multi-fidelity search (None: the scan uses `params`):
/// `params` with the scan's resolution (custom settings: a preset would override it) or with
/// the scan's preset instead of the refinement's.
fn multi_fidelity_scan(
    params: &BTreeMap<String, f64>,
    scan_resolution: Option<u32>,
    scan_preset: Option<&str>,
) -> Result<Option<BTreeMap<String, f64>>> {
    let mut p = params.clone();
    match (scan_resolution, scan_preset) {
        (None, None) => return Ok(None),
        (Some(_), Some(_)) => bail!("--scan-resolution and --scan-preset: give one of the two"),
        (Some(r), None) => {
            if p.remove("preset").is_some_and(|v| v != 0.0) {
                bail!("--scan-resolution with --preset: the preset fixes the resolution; use --resolution N --scan-resolution M, or --scan-preset NAME");
            }
            p.insert("resolution".into(), r as f64);
        }
        (None, Some(name)) => {
            p.insert("preset".into(), preset_number(name));
        }
    }
    Ok(Some(p))
}

/// FMU parameters that set the numerics (a search given any of them keeps them as given).
const NUMERICS: [&str; 5] = [
    "preset",
    "resolution",
    "lattice_velocity",
    "rk4",
    "double_precision",
];

fn run_search(a: &SearchArgs) -> Result<()> {
    let scan_given = a.scan_preset.is_some() || a.scan_resolution.is_some();
    let s = setup(&a.common, !scan_given)?;
    // The default search: `fine` after a `fast` scan (see `Setup::default_numerics`).
    let scan_preset = a
        .scan_preset
        .as_deref()
        .or(s.default_numerics.then_some("fast"));
    let scan_params = multi_fidelity_scan(&s.params, a.scan_resolution, scan_preset)?;
    let cfg = SearchConfig {
        amplitude: a.amplitude,
        f_min: a.f_min,
        f_max: a.f_max,
        scan_points: a.scan_points,
        tolerance_log10: a.tolerance,
        max_refine_iters: a.max_refine,
        params: s.params.clone(),
        scan_params,
        run: s.run.clone(),
    };
    let planned = 1 + a.scan_points as u64 + u64::from(cfg.scan_params.is_some());
    let msg = format!(
        "capsim-opt: {} | A = {} | f* in [{}, {}] | scan {} points | tolerance {} in log10 f* | jobs {} | {}",
        s.fmu_path.display(),
        a.amplitude,
        a.f_min,
        a.f_max,
        a.scan_points,
        a.tolerance,
        s.run.jobs,
        search::format_params(&s.params)
    );
    if a.common.json {
        eprintln!("{msg}");
    } else {
        println!("{msg}");
    }
    let table = Table::new(a.common.json, planned);
    let observer = |e: &Evaluation| table.row(e);
    let eval = Evaluator::new(&s.sim, &s.cache, a.common.step)
        .with_observer(&observer)
        .with_serial_threads(s.serial_threads);
    let result = search::search(&eval, &cfg);
    table.bar.finish_and_clear();
    let result = result?;
    let evals = eval.evaluations();

    let mut json = report_json(&s, &a.common.report, &result)?;
    let obj = json.as_object_mut().expect("an object");
    obj.insert(
        "resolution".into(),
        cfg.params.get("resolution").copied().into(),
    );
    obj.insert(
        "scan_resolution".into(),
        cfg.scan_params
            .as_ref()
            .unwrap_or(&cfg.params)
            .get("resolution")
            .copied()
            .into(),
    );
    // The FMU's preset of the refinement and of the scan (0 or absent: custom settings).
    obj.insert("preset".into(), cfg.params.get("preset").copied().into());
    obj.insert(
        "scan_preset".into(),
        cfg.scan_params
            .as_ref()
            .unwrap_or(&cfg.params)
            .get("preset")
            .copied()
            .into(),
    );
    obj.insert("jobs".into(), s.run.jobs.into());
    obj.insert(
        "report".into(),
        a.common.report.display().to_string().into(),
    );
    let mut with_evals = json.clone();
    with_evals
        .as_object_mut()
        .expect("an object")
        .insert("evaluation_list".into(), serde_json::to_value(&evals)?);
    report::write_json(&a.common.report.join("result.json"), &with_evals)?;
    report::write_evaluations_csv(&a.common.report.join("evaluations.csv"), &evals)?;
    report::plot_search(
        &a.common.report.join("ratio_vs_frequency.svg"),
        &result,
        &evals,
    )?;

    if a.common.json {
        if result.at_range_edge {
            eprintln!(
                "warning: the optimum is at the edge of [{}, {}]; the minimum may lie outside: widen --f-min/--f-max",
                a.f_min, a.f_max
            );
        }
        if result.at_bracket_edge {
            eprintln!(
                "warning: the optimum is at the edge of the scan's bracket [{:.4e}, {:.4e}]: the refinement's minimum may lie outside it; rerun with a scan closer to the refinement (e.g. --scan-preset balanced, or no --scan-preset)",
                result.bracket[0], result.bracket[1]
            );
        }
        println!("{}", serde_json::to_string(&json)?);
    } else {
        println!();
        if result.from_scan {
            println!(
                "f_opt        = {:.5e}  (log10 = {:.4}: the scan point at the edge of the range, better than Brent's iterates)",
                result.f_opt, result.log10_f_opt
            );
        } else {
            println!(
                "f_opt        = {:.5e}  (log10 = {:.4}, within ±{} of the minimizer if unimodal in [{:.4e}, {:.4e}])",
                result.f_opt, result.log10_f_opt, result.tolerance_log10, result.bracket[0], result.bracket[1]
            );
        }
        println!(
            "ratio_at_opt = {:.5}  (T* = {}, T*_steady = {:.5})",
            result.ratio_at_opt,
            result
                .t_star_at_opt
                .map_or("-".into(), |t| format!("{t:.5}")),
            result.refine.t_steady
        );
        println!(
            "simulations  = {} new, {} evaluations ({} from the cache, {} penalized)",
            result.simulations,
            result.evaluations,
            result.cached_evaluations,
            result.penalized_evaluations
        );
        println!("wall_time_s  = {:.2}", result.wall_time_s);
        if result.at_range_edge {
            println!(
                "warning: the optimum is at the edge of [{}, {}]; the minimum may lie outside: widen --f-min/--f-max",
                a.f_min, a.f_max
            );
        }
        if result.at_bracket_edge {
            println!(
                "warning: the optimum is at the edge of the scan's bracket [{:.4e}, {:.4e}]: the refinement's minimum may lie outside it; rerun with a scan closer to the refinement (e.g. --scan-preset balanced, or no --scan-preset)",
                result.bracket[0], result.bracket[1]
            );
        }
        println!("report       = {}", a.common.report.display());
    }
    Ok(())
}

fn run_sweep(a: &SweepArgs) -> Result<()> {
    let s = setup(&a.common, false)?;
    let cfg = SweepConfig {
        amplitudes: a.amplitudes.clone(),
        frequencies: a.frequencies.clone(),
        params: s.params.clone(),
        run: s.run.clone(),
    };
    let planned = 1 + (a.amplitudes.len() * a.frequencies.len()) as u64;
    let table = Table::new(a.common.json, planned);
    let observer = |e: &Evaluation| table.row(e);
    let eval = Evaluator::new(&s.sim, &s.cache, a.common.step)
        .with_observer(&observer)
        .with_serial_threads(s.serial_threads);
    let result = search::sweep(&eval, &cfg);
    table.bar.finish_and_clear();
    let result = result?;
    let json = report_json(&s, &a.common.report, &result)?;
    report::write_json(&a.common.report.join("result.json"), &json)?;
    let evals = eval.evaluations();
    report::write_evaluations_csv(&a.common.report.join("evaluations.csv"), &evals)?;
    report::plot_sweep(&a.common.report.join("sweep.svg"), &result)?;
    if a.common.json {
        println!("{}", serde_json::to_string(&json)?);
    } else {
        println!();
        println!(
            "T*_steady = {:.5}; {} points, {} new simulations, {:.2} s; report in {}",
            result.fidelity.t_steady,
            result.points.len(),
            result.simulations,
            result.wall_time_s,
            a.common.report.display()
        );
    }
    Ok(())
}

/// Create the report directory; the result as a JSON object with the FMU's path and identity.
fn report_json(
    s: &Setup,
    report: &std::path::Path,
    result: &impl serde::Serialize,
) -> Result<serde_json::Value> {
    std::fs::create_dir_all(report)
        .with_context(|| format!("cannot create the report directory {}", report.display()))?;
    let mut json = serde_json::to_value(result)?;
    let obj = json.as_object_mut().expect("an object");
    obj.insert("fmu".into(), s.fmu_path.display().to_string().into());
    obj.insert("model".into(), s.sim.identity().into());
    Ok(json)
}

fn main() {
    let cli = Cli::parse();
    let r = match &cli.command {
        None => run_search(&cli.search),
        Some(Command::Search(a)) => run_search(a),
        Some(Command::Sweep(a)) => run_sweep(a),
    };
    if let Err(e) = r {
        eprintln!("capsim-opt: error: {e:#}");
        std::process::exit(1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn multi_fidelity_scan_parameters() {
        let fine: BTreeMap<String, f64> = [("preset".to_string(), 3.0), ("Ca".to_string(), 1.2)]
            .into_iter()
            .collect();
        // No multi-fidelity: the scan uses the refinement's parameters.
        assert_eq!(multi_fidelity_scan(&fine, None, None).unwrap(), None);
        // A scan preset replaces the refinement's preset and keeps the rest.
        let scan = multi_fidelity_scan(&fine, None, Some("balanced"))
            .unwrap()
            .unwrap();
        assert_eq!(scan.get("preset"), Some(&2.0));
        assert_eq!(scan.get("Ca"), Some(&1.2));
        // A scan resolution cannot go with a preset (the preset would override it) ...
        let err = multi_fidelity_scan(&fine, Some(8), None).unwrap_err();
        assert!(err.to_string().contains("--scan-preset"), "{err}");
        // ... but goes with custom settings.
        let custom: BTreeMap<String, f64> =
            [("resolution".to_string(), 16.0)].into_iter().collect();
        let scan = multi_fidelity_scan(&custom, Some(12), None)
            .unwrap()
            .unwrap();
        assert_eq!(scan.get("resolution"), Some(&12.0));
        assert!(multi_fidelity_scan(&custom, Some(12), Some("fast")).is_err());
    }
}
