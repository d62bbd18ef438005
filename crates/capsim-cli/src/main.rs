//! `capsim`: the command-line front end of the capsule simulator.
//!
//! * `capsim run [SCENE.toml] [--out DIR]` — run a scene (built-in default without one);
//! * `capsim verify {poiseuille|womersley|membrane|all} [--json]` — verification cases;
//! * `capsim bench [--json]` — speed measurements.
//!
//! Exit status: 0 success, 2 a verification case failed (its report is still printed),
//! 1 any other error.

mod report;
mod run;
mod run_capsule;
mod run_shear;

/// Set by the Ctrl-C handler; run loops stop at the next output interval and keep their
/// files.
static INTERRUPTED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Whether Ctrl-C was pressed.
pub fn interrupted() -> bool {
    INTERRUPTED.load(std::sync::atomic::Ordering::Relaxed)
}
mod scene;
mod study;
mod vtk;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use scene::Scene;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "capsim",
    version,
    about = "Elastic capsule in pulsatile tube flow (lattice Boltzmann)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scene and write timeseries.csv and summary.json.
    Run {
        /// Scene file (TOML). Without one, the built-in default (scenes/default.toml).
        scene: Option<PathBuf>,
        /// Output directory (created if missing).
        #[arg(long, default_value = "out")]
        out: PathBuf,
        /// Worker threads (overrides numerics.threads; 0 = all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// End time in γ̇m t (overrides run.end_time, e.g. for a short check).
        #[arg(long)]
        end_time: Option<f64>,
    },
    /// Run a verification case against exact solutions.
    Verify {
        #[command(subcommand)]
        case: VerifyCase,
    },
    /// Long studies that write a report (docs/accuracy.md).
    Study {
        #[command(subcommand)]
        what: StudyKind,
    },
    /// Measure lattice speed (MLUPS), memory bandwidth and roofline fraction.
    Bench {
        /// Print the report as one JSON object.
        #[arg(long)]
        json: bool,
        /// Print the report as Markdown tables (docs/performance.md).
        #[arg(long, conflicts_with = "json")]
        markdown: bool,
        /// Short run (small lattices, few steps).
        #[arg(long)]
        quick: bool,
        /// Thread counts to measure, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        threads: Vec<usize>,
    },
}

/// The studies.
#[derive(Subcommand, Clone)]
enum StudyKind {
    /// Speed against error of every accuracy knob (resolution, u, f32/f64, Euler/RK4,
    /// kernel, mesh level, indicator interval): writes DIR/accuracy.md, accuracy.json and
    /// accuracy-pareto.svg. About 35 min on 2 cores (the fine-preset runs added in session
    /// 7 take about 4 of them).
    Accuracy {
        /// Output directory.
        #[arg(long, default_value = "docs")]
        out: PathBuf,
        /// Runs at a time (one thread each).
        #[arg(long, default_value_t = 2)]
        jobs: usize,
        /// Longest run, γ̇m t (a run stops 0.5 after its migration).
        #[arg(long, default_value_t = 20.0)]
        end_time: f64,
        /// Tiny version (CI test of the command; the numbers mean nothing).
        #[arg(long)]
        quick: bool,
        /// Rewrite the report from a finished study's accuracy.json (no runs).
        #[arg(long, value_name = "JSON")]
        from: Option<PathBuf>,
    },
    /// Error bar on the migration time T* of a capsule scene: runs it at the lattice
    /// velocity u, u/2 (and u/4 with `--levels 3`) and Richardson-extrapolates T* to u → 0
    /// (order 2 assumed with two levels, observed with three; docs/accuracy.md). Writes
    /// DIR/richardson.json and prints it.
    Richardson {
        /// Capsule scene (default: the built-in default scene).
        scene: Option<PathBuf>,
        /// Number of lattice velocities: 2 (u, u/2) or 3 (u, u/2, u/4).
        #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(2..=3))]
        levels: u32,
        /// Runs at a time (one thread each).
        #[arg(long, default_value_t = 2)]
        jobs: usize,
        /// Output directory.
        #[arg(long, default_value = "out/richardson")]
        out: PathBuf,
    },
}

/// Marker velocity for `verify shear` (`capsim_capsule::MarkerVelocity`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum MarkerVelocityArg {
    /// The velocity of the step's collision.
    Collision,
    /// The velocity moment of the populations after the step (the default).
    PostStream,
}

/// Membrane law for `verify shear`.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum LawArg {
    /// Neo-Hookean.
    NeoHookean,
    /// Skalak with `--skalak-c`.
    Skalak,
}

