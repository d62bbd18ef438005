//! The `capsim run` driver: build the fluid for a validated scene, step it with the
//! pulsatile forcing and write `timeseries.csv` and `summary.json`.
//!
//! Observables (sampled every `run.output_interval`, never inside the step loop):
//! * `u_center_over_vmax`: u_z at the fluid node nearest the axis (slice z = 0) over the
//!   lattice Vmax u;
//! * `flow_rate_over_steady`: Σ u_z over the fluid nodes of the slice z = 0 over the exact
//!   steady Hagen–Poiseuille sum Σ G0 (R² − r²)/(4ν) over the same nodes;
//! * `max_lattice_speed`: max |u| over all fluid nodes (lattice units).

use crate::scene::{Initial, Plan, Precision, Scene};
use anyhow::{Context, Result};
use capsim_lattice::{Fluid, FluidConfig, Geometry, PulsatileForcing, Real, Shape};
use serde::Serialize;
use std::fs::File;
use std::io::{BufWriter, IsTerminal, Write};
use std::path::Path;
use std::time::Instant;

/// Header of `timeseries.csv`: dimensionless time, centreline velocity / Vmax, flow
/// rate / steady flow rate, max lattice speed (Δx/Δt).
pub const CSV_HEADER: &str = "gamma_t,u_center_over_vmax,flow_rate_over_steady,max_lattice_speed";

/// One row of `timeseries.csv`.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Sample {
    /// γ̇m t.
    pub gamma_t: f64,
    /// Centreline u_z / Vmax.
    pub u_center_over_vmax: f64,
    /// Q / Q_steady over the slice z = 0.
    pub flow_rate_over_steady: f64,
    /// Largest |u| (lattice units).
    pub max_lattice_speed: f64,
}

/// The lattice built for a scene.
#[derive(Debug, Clone, Serialize)]
pub struct LatticeInfo {
    /// Box size.
    pub nx: usize,
    /// Box size.
    pub ny: usize,
    /// Box size (periodic, tube length).
    pub nz: usize,
    /// Fluid nodes.
    pub fluid_nodes: usize,
    /// Tube axis in lattice coordinates.
    pub axis: [f64; 2],
    /// Distance of the centreline probe node from the axis (Δx).
    pub probe_radius: f64,
    /// Fluid nodes in the sampled slice z = 0.
    pub slice_nodes: usize,
}

/// Womersley comparison for a pulsatile scene.
#[derive(Debug, Clone, Serialize)]
pub struct WomersleyInfo {
    /// Wo = R √(ω/ν).
    pub number: f64,
    /// Exact centreline amplitude of the oscillating part relative to its steady
    /// (quasi-static) response, |Z(Wo, r = 0)|.
    pub exact_centreline_amplitude: f64,
    /// Exact centreline phase relative to the forcing sin φ (degrees, negative = lag).
    pub exact_centreline_phase_deg: f64,
    /// Exact amplitude at the probe node's radius (the measured value compares with this).
    pub exact_probe_amplitude: f64,
    /// Exact phase at the probe radius (degrees).
    pub exact_probe_phase_deg: f64,
    /// Measured amplitude: least-squares fit u = a + b sin φ + c cos φ to the samples after
    /// the start-up transient, |(b, c)| over A times the steady probe velocity.
    pub measured_amplitude: Option<f64>,
    /// Measured phase atan2(c, b) in degrees.
    pub measured_phase_deg: Option<f64>,
    /// Samples used in the fit.
    pub fit_samples: usize,
    /// Why no measurement is given (too few samples per period or too short a run).
    pub note: Option<String>,
}

/// Timing.
#[derive(Debug, Clone, Serialize)]
pub struct Performance {
    /// Wall time of the time loop including sampling (s).
    pub wall_time_s: f64,
    /// Million lattice updates per second, fluid nodes × steps / wall time / 1e6.
    pub mlups: f64,
    /// What MLUPS counts.
    pub mlups_counts: &'static str,
    /// Threads used.
    pub threads: usize,
    /// Instruction set of the kernel.
    pub simd: String,
}

