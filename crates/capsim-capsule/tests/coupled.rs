//! CI-sized runs of the coupled capsule-in-tube scene. Each tolerance says why.

use capsim_capsule::{CapsuleError, CapsuleInTube, CapsuleParams};

fn coarse() -> CapsuleParams {
    CapsuleParams {
        resolution: 10.0, // R = 12.5, L = 50: 25 k fluid nodes
        r0_over_r: 0.45,  // 1.75 Δx clearance: runs at this resolution
        threads: 2,
        ..Default::default()
    }
}

/// Steps `sim` to γ̇m t = `end`, observing every `every` steps; returns the peak D12 and the
/// largest |ΔV|/V0 seen.
fn run_to(sim: &mut CapsuleInTube<f32>, end: f64, every: usize) -> (f64, f64) {
    let mut d12_max = 0.0f64;
    let mut dv_max = 0.0f64;
    while sim.gamma_t() < end {
        for _ in 0..every {
            sim.step().unwrap();
        }
        let o = sim.observe().unwrap();
        d12_max = d12_max.max(o.d12);
        dv_max = dv_max.max(o.volume_error.abs());
    }
    (d12_max, dv_max)
}

#[test]
fn capsule_migrates_to_the_axis_deforms_and_keeps_its_volume() {
    let mut sim = CapsuleInTube::<f32>::new(coarse()).unwrap();
    let r0 = sim.observe().unwrap().r_over_r;
    let (d12_max, dv_max) = run_to(&mut sim, 1.0, 50);
    let r1 = sim.observe().unwrap().r_over_r;
    // Axial migration (the paper's effect): measured 0.45 → 0.36 at resolution 12 by
    // γ̇m t = 0.8. A sign or step-order error in the coupling leaves it in place or drives
    // it outward; 0.02 R is 5 % of the start.
    assert!(r1 < r0 - 0.02, "r/R {r0} → {r1}");
    // Ca = 1.2 is soft: the capsule deforms strongly just after onset (measured D12 ≈ 0.36).
    assert!(d12_max > 0.1, "peak D12 {d12_max}");
    // The paper keeps |ΔV|/V0 below 1e-5; the correction step holds it at round-off.
    assert!(dv_max < 1e-5, "volume error {dv_max}");
}

#[test]
fn paper_start_at_coarse_resolution_stops_with_advice() {
    // Hard case: r0/R = 0.55 leaves 0.05 R = 0.6 Δx to the wall at resolution 10. The run
    // must stop with a message that names the problem and the remedy — never a NaN.
    let mut sim = CapsuleInTube::<f32>::new(CapsuleParams {
        r0_over_r: 0.55,
        ..coarse()
    })
    .unwrap();
    let mut err = None;
    while sim.gamma_t() < 1.0 {
        if let Err(e) = sim.step() {
            err = Some(e);
            break;
        }
        let o = sim.observe().unwrap();
        assert!(o.r_over_r.is_finite() && o.d12.is_finite());
    }
    let e = err.expect("the near-wall start is known to fail at this resolution");
    let msg = e.to_string();
    assert!(matches!(e, CapsuleError::Diverged { .. }), "{msg}");
    assert!(
        msg.contains("left the fluid") && msg.contains("halfway"),
        "{msg}"
    );
}

#[test]
fn paper_start_runs_with_the_halfway_wall_at_low_lattice_velocity() {
    // The same hard case with the remedy the message names: halfway bounce-back and
    // u = 0.01. Measured (session 4, resolution 10): the capsule deforms to D12 ≈ 0.42 at
    // γ̇m t ≈ 0.35 and leaves the wall, r/R = 0.43 at γ̇m t = 1.5 (docs/coupling.md).
    let mut sim = CapsuleInTube::<f32>::new(CapsuleParams {
        r0_over_r: 0.55,
        wall: capsim_capsule::WallRule::Halfway,
        lattice_velocity: 0.01,
        ..coarse()
    })
    .unwrap();
    let (d12_max, dv_max) = run_to(&mut sim, 1.0, 50);
    let o = sim.observe().unwrap();
    // Migration away from the wall: 0.05 R at γ̇m t = 1 is 5× the step-to-step wobble.
    assert!(o.r_over_r < 0.50, "r/R = {} at γ̇m t = 1", o.r_over_r);
    // The early deformation peak of the paper's Fig. 2(b), then relaxation below it.
    assert!(d12_max > 0.3, "peak D12 {d12_max}");
    assert!(o.d12 < d12_max, "D12 {} still at its peak {d12_max}", o.d12);
    assert!(dv_max < 1e-5, "volume error {dv_max}");
}

#[test]
fn viscosity_contrast_runs_the_indicator_path() {
    let mut sim = CapsuleInTube::<f32>::new(CapsuleParams {
        viscosity_ratio: 5.0,
        ..coarse()
    })
    .unwrap();
    for _ in 0..200 {
        sim.step().unwrap();
    }
    let o = sim.observe().unwrap();
    assert!(o.volume_error.abs() < 1e-5 && o.r_over_r.is_finite());
}

#[test]
fn absurd_inputs_are_refused_before_any_step() {
    let bad = |p: CapsuleParams| CapsuleInTube::<f32>::new(p).err().map(|e| e.to_string());
    let e = bad(CapsuleParams {
        capillary: -1.0,
        ..coarse()
    })
    .unwrap();
    assert!(e.contains("capillary = -1"), "{e}");
    let e = bad(CapsuleParams {
        viscosity_ratio: 0.0,
        ..coarse()
    })
    .unwrap();
    assert!(e.contains("viscosity_ratio = 0"), "{e}");
    let e = bad(CapsuleParams {
        r0_over_r: 0.99,
        ..coarse()
    })
    .unwrap();
    assert!(e.contains("r0_over_R = 0.99"), "{e}");
    let e = bad(CapsuleParams {
        resolution: 2.0,
        ..coarse()
    })
    .unwrap();
    assert!(
        e.contains("radius") || e.contains("resolution") || e.contains("nodes_per"),
        "{e}"
    );
    let e = bad(CapsuleParams {
        amplitude: 9.0,
        ..coarse()
    })
    .unwrap();
    assert!(e.contains("Mach"), "{e}");
}