#[derive(Subcommand, Clone, Copy)]
enum VerifyCase {
    /// Hagen–Poiseuille tube flow: L2 error at R = 8.5 and 16.5, order, f32, τ-independence.
    Poiseuille {
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Skip the f32, τ = 20, BGK and staircase runs.
        #[arg(long)]
        quick: bool,
        /// Worker threads.
        #[arg(long, default_value_t = 1)]
        threads: usize,
    },
    /// Womersley oscillating tube flow at Wo = 1, 2, 5: centreline amplitude and phase.
    Womersley {
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Worker threads.
        #[arg(long, default_value_t = 2)]
        threads: usize,
    },
    /// Capsule in simple shear (neo-Hookean, λ = 1): steady D12 against Ramanujan &
    /// Pozrikidis 1998 at Ca = 0.075, 0.15, 0.6 and the small-Ca slope 25/12.
    Shear {
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Run one capillary number only (Ca = µ γ̇ a / Gs).
        #[arg(long)]
        ca: Option<f64>,
        /// Capsule radius in lattice units. The default 12 meets the 5 % targets (about 11 min
        /// on 2 quiet cores for the four runs); `--radius 8` takes about 3 min and misses them
        /// by up to 0.9 points (docs/validation.md).
        #[arg(long, default_value_t = 12.0)]
        radius: f64,
        /// Membrane law (the reference data are neo-Hookean; Skalak checks the slope only).
        #[arg(long, value_enum, default_value_t = LawArg::NeoHookean)]
        law: LawArg,
        /// Skalak C for --law skalak.
        #[arg(long, default_value_t = 1.0)]
        skalak_c: f64,
        /// Which fluid velocity moves the markers (docs/accuracy.md, "Which velocity moves
        /// the markers").
        #[arg(long, value_enum, default_value_t = MarkerVelocityArg::PostStream)]
        marker_velocity: MarkerVelocityArg,
        /// Worker threads.
        #[arg(long, default_value_t = 2)]
        threads: usize,
    },
    /// Membrane mechanics: tensions, inflation, energy–force consistency, bending, volume.
    Membrane {
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// All of the above; with --json one object {"case": "all", "passed", "cases": [...]}.
    All {
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Quick Poiseuille case.
        #[arg(long)]
        quick: bool,
        /// Worker threads for the fluid cases.
        #[arg(long, default_value_t = 2)]
        threads: usize,
    },
}

fn main() -> ExitCode {
    // Ctrl-C: finish the current output interval, write the summary, keep the files.
    // A second Ctrl-C while stopping falls back to the default (immediate) exit.
    let _ = ctrlc::set_handler(|| {
        if INTERRUPTED.swap(true, std::sync::atomic::Ordering::Relaxed) {
            std::process::exit(130);
        }
    });
    match real_main(Cli::parse()) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(2),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}

/// The scene at `path`, or the built-in default, with its origin for messages.
fn load_scene(path: Option<&std::path::Path>) -> Result<(Scene, String)> {
    Ok(match path {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read scene {}", path.display()))?;
            let origin = path.display().to_string();
            (Scene::parse(&text, &origin)?, origin)
        }
        None => (Scene::builtin_default(), "built-in default".to_string()),
    })
}