/// What `summary.json` holds.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// capsim version.
    pub capsim_version: &'static str,
    /// Scene file, or "built-in default".
    pub scene_origin: String,
    /// The scene with every default filled in (after command-line overrides).
    pub scene: Scene,
    /// Derived lattice parameters.
    pub derived: Plan,
    /// The lattice.
    pub lattice: LatticeInfo,
    /// Steps taken.
    pub steps: u64,
    /// Rows written to timeseries.csv.
    pub samples: usize,
    /// Last sample.
    pub last: Sample,
    /// Womersley comparison (null for steady forcing).
    pub womersley: Option<WomersleyInfo>,
    /// Timing.
    pub performance: Performance,
}

/// Print the plan (stdout).
pub fn print_plan(scene: &Scene, plan: &Plan, origin: &str) {
    let u = &plan.units;
    println!("capsim {} — scene {origin}", env!("CARGO_PKG_VERSION"));
    println!(
        "  resolution {} nodes/diameter: a0 = {} Δx, R = {} Δx, nz = {}, precision {:?}, {} threads",
        scene.numerics.resolution,
        u.a0,
        u.radius,
        plan.nz,
        scene.numerics.precision,
        plan.threads
    );
    println!(
        "  lattice u = {}, ν = {:.6}, τ = {:.6}, G0 = {:.6e}, γ̇m = {:.6e} per step",
        u.input.lattice_velocity, u.nu, u.tau, u.body_force, u.shear_rate
    );
    match (plan.steps_per_period, plan.womersley) {
        (Some(spp), Some(wo)) => println!(
            "  forcing A = {}, f* = {} ({:.1} steps per period), Wo = {:.4}",
            scene.flow.amplitude, scene.flow.frequency, spp, wo
        ),
        _ => println!("  forcing steady (A = {})", scene.flow.amplitude),
    }
    println!(
        "  end γ̇m t = {} → {} steps, sample every {} steps",
        scene.run.end_time, plan.steps, plan.output_steps
    );
    if let Some(c) = plan.constraints.first() {
        println!(
            "  limiting constraint: {} — {} = {:.4} vs limit {} ({:.1} % of the allowed range)",
            c.description,
            c.name,
            c.value,
            c.limit,
            100.0 * c.utilisation
        );
    }
}

/// Run the scene, writing into `out`.
pub fn run(scene: &Scene, plan: &Plan, origin: &str, out: &Path) -> Result<Summary> {
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create output directory {}", out.display()))?;
    match scene.numerics.precision {
        Precision::F32 => drive::<f32>(scene, plan, origin, out),
        Precision::F64 => drive::<f64>(scene, plan, origin, out),
    }
}

/// Least squares u = a + b sin φ + c cos φ, accumulated one sample at a time.
#[derive(Default)]
struct HarmonicFit {
    ata: [[f64; 3]; 3],
    atb: [f64; 3],
    n: usize,
}

impl HarmonicFit {
    fn add(&mut self, phase: f64, u: f64) {
        let basis = [1.0, phase.sin(), phase.cos()];
        for i in 0..3 {
            self.atb[i] += basis[i] * u;
            for j in 0..3 {
                self.ata[i][j] += basis[i] * basis[j];
            }
        }
        self.n += 1;
    }

    /// (b, c) by Cramer's rule.
    fn solve(&self) -> Option<[f64; 2]> {
        let det = |m: [[f64; 3]; 3]| {
            m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
                - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
                + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
        };
        let d = det(self.ata);
        if d.is_nan() || d.abs() <= 1e-12 * (self.n as f64).powi(3) {
            return None;
        }
        let col = |k: usize| {
            let mut m = self.ata;
            for (row, b) in m.iter_mut().zip(self.atb) {
                row[k] = b;
            }
            det(m) / d
        };
        Some([col(1), col(2)])
    }
}

