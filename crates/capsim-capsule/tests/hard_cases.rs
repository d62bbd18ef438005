//! Hard cases of the speed-against-error issue, CI-sized: each runs within its checks or
//! stops early with a message that names the limit — never a NaN, never a hang.

use capsim_capsule::{
    choose_lattice_velocity, lattice_stiffness_ratio, stiffness_number, CapsuleError,
    CapsuleInTube, CapsuleParams, MarkerVelocity, LATTICE_STIFFNESS_LIMIT,
    LATTICE_STIFFNESS_LIMIT_COLLISION,
};

fn coarse() -> CapsuleParams {
    CapsuleParams {
        resolution: 8.0,
        r0_over_r: 0.4,
        length_over_a0: 5.0,
        threads: 1,
        ..Default::default()
    }
}

/// Run to `end` γ̇m t; every observation finite. Ok(steps) or the error that stopped it.
fn drive(sim: &mut CapsuleInTube<f32>, end: f64) -> Result<u64, CapsuleError> {
    while sim.gamma_t() < end {
        for _ in 0..20 {
            sim.step()?;
        }
        let o = sim.observe()?;
        assert!(
            o.r_over_r.is_finite() && o.d12.is_finite() && o.volume_error.is_finite(),
            "non-finite output at γ̇m t = {}: {o:?}",
            o.gamma_t
        );
    }
    Ok(sim.steps())
}

/// A stop must say what happened and what to change.
fn assert_clear(e: &CapsuleError) {
    let m = e.to_string();
    assert!(
        ["lower", "raise", "reduce", "start the capsule"]
            .iter()
            .any(|w| m.contains(w)),
        "the message must say what to change: {m}"
    );
}

#[test]
fn flow_reversal_a4_runs_or_stops_clearly() {
    // A = 4: the flow reverses for part of each period (G(t) < 0 when sin φ < −1/4).
    for frequency in [0.01, 0.5] {
        let mut sim = CapsuleInTube::<f32>::new(CapsuleParams {
            amplitude: 4.0,
            frequency,
            ..coarse()
        })
        .unwrap();
        // One full period at f* = 0.5 (2 γ̇m t); at f* = 0.01 the first 2 γ̇m t of the
        // upswing (peak flow 5 times the mean).
        match drive(&mut sim, 2.0) {
            Ok(_) => {
                let o = sim.observe().unwrap();
                eprintln!("A = 4, f* = {frequency}: ran, {o:?}");
                assert!(o.volume_error.abs() < 1e-5, "{o:?}");
            }
            Err(e) => {
                eprintln!("A = 4, f* = {frequency}: stopped: {e}");
                assert_clear(&e)
            }
        }
    }
}

#[test]
fn fast_oscillation_f5_behaves_like_steady_flow() {
    // f* = 5: the capsule cannot follow; over a short window r/R stays within 0.01 of the
    // steady run (measured 0.009 over the whole migration at resolution 12).
    let mut steady = CapsuleInTube::<f32>::new(coarse()).unwrap();
    let mut fast = CapsuleInTube::<f32>::new(CapsuleParams {
        amplitude: 1.0,
        frequency: 5.0,
        ..coarse()
    })
    .unwrap();
    drive(&mut steady, 1.0).unwrap();
    drive(&mut fast, 1.0).unwrap();
    let (a, b) = (steady.observe().unwrap(), fast.observe().unwrap());
    assert!((a.r_over_r - b.r_over_r).abs() < 0.01, "{a:?} vs {b:?}");
}

#[test]
fn abrupt_input_changes_keep_the_forcing_continuous() {
    // A host may jump amplitude and frequency at any step: the phase is integrated, so the
    // body force changes only by the amplitude jump itself and the run stays finite.
    let mut sim = CapsuleInTube::<f32>::new(CapsuleParams {
        amplitude: 1.0,
        frequency: 0.5,
        ..coarse()
    })
    .unwrap();
    drive(&mut sim, 0.3).unwrap();
    for (a, f) in [(3.0, 5.0), (0.0, 0.01), (2.0, 0.001), (1.0, 2.0)] {
        sim.set_pulsation(a, f).unwrap();
        let end = sim.gamma_t() + 0.1;
        drive(&mut sim, end).unwrap();
    }
    // A jump beyond the Mach limit is refused, the run goes on with the old inputs.
    let e = sim.set_pulsation(9.0, 1.0).unwrap_err().to_string();
    assert!(e.contains("Mach"), "{e}");
    let end = sim.gamma_t() + 0.05;
    drive(&mut sim, end).unwrap();
}