/// Ok(passed) or an error.
fn real_main(cli: Cli) -> Result<bool> {
    match cli.command {
        Command::Run {
            scene,
            out,
            threads,
            end_time,
        } => {
            let (mut s, origin) = load_scene(scene.as_deref())?;
            if let Some(t) = threads {
                s.numerics.threads = t;
            }
            if s.kind == scene::SceneKind::Shear {
                let n = match s.numerics.threads {
                    0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
                    n => n,
                };
                return run_shear::run(&s, &origin, &out, n, end_time).map(|_| true);
            }
            if s.shear.is_some() {
                anyhow::bail!("scene {origin}: a [shear] section needs kind = \"shear\"");
            }
            if let Some(t) = end_time {
                s.run.end_time = t;
            }
            run_capsule::resolve_auto_velocity(&mut s)?;
            let plan = s.plan()?;
            run::print_plan(&s, &plan, &origin);
            if s.capsule.is_some() {
                return run_capsule::run(&s, &plan, &origin, &out).map(|_| true);
            }
            let sum = run::run(&s, &plan, &origin, &out)?;
            println!(
                "done: {} steps in {:.2} s, {:.1} MLUPS (fluid nodes only); last sample γ̇m t = {:.4}: \
                 u_c/Vmax = {:.5}, Q/Q_steady = {:.5}",
                sum.steps,
                sum.performance.wall_time_s,
                sum.performance.mlups,
                sum.last.gamma_t,
                sum.last.u_center_over_vmax,
                sum.last.flow_rate_over_steady
            );
            if let Some(w) = &sum.womersley {
                match (w.measured_amplitude, w.measured_phase_deg) {
                    (Some(a), Some(p)) => println!(
                        "Womersley Wo = {:.4}: centreline amplitude {a:.5} (exact at probe {:.5}), \
                         phase {p:.3}° (exact {:.3}°)",
                        w.number, w.exact_probe_amplitude, w.exact_probe_phase_deg
                    ),
                    _ => println!(
                        "Womersley Wo = {:.4}: exact centreline amplitude {:.5}, phase {:.3}°",
                        w.number, w.exact_centreline_amplitude, w.exact_centreline_phase_deg
                    ),
                }
            }
            println!(
                "wrote {} and {}",
                out.join("timeseries.csv").display(),
                out.join("summary.json").display()
            );
            Ok(true)
        }
        Command::Verify { case } => verify(case),
        Command::Study {
            what:
                StudyKind::Accuracy {
                    out,
                    jobs,
                    end_time,
                    quick,
                    from,
                },
        } => {
            let t0 = std::time::Instant::now();
            let cases = match &from {
                Some(path) => {
                    let text = std::fs::read_to_string(path)
                        .with_context(|| format!("cannot read {}", path.display()))?;
                    serde_json::from_str::<Vec<study::Case>>(&text)
                        .with_context(|| format!("{} is not a study result", path.display()))?
                }
                None => {
                    let mut cases = study::cases(quick);
                    eprintln!("study accuracy: {} runs, {jobs} at a time", cases.len());
                    study::run_all(&mut cases, jobs, if quick { 0.3 } else { end_time });
                    cases
                }
            };
            std::fs::create_dir_all(&out)?;
            let command = format!(
                "capsim study accuracy --jobs {jobs} --end-time {end_time}{}",
                if quick { " --quick" } else { "" }
            );
            let machine = match &from {
                Some(p) => format!(
                    "the machine of the original run (this report was rewritten from {} with --from)",
                    p.display()
                ),
                None => format!(
                    "{} cores, {:.0} s in all",
                    std::thread::available_parallelism().map_or(0, |n| n.get()),
                    t0.elapsed().as_secs_f64()
                ),
            };
            let md = study::markdown(&cases, &command, &machine)
                + &study::ratio_table(&cases)
                + &study::preset_table(&cases);
            std::fs::write(out.join("accuracy.md"), &md)?;
            std::fs::write(
                out.join("accuracy.json"),
                serde_json::to_string_pretty(&cases)?,
            )?;
            study::pareto_svg(&cases, &out.join("accuracy-pareto.svg"))?;
            println!("{md}");
            println!("wrote {}", out.join("accuracy.md").display());
            Ok(true)
        }
        Command::Study {
            what:
                StudyKind::Richardson {
                    scene,
                    levels,
                    jobs,
                    out,
                },
        } => {
            let (s, origin) = load_scene(scene.as_deref())?;
            let report = study::richardson_study(&s, &origin, levels as usize, jobs)?;
            std::fs::create_dir_all(&out)
                .with_context(|| format!("cannot create {}", out.display()))?;
            let text = serde_json::to_string_pretty(&report)?;
            std::fs::write(out.join("richardson.json"), &text)?;
            println!("{text}");
            Ok(true)
        }
        Command::Bench {
            json,
            markdown,
            quick,
            threads,
        } => {
            if threads.is_empty() || threads.iter().any(|&t| t == 0 || t > 256) {
                anyhow::bail!("--threads: each count must be in [1, 256], got {threads:?}");
            }
            let rep = capsim_bench::run_bench(&capsim_bench::BenchOptions { quick, threads });
            let value = serde_json::to_value(&rep)?;
            if markdown {
                print!("{}", rep.markdown());
            } else if json {
                println!("{}", serde_json::to_string(&value)?);
            } else {
                report::print_value(&value);
            }
            Ok(true)
        }
    }
}

