//! The half tube with a mirror plane (`Symmetry::MirrorY`) gives the whole tube's run.

use capsim_capsule::{CapsuleInTube, CapsuleParams, MarkerVelocity, Symmetry};
use capsim_lattice::Real;

fn scene(symmetry: Symmetry, viscosity_ratio: f64, threads: usize) -> CapsuleParams {
    CapsuleParams {
        resolution: 8.0, // R = 10 (an integer radius: the axis lies on a lattice row)
        r0_over_r: 0.35,
        length_over_a0: 6.0,
        viscosity_ratio,
        indicator_interval: 3,
        amplitude: 1.0,
        frequency: 0.5,
        threads,
        symmetry,
        ..Default::default()
    }
}

/// Largest marker distance (Δx) between two runs, and the larger |r/R| difference.
fn distance<T: Real>(a: &CapsuleInTube<T>, b: &CapsuleInTube<T>) -> (f64, f64) {
    let d = a
        .positions()
        .iter()
        .zip(b.positions())
        .map(|(p, q)| (*p - *q).norm())
        .fold(0.0, f64::max);
    (d, (a.r_over_r() - b.r_over_r()).abs())
}

fn compare<T: Real>(lambda: f64, threads: usize, steps: usize) -> (f64, f64, f64) {
    compare_with::<T>(lambda, threads, steps, MarkerVelocity::PostStream)
}

fn compare_with<T: Real>(
    lambda: f64,
    threads: usize,
    steps: usize,
    marker_velocity: MarkerVelocity,
) -> (f64, f64, f64) {
    let p = |symmetry| CapsuleParams {
        marker_velocity,
        ..scene(symmetry, lambda, threads)
    };
    let mut whole = CapsuleInTube::<T>::new(p(Symmetry::None)).unwrap();
    let mut half = CapsuleInTube::<T>::new(p(Symmetry::MirrorY)).unwrap();
    // About half the lattice (the mirror row counts once).
    let ratio = half.fluid_nodes() as f64 / whole.fluid_nodes() as f64;
    assert!((0.5..0.56).contains(&ratio), "{ratio}");
    let r0 = whole.r_over_r();
    for _ in 0..steps {
        whole.step().unwrap();
        half.step().unwrap();
    }
    let (d, dr) = distance(&whole, &half);
    (d, dr, (whole.r_over_r() - r0).abs())
}

/// f64: the two runs agree to round-off while the capsule migrates and deforms under
/// pulsation, with and without a viscosity contrast, on one and two threads (two threads
/// take the split step).
///
/// Tolerances: measured 1.5–2.3e-13 Δx (f64) and 1.4e-8 Δx, 8.6e-11 in r/R (f32), the
/// order of the precisions' round-off accumulated over 400 steps; the bounds leave about
/// three orders of magnitude for other compilers and thread counts. A modelling error is
/// far above them: without the half force on the plane the markers are off by 0.28 Δx.
#[test]
fn mirror_symmetry_gives_the_whole_tube_run() {
    for (lambda, threads) in [(1.0, 1), (1.0, 2), (5.0, 2)] {
        let (d, dr, moved) = compare::<f64>(lambda, threads, 400);
        println!("f64 λ {lambda} threads {threads}: max marker distance {d:e} Δx, |Δ r/R| {dr:e}, moved {moved:e}");
        assert!(moved > 1e-3, "the capsule must migrate: {moved}");
        assert!(d < 1e-9, "λ {lambda}, {threads} threads: {d:e} Δx");
    }
    // The collision velocity (stored by the sweep, mirrored below the plane by the same
    // source as the post-stream one).
    for threads in [1, 2] {
        let (d, _, moved) = compare_with::<f64>(1.0, threads, 400, MarkerVelocity::Collision);
        println!("f64 collision velocity, threads {threads}: {d:e} Δx, moved {moved:e}");
        assert!(moved > 1e-3 && d < 1e-9, "{threads} threads: {d:e} Δx");
    }
    // f32, the production precision: round-off of f32 sums (ε = 6e-8 relative on positions
    // of ~30 Δx), far below the discretization.
    let (d, dr, moved) = compare::<f32>(1.0, 1, 400);
    println!("f32: max marker distance {d:e} Δx, |Δ r/R| {dr:e}, moved {moved:e}");
    assert!(
        d < 1e-5 && dr < 1e-7,
        "{d:e} Δx, {dr:e} in r/R (moved {moved:e})"
    );
}

/// A radius that puts the axis between lattice rows is refused with the reason.
#[test]
fn mirror_symmetry_needs_the_axis_on_a_lattice_row() {
    let p = CapsuleParams {
        resolution: 6.0, // R = 7.5
        ..scene(Symmetry::MirrorY, 1.0, 1)
    };
    let e = CapsuleInTube::<f32>::new(p).err().unwrap().to_string();
    assert!(e.contains("mirror symmetry") && e.contains("8.5"), "{e}");
}

/// A saved half-tube state (checkpoint, FMU state) continues bit-identically, on another
/// thread count and in place, as a whole-tube one does (`state.rs`).
#[test]
fn mirrored_state_continues_bit_identically() {
    let bits = |sim: &CapsuleInTube<f32>| -> Vec<u64> {
        sim.positions()
            .iter()
            .flat_map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
            .chain([sim.r_over_r().to_bits()])
            .collect()
    };
    let run = |sim: &mut CapsuleInTube<f32>, n: usize| {
        for _ in 0..n {
            sim.step().unwrap();
        }
    };
    let mut a = CapsuleInTube::<f32>::new(scene(Symmetry::Auto, 1.0, 1)).unwrap();
    assert!(
        a.fluid().geometry().mirror_y.is_some(),
        "resolution 8 takes the half"
    );
    run(&mut a, 40);
    let saved = a.save_state();
    run(&mut a, 41);
    let mut b = CapsuleInTube::<f32>::from_state(&saved, 2).unwrap();
    run(&mut b, 41);
    assert_eq!(bits(&a), bits(&b));
    let mut c = CapsuleInTube::<f32>::new(scene(Symmetry::Auto, 1.0, 1)).unwrap();
    run(&mut c, 7);
    c.restore_state(&saved).unwrap();
    run(&mut c, 41);
    assert_eq!(bits(&a), bits(&c));
}

/// A mesh without mirror partners (one node moved off its image) is refused by name.
#[test]
fn an_unpaired_mesh_is_refused() {
    use capsim_membrane::Vec3;
    let geom = capsim_lattice::Geometry::tube(10.0, [0.0, 0.0], 20).unwrap();
    let plane = 11.0;
    let mut nodes = vec![
        Vec3::new(5.0, plane + 2.0, 3.0),
        Vec3::new(5.0, plane - 2.0, 3.0),
        Vec3::new(6.0, plane, 4.0),
    ];
    let kernel = capsim_ibm::Kernel::Peskin4;
    assert!(capsim_capsule::MirrorMarkers::new(&nodes, plane, &geom, kernel).is_ok());
    nodes[1].x += 1e-3;
    let e = capsim_capsule::MirrorMarkers::new(&nodes, plane, &geom, kernel)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("without a mirror image") && e.contains("symmetry"),
        "{e}"
    );
}
