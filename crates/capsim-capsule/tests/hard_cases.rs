//! Hard cases of the speed-against-error issue, CI-sized: each runs within its checks or
//! stops early with a message that names the limit — never a NaN, never a hang.

use capsim_capsule::{CapsuleError, CapsuleInTube, CapsuleParams};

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
