//! `capsim study accuracy`: speed against error of every accuracy knob of the coupled tube
//! scene (docs/accuracy.md). One knob is varied at a time from the default (resolution 12,
//! f32, RK4, u = 0.02, Peskin 4-point, mesh from the resolution) and each run is compared
//! with the finest affordable reference. Runs go in parallel, one thread each, so the wall
//! times compare like with like.

use anyhow::{Context, Result};
use capsim_capsule::study::{
    max_trace_difference, richardson, run_until_migrated, Richardson, RunSummary,
};
use capsim_capsule::{CapsuleParams, Integrator, Kernel};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;
use std::sync::Mutex;

/// One run of the study.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Case {
    /// Group ("steady", "pulsatile", "viscosity contrast").
    pub group: String,
    /// What differs from the default.
    pub label: String,
    /// The knob's name (for the table).
    pub knob: String,
    /// Parameters.
    pub params: CapsuleParams,
    /// f64 populations.
    pub double: bool,
    /// Label of the case it is compared with.
    pub reference: String,
    /// Result.
    pub result: Option<RunSummary>,
}

fn base(quick: bool) -> CapsuleParams {
    CapsuleParams {
        resolution: if quick { 6.0 } else { 12.0 },
        r0_over_r: 0.45,
        length_over_a0: if quick { 4.0 } else { 10.0 },
        threads: 1,
        ..Default::default()
    }
}

/// The list of runs (quick: a tiny version for the CI test of this command).
pub fn cases(quick: bool) -> Vec<Case> {
    let b = base(quick);
    let fine = if quick { 8.0 } else { 24.0 };
    let mut out = Vec::new();
    let mut add = |group: &str,
                   knob: &str,
                   label: String,
                   p: CapsuleParams,
                   double: bool,
                   reference: &str| {
        out.push(Case {
            group: group.into(),
            knob: knob.into(),
            label,
            params: p,
            double,
            reference: reference.into(),
            result: None,
        })
    };
    for (group, amplitude) in [("steady", 0.0), ("pulsatile", 1.0)] {
        let g = CapsuleParams {
            amplitude,
            frequency: 0.01,
            ..b
        };
        let reference = format!("{group}: resolution {fine} (reference)");
        add(
            group,
            "reference",
            reference.clone(),
            CapsuleParams {
                resolution: fine,
                ..g
            },
            false,
            "",
        );
        let resolutions: &[f64] = match (quick, group) {
            (true, _) => &[6.0],
            (false, "steady") => &[8.0, 10.0, 12.0, 16.0],
            (false, _) => &[8.0, 12.0, 16.0],
        };
        if !quick {
            // The fine preset (its own u: the bias of T* grows as (u R)²).
            let fine_preset = capsim_capsule::Preset::Fine.settings();
            add(
                group,
                "preset",
                format!(
                    "{group}: resolution {}, u = {} (fine preset)",
                    fine_preset.resolution, fine_preset.lattice_velocity
                ),
                capsim_capsule::Preset::Fine.apply(g),
                false,
                &reference,
            );
        }
        for &r in resolutions {
            let label = if r == b.resolution {
                format!("{group}: default (resolution {r})")
            } else {
                format!("{group}: resolution {r}")
            };
            add(
                group,
                "resolution",
                label,
                CapsuleParams { resolution: r, ..g },
                false,
                &reference,
            );
        }
        if group == "pulsatile" || quick {
            continue;
        }
        add(
            group,
            "lattice velocity",
            format!("{group}: u = 0.01"),
            CapsuleParams {
                lattice_velocity: 0.01,
                ..g
            },
            false,
            &reference,
        );
        add(
            group,
            "lattice velocity",
            format!("{group}: u = 0.005"),
            CapsuleParams {
                lattice_velocity: 0.005,
                ..g
            },
            false,
            &reference,
        );
        add(
            group,
            "lattice velocity",
            format!("{group}: u = 0.03"),
            CapsuleParams {
                lattice_velocity: 0.03,
                ..g
            },
            false,
            &reference,
        );
        add(
            group,
            "precision",
            format!("{group}: f64"),
            g,
            true,
            &reference,
        );
        add(
            group,
            "integrator",
            format!("{group}: explicit Euler"),
            CapsuleParams {
                integrator: Integrator::Euler,
                ..g
            },
            false,
            &reference,
        );
        add(
            group,
            "kernel",
            format!("{group}: Roma 3-point kernel"),
            CapsuleParams {
                kernel: Kernel::Roma3,
                ..g
            },
            false,
            &reference,
        );
        add(
            group,
            "kernel",
            format!("{group}: 2-point hat kernel"),
            CapsuleParams {
                kernel: Kernel::Hat2,
                ..g
            },
            false,
            &reference,
        );
        add(
            group,
            "mesh level",
            format!("{group}: mesh level 2 (320 faces)"),
            CapsuleParams { mesh_level: 2, ..g },
            false,
            &reference,
        );
        add(
            group,
            "mesh level",
            format!("{group}: mesh level 4 (5120 faces)"),
            CapsuleParams { mesh_level: 4, ..g },
            false,
            &reference,
        );
    }
    // Viscosity contrast: the indicator update interval, against updating every step.
    let g = CapsuleParams {
        viscosity_ratio: 5.0,
        ..b
    };
    let reference = "λ = 5: indicator every step (reference)".to_string();
    add(
        "viscosity contrast",
        "reference",
        reference.clone(),
        CapsuleParams {
            indicator_interval: 1,
            ..g
        },
        false,
        "",
    );
    for n in if quick { vec![10] } else { vec![10, 50] } {
        let label = if n == 10 {
            format!("λ = 5: indicator every {n} steps (default)")
        } else {
            format!("λ = 5: indicator every {n} steps")
        };
        add(
            "viscosity contrast",
            "indicator interval",
            label,
            CapsuleParams {
                indicator_interval: n,
                ..g
            },
            false,
            &reference,
        );
    }
    out
}

