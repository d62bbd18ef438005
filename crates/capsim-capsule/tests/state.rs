//! The saved state (checkpoint and FMU state) continues bit-identically, whatever the
//! thread count (the one-thread check is in `no_threads.rs`).

use capsim_capsule::{CapsuleInTube, CapsuleParams, CapsuleState, MarkerVelocity};

fn tiny(viscosity_ratio: f64, threads: usize) -> CapsuleParams {
    CapsuleParams {
        resolution: 6.0, // R = 7.5, L = 30: about 5 k fluid nodes
        r0_over_r: 0.3,
        length_over_a0: 5.0,
        viscosity_ratio,
        indicator_interval: 3,
        amplitude: 1.0,
        frequency: 0.5,
        threads,
        ..Default::default()
    }
}

fn bits(sim: &CapsuleInTube<f32>) -> Vec<u64> {
    sim.positions()
        .iter()
        .flat_map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
        .collect()
}

fn run(sim: &mut CapsuleInTube<f32>, steps: usize) {
    for _ in 0..steps {
        sim.step().unwrap();
    }
}

#[test]
fn restored_state_continues_bit_identically_across_thread_counts() {
    for lambda in [1.0, 5.0] {
        let mut a = CapsuleInTube::<f32>::new(tiny(lambda, 1)).unwrap();
        run(&mut a, 40);
        let saved: CapsuleState<f32> = a.save_state();
        // Through bytes, as the FMU state goes (postcard: exact for floats).
        let bytes = postcard::to_stdvec(&saved).unwrap();
        let back: CapsuleState<f32> = postcard::from_bytes(&bytes).unwrap();
        assert!(back == saved, "the byte round trip changed the state");
        run(&mut a, 41); // 41: the indicator interval 3 does not divide the gap
        let mut b = CapsuleInTube::<f32>::from_state(&back, 2).unwrap();
        run(&mut b, 41);
        assert_eq!(bits(&a), bits(&b), "λ = {lambda}");
        assert_eq!(a.steps(), b.steps());
        // In place, into a sim that has run elsewhere.
        let mut c = CapsuleInTube::<f32>::new(tiny(lambda, 1)).unwrap();
        run(&mut c, 7);
        c.restore_state(&saved).unwrap();
        run(&mut c, 41);
        assert_eq!(bits(&a), bits(&c), "λ = {lambda}, in place");
    }
}

#[test]
fn state_of_another_scene_is_refused() {
    let a = CapsuleInTube::<f32>::new(tiny(1.0, 1)).unwrap();
    let mut other = CapsuleInTube::<f32>::new(CapsuleParams {
        capillary: 0.6,
        ..tiny(1.0, 1)
    })
    .unwrap();
    let err = other
        .restore_state(&a.save_state())
        .unwrap_err()
        .to_string();
    assert!(err.contains("other parameters"), "{err}");
}

/// `CapsuleInTube::held_planes` covers every plane where the force field is non-zero (the
/// split step sweeps the others without the field, and `capsim bench` steps its no-work
/// split over these planes), and no more than the support plus one plane on each side: after
/// every block of steps, plain and split, while the capsule crosses the periodic seam.
#[test]
fn held_planes_cover_the_force_field() {
    for threads in [1, 2] {
        let mut sim = CapsuleInTube::<f32>::new(CapsuleParams {
            length_over_a0: 8.0, // nz = 24: the support (10 planes) leaves room for the split
            ..tiny(1.0, threads)
        })
        .unwrap();
        let nz = sim.fluid().geometry().nz;
        let plane = sim.fluid().geometry().nx * sim.fluid().geometry().ny;
        let mut state = sim.save_state();
        for x in state.positions.iter_mut() {
            x.z -= 0.5 * nz as f64 - 0.3;
        }
        sim.restore_state(&state).unwrap();
        let mut wrapped = false;
        for block in 0..6 {
            sim.set_overlap(block % 2 == 0);
            run(&mut sim, 20);
            let held = sim
                .held_planes()
                .expect("the support leaves planes outside");
            assert!(held.len < nz, "{held:?}");
            wrapped |= held.start + held.len > nz;
            let inside = |z: usize| (z + nz - held.start) % nz < held.len;
            let field = sim
                .fluid()
                .force_field()
                .expect("a capsule scene has a field");
            let nonzero = |z: usize| {
                field
                    .iter()
                    .any(|f| f[z * plane..(z + 1) * plane].iter().any(|&v| v != 0.0))
            };
            // One empty plane on each side of the support, then the support.
            let at = |k: usize| (held.start + k) % nz;
            assert!(!nonzero(at(0)) && nonzero(at(1)), "{held:?}");
            assert!(
                !nonzero(at(held.len - 1)) && nonzero(at(held.len - 2)),
                "{held:?}"
            );
            let mut nonzero_planes = 0;
            for z in 0..nz {
                let nonzero = nonzero(z);
                assert!(
                    inside(z) || !nonzero,
                    "threads {threads}, step {}: force in plane {z} outside {held:?}",
                    sim.steps()
                );
                nonzero_planes += usize::from(nonzero);
            }
            // The field fills the support: all held planes but the two margins.
            assert_eq!(nonzero_planes, held.len - 2, "threads {threads}");
        }
        assert!(
            wrapped,
            "the held planes crossed the seam (threads {threads})"
        );
    }
}

