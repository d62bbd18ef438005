//! `capsim run` for a scene with a `[capsule]` section: the coupled capsule-in-tube run.
//! A thin adapter: the physics is `capsim_capsule::CapsuleInTube`; this writes
//! `timeseries.csv` and `summary.json` and prints progress.

use crate::scene::{CapsuleSection, Plan, Precision, Scene};
use anyhow::{Context, Result};
use capsim_capsule::{CapsuleInTube, CapsuleParams, Observation};
use capsim_lattice::Real;
use serde::Serialize;
use std::io::{IsTerminal, Write};
use std::path::Path;
use std::time::Instant;

/// Header of the capsule `timeseries.csv` (units in the names).
pub const HEADER: &str =
    "gamma_t,r_over_R,D12,x_over_R,y_over_R,z_over_R,volume_error,area_error,membrane_energy,max_lattice_speed,max_density_deviation";

/// What `summary.json` holds for a capsule run.
#[derive(Debug, Serialize)]
struct CapsuleSummary<'a> {
    capsim_version: &'static str,
    scene_origin: &'a str,
    scene: &'a Scene,
    derived: &'a Plan,
    capsule_params: CapsuleParams,
    /// Δx, Δt, Vmax, γ̇m and D in SI units, from `[physical]` (labels only).
    physical: capsim_units::PhysicalUnits,
    membrane_nodes: usize,
    steps: u64,
    samples: usize,
    /// "finished" or the error that stopped the run (the files hold everything up to it).
    status: String,
    /// Migration time T* (γ̇m t), interpolated crossing of r/R below the threshold.
    migration_time: Option<f64>,
    /// Threshold on r/R.
    migration_threshold: f64,
    /// Path length of the centroid until T* (or the end), radial plane, in units of R.
    distance_radial_over_r: f64,
    /// Same in 3-D (axial motion included), in units of R.
    distance_3d_over_r: f64,
    /// Migration speed V* = L*/(T* Vmax) from the radial path (null before T*).
    migration_speed_radial: Option<f64>,
    /// Peak D12 and its time.
    peak_d12: f64,
    peak_d12_time: f64,
    /// Largest |ΔV|/V0 seen.
    max_volume_error: f64,
    last: Observation,
    wall_time_s: f64,
    mlups: f64,
    mlups_counts: &'static str,
    /// The SIMD level the run went on at ("Avx512", "Avx2", "Baseline"): the faster of
    /// AVX-512 and AVX2 over the first steps where the CPU has both (`CapsuleInTube`'s SIMD
    /// trial), else the detected one or `CAPSIM_SIMD`'s.
    simd_level: String,
    /// Wall time per phase of the step (s) and each phase's share of the step.
    phase_times: capsim_capsule::PhaseTimes,
    /// 1 − (time the fluid's sweeps ran)/(step time): the coupling time that no sweep hid.
    /// Not the coupling's cost against the fluid step alone: in a split step one thread
    /// sweeps alone beside the coupling, so the sweeps themselves take longer. `capsim
    /// bench` measures that cost (session 17: about 33 % of the step at d0 = 32, 44–48 % at 12;
    /// until session 16 this field was called `non_fluid_share`).
    exposed_coupling_share: f64,
}

/// Run the coupled scene into `out`.
pub fn run(scene: &Scene, plan: &Plan, origin: &str, out: &Path) -> Result<()> {
    let c = scene.capsule.as_ref().expect("capsule scene");
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create output directory {}", out.display()))?;
    match scene.numerics.precision {
        Precision::F32 => drive::<f32>(scene, c, plan, origin, out),
        Precision::F64 => drive::<f64>(scene, c, plan, origin, out),
    }
}