/// Run every case, `jobs` at a time (the references first: they are the longest).
pub fn run_all(cases: &mut [Case], jobs: usize, end_time: f64) {
    let next = Mutex::new(0usize);
    let results: Vec<Mutex<Option<RunSummary>>> = cases.iter().map(|_| Mutex::new(None)).collect();
    let order: Vec<usize> = {
        let mut o: Vec<usize> = (0..cases.len()).collect();
        // Longest first: resolution⁴ / u.
        o.sort_by(|&a, &b| {
            let cost = |c: &Case| c.params.resolution.powi(4) / c.params.lattice_velocity;
            cost(&cases[b]).total_cmp(&cost(&cases[a]))
        });
        o
    };
    let shared: &[Case] = cases;
    std::thread::scope(|s| {
        for _ in 0..jobs.max(1) {
            s.spawn(|| loop {
                let k = {
                    let mut n = next.lock().unwrap();
                    let k = *n;
                    *n += 1;
                    k
                };
                let Some(&i) = order.get(k) else { break };
                let c = &shared[i];
                eprintln!("  running {}", c.label);
                let r = if c.double {
                    run_until_migrated::<f64>(c.params, end_time, 0.5, 0.05)
                } else {
                    run_until_migrated::<f32>(c.params, end_time, 0.5, 0.05)
                };
                let r = r.unwrap_or_else(|e| RunSummary {
                    trace: Vec::new(),
                    migration_time: None,
                    peak_d12: f64::NAN,
                    max_volume_error: f64::NAN,
                    wall_s: 0.0,
                    mlups: 0.0,
                    steps: 0,
                    stopped: Some(e.to_string()),
                });
                eprintln!(
                    "  done {}: T* = {:?}, {:.1} s",
                    c.label, r.migration_time, r.wall_s
                );
                *results[i].lock().unwrap() = Some(r);
            });
        }
    });
    for (c, r) in cases.iter_mut().zip(results) {
        c.result = r.into_inner().unwrap();
    }
}

/// Errors of a case against its reference.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Errors {
    /// (T* − T*_ref)/T*_ref.
    pub migration_time: f64,
    /// peak D12 − peak D12_ref.
    pub peak_d12: f64,
    /// max_t |r/R − r/R_ref|.
    pub r_over_r: f64,
    /// max_t |D12 − D12_ref|.
    pub d12: f64,
}

/// The errors of `c` against the case labelled `c.reference` in `all`.
pub fn errors(c: &Case, all: &[Case]) -> Option<Errors> {
    // A run that stopped early has no comparable history.
    let r = c.result.as_ref().filter(|r| r.stopped.is_none())?;
    let reference = all
        .iter()
        .find(|x| x.label == c.reference)?
        .result
        .as_ref()?;
    let (dr, dd) = max_trace_difference(&r.trace, &reference.trace);
    let rel = match (r.migration_time, reference.migration_time) {
        (Some(a), Some(b)) => (a - b) / b,
        _ => f64::NAN,
    };
    Some(Errors {
        migration_time: rel,
        peak_d12: r.peak_d12 - reference.peak_d12,
        r_over_r: dr,
        d12: dd,
    })
}