/// The split step (coupling beside the sweep of the planes away from the capsule, two
/// threads) and its one-thread sequential form (held planes first, the others without the
/// force field) give the plain step's run bit for bit, while the capsule drifts along the
/// tube (the held planes move with it) and across the periodic seam, with and without a
/// viscosity contrast.
#[test]
fn split_steps_are_bit_identical_to_plain_steps() {
    // Both marker velocities: with the collision's, the held sweep stores the velocity that
    // the coupling reads, in the box of the support (which the test's capsule moves through).
    let mut last = Vec::new();
    for (lambda, marker_velocity) in [
        (1.0, MarkerVelocity::PostStream),
        (5.0, MarkerVelocity::PostStream),
        (1.0, MarkerVelocity::Collision),
        (5.0, MarkerVelocity::Collision),
    ] {
        let p = |threads| CapsuleParams {
            length_over_a0: 8.0, // nz = 24: the support (10 planes) leaves room for the split
            marker_velocity,
            ..tiny(lambda, threads)
        };
        let mut plain = CapsuleInTube::<f32>::new(p(1)).unwrap();
        plain.set_overlap(false);
        let mut sequential = CapsuleInTube::<f32>::new(p(1)).unwrap();
        let mut split = CapsuleInTube::<f32>::new(p(2)).unwrap();
        // Start on the periodic seam: the held planes wrap around z = 0.
        let nz = 24.0;
        for sim in [&mut plain, &mut sequential, &mut split] {
            let mut state = sim.save_state();
            for x in state.positions.iter_mut() {
                x.z -= 0.5 * nz - 0.3;
            }
            sim.restore_state(&state).unwrap();
        }
        let z0 = split.positions()[0].z;
        for _ in 0..6 {
            run(&mut plain, 50);
            run(&mut sequential, 50);
            run(&mut split, 50);
            let step = plain.steps();
            assert_eq!(bits(&plain), bits(&split), "λ = {lambda}, step {step}");
            assert_eq!(bits(&plain), bits(&sequential), "λ = {lambda}, step {step}");
        }
        assert_eq!(split.phase_times().overlapped_steps, 300, "λ = {lambda}");
        assert_eq!(
            sequential.phase_times().held_first_steps,
            300,
            "λ = {lambda}"
        );
        assert_eq!(sequential.phase_times().overlapped_steps, 0);
        assert_eq!(plain.phase_times().overlapped_steps, 0);
        assert_eq!(plain.phase_times().held_first_steps, 0);
        // The capsule moved along the tube, so the held planes changed.
        assert!((split.positions()[0].z - z0).abs() > 1.0, "λ = {lambda}");
        last.push(bits(&split));
    }
    // The two velocities are different models: the runs differ.
    assert_ne!(last[0], last[2]);
    assert_ne!(last[1], last[3]);
}

/// The collision velocity with the four-stage RK4 (which reads the fluid at stage positions
/// up to |U| dt from X^n, inside the stored box's margin of one node) and with the plain step
/// order: it runs, and the capsule follows the post-stream run to within the one-step
/// modelling difference.
#[test]
fn collision_velocity_runs_with_full_rk4() {
    let p = |marker_velocity| CapsuleParams {
        integrator: capsim_capsule::Integrator::Rk4,
        marker_velocity,
        ..tiny(1.0, 1)
    };
    let mut a = CapsuleInTube::<f32>::new(p(MarkerVelocity::Collision)).unwrap();
    let mut b = CapsuleInTube::<f32>::new(p(MarkerVelocity::PostStream)).unwrap();
    let r0 = a.r_over_r();
    run(&mut a, 200);
    run(&mut b, 200);
    let (ra, rb) = (a.r_over_r(), b.r_over_r());
    assert!((ra - r0).abs() > 1e-4, "the capsule moved: {r0} -> {ra}");
    // The modelling difference after 200 steps is ~1e-4 relative in r/R (resolution 12,
    // examples/marker_velocity: 4.2e-5 on 0.449); a wrong velocity (zeros, a stale field)
    // moves the capsule by far more than the 1e-3 allowed.
    assert!((ra - rb).abs() < 1e-3 * r0, "{ra} vs {rb}");
}

/// `advance(n)` is n calls of `step`, bit for bit, with two threads (one visit of the pool
/// per call) and from inside the pool already (no visit), for λ = 1 and λ = 5 (the
/// indicator's steps).
#[test]
fn advance_is_the_steps_one_by_one() {
    for lambda in [1.0, 5.0] {
        let mut one_by_one = CapsuleInTube::<f32>::new(tiny(lambda, 2)).unwrap();
        let mut advanced = CapsuleInTube::<f32>::new(tiny(lambda, 2)).unwrap();
        run(&mut one_by_one, 100);
        advanced.advance(60).unwrap();
        advanced.advance(0).unwrap();
        let pool = advanced
            .fluid()
            .thread_pool()
            .expect("two threads have a pool");
        pool.install(|| advanced.advance(40)).unwrap();
        assert_eq!(advanced.steps(), 100, "λ = {lambda}");
        assert_eq!(bits(&one_by_one), bits(&advanced), "λ = {lambda}");
    }
}

/// The SIMD trial (the first steps alternate AVX-512 and AVX2, then keep the faster) changes
/// no value: a run with it and one without give the same positions bit for bit, before and
/// after the trial's end (512 steps).
#[test]
fn the_simd_trial_changes_no_value() {
    let mut trial = CapsuleInTube::<f32>::new(tiny(1.0, 2)).unwrap();
    let mut fixed = CapsuleInTube::<f32>::new(tiny(1.0, 2)).unwrap();
    fixed.set_simd_trial(false);
    for _ in 0..3 {
        trial.advance(200).unwrap();
        fixed.advance(200).unwrap();
        assert_eq!(bits(&trial), bits(&fixed), "step {}", trial.steps());
    }
}