#[test]
fn strong_viscosity_contrast_lambda_10_runs() {
    let mut sim = CapsuleInTube::<f32>::new(CapsuleParams {
        viscosity_ratio: 10.0,
        ..coarse()
    })
    .unwrap();
    drive(&mut sim, 0.3).unwrap();
    let o = sim.observe().unwrap();
    assert!(o.volume_error.abs() < 1e-5, "{o:?}");
}

/// The steady scene of the stability map (docs/hard-cases.md, "The membrane against the
/// lattice fluid"): r0/R = 0.45, checks every 10 steps.
fn map_case(resolution: f64, u: f64, marker_velocity: MarkerVelocity) -> CapsuleParams {
    CapsuleParams {
        resolution,
        lattice_velocity: u,
        marker_velocity,
        r0_over_r: 0.45,
        threads: 1,
        check_interval: 10,
        ..Default::default()
    }
}

/// M of a scene, from its own units and mesh: S (τ − 1/2).
fn ratio_of(sim: &CapsuleInTube<f32>) -> f64 {
    let (p, u) = (sim.params(), sim.units());
    let m = sim.membrane();
    let h = m.mesh.edge_stats(&m.mesh.reference).mean;
    stiffness_number(
        p.skalak_c,
        p.capillary,
        p.lattice_velocity,
        u.a0,
        u.radius,
        h,
    ) * (u.tau - 0.5)
}

/// The first error within `steps` steps.
fn first_stop(sim: &mut CapsuleInTube<f32>, steps: usize) -> Option<CapsuleError> {
    (0..steps).find_map(|_| sim.step().err())
}

#[test]
fn membrane_stiffer_than_the_lattice_fluid_is_refused_and_blows_up_when_forced() {
    // Resolution 12, u = 0.06: S = 1.11 passes the stiffness-number limit (S ≤ 2), but
    // τ = 27.5 and M = S (τ − 1/2) = 30 > 15 (the limit at τ ≥ 18.5). Measured: it blows up
    // at step 104 (docs/hard-cases.md).
    let p = map_case(12.0, 0.06, MarkerVelocity::PostStream);
    let e = CapsuleInTube::<f32>::new(p).err().expect("refused");
    let mut sim = CapsuleInTube::<f32>::new_beyond_stability_limits(p).unwrap();
    let m = ratio_of(&sim);
    // The message names M with two decimals, the value of the scene's own units.
    let shown = format!("{m:.2}");
    assert!(
        matches!(&e, CapsuleError::StabilityLimit { what, .. }
            if what.contains("membrane–lattice stiffness") && what.contains(&shown)),
        "{e} (M = {shown})"
    );
    // The closed form (3/2)(1+2C) u² a0/(Ca Re h) against S (τ − 1/2) from the scene's own
    // units: two routes through a handful of f64 products and quotients, so equal to within
    // a few ulp; 1e-9 relative leaves room and still catches any wrong factor.
    let (p, u) = (sim.params(), sim.units());
    let h = sim
        .membrane()
        .mesh
        .edge_stats(&sim.membrane().mesh.reference)
        .mean;
    let closed = lattice_stiffness_ratio(p.skalak_c, p.capillary, p.reynolds, 0.06, u.a0, h);
    assert!((closed - m).abs() < 1e-9 * m, "{closed} against {m}");
    assert!(m > 25.0 && m < 35.0, "M = {m}");
    assert_clear(&e);
    let stop = first_stop(&mut sim, 1000).expect("beyond the limit it blows up");
    assert!(matches!(stop, CapsuleError::Diverged { .. }), "{stop}");
    assert_clear(&stop);
    // Inside the limit (u = 0.035: τ = 16.25, M = 10.2; stable in the map up to 15) it runs.
    let mut sim = CapsuleInTube::<f32>::new(map_case(12.0, 0.035, MarkerVelocity::PostStream))
        .expect("accepted");
    assert!(ratio_of(&sim) < LATTICE_STIFFNESS_LIMIT);
    // At small τ the limit is higher, as measured: Ca = 0.2 at resolution 16, u = 0.02
    // (τ = 12.5, M = 20.0, stable for 5000 steps) is accepted.
    let stiff = CapsuleParams {
        capillary: 0.2,
        ..map_case(16.0, 0.02, MarkerVelocity::PostStream)
    };
    let s2 = CapsuleInTube::<f32>::new(stiff).expect("accepted at small τ");
    assert!(
        ratio_of(&s2) > LATTICE_STIFFNESS_LIMIT,
        "M = {}",
        ratio_of(&s2)
    );
    if let Some(e) = first_stop(&mut sim, 1000) {
        panic!("M = {:.1} must run: {e}", ratio_of(&sim));
    }
}