fn fmt_opt(x: Option<f64>, prec: usize) -> String {
    x.map_or("—".into(), |v| format!("{v:.prec$}"))
}

/// The Markdown report.
pub fn markdown(cases: &[Case], command: &str, machine: &str) -> String {
    let mut m = String::new();
    let _ = writeln!(m, "# Speed against error\n");
    let _ = writeln!(
        m,
        "Produced by `{command}` on {machine}. Every run uses one thread. Two runs go at a \
         time, so the wall times compare like with like; a run alone with two threads is \
         faster, mostly in the fluid part. The raw results are in `docs/accuracy.json`.\n"
    );
    let _ = writeln!(
        m,
        "**Default**: capsule diameter 12 lattice nodes, f32 populations, RK4 marker update, \
         u = 0.02, Peskin 4-point kernel, mesh level from the resolution. The tube is the \
         paper's: a0/R = 0.4, L = 10 a0, Re = 0.2, Ca = 1.2, C = 100, kb = 7.8e-3. The start \
         is r0/R = 0.45 (docs/coupling.md) and the migration threshold is r/R = 0.024. Each \
         knob is varied alone. Errors are against the reference of the same group: the finest \
         affordable resolution. For the indicator interval, the reference is an update every \
         step. The errors are:\n\n\
         - ΔT* = relative error of the migration time;\n\
         - Δpeak D12 = difference of the largest deformation;\n\
         - max|Δr/R| and max|ΔD12| = largest differences of the histories, sampled every \
         0.05 γ̇m t.\n"
    );
    let mut group = String::new();
    for c in cases {
        if c.group != group {
            group = c.group.clone();
            let _ = writeln!(
                m,
                "\n## {group}\n\n| run | T* | ΔT* | peak D12 | Δpeak D12 | max\\|Δr/R\\| | max\\|ΔD12\\| | max\\|ΔV\\|/V0 | wall (s) | MLUPS | status |\n|---|---|---|---|---|---|---|---|---|---|---|"
            );
        }
        let Some(r) = &c.result else { continue };
        let e = errors(c, cases);
        let pct = |x: f64| {
            if x.is_nan() {
                "—".into()
            } else {
                format!("{:+.1} %", 100.0 * x)
            }
        };
        let _ = writeln!(
            m,
            "| {} | {} | {} | {:.3} | {} | {} | {} | {:.1e} | {:.1} | {:.1} | {} |",
            c.label,
            fmt_opt(r.migration_time, 2),
            e.map_or("—".into(), |e| pct(e.migration_time)),
            r.peak_d12,
            e.map_or("—".into(), |e| format!("{:+.3}", e.peak_d12)),
            e.map_or("—".into(), |e| format!("{:.4}", e.r_over_r)),
            e.map_or("—".into(), |e| format!("{:.3}", e.d12)),
            r.max_volume_error,
            r.wall_s,
            r.mlups,
            r.stopped.as_deref().map_or("finished".to_string(), |s| {
                format!("stopped: {}", s.chars().take(80).collect::<String>())
            }),
        );
    }
    m
}

/// The objective capsim-opt minimizes, T*(A = 1, f* = 0.01)/T*_steady, per resolution (the
/// resolutions run in both groups), against the reference resolution's.
pub fn ratio_table(cases: &[Case]) -> String {
    let find = |group: &str, res: f64| {
        cases
            .iter()
            .find(|c| {
                c.group == group
                    && c.params.resolution == res
                    && (c.knob == "resolution" || c.knob == "reference")
            })
            .and_then(|c| c.result.as_ref()?.migration_time)
    };
    let mut rows: Vec<(f64, f64, bool)> = Vec::new();
    for c in cases
        .iter()
        .filter(|c| c.group == "pulsatile" && (c.knob == "resolution" || c.knob == "reference"))
    {
        let r = c.params.resolution;
        if let (Some(p), Some(s)) = (find("pulsatile", r), find("steady", r)) {
            rows.push((r, p / s, c.knob == "reference"));
        }
    }
    let Some(&(_, reference, _)) = rows.iter().find(|r| r.2) else {
        return String::new();
    };
    rows.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut m = String::from(
        "
## The optimizer's objective

capsim-opt minimizes T*(A, f*)/T*_steady. At A = 1, f* = 0.01, per resolution:

| resolution | T*/T*_steady | error against the reference |
|---|---|---|
",
    );
    for (r, v, is_ref) in rows {
        let e = if is_ref {
            "(reference)".to_string()
        } else {
            format!("{:+.1} %", 100.0 * (v / reference - 1.0))
        };
        let _ = writeln!(m, "| {r} | {v:.4} | {e} |");
    }
    m
}