#[test]
fn stiff_membrane_is_refused_or_slowed_down_automatically() {
    // Hard case of the issue: Ca = 0.05. At u = 0.02 the explicit membrane update is
    // unstable (measured: the mesh inverts within 300 steps, stiffness number S = 8.9 at
    // resolution 12): the scene must be refused before any step, naming S and the remedy.
    let stiff = CapsuleParams {
        capillary: 0.05,
        ..coarse()
    };
    let e = CapsuleInTube::<f32>::new(stiff)
        .err()
        .expect("refused")
        .to_string();
    assert!(
        e.contains("stiffness number") && e.contains("lattice_velocity"),
        "{e}"
    );
    // With the automatic choice (u = 0) the stiffness limit binds and the run is stable.
    let auto = CapsuleParams {
        lattice_velocity: 0.0,
        ..stiff
    };
    let choice = capsim_capsule::choose_lattice_velocity(&auto).unwrap();
    assert!(
        choice.limited_by.starts_with("membrane stiffness"),
        "{choice:?}"
    );
    assert!(choice.lattice_velocity < 0.02);
    let mut sim = CapsuleInTube::<f32>::new(auto).unwrap();
    for _ in 0..300 {
        sim.step().unwrap();
    }
    let o = sim.observe().unwrap();
    assert!(
        o.volume_error.abs() < 1e-5 && o.d12.is_finite() && o.d12 < 0.5,
        "{o:?}"
    );
}

#[test]
fn fast_pulsation_follows_the_steady_trajectory() {
    // Issue / paper appendix: at f* = 5 the capsule does not feel the oscillation and its
    // trajectory collapses on the steady one. Measured on the coarse default scene over 10
    // γ̇m t: max |Δ(r/R)| = 0.009. Here over γ̇m t = 0.8 at resolution 10: the bound 0.02 R
    // (the 2 %) is what a real effect of the pulsation would exceed.
    let run = |amplitude: f64| {
        let mut sim = CapsuleInTube::<f32>::new(CapsuleParams {
            amplitude,
            frequency: 5.0,
            ..coarse()
        })
        .unwrap();
        let mut r = Vec::new();
        while sim.gamma_t() < 0.8 {
            for _ in 0..100 {
                sim.step().unwrap();
            }
            r.push(sim.observe().unwrap().r_over_r);
        }
        r
    };
    let (steady, fast) = (run(0.0), run(1.0));
    let d = steady
        .iter()
        .zip(&fast)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(d < 0.02, "max |Δ(r/R)| = {d}");
    // And the capsule moved (the comparison is not between two capsules at rest).
    assert!(steady[0] - steady.last().unwrap() > 0.01);
}

#[test]
fn reversing_flow_runs_or_stops_with_advice() {
    // Hard case of issue 6: A = 4 (the flow reverses every period), f* = 0.5. Measured at
    // resolution 10: at u = 0.02 the strongly stretched membrane (area +21 %) inverts at
    // γ̇m t ≈ 0.37 and the run must stop saying to lower u; at u = 0.01 it runs.
    let p = CapsuleParams {
        amplitude: 4.0,
        frequency: 0.5,
        ..coarse()
    };
    let run = |u: f64, end: f64| -> Result<f64, CapsuleError> {
        let mut sim = CapsuleInTube::<f32>::new(CapsuleParams {
            lattice_velocity: u,
            ..p
        })?;
        while sim.gamma_t() < end {
            for _ in 0..100 {
                sim.step()?;
            }
            let o = sim.observe()?;
            assert!(
                o.r_over_r.is_finite() && o.volume_error.abs() < 1e-5,
                "{o:?}"
            );
        }
        Ok(sim.observe()?.r_over_r)
    };
    match run(0.02, 0.5) {
        Ok(r) => assert!(r.is_finite()),
        Err(e) => {
            let m = e.to_string();
            assert!(m.contains("lower the lattice velocity"), "{m}");
        }
    }
    let r = run(0.01, 0.5).expect("A = 4 runs at u = 0.01");
    assert!(r < 0.45, "the capsule still migrates inward: r/R = {r}");
}

#[test]
fn strong_pulsation_passes_its_peak_at_resolution_12_with_the_halfway_wall() {
    // A = 4, f* = 0.5 at resolution 12, u = 0.01: the Bouzidi wall stops at γ̇m t = 0.42,
    // before the forcing peak (5 G0 at γ̇m t = 0.5); the halfway wall runs through it and on
    // to γ̇m t = 2 (r/R = 0.158; session 4, docs/hard-cases.md).
    let mut sim = CapsuleInTube::<f32>::new(CapsuleParams {
        resolution: 12.0,
        amplitude: 4.0,
        frequency: 0.5,
        lattice_velocity: 0.01,
        wall: capsim_capsule::WallRule::Halfway,
        ..coarse()
    })
    .unwrap();
    let (d12_max, dv_max) = run_to(&mut sim, 0.7, 100);
    assert!(dv_max < 1e-5, "volume error {dv_max}");
    // The peak forcing stretches the capsule hard (0.527 measured at γ̇m t = 0.5).
    assert!(d12_max > 0.4, "peak D12 {d12_max}");
}
