//! The lattice knobs of `CapsuleParams` (collision operator, wall rule) reach the fluid, and
//! a bad one is refused with its name.

use capsim_capsule::{CapsuleInTube, CapsuleParams, Collision, WallRule, WallTreatment};

fn tiny() -> CapsuleParams {
    CapsuleParams {
        resolution: 6.0, // R = 7.5, L = 30: about 5 k fluid nodes
        r0_over_r: 0.3,
        length_over_a0: 5.0,
        ..Default::default()
    }
}

/// r/R after 200 steps.
fn r_after(p: CapsuleParams) -> f64 {
    let mut sim = CapsuleInTube::<f64>::new(p).unwrap();
    for _ in 0..200 {
        sim.step().unwrap();
    }
    sim.observe().unwrap().r_over_r
}

#[test]
fn collision_and_wall_rule_change_the_run() {
    let base = r_after(tiny());
    let magic = r_after(CapsuleParams {
        collision: Collision::Trt { magic: 3.0 },
        ..tiny()
    });
    let wall = r_after(CapsuleParams {
        wall: WallRule::Halfway,
        ..tiny()
    });
    // The capsule moves by about 1e-3 R in 200 steps; a knob that is silently dropped
    // would give exactly the same f64 trajectory.
    assert!(base.is_finite() && magic.is_finite() && wall.is_finite());
    assert!(
        (magic - base).abs() > 1e-9,
        "Λ had no effect: {base} vs {magic}"
    );
    assert!(
        (wall - base).abs() > 1e-9,
        "wall rule had no effect: {base} vs {wall}"
    );
    // The interpolation's wall treatment acts on markers within 2 Δx of the wall only: a
    // capsule 0.75 Δx from the wall (r0/R = 0.5 here) feels it, the one above does not.
    let near = |w| {
        r_after(CapsuleParams {
            r0_over_r: 0.5,
            wall_interpolation: w,
            ..tiny()
        })
    };
    let (wv, im) = (
        near(WallTreatment::WallVelocity),
        near(WallTreatment::Image),
    );
    assert!((wv - im).abs() > 1e-9, "image had no effect: {wv} vs {im}");
    let far = r_after(CapsuleParams {
        wall_interpolation: WallTreatment::Image,
        ..tiny()
    });
    assert_eq!(far.to_bits(), base.to_bits(), "no marker is near the wall");
    // And the default really is TRT Λ = 3/16 with the corrected Bouzidi rule.
    let explicit = r_after(CapsuleParams {
        collision: Collision::Trt { magic: 3.0 / 16.0 },
        wall: WallRule::Bouzidi,
        ..tiny()
    });
    assert_eq!(explicit.to_bits(), base.to_bits());
}

#[test]
fn bad_magic_is_refused_with_its_name() {
    let e = CapsuleInTube::<f32>::new(CapsuleParams {
        collision: Collision::Trt { magic: -1.0 },
        ..tiny()
    })
    .err()
    .expect("a negative Λ must be refused");
    assert!(e.to_string().contains("magic"), "{e}");
}

#[test]
fn fluid_fields_hold_the_poiseuille_start_and_the_viscosity_of_the_capsule() {
    use capsim_capsule::FluidFields;
    let check = |f: &FluidFields| {
        let [nx, ny, nz] = f.dims;
        assert_eq!(f.velocity.len(), nx * ny * nz);
        for k in 0..f.velocity.len() {
            if f.fluid[k] == 0 {
                assert_eq!(f.velocity[k], [0.0; 3]);
                assert_eq!(f.density[k], 1.0);
            }
        }
    };
    // λ = 1: no viscosity field; the start is Poiseuille with centreline speed Vmax.
    let sim = CapsuleInTube::<f64>::new(tiny()).unwrap();
    let f = sim.fluid_fields();
    check(&f);
    assert!(f.viscosity.is_none());
    let umax = f.velocity.iter().map(|v| v[2]).fold(0.0f32, f32::max);
    // The nearest node to the offset axis is within √2/2 Δx of it: u/Vmax ≥ 1 − 0.5/R².
    assert!(
        umax <= 1.0 + 1e-6 && umax >= 1.0 - 0.501 / 7.5f32.powi(2),
        "{umax}"
    );
    // λ = 5: µ/µ0 = 1 + 4α, and Σα is the capsule volume (the indicator's own test holds
    // it to 0.5 % at diameter 16; at diameter 6 it is within a few per cent).
    let sim = CapsuleInTube::<f64>::new(CapsuleParams {
        viscosity_ratio: 5.0,
        ..tiny()
    })
    .unwrap();
    let f = sim.fluid_fields();
    check(&f);
    let mu = f.viscosity.as_ref().expect("λ ≠ 1 keeps an indicator");
    assert!(mu.iter().all(|&m| (1.0..=5.0 + 1e-6).contains(&m)));
    let volume: f64 = mu.iter().map(|&m| (m as f64 - 1.0) / 4.0).sum();
    let a0 = sim.units().a0;
    let sphere = 4.0 / 3.0 * std::f64::consts::PI * a0.powi(3);
    assert!((volume / sphere - 1.0).abs() < 0.05, "{volume} vs {sphere}");
}

/// The fine preset is finer than the balanced one in both measured error laws of the
/// migration time (docs/accuracy.md): more nodes per diameter, and a smaller lattice-velocity
/// bias, ≈ −0.36 (u R)²/Re relative (R in lattice units), which grows with R at a fixed u;
/// and each preset applies its own u.
#[test]
fn finer_presets_do_not_raise_the_velocity_bias() {
    use capsim_capsule::Preset;
    let bias = |p: Preset| {
        let s = p.settings();
        let radius = s.resolution / (2.0 * CapsuleParams::default().confinement);
        0.36 * (s.lattice_velocity * radius).powi(2) / CapsuleParams::default().reynolds
    };
    let [_, balanced, fine] = Preset::ALL.map(bias);
    assert!(Preset::Fine.settings().resolution > Preset::Balanced.settings().resolution);
    assert!(fine < balanced, "fine {fine} against balanced {balanced}");
    // Fine: 0.36 · (0.01 · 20)² / 0.2 = 7.2 % (measured: 12.94 against 13.56 at u → 0, −4.6 %).
    assert!((fine - 0.072).abs() < 1e-9, "{fine}");
    let applied = Preset::Fine.apply(CapsuleParams::default());
    assert_eq!((applied.resolution, applied.lattice_velocity), (16.0, 0.01));
}
