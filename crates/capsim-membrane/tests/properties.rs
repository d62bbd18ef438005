//! Property tests: rigid motions change no energy and give zero net force and torque; the
//! volume correction works from any small perturbation.

use capsim_membrane::verify::{case_rigid_invariance, case_volume_correction};
use capsim_membrane::Vec3;
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn rigid_motion_invariance(
        seed in 0u64..1000,
        ax in -1.0f64..1.0, ay in -1.0f64..1.0, az in 0.1f64..1.0,
        angle in -3.1f64..3.1,
        tx in -200.0f64..200.0, ty in -200.0f64..200.0, tz in -200.0f64..200.0,
    ) {
        let (de, nf, nt) = case_rigid_invariance(seed, Vec3::new(ax, ay, az), angle, Vec3::new(tx, ty, tz));
        // Energy is a sum of ~10³ O(1) terms evaluated on rotated/shifted coordinates up to
        // |x| ≈ 200: round-off ≲ 1e-13 relative (measured ~3e-15 at the origin); bound 1e-11.
        prop_assert!(de <= 1e-11, "energy change {de:e}");
        // Net force and torque cancel exactly in exact arithmetic (each term is translation and
        // rotation invariant): round-off relative to Σ|F| ~ 1e-16·√N; bound 1e-12.
        prop_assert!(nf <= 1e-12, "net force {nf:e}");
        prop_assert!(nt <= 1e-12, "net torque {nt:e}");
    }

    #[test]
    fn volume_correction_any_seed(seed in 0u64..10_000) {
        let (after, shift_n, shift_r, before) = case_volume_correction(3, seed);
        prop_assert!((before - 0.01).abs() < 1e-12);
        // Newton on the exact cubic: round-off residual.
        prop_assert!(after <= 1e-12, "after {after:e}");
        // Issue bound 1e-5·a0 on the centroid shift of the correction the coupling runs (with
        // the re-centring): round-off, measured ≤ 1.9e-15 over all 10 000 seeds.
        prop_assert!(shift_r <= 1e-12, "re-centred shift {shift_r:e}");
        // The normal step alone moves the centroid by the mean vertex normal of the perturbed
        // mesh: measured over all 10 000 seeds of this domain (session 6) mean 4.1e-6, max
        // 1.21e-5 (seed 5258; 8 seeds above 1e-5, which made a 1e-5 bound fail in about 2 % of
        // the runs). Bound 2e-5: the exhaustive maximum with a margin of 1.6.
        prop_assert!(shift_n <= 2e-5, "normal-step shift {shift_n:e}");
    }
}