/// The `shear` case: D12 within 5 % of Ramanujan & Pozrikidis (notes §5) and of the
/// small-deformation slope 25/12 (Barthès-Biesel & Rallison 1981, neo-Hookean).
fn shear(
    only: Option<f64>,
    radius: f64,
    law: capsim_membrane::Law,
    marker_velocity: capsim_capsule::MarkerVelocity,
    threads: usize,
) -> Result<serde_json::Value> {
    use capsim_capsule::shear::{run_shear, ShearRun};
    let mut rep = capsim_validation::CaseReport::new("shear");
    // The digitized reference (Ramanujan & Pozrikidis) is for neo-Hookean membranes; the
    // small-deformation slope is (5/4)(2 + 3C)/(1 + 2C) for Skalak (25/12 for NH and C = 1).
    let slope_ref = match law {
        capsim_membrane::Law::NeoHookean => 25.0 / 12.0,
        capsim_membrane::Law::Skalak { c } => 1.25 * (2.0 + 3.0 * c) / (1.0 + 2.0 * c),
    };
    let reference: &[(f64, f64)] = match law {
        capsim_membrane::Law::NeoHookean => &[(0.075, 0.150), (0.15, 0.261), (0.6, 0.500)],
        capsim_membrane::Law::Skalak { .. } => &[],
    };
    let cases: Vec<(f64, Option<f64>)> = match only {
        Some(ca) => vec![(
            ca,
            reference
                .iter()
                .find(|r| (r.0 - ca).abs() < 1e-12)
                .map(|r| r.1),
        )],
        None => reference
            .iter()
            .map(|&(c, d)| (c, Some(d)))
            .chain(std::iter::once((0.02, None)))
            .collect(),
    };
    rep.setting("radius", radius);
    rep.setting("law", format!("{law:?}"));
    rep.setting("marker_velocity", format!("{marker_velocity:?}"));
    for (ca, d_ref) in cases {
        let mut run = ShearRun::validation(radius, ca);
        run.threads = threads;
        run.law = law;
        run.marker_velocity = marker_velocity;
        let r = run_shear(&run).with_context(|| format!("shear case Ca = {ca} could not run"))?;
        rep.info(&format!("d12_Ca{ca}"), r.d12);
        rep.info(&format!("inclination_deg_Ca{ca}"), r.inclination_deg);
        rep.at_most(&format!("volume_error_Ca{ca}"), r.max_volume_error, 1e-5);
        rep.setting(&format!("steps_Ca{ca}"), r.steps);
        rep.setting("particle_reynolds", r.reynolds);
        rep.setting("membrane_nodes", r.nodes);
        match d_ref {
            Some(d) => rep.at_most(
                &format!("d12_rel_error_Ca{ca}"),
                (r.d12 / d - 1.0).abs(),
                0.05,
            ),
            None if ca <= 0.03 => {
                let slope = r.d12 / ca;
                rep.info(&format!("slope_Ca{ca}"), slope);
                rep.at_most("slope_rel_error", (slope / slope_ref - 1.0).abs(), 0.05);
            }
            None => {}
        }
    }
    Ok(serde_json::to_value(rep)?)
}

fn verify(case: VerifyCase) -> Result<bool> {
    let poiseuille = |quick, threads| -> Result<serde_json::Value> {
        let r = capsim_validation::poiseuille::verify(quick, threads)
            .context("poiseuille case could not run")?;
        Ok(serde_json::to_value(r)?)
    };
    let womersley = |threads| -> Result<serde_json::Value> {
        let r = capsim_validation::womersley::verify(threads)
            .context("womersley case could not run")?;
        Ok(serde_json::to_value(r)?)
    };
    let membrane = || -> Result<serde_json::Value> {
        Ok(serde_json::to_value(capsim_membrane::verify_all())?)
    };
    let (json, reports) = match case {
        VerifyCase::Poiseuille {
            json,
            quick,
            threads,
        } => (json, vec![poiseuille(quick, threads)?]),
        VerifyCase::Womersley { json, threads } => (json, vec![womersley(threads)?]),
        VerifyCase::Membrane { json } => (json, vec![membrane()?]),
        VerifyCase::Shear {
            json,
            ca,
            radius,
            law,
            skalak_c,
            marker_velocity,
            threads,
        } => {
            let law = match law {
                LawArg::NeoHookean => capsim_membrane::Law::NeoHookean,
                LawArg::Skalak => capsim_membrane::Law::Skalak { c: skalak_c },
            };
            let mv = match marker_velocity {
                MarkerVelocityArg::Collision => capsim_capsule::MarkerVelocity::Collision,
                MarkerVelocityArg::PostStream => capsim_capsule::MarkerVelocity::PostStream,
            };
            (json, vec![shear(ca, radius, law, mv, threads)?])
        }
        VerifyCase::All {
            json,
            quick,
            threads,
        } => (
            json,
            vec![
                poiseuille(quick, threads)?,
                womersley(threads)?,
                membrane()?,
            ],
        ),
    };
    let passed = reports.iter().all(report::passed);
    if json {
        let value = if let [one] = &reports[..] {
            one.clone()
        } else {
            serde_json::json!({ "case": "all", "passed": passed, "cases": reports })
        };
        println!("{}", serde_json::to_string(&value)?);
    } else {
        for r in &reports {
            report::print_case(r);
        }
        if reports.len() > 1 {
            println!("all cases: {}", if passed { "passed" } else { "FAILED" });
        }
    }
    Ok(passed)
}