#[test]
fn the_collision_velocity_has_its_own_lower_stiffness_limit() {
    // Resolution 16, u = 0.03: M = 7.5 at τ = 18.5, inside the default velocity's limit
    // (15) and above the collision velocity's 3.5. Measured: the collision velocity blows up
    // at step 339 (docs/hard-cases.md), the default runs.
    let p = map_case(16.0, 0.03, MarkerVelocity::Collision);
    assert!(CapsuleInTube::<f32>::new(map_case(16.0, 0.03, MarkerVelocity::PostStream)).is_ok());
    let e = CapsuleInTube::<f32>::new(p).err().expect("refused");
    assert!(matches!(&e, CapsuleError::StabilityLimit { .. }), "{e}");
    assert!(e.to_string().contains("collision"), "{e}");
    assert_clear(&e);
    let mut sim = CapsuleInTube::<f32>::new_beyond_stability_limits(p).unwrap();
    let stop = first_stop(&mut sim, 1000).expect("beyond the limit it blows up");
    // The fluid blows up first here; the stop says that the coupling did it, and names M.
    assert!(matches!(stop, CapsuleError::Diverged { .. }), "{stop}");
    assert!(
        stop.to_string().contains("membrane–lattice stiffness M"),
        "{stop}"
    );
    assert_clear(&stop);
    // Resolution 12, u = 0.02, the accuracy study's collision runs: M = 3.34 is accepted.
    let sim = CapsuleInTube::<f32>::new(map_case(12.0, 0.02, MarkerVelocity::Collision))
        .expect("accepted");
    let m = ratio_of(&sim);
    assert!(m > 3.0 && m < LATTICE_STIFFNESS_LIMIT_COLLISION, "M = {m}");
    // The automatic choice at the paper's resolution: M binds for the collision velocity
    // (u = 0.0145, M = 3.5 to round-off) but not for the default one (u = 0.02, M = 6.7).
    let auto = |mv| {
        choose_lattice_velocity(&CapsuleParams {
            resolution: 32.0,
            lattice_velocity: 0.0,
            marker_velocity: mv,
            ..Default::default()
        })
        .unwrap()
    };
    let c = auto(MarkerVelocity::Collision);
    assert!(c.limited_by.starts_with("membrane–lattice"), "{c:?}");
    let sim = CapsuleInTube::<f32>::new(map_case(
        32.0,
        c.lattice_velocity,
        MarkerVelocity::Collision,
    ))
    .unwrap();
    // The bisection stops at 1e-12 relative in u, so M (∝ u²) is within ~1e-11 of the
    // limit; 1e-9 allows the two routes' round-off as above.
    let m = ratio_of(&sim);
    assert!(
        (m - LATTICE_STIFFNESS_LIMIT_COLLISION).abs() < 1e-9,
        "M = {m}"
    );
    let d = auto(MarkerVelocity::PostStream);
    assert_eq!(d.lattice_velocity, 0.02, "{d:?}");
}

#[test]
fn a_pulsatile_run_past_the_peak_stiffness_is_warned_and_blows_up_at_the_peak() {
    // Resolution 12, A = 2, f* = 0.5. u = 0.025: M = 5.2, M (1 + A) = 15.6, above the
    // warning level 12; measured, it blows up at the first forcing peak (step 1200, γ̇m t =
    // 0.50; docs/hard-cases.md, session 12). u = 0.02: M (1 + A) = 10.0, no warning, and
    // it runs past the peak. Accepted either way: pulsatile runs at up to 22.8 also ran.
    let case = |u: f64| CapsuleParams {
        amplitude: 2.0,
        frequency: 0.5,
        ..map_case(12.0, u, MarkerVelocity::PostStream)
    };
    let mut sim = CapsuleInTube::<f32>::new(case(0.025)).expect("a warning, not a refusal");
    let peak = format!("{:.1}", ratio_of(&sim) * 3.0);
    let w = sim.stability_warning().expect("warned");
    assert!(
        w.contains(&format!("M (1 + A) = {peak}")) && w.contains("lower lattice_velocity"),
        "{w}"
    );
    let stop = first_stop(&mut sim, 1500).expect("it blows up at the first peak");
    assert!(matches!(stop, CapsuleError::Diverged { .. }), "{stop}");
    assert!(
        stop.to_string().contains(&format!("M (1 + A) = {peak}")),
        "{stop}"
    );
    assert_clear(&stop);
    // The peak is at γ̇m t = 0.5 (a quarter period); the calm case runs to 0.75.
    let mut calm = CapsuleInTube::<f32>::new(case(0.02)).unwrap();
    assert!(calm.stability_warning().is_none());
    if let Err(e) = drive(&mut calm, 0.75) {
        panic!("M (1 + A) = {:.1} must run: {e}", ratio_of(&calm) * 3.0);
    }
    // Raising the amplitude mid-run (what the FMU does at a new input) brings the warning.
    calm.set_pulsation(4.0, 0.5).unwrap();
    assert!(calm.stability_warning().is_some());
    // The automatic velocity keeps M (1 + A) to the warning level: at A = 4 it is the
    // binding limit (u = 0.017 against Mach's 0.02), met to round-off (a square root of a
    // few f64 products; 1e-9 relative catches any wrong factor).
    assert_automatic_velocity_meets_the_pulsatile_level(
        CapsuleParams {
            amplitude: 4.0,
            ..case(0.0)
        },
        "pulsation peak: M (1 + A) ≤ 12",
    );
    assert_eq!(
        MarkerVelocity::PostStream.pulsatile_stiffness_warning(),
        capsim_capsule::PULSATILE_STIFFNESS_WARNING
    );
}