/// For a capsule scene with `numerics.lattice_velocity = 0`, choose u automatically
/// (Mach, kinetic lag, membrane stiffness), write it into the scene and print the choice.
pub fn resolve_auto_velocity(scene: &mut Scene) -> Result<()> {
    let Some(c) = scene.capsule.clone() else {
        return Ok(());
    };
    if scene.numerics.lattice_velocity != 0.0 {
        return Ok(());
    }
    let mut p = base_params(scene, &c);
    p.lattice_velocity = 0.0;
    let choice = capsim_capsule::choose_lattice_velocity(&p)
        .context("cannot choose the lattice velocity")?;
    println!(
        "  lattice velocity chosen automatically: u = {:.5} (limited by {}); limits: {}",
        choice.lattice_velocity,
        choice.limited_by,
        choice
            .limits
            .iter()
            .map(|(n, u)| format!("{n}: {u:.4}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    scene.numerics.lattice_velocity = choice.lattice_velocity;
    Ok(())
}

/// The coupled run's parameters for a capsule scene (validated, the lattice velocity
/// resolved when automatic), one thread: what `capsim study richardson` varies.
pub fn scene_params(scene: &Scene, origin: &str) -> Result<CapsuleParams> {
    let mut s = scene.clone();
    let Some(c) = s.capsule.clone() else {
        anyhow::bail!("scene {origin} has no [capsule] section: nothing migrates");
    };
    resolve_auto_velocity(&mut s)?;
    let plan = s.plan()?;
    Ok(CapsuleParams {
        threads: 1,
        ..params(&s, &c, &plan)
    })
}

fn base_params(scene: &Scene, c: &CapsuleSection) -> CapsuleParams {
    CapsuleParams {
        resolution: scene.numerics.resolution,
        confinement: scene.tube.confinement,
        length_over_a0: scene.tube.length,
        reynolds: scene.flow.reynolds,
        capillary: c.capillary,
        viscosity_ratio: c.viscosity_ratio,
        skalak_c: c.skalak_c,
        bending: c.bending,
        r0_over_r: c.r0_over_r,
        amplitude: scene.flow.amplitude,
        frequency: scene.flow.frequency,
        lattice_velocity: scene.numerics.lattice_velocity,
        mesh_level: c.mesh_level,
        migration_threshold: c.migration_threshold,
        integrator: c.integrator,
        marker_velocity: c.marker_velocity,
        kernel: c.kernel,
        wall_interpolation: c.wall_interpolation,
        wall_repulsion_range: c.wall_repulsion_range,
        wall_repulsion_strength: c.wall_repulsion_strength,
        indicator_interval: c.indicator_interval.max(1),
        collision: scene.numerics.collision(),
        wall: scene.numerics.wall,
        symmetry: scene.numerics.symmetry,
        ..CapsuleParams::default()
    }
}

fn params(scene: &Scene, c: &CapsuleSection, plan: &Plan) -> CapsuleParams {
    CapsuleParams {
        check_interval: plan.check_steps.clamp(1, u32::MAX as u64) as u32,
        threads: plan.threads,
        ..base_params(scene, c)
    }
}

fn drive<T: Real>(
    scene: &Scene,
    c: &CapsuleSection,
    plan: &Plan,
    origin: &str,
    out: &Path,
) -> Result<()> {
    let p = params(scene, c, plan);
    let mut sim = CapsuleInTube::<T>::new(p).context("cannot set up the capsule scene")?;
    match sim.fluid().geometry().mirror_y {
        Some(j) => println!(
            "  lattice: the half tube y ≥ axis (mirror plane at row {j}, numerics.symmetry = {}): {} fluid nodes",
            match scene.numerics.symmetry {
                capsim_capsule::Symmetry::MirrorY => "\"mirror-y\"",
                _ => "\"auto\"",
            },
            sim.fluid_nodes()
        ),
        None => println!("  lattice: the whole tube, {} fluid nodes", sim.fluid_nodes()),
    }
    if let Some(w) = sim.stability_warning() {
        eprintln!("warning: {w}");
    }
    let physical = sim
        .units()
        .physical(scene.physical)
        .context("cannot derive the physical units")?;
    let csv_path = out.join("timeseries.csv");
    let mut csv = std::io::BufWriter::new(
        std::fs::File::create(&csv_path)
            .with_context(|| format!("cannot write {}", csv_path.display()))?,
    );
    writeln!(csv, "{HEADER}")?;
    let write_row = |csv: &mut std::io::BufWriter<std::fs::File>,
                     o: &Observation,
                     stats: capsim_lattice::FieldStats| {
        writeln!(
            csv,
            "{:.6},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.3e},{:.3e},{:.6e},{:.6e},{:.3e}",
            o.gamma_t,
            o.r_over_r,
            o.d12,
            o.centroid_over_r[0],
            o.centroid_over_r[1],
            o.centroid_over_r[2],
            o.volume_error,
            o.area_error,
            o.membrane_energy,
            stats.max_speed,
            (stats.max_density - 1.0).max(1.0 - stats.min_density)
        )
    };
    let tty = std::io::stderr().is_terminal();
    let vtk_steps = (scene.run.vtk_interval > 0.0)
        .then(|| (sim.units().gamma_t_to_steps(scene.run.vtk_interval).round() as u64).max(1));
    let mut vtk = match vtk_steps {
        Some(_) => Some(crate::vtk::VtkSeries::new(
            &out.join("vtk"),
            crate::vtk::Scales {
                dx_um: physical.dx_m * 1e6,
                seconds_per_gamma_t: 1.0 / physical.shear_rate_per_s,
            },
        )?),
        None => None,
    };
    let snapshot = |v: &mut crate::vtk::VtkSeries, sim: &CapsuleInTube<T>| -> Result<()> {
        v.write_membrane(
            sim.gamma_t(),
            sim.positions(),
            &sim.membrane().mesh.triangles,
        )?;
        if scene.run.vtk_fluid {
            v.write_fluid(sim.gamma_t(), &sim.fluid_fields())?;
        }
        Ok(())
    };
    if let Some(v) = vtk.as_mut() {
        snapshot(v, &sim)?;
    }
    let first = sim.observe()?;
    write_row(&mut csv, &first, sim.field_stats())?;
    let (mut samples, mut last, mut peak, mut peak_t, mut dv_max) =
        (1, first, first.d12, 0.0, 0.0f64);
    let (mut l_rad, mut l_3d) = (0.0f64, 0.0f64);
    let start = Instant::now();
    let mut status = "finished".to_string();
    'outer: while sim.steps() < plan.steps {
        if crate::interrupted() {
            status = "interrupted (Ctrl-C)".to_string();
            break;
        }
        let n = plan.output_steps.min(plan.steps - sim.steps());
        if let Err(e) = sim.advance(n) {
            status = e.to_string();
            break 'outer;
        }
        let o = sim.observe()?;
        write_row(&mut csv, &o, sim.field_stats())?;
        // Keep the file complete up to this sample whatever happens next.
        csv.flush()?;
        samples += 1;
        if let (Some(v), Some(k)) = (vtk.as_mut(), vtk_steps) {
            // Snapshots at whole multiples of the VTK interval (sampled at output times).
            if sim.steps() / k != (sim.steps() - n) / k {
                snapshot(v, &sim)?;
            }
        }
        // Path length of the centroid until T* (sampled at the output interval).
        if sim.migration_time().is_none() {
            let d = |k: usize| {
                (0..k)
                    .map(|i| (o.centroid_over_r[i] - last.centroid_over_r[i]).powi(2))
                    .sum::<f64>()
                    .sqrt()
            };
            l_rad += d(2);
            l_3d += d(3);
        }
        if o.d12 > peak {
            peak = o.d12;
            peak_t = o.gamma_t;
        }
        dv_max = dv_max.max(o.volume_error.abs());
        last = o;
        if tty {
            let frac = sim.steps() as f64 / plan.steps as f64;
            let el = start.elapsed().as_secs_f64();
            eprint!(
                "\r  γ̇m t = {:.3}  r/R = {:.4}  D12 = {:.4}  {:5.1} %  ETA {:.0} s   ",
                o.gamma_t,
                o.r_over_r,
                o.d12,
                100.0 * frac,
                el / frac.max(1e-9) - el
            );
        }
    }
    if tty {
        eprintln!();
    }
    csv.flush()?;
    let wall = start.elapsed().as_secs_f64();
    let mlups = sim.fluid_nodes() as f64 * sim.steps() as f64 / wall.max(1e-9) / 1e6;
    let t_star = sim.migration_time();
    let sum = CapsuleSummary {
        capsim_version: env!("CARGO_PKG_VERSION"),
        scene_origin: origin,
        scene,
        derived: plan,
        capsule_params: p,
        physical,
        membrane_nodes: sim.positions().len(),
        steps: sim.steps(),
        samples,
        status: status.clone(),
        migration_time: t_star,
        migration_threshold: p.migration_threshold,
        distance_radial_over_r: l_rad,
        distance_3d_over_r: l_3d,
        // V* = L/(T Vmax) = (L*/R)·R·γ̇m/(T*·4Rγ̇m) = L*/(4 T*).
        migration_speed_radial: t_star.map(|t| l_rad / (4.0 * t)),
        peak_d12: peak,
        peak_d12_time: peak_t,
        max_volume_error: dv_max,
        last,
        wall_time_s: wall,
        mlups,
        mlups_counts: "fluid nodes only",
        simd_level: format!("{:?}", sim.simd_level()),
        phase_times: sim.phase_times(),
        exposed_coupling_share: {
            let t = sim.phase_times();
            1.0 - t.fluid / t.total().max(1e-12)
        },
    };
    let sum_path = out.join("summary.json");
    std::fs::write(&sum_path, serde_json::to_string_pretty(&sum)?)
        .with_context(|| format!("cannot write {}", sum_path.display()))?;
    println!(
        "{}: {} steps in {:.2} s, {:.1} MLUPS (fluid nodes only); γ̇m t = {:.3}: r/R = {:.4}, \
         D12 = {:.4}; peak D12 {:.4} at γ̇m t = {:.3}; T* = {}",
        if status == "finished" {
            "done"
        } else {
            "stopped"
        },
        sim.steps(),
        wall,
        mlups,
        last.gamma_t,
        last.r_over_r,
        last.d12,
        peak,
        peak_t,
        t_star.map_or("not reached".to_string(), |t| format!("{t:.3}"))
    );
    if status != "finished" {
        anyhow::bail!("{status} (outputs up to here are in {})", out.display());
    }
    Ok(())
}