/// The accuracy presets with their measured errors: each preset takes the run of the study
/// with its resolution, lattice velocity and integrator (Euler or a Runge–Kutta form;
/// balanced = the default). A preset
/// without such a run shows "not run" rather than another run's numbers: until session 9
/// `fast` (Euler) borrowed the resolution-8 rk4-linear run, and at resolution 8 Euler moves
/// T* by −8 % (12.02 against 11.02).
pub fn preset_table(cases: &[Case]) -> String {
    let pick = |group: &str, st: capsim_capsule::PresetSettings| {
        cases.iter().find(|c| {
            c.group == group
                && c.params.resolution == st.resolution
                && c.params.lattice_velocity == st.lattice_velocity
                // rk4 and rk4-linear agree within 4e-6 on T* (docs/accuracy.md); Euler does not.
                && (c.params.integrator == Integrator::Euler) == (st.integrator == Integrator::Euler)
                && matches!(c.knob.as_str(), "resolution" | "reference" | "preset")
        })
    };
    let mut m = String::from(
        "\n## Presets\n\nThe presets of scenes (`numerics.preset`), the FMU (`preset`) and capsim-opt (`--preset`), with the errors measured above (steady and pulsatile groups; the objective is T*(A = 1, f* = 0.01)/T*_steady). `fast` also switches to explicit Euler, whose own effect is in the steady table.\n\n| preset | settings | ΔT* steady | ΔT* pulsatile | max\\|Δr/R\\| steady | wall time steady (s) | cost against balanced |\n|---|---|---|---|---|---|---|\n",
    );
    let balanced = capsim_capsule::Preset::Balanced.settings();
    let base_wall = pick("steady", balanced)
        .and_then(|c| c.result.as_ref())
        .map(|r| r.wall_s);
    for preset in capsim_capsule::Preset::ALL {
        let st = preset.settings();
        let (s, p) = (pick("steady", st), pick("pulsatile", st));
        // "—": the run stopped early (no comparable history).
        let err = |c: Option<&Case>| match c {
            None => "not run".to_string(),
            Some(c) if c.knob == "reference" => "(reference)".to_string(),
            Some(c) => errors(c, cases).map_or("—".to_string(), |e| {
                format!("{:+.1} %", 100.0 * e.migration_time)
            }),
        };
        let dr = match s {
            None => "not run".to_string(),
            Some(c) if c.knob == "reference" => "(reference)".to_string(),
            Some(c) => errors(c, cases).map_or("—".to_string(), |e| format!("{:.4}", e.r_over_r)),
        };
        let wall = s.and_then(|c| c.result.as_ref()).map(|r| r.wall_s);
        let _ = writeln!(
            m,
            "| {} | resolution {}, {:?}, u = {} | {} | {} | {} | {} | {} |",
            preset.name(),
            st.resolution,
            st.integrator,
            st.lattice_velocity,
            err(s),
            err(p),
            dr,
            wall.map_or("—".into(), |w| format!("{w:.0}")),
            match (wall, base_wall) {
                (Some(w), Some(b)) if b > 0.0 => format!("{:.2}×", w / b),
                _ => "—".into(),
            }
        );
    }
    m
}