/// The automatic lattice velocity of `params` (a pulsation) is bound by the pulsatile
/// level (its limit's name contains `limit`) and meets it to round-off: a square root of a
/// few f64 products, so 1e-9 relative catches any wrong factor; the run it gives is not
/// warned.
fn assert_automatic_velocity_meets_the_pulsatile_level(params: CapsuleParams, limit: &str) {
    let choice = choose_lattice_velocity(&params).unwrap();
    assert!(choice.limited_by.contains(limit), "{choice:?}");
    let auto = CapsuleInTube::<f32>::new(CapsuleParams {
        lattice_velocity: choice.lattice_velocity,
        ..params
    })
    .unwrap();
    let m_peak = ratio_of(&auto) * (1.0 + params.amplitude);
    let level = params.marker_velocity.pulsatile_stiffness_warning();
    assert!(
        (m_peak - level).abs() < 1e-9 * m_peak,
        "M (1 + A) = {m_peak} against {level}"
    );
    assert!(auto.stability_warning().is_none());
}

#[test]
fn the_collision_velocity_is_warned_from_a_lower_pulsatile_level() {
    // Resolution 16, u = 0.02: M = 3.3, inside the collision velocity's steady limit 3.5.
    // At f* = 0.5, A = 1 (M (1 + A) = 6.6) it ran; A = 1.5 (8.3) blew up at the first peak
    // (step 2100) in the session-12 map, where the post-stream velocity runs far beyond.
    let case = |amplitude: f64, mv: MarkerVelocity| CapsuleParams {
        amplitude,
        frequency: 0.5,
        ..map_case(16.0, 0.02, mv)
    };
    let quiet = CapsuleInTube::<f32>::new(case(1.0, MarkerVelocity::Collision)).unwrap();
    assert!(quiet.stability_warning().is_none());
    let mut sim = CapsuleInTube::<f32>::new(case(1.5, MarkerVelocity::Collision)).unwrap();
    let w = sim.stability_warning().expect("warned above 7");
    assert!(
        w.contains("collision") && w.contains("lower lattice_velocity"),
        "{w}"
    );
    // The same run with the post-stream velocity is far below its level 12.
    let post = CapsuleInTube::<f32>::new(case(1.5, MarkerVelocity::PostStream)).unwrap();
    assert!(post.stability_warning().is_none());
    let stop = first_stop(&mut sim, 2600).expect("it blows up at the first peak");
    assert!(matches!(stop, CapsuleError::Diverged { .. }), "{stop}");
    assert_clear(&stop);
    // The automatic velocity keeps the collision level, to round-off.
    assert_automatic_velocity_meets_the_pulsatile_level(
        case(2.0, MarkerVelocity::Collision),
        "pulsation peak: M (1 + A) ≤ 7 (collision)",
    );
    assert_eq!(
        MarkerVelocity::Collision.pulsatile_stiffness_warning(),
        capsim_capsule::PULSATILE_STIFFNESS_WARNING_COLLISION
    );
}

/// `advance` stops at the first error, where the steps one by one stop, with the same error:
/// the blow-up of the stiffness map's refused case (resolution 12, u = 0.06), two threads.
#[test]
fn advance_stops_at_the_first_error() {
    let p = CapsuleParams {
        threads: 2,
        ..map_case(12.0, 0.06, MarkerVelocity::PostStream)
    };
    let mut one_by_one = CapsuleInTube::<f32>::new_beyond_stability_limits(p).unwrap();
    let stop = first_stop(&mut one_by_one, 1000).expect("beyond the limit it blows up");
    let mut advanced = CapsuleInTube::<f32>::new_beyond_stability_limits(p).unwrap();
    let err = advanced
        .advance(1000)
        .expect_err("it blows up inside the call");
    assert_eq!(advanced.steps(), one_by_one.steps());
    assert!(advanced.steps() < 1000, "{}", advanced.steps());
    assert_eq!(err.to_string(), stop.to_string());
}