fn drive<T: Real>(scene: &Scene, plan: &Plan, origin: &str, out: &Path) -> Result<Summary> {
    let u = plan.units;
    let (radius, nu, g0, vmax) = (u.radius, u.nu, u.body_force, u.input.lattice_velocity);
    let geom = Geometry::tube(radius, scene.tube.axis_offset, plan.nz)
        .context("cannot build the tube geometry")?;
    let [ax, ay] = match geom.shape {
        Shape::Tube { axis, .. } => axis,
        Shape::Channel { .. } => unreachable!("a tube scene builds a tube"),
    };
    let steady = |r2: f64| g0 * (radius * radius - r2) / (4.0 * nu);
    // The sampled slice z = 0: node indices and the steady profile there.
    let mut slice: Vec<usize> = Vec::new();
    let mut steady_sum = 0.0;
    let mut probe = (usize::MAX, f64::INFINITY);
    for y in 0..geom.ny {
        for x in 0..geom.nx {
            let n = geom.index(x, y, 0);
            if geom.fluid[n] {
                let r2 = (x as f64 - ax).powi(2) + (y as f64 - ay).powi(2);
                slice.push(n);
                steady_sum += steady(r2);
                if r2 < probe.1 {
                    probe = (n, r2);
                }
            }
        }
    }
    let (probe, probe_r2) = probe;
    let lattice = LatticeInfo {
        nx: geom.nx,
        ny: geom.ny,
        nz: geom.nz,
        fluid_nodes: geom.fluid_count,
        axis: [ax, ay],
        probe_radius: probe_r2.sqrt(),
        slice_nodes: slice.len(),
    };
    let mut fluid = Fluid::<T>::new(
        geom,
        FluidConfig {
            tau: u.tau,
            collision: scene.numerics.collision(),
            wall: scene.numerics.wall,
            threads: plan.threads,
            conserve_mass: true,
        },
    )
    .context("cannot build the fluid solver")?;
    // Guo forcing reads u = (j + F/2)/ρ: set j = u0 − F/2 so that the first sample shows
    // the intended initial velocity u0 (phase 0: F = G0).
    let initial = scene.flow.initial;
    fluid.set_equilibrium(|x, y, _| {
        let r2 = (x as f64 - ax).powi(2) + (y as f64 - ay).powi(2);
        let u0 = match initial {
            Initial::Poiseuille => steady(r2),
            Initial::Rest => 0.0,
        };
        [0.0, 0.0, u0 - 0.5 * g0]
    });
    let mut forcing = PulsatileForcing::new(g0, scene.flow.amplitude, plan.frequency_per_step);

    let csv_path = out.join("timeseries.csv");
    let mut csv = BufWriter::new(
        File::create(&csv_path).with_context(|| format!("cannot write {}", csv_path.display()))?,
    );
    writeln!(csv, "{CSV_HEADER}")?;

    // Womersley fit after the start-up transient: the slowest viscous mode decays at
    // ν j0²/R² (j0 = 2.405), the kinetic modes at ~1/τ per step.
    let pulsatile = scene.is_pulsatile();
    let fit_start = (10.0 * radius * radius / (5.783 * nu) + 20.0 * u.tau).ceil() as u64;
    let mut fit = HarmonicFit::default();

    let progress = std::io::stderr().is_terminal();
    let mut samples = 0usize;
    let mut sample = |fluid: &Fluid<T>,
                      forcing: &PulsatileForcing,
                      csv: &mut BufWriter<File>,
                      fit: &mut HarmonicFit|
     -> Result<Sample> {
        let force = forcing.force();
        let stats = fluid.check(force).with_context(|| {
            format!("at γ̇m t = {:.4}", u.steps_to_gamma_t(fluid.steps() as f64))
        })?;
        let uc = fluid.density_velocity(probe, force).1[2];
        let q: f64 = slice
            .iter()
            .map(|&n| fluid.density_velocity(n, force).1[2])
            .sum();
        let s = Sample {
            gamma_t: u.steps_to_gamma_t(fluid.steps() as f64),
            u_center_over_vmax: uc / vmax,
            flow_rate_over_steady: q / steady_sum,
            max_lattice_speed: stats.max_speed,
        };
        writeln!(
            csv,
            "{},{},{},{}",
            s.gamma_t, s.u_center_over_vmax, s.flow_rate_over_steady, s.max_lattice_speed
        )?;
        csv.flush()?;
        if pulsatile && fluid.steps() >= fit_start {
            fit.add(forcing.phase, uc);
        }
        samples += 1;
        Ok(s)
    };

    let mut last = sample(&fluid, &forcing, &mut csv, &mut fit)?;
    let start = Instant::now();
    let mut step = 0u64;
    while step < plan.steps {
        if crate::interrupted() {
            eprintln!("interrupted (Ctrl-C) at step {step}: the files keep every sample so far");
            break;
        }
        let to_output = plan.output_steps - step % plan.output_steps;
        let to_check = plan.check_steps - step % plan.check_steps;
        let chunk = to_output.min(to_check).min(plan.steps - step);
        let output = (step + chunk).is_multiple_of(plan.output_steps) || step + chunk == plan.steps;
        // The inner loop: no allocation, no I/O; one visit of the thread pool per chunk.
        // A chunk that ends with a check screens the fluid inside its last step's sweep
        // (`Fluid::screen_next_step`) instead of a pass of its own after it.
        let pool = fluid.thread_pool();
        capsim_lattice::run_awake(pool.as_deref(), || {
            for k in 0..chunk {
                if k + 1 == chunk && !output {
                    fluid.screen_next_step();
                }
                fluid.step(forcing.force());
                forcing.advance(1.0);
            }
        });
        step += chunk;
        if output {
            last = sample(&fluid, &forcing, &mut csv, &mut fit)?;
            if progress {
                let el = start.elapsed().as_secs_f64();
                let eta = el * (plan.steps - step) as f64 / step as f64;
                eprint!(
                    "\r  step {step}/{} γ̇m t = {:.3}  u_c/Vmax = {:.4}  Q/Qs = {:.4}  {:.0} s elapsed, ETA {:.0} s   ",
                    plan.steps, last.gamma_t, last.u_center_over_vmax, last.flow_rate_over_steady, el, eta
                );
            }
        } else if fluid.take_screen() != Some(true) {
            // The screen saw a node outside its band one step ago: the exact check decides
            // on the fluid now, and words the error.
            fluid
                .check(forcing.force())
                .with_context(|| format!("at γ̇m t = {:.4}", u.steps_to_gamma_t(step as f64)))?;
        }
    }
    let wall = start.elapsed().as_secs_f64();
    if progress {
        eprintln!();
    }
    csv.flush()?;

    let womersley = plan.womersley.map(|wo| {
        let exact0 = capsim_validation::womersley::exact_response(wo, 0.0);
        let exactp =
            capsim_validation::womersley::exact_response(wo, lattice.probe_radius / radius);
        let per_period = plan.steps_per_period.unwrap_or(f64::INFINITY) / plan.output_steps as f64;
        let fitted_steps = plan.steps.saturating_sub(fit_start) as f64;
        let (mut amp, mut phase, mut note) = (None, None, None);
        if per_period < 8.0 {
            note = Some(format!(
                "{per_period:.1} samples per period; the fit needs ≥ 8 (lower run.output_interval)"
            ));
        } else if fitted_steps < plan.steps_per_period.unwrap_or(f64::INFINITY) {
            note = Some("less than one forcing period after the start-up transient".into());
        } else if let Some([b, c]) = fit.solve() {
            let steady_probe = scene.flow.amplitude * steady(probe_r2);
            amp = Some(b.hypot(c) / steady_probe);
            phase = Some(c.atan2(b).to_degrees());
        }
        WomersleyInfo {
            number: wo,
            exact_centreline_amplitude: exact0.norm(),
            exact_centreline_phase_deg: exact0.arg().to_degrees(),
            exact_probe_amplitude: exactp.norm(),
            exact_probe_phase_deg: exactp.arg().to_degrees(),
            measured_amplitude: amp,
            measured_phase_deg: phase,
            fit_samples: fit.n,
            note,
        }
    });
    let summary = Summary {
        capsim_version: env!("CARGO_PKG_VERSION"),
        scene_origin: origin.to_string(),
        scene: scene.clone(),
        derived: plan.clone(),
        steps: fluid.steps(),
        samples,
        last,
        womersley,
        performance: Performance {
            wall_time_s: wall,
            mlups: lattice.fluid_nodes as f64 * plan.steps as f64 / wall / 1e6,
            mlups_counts: "fluid nodes only",
            threads: plan.threads,
            simd: format!("{:?}", fluid.simd()),
        },
        lattice,
    };
    let path = out.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&summary)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(summary)
}