/// The Pareto plot: max|Δr/R| against wall time, per group (SVG).
pub fn pareto_svg(cases: &[Case], path: &Path) -> Result<()> {
    use plotters::prelude::*;
    let pts: Vec<(String, String, f64, f64)> = cases
        .iter()
        .filter_map(|c| {
            let e = errors(c, cases)?;
            let r = c.result.as_ref()?;
            (e.r_over_r > 0.0 && r.wall_s > 0.0)
                .then(|| (c.group.clone(), c.label.clone(), r.wall_s, e.r_over_r))
        })
        .collect();
    if pts.is_empty() {
        return Ok(());
    }
    let (xmin, xmax) = pts
        .iter()
        .fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.2), a.1.max(p.2)));
    let (ymin, ymax) = pts
        .iter()
        .fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.3), a.1.max(p.3)));
    let root = SVGBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "max |Δ r/R| against wall time (one thread)",
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(
            ((xmin * 0.7)..(xmax * 1.4)).log_scale(),
            ((ymin * 0.5)..(ymax * 2.0)).log_scale(),
        )?;
    chart
        .configure_mesh()
        .x_desc("wall time (s)")
        .y_desc("max |Δ r/R| against the reference")
        .draw()?;
    let colors = [RED, BLUE, GREEN];
    let groups: Vec<String> = {
        let mut g: Vec<String> = pts.iter().map(|p| p.0.clone()).collect();
        g.dedup();
        g
    };
    for (k, g) in groups.iter().enumerate() {
        let color = colors[k % colors.len()];
        let mine: Vec<&(String, String, f64, f64)> = pts.iter().filter(|p| &p.0 == g).collect();
        chart
            .draw_series(
                mine.iter()
                    .map(|p| Circle::new((p.2, p.3), 5, color.filled())),
            )?
            .label(g.clone())
            .legend(move |(x, y)| Circle::new((x, y), 5, color.filled()));
        chart.draw_series(mine.iter().map(|p| {
            let short = p.1.split(": ").nth(1).unwrap_or(&p.1).to_string();
            Text::new(short, (p.2 * 1.05, p.3), ("sans-serif", 11).into_font())
        }))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    root.present()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// What `capsim study richardson` writes.
#[derive(Debug, Clone, Serialize)]
pub struct RichardsonReport {
    /// Scene file or "built-in default".
    pub scene: String,
    /// What was varied and how.
    pub method: &'static str,
    /// One run per lattice velocity, coarsest (largest u) first.
    pub runs: Vec<RichardsonRun>,
    /// T* extrapolated to u → 0 with its error estimate; `None` when a run did not migrate
    /// or the three values are not in the asymptotic range.
    pub richardson: Option<Richardson>,
    /// The order assumed with two levels (measured: the T* error falls about 4× per halving
    /// of u at resolution 12, docs/accuracy.md).
    pub assumed_order: f64,
    /// Wall time of the study, s.
    pub wall_s: f64,
}

/// One run of the Richardson study.
#[derive(Debug, Clone, Serialize)]
pub struct RichardsonRun {
    /// Lattice velocity u.
    pub lattice_velocity: f64,
    /// Migration time T* (γ̇m t).
    pub migration_time: Option<f64>,
    /// Lattice steps.
    pub steps: u64,
    /// Wall time, s.
    pub wall_s: f64,
    /// Why it stopped early, if it did.
    pub stopped: Option<String>,
}

/// Run the capsule scene at u/2^k (k < `levels`), `jobs` at a time, until each migrates
/// (capped at twice the scene's end time), and extrapolate T* to u → 0.
pub fn richardson_study(
    scene: &crate::scene::Scene,
    origin: &str,
    levels: usize,
    jobs: usize,
) -> Result<RichardsonReport> {
    const ASSUMED_ORDER: f64 = 2.0;
    let t0 = std::time::Instant::now();
    let base = crate::run_capsule::scene_params(scene, origin)?;
    let double = scene.numerics.precision == crate::scene::Precision::F64;
    let mut cases: Vec<Case> = (0..levels)
        .map(|k| {
            let u = base.lattice_velocity / 2f64.powi(k as i32);
            Case {
                group: "richardson".into(),
                label: format!("u = {u}"),
                knob: "lattice velocity".into(),
                params: CapsuleParams {
                    lattice_velocity: u,
                    ..base
                },
                double,
                reference: String::new(),
                result: None,
            }
        })
        .collect();
    eprintln!(
        "study richardson: {levels} runs (u = {} / 2^k), {jobs} at a time",
        base.lattice_velocity
    );
    run_all(&mut cases, jobs, 2.0 * scene.run.end_time);
    let runs: Vec<RichardsonRun> = cases
        .iter()
        .map(|c| {
            let r = c.result.as_ref();
            RichardsonRun {
                lattice_velocity: c.params.lattice_velocity,
                migration_time: r.and_then(|r| r.migration_time),
                steps: r.map_or(0, |r| r.steps),
                wall_s: r.map_or(0.0, |r| r.wall_s),
                stopped: r.and_then(|r| r.stopped.clone()),
            }
        })
        .collect();
    let values: Option<Vec<f64>> = runs.iter().map(|r| r.migration_time).collect();
    Ok(RichardsonReport {
        scene: origin.to_string(),
        method: "T* at u, u/2(, u/4) with the scene's other settings, one thread each; \
                 T(0) = T_n + (T_n - T_{n-1})/(2^p - 1)",
        richardson: values.and_then(|v| richardson(&v, 2.0, ASSUMED_ORDER)),
        runs,
        assumed_order: ASSUMED_ORDER,
        wall_s: t0.elapsed().as_secs_f64(),
    })
}
