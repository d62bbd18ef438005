//! Interpolation, spreading and momentum conservation of the coupling.
#![allow(clippy::needless_range_loop)]

use capsim_ibm::*;
use capsim_lattice::{Fluid, FluidConfig, Geometry};
use capsim_membrane::{suggest_level, Mesh, Vec3};
use std::cell::Cell;
use std::collections::HashSet;

const KERNELS: [Kernel; 3] = [Kernel::Peskin4, Kernel::Roma3, Kernel::Hat2];

/// splitmix64 reals in [−1, 1).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
    fn vec(&mut self) -> Vec3 {
        Vec3::new(self.next(), self.next(), self.next())
    }
}

/// Capsule of diameter `d` (mesh level from `suggest_level`) centred at `c`.
fn capsule(d: f64, c: Vec3) -> Vec<Vec3> {
    let m = Mesh::icosphere(suggest_level(d).unwrap(), 0.5 * d).unwrap();
    m.reference.iter().map(|&p| p + c).collect()
}

/// Paper-like tube for a capsule of diameter 16: a0/R = 0.4 → R = 20, L = 10 a0 = 80.
fn tube16() -> Geometry {
    Geometry::tube(20.0, [0.31, 0.27], 80).unwrap()
}

fn axis(g: &Geometry) -> [f64; 2] {
    match g.shape {
        capsim_lattice::Shape::Tube { axis, .. } => axis,
        _ => unreachable!(),
    }
}

#[test]
fn interpolation_is_exact_for_linear_fields_away_from_walls() {
    let g = Geometry::channel(30, 24, 24, [0.0; 3], [0.0; 3]).unwrap();
    let field = |c: [usize; 3]| {
        let (x, y, z) = (c[0] as f64, c[1] as f64, c[2] as f64);
        [
            0.01 + 1e-3 * x - 2e-3 * y + 5e-4 * z,
            -0.02 + 3e-4 * x + 1e-3 * z,
            0.005 - 7e-4 * y,
        ]
    };
    let src = FieldVelocity { geom: &g, field };
    let mut rng = Rng(7);
    // Markers well inside (x in [10, 20], y, z in [8, 16]: no wrap, no wall).
    let pos: Vec<Vec3> = (0..200)
        .map(|_| {
            let r = rng.vec();
            Vec3::new(15.0 + 5.0 * r.x, 12.0 + 4.0 * r.y, 12.0 + 4.0 * r.z)
        })
        .collect();
    for kernel in KERNELS {
        let params = IbmParams {
            kernel,
            ..IbmParams::default()
        };
        let mut s = Scratch::new(&g, pos.len(), kernel);
        let mut u = vec![Vec3::ZERO; pos.len()];
        let rep = interpolate(&mut u, &mut s, &src, &pos, &g, &params).unwrap();
        assert_eq!(rep.markers_near_wall, 0);
        for (p, v) in pos.iter().zip(&u) {
            let e = [
                0.01 + 1e-3 * p.x - 2e-3 * p.y + 5e-4 * p.z,
                -0.02 + 3e-4 * p.x + 1e-3 * p.z,
                0.005 - 7e-4 * p.y,
            ];
            // Partition of unity + zero first moment make it exact; values ~0.03, 64 terms:
            // round-off ~1e-17, bound 1e-15.
            for a in 0..3 {
                assert!((v[a] - e[a]).abs() < 1e-15, "{kernel:?}: {v:?} vs {e:?}");
            }
        }
    }
}

/// A source that counts its evaluations.
struct Counting<'a> {
    geom: &'a Geometry,
    calls: Cell<usize>,
}
impl VelocitySource for Counting<'_> {
    fn velocity(&self, n: usize) -> [f64; 3] {
        self.calls.set(self.calls.get() + 1);
        let c = self.geom.coords(n);
        [c[0] as f64 * 1e-3, 0.0, 0.0]
    }
}

#[test]
fn each_node_velocity_is_evaluated_once() {
    let g = tube16();
    let a = axis(&g);
    let pos = capsule(16.0, Vec3::new(a[0], a[1], 40.0));
    let params = IbmParams::default();
    let mut s = Scratch::new(&g, pos.len(), params.kernel);
    let mut u = vec![Vec3::ZERO; pos.len()];
    let src = Counting {
        geom: &g,
        calls: Cell::new(0),
    };
    let rep = interpolate(&mut u, &mut s, &src, &pos, &g, &params).unwrap();
    let mut distinct = HashSet::new();
    for &p in &pos {
        let st = Stencil::new(params.kernel, &g, p);
        for k in 0..4 {
            for j in 0..4 {
                for i in 0..4 {
                    distinct.insert(st.index(&g, i, j, k));
                }
            }
        }
    }
    // Exact counts: every distinct support node once, no more.
    assert_eq!(src.calls.get(), distinct.len());
    assert_eq!(rep.nodes_evaluated, distinct.len());
    // A second call invalidates the cache (the fluid may have changed) and re-evaluates.
    interpolate(&mut u, &mut s, &src, &pos, &g, &params).unwrap();
    assert_eq!(src.calls.get(), 2 * distinct.len());
    // RK4 on the frozen field shares the cache between its stages: the stage stencils move by
    // |U| dt ≤ 0.03 Δx, so at most a few extra nodes (bound: 10 % more).
    let before = src.calls.get();
    let mut x = pos.clone();
    advect_markers(&mut x, &mut s, &src, &g, &params, 1.0, Integrator::Rk4).unwrap();
    let rk = src.calls.get() - before;
    assert!(
        rk >= distinct.len() && rk as f64 <= 1.1 * distinct.len() as f64,
        "{rk}"
    );
}

fn random_forces(n: usize, seed: u64) -> Vec<Vec3> {
    let mut rng = Rng(seed);
    // Non-zero net force and torque on purpose.
    (0..n)
        .map(|_| rng.vec() * 1e-3 + Vec3::new(2e-4, -1e-4, 3e-4))
        .collect()
}

fn torque_of_field(g: &Geometry, ff: &[Vec<f64>; 3]) -> Vec3 {
    let mut t = Vec3::ZERO;
    for n in 0..g.box_nodes() {
        let c = g.coords(n);
        let x = Vec3::new(c[0] as f64, c[1] as f64, c[2] as f64);
        t += x.cross(Vec3::new(ff[0][n], ff[1][n], ff[2][n]));
    }
    t
}

#[test]
fn spreading_conserves_force_and_torque_away_from_walls() {
    let g = tube16();
    let a = axis(&g);
    let pos = capsule(16.0, Vec3::new(a[0] + 0.37, a[1] - 0.21, 40.13));
    let forces = random_forces(pos.len(), 3);
    let total: Vec3 = forces.iter().fold(Vec3::ZERO, |s, &f| s + f);
    let torque: Vec3 = pos
        .iter()
        .zip(&forces)
        .fold(Vec3::ZERO, |s, (&x, &f)| s + x.cross(f));
    let scale: f64 = forces.iter().map(|f| f.norm()).sum();
    for kernel in KERNELS {
        let params = IbmParams {
            kernel,
            ..IbmParams::default()
        };
        let mut s = Scratch::new(&g, pos.len(), kernel);
        let n = g.box_nodes();
        let mut ff = [vec![0.0f64; n], vec![0.0; n], vec![0.0; n]];
        let rep = spread(&mut ff, &mut s, &forces, &pos, &g, &params).unwrap();
        assert_eq!(rep.renormalized, 0);
        let spread_total = field_total(&ff);
        for a in 0..3 {
            // Round-off: ~|F|·1e-16 per addition, 642 markers × 64 nodes → 1e-12 of Σ|F|.
            assert!(
                (spread_total[a] - total[a]).abs() < 1e-12 * scale,
                "{kernel:?}"
            );
            assert_eq!(rep.marker_force[a], total[a]);
        }
        // Torque about the origin: Σ x f = Σ X F by the zero first moment (the capsule
        // sits mid-tube in z, so no support wraps). Lever arms ≤ 60: bound 1e-12·60·Σ|F|.
        let t = torque_of_field(&g, &ff);
        for a in 0..3 {
            assert!(
                (t[a] - torque[a]).abs() < 6e-11 * scale,
                "{kernel:?}: torque {t:?} vs {torque:?}"
            );
        }
        // clear_spread restores an exactly zero field.
        clear_spread(&mut ff, &mut s);
        assert!(ff.iter().all(|f| f.iter().all(|&v| v == 0.0)));
        assert_eq!(s.touched_nodes(), 0);
    }
}

#[test]
fn spreading_near_the_wall_keeps_all_momentum_in_the_fluid() {
    // The paper's start: r0/R = 0.55, gap 0.05 R = 1 Δx at capsule diameter 16 (R = 20).
    let g = tube16();
    let a = axis(&g);
    let pos = capsule(16.0, Vec3::new(a[0] + 11.0, a[1], 40.0));
    let forces = random_forces(pos.len(), 11);
    let total: Vec3 = forces.iter().fold(Vec3::ZERO, |s, &f| s + f);
    let scale: f64 = forces.iter().map(|f| f.norm()).sum();
    let params = IbmParams::default();
    let mut s = Scratch::new(&g, pos.len(), params.kernel);
    let n = g.box_nodes();
    let mut ff = [vec![0.0f64; n], vec![0.0; n], vec![0.0; n]];
    let rep = spread(&mut ff, &mut s, &forces, &pos, &g, &params).unwrap();
    // The 4-point support (±2 Δx) of the markers facing the wall reaches solid nodes.
    assert!(rep.renormalized > 10, "{rep:?}");
    // At 1 Δx from the wall the solid part of the support is the outer tail, ~5 % (measured
    // 0.9497): require a visible deficit.
    assert!(
        rep.min_fluid_weight < 0.98 && rep.min_fluid_weight > 0.9,
        "{rep:?}"
    );
    assert_eq!(rep.lost, [0.0; 3]);
    let st = field_total(&ff);
    for a in 0..3 {
        // Same round-off budget as away from walls.
        assert!((st[a] - total[a]).abs() < 1e-12 * scale);
    }
    // Nothing was written into solid nodes.
    for m in 0..n {
        if !g.fluid[m] {
            assert!(ff.iter().all(|f| f[m] == 0.0));
        }
    }
}

#[test]
fn periodic_wrap_along_z() {
    let g = Geometry::channel(20, 16, 12, [0.0; 3], [0.0; 3]).unwrap();
    let nz = g.nz as f64;
    let field = |c: [usize; 3]| {
        let z = c[2] as f64;
        let y = c[1] as f64;
        [
            (2.0 * std::f64::consts::PI * z / nz).sin() * 1e-2,
            (2.0 * std::f64::consts::PI * y / 16.0).cos() * 1e-2,
            0.0,
        ]
    };
    let src = FieldVelocity { geom: &g, field };
    let params = IbmParams::default();
    // Same marker seen at z, z + nz and z − nz (and y ± ny, periodic in a channel).
    let p = Vec3::new(10.3, 0.4, 0.7);
    let pos = vec![p, p + Vec3::new(0.0, 0.0, nz), p - Vec3::new(0.0, 16.0, nz)];
    let mut s = Scratch::new(&g, 3, params.kernel);
    let mut u = vec![Vec3::ZERO; 3];
    interpolate(&mut u, &mut s, &src, &pos, &g, &params).unwrap();
    // Same nodes and weights up to the rounding of the shifted coordinate (1e-15 · 12).
    for k in 1..3 {
        assert!((u[k] - u[0]).norm() < 1e-15, "{:?} vs {:?}", u[k], u[0]);
    }
    // Spreading across the seam keeps the total.
    let n = g.box_nodes();
    let mut ff = [vec![0.0f64; n], vec![0.0; n], vec![0.0; n]];
    let f = vec![Vec3::new(1.0, 2.0, 3.0); 3];
    spread(&mut ff, &mut s, &f, &pos, &g, &params).unwrap();
    let t = field_total(&ff);
    // 3 markers × 64 nodes, values ≤ 3: round-off ≤ 1e-14.
    assert!((t[0] - 3.0).abs() < 1e-14 && (t[1] - 6.0).abs() < 1e-14 && (t[2] - 9.0).abs() < 1e-14);
    // The seam nodes z = nz − 1 and z = 0, 1, 2 received force; z = 5 did not.
    let zsum = |z: usize| -> f64 {
        (0..g.ny)
            .flat_map(|y| (0..g.nx).map(move |x| (x, y)))
            .map(|(x, y)| ff[2][g.index(x, y, z)])
            .sum()
    };
    assert!(zsum(g.nz - 1) > 0.0 && zsum(0) > 0.0 && zsum(2) > 0.0);
    assert_eq!(zsum(5), 0.0);
}

#[test]
fn fluid_adapter_reads_the_lattice_velocity() {
    let g = Geometry::channel(16, 8, 8, [0.0; 3], [0.0; 3]).unwrap();
    let mut fluid: Fluid<f64> = Fluid::new(g.clone(), FluidConfig::default()).unwrap();
    let u0 = [0.01, -0.02, 0.03];
    fluid.set_equilibrium(|_, _, _| u0);
    let src = FluidVelocity::new(&fluid, [0.0; 3]);
    let pos = vec![Vec3::new(8.2, 3.3, 4.9), Vec3::new(5.0, 0.1, 7.9)];
    let params = IbmParams::default();
    let mut s = Scratch::new(&g, 2, params.kernel);
    let mut u = vec![Vec3::ZERO; 2];
    interpolate(&mut u, &mut s, &src, &pos, &g, &params).unwrap();
    for v in &u {
        for a in 0..3 {
            // Equilibrium moments are exact; ρ = 1 + O(1e-16): 1e-14.
            assert!((v[a] - u0[a]).abs() < 1e-14, "{v:?}");
        }
    }
}

#[test]
fn typed_errors_name_the_bad_value() {
    let g = Geometry::channel(8, 8, 8, [0.0; 3], [0.0; 3]).unwrap();
    let params = IbmParams::default();
    let mut s = Scratch::new(&g, 2, params.kernel);
    let src = FieldVelocity {
        geom: &g,
        field: |_| [0.0; 3],
    };
    let mut u = vec![Vec3::ZERO; 1];
    let pos = vec![Vec3::new(4.0, 4.0, 4.0), Vec3::new(f64::NAN, 1.0, 2.0)];
    assert_eq!(
        interpolate(&mut u, &mut s, &src, &pos, &g, &params).unwrap_err(),
        IbmError::LengthMismatch {
            what: "velocities",
            expected: 2,
            got: 1
        }
    );
    let mut u = vec![Vec3::ZERO; 2];
    let e = interpolate(&mut u, &mut s, &src, &pos, &g, &params).unwrap_err();
    assert!(
        e.to_string()
            .starts_with("marker 1 has a non-finite position"),
        "{e}"
    );
    let mut x = vec![Vec3::new(4.0, 4.0, 4.0)];
    let e = advect_markers(&mut x, &mut s, &src, &g, &params, -1.0, Integrator::Euler).unwrap_err();
    assert_eq!(
        e.to_string(),
        "dt = -1 is out of range: allowed (0, inf) lattice time steps"
    );
    let g2 = Geometry::channel(9, 8, 8, [0.0; 3], [0.0; 3]).unwrap();
    assert!(matches!(
        interpolate(&mut u, &mut s, &src, &pos[..1].repeat(2), &g2, &params),
        Err(IbmError::ScratchMismatch { .. })
    ));
}

#[test]
fn euler_and_rk4_on_a_frozen_rotation_field() {
    // Solid-body rotation u = Ω ẑ × (x − c) sampled on the nodes: linear, so interpolation is
    // exact and the marker ODE has the exact solution of a circle. Ω = 1e-3 per step
    // (a capsule tank-treading at γ̇ = 2e-3, larger than the paper's γ̇m ~ 1e-4).
    let g = Geometry::channel(40, 40, 8, [0.0; 3], [0.0; 3]).unwrap();
    let (cx, cy, om) = (20.5, 20.0, 1e-3);
    let field = move |c: [usize; 3]| [-om * (c[1] as f64 - cy), om * (c[0] as f64 - cx), 0.0];
    let src = FieldVelocity { geom: &g, field };
    let params = IbmParams::default();
    let r0 = 8.0;
    let steps = 1000; // one radian
    let mut errs = [0.0; 3];
    let all = [Integrator::Euler, Integrator::Rk4, Integrator::Rk4Linear];
    for (e, integ) in errs.iter_mut().zip(all) {
        let mut x = vec![Vec3::new(cx + r0, cy, 4.0)];
        let mut s = Scratch::new(&g, 1, params.kernel);
        for _ in 0..steps {
            advect_markers(&mut x, &mut s, &src, &g, &params, 1.0, integ).unwrap();
        }
        let th = om * steps as f64;
        let exact = Vec3::new(cx + r0 * th.cos(), cy + r0 * th.sin(), 4.0);
        *e = (x[0] - exact).norm();
    }
    eprintln!(
        "rotation, 1 rad in 1000 steps: |X − X_exact| Euler {:.3e}, RK4 {:.3e}, RK4-linear {:.3e}",
        errs[0], errs[1], errs[2]
    );
    // Euler: radius grows by (1 + (Ωdt)²)^(n/2) → r0·n(Ωdt)²/2 = 4e-3 (plus phase error of
    // the same order): within 20 % of 4e-3. RK4: O(n (Ωdt)⁵ r0) ≈ 1e-14 → round-off bound 1e-11.
    assert!((errs[0] / 4.0e-3 - 1.0).abs() < 0.2, "{}", errs[0]);
    assert!(errs[1] < 1e-11, "{}", errs[1]);
    // The field is linear, so RK4 on its linearization is RK4: the same bound.
    assert!(errs[2] < 1e-11, "{}", errs[2]);
}

#[test]
fn gradient_of_the_interpolant_is_exact_for_linear_fields() {
    // u = A x + b: interpolation and its kernel-derivative gradient reproduce it exactly for
    // every kernel (partition of unity and first moment of φ and of φ′), away from walls.
    let g = Geometry::channel(30, 30, 30, [0.0; 3], [0.0; 3]).unwrap();
    let a = [
        [1e-3, -2e-3, 5e-4],
        [3e-4, 7e-4, -1e-3],
        [-6e-4, 2e-4, 9e-4],
    ];
    let b = [0.01, -0.02, 0.005];
    let field = move |c: [usize; 3]| -> [f64; 3] {
        std::array::from_fn(|r| b[r] + (0..3).map(|q| a[r][q] * c[q] as f64).sum::<f64>())
    };
    let src = FieldVelocity { geom: &g, field };
    let mut rng = Rng(7);
    let pos: Vec<Vec3> = (0..200)
        .map(|_| Vec3::new(15.0, 15.0, 15.0) + rng.vec() * 8.0)
        .collect();
    for kernel in KERNELS {
        let params = IbmParams {
            kernel,
            ..IbmParams::default()
        };
        let mut s = Scratch::new(&g, pos.len(), kernel);
        let mut ug = vec![[Vec3::ZERO; 4]; pos.len()];
        interpolate_with_gradient(&mut ug, &mut s, &src, &pos, &g, &params).unwrap();
        let u: Vec<Vec3> = ug.iter().map(|v| v[0]).collect();
        let mut plain = vec![Vec3::ZERO; pos.len()];
        interpolate(&mut plain, &mut s, &src, &pos, &g, &params).unwrap();
        for k in 0..pos.len() {
            // The value is the plain interpolation, bit for bit.
            assert_eq!(u[k], plain[k], "{kernel:?}");
            let exact = field([0, 0, 0]);
            let p = pos[k];
            let want = Vec3::new(
                exact[0] + a[0][0] * p.x + a[0][1] * p.y + a[0][2] * p.z,
                exact[1] + a[1][0] * p.x + a[1][1] * p.y + a[1][2] * p.z,
                exact[2] + a[2][0] * p.x + a[2][1] * p.y + a[2][2] * p.z,
            );
            assert!((u[k] - want).norm() < 1e-14, "{kernel:?}");
            for q in 0..3 {
                let col = Vec3::new(a[0][q], a[1][q], a[2][q]);
                assert!((ug[k][q + 1] - col).norm() < 1e-13, "{kernel:?} ∂/∂x{q}");
            }
        }
    }
}

#[test]
fn rk4_linear_follows_rk4_on_a_curved_frozen_field() {
    // A quadratic shear u_z = c (x − 20)² plus a rotation in (x, y): the streamlines curve,
    // and the linearization drops the O(δ²∇²U) term of each stage. Over 2000 steps the
    // markers must stay within 1 % of the Euler–RK4 gap of the RK4 result.
    let g = Geometry::channel(40, 40, 40, [0.0; 3], [0.0; 3]).unwrap();
    let (cx, cy, om, c) = (20.5, 20.0, 1e-3, 1e-4);
    let field = move |p: [usize; 3]| {
        let (x, y) = (p[0] as f64, p[1] as f64);
        [-om * (y - cy), om * (x - cx), c * (x - 20.0).powi(2)]
    };
    let src = FieldVelocity { geom: &g, field };
    let params = IbmParams::default();
    let start: Vec<Vec3> = (0..16)
        .map(|k| {
            let t = k as f64 * 0.4;
            Vec3::new(cx + 6.0 * t.cos(), cy + 6.0 * t.sin(), 20.0)
        })
        .collect();
    let run = |integ| {
        let mut x = start.clone();
        let mut s = Scratch::new(&g, x.len(), params.kernel);
        for _ in 0..2000 {
            advect_markers(&mut x, &mut s, &src, &g, &params, 1.0, integ).unwrap();
        }
        x
    };
    let (e, r, l) = (
        run(Integrator::Euler),
        run(Integrator::Rk4),
        run(Integrator::Rk4Linear),
    );
    let gap = |a: &[Vec3], b: &[Vec3]| {
        a.iter()
            .zip(b)
            .map(|(p, q)| (*p - *q).norm())
            .fold(0.0, f64::max)
    };
    let (euler_gap, linear_gap) = (gap(&e, &r), gap(&l, &r));
    eprintln!(
        "after 2000 steps: |Euler − RK4| {euler_gap:.3e}, |RK4-linear − RK4| {linear_gap:.3e}"
    );
    assert!(euler_gap > 1e-4, "{euler_gap}");
    assert!(linear_gap < 0.01 * euler_gap, "{linear_gap} vs {euler_gap}");
}

#[test]
fn markers_thrown_out_of_the_tube_are_lost_force_not_a_panic() {
    // A blow-up can move every marker beyond the tube's bounded x range within one step
    // (measured: resolution 12, u = 0.05, markers at x = 40..90 in a box of nx = 33). The
    // spreading must report their whole force as lost (the capsule's divergence checks then
    // stop the run with a message), not panic on the empty box; the interpolation reads zero
    // velocity there.
    let g = tube16();
    let a = axis(&g);
    let nx = g.nx as f64;
    let pos = capsule(16.0, Vec3::new(nx + 30.0, a[1], 40.0));
    let forces = random_forces(pos.len(), 5);
    let total: Vec3 = forces.iter().fold(Vec3::ZERO, |s, &f| s + f);
    let params = IbmParams::default();
    for inside_first in [false, true] {
        let mut s = Scratch::new(&g, pos.len(), params.kernel);
        let n = g.box_nodes();
        let mut ff = [vec![0.0f64; n], vec![0.0; n], vec![0.0; n]];
        if inside_first {
            // A box built around markers inside the tube first, as in a run.
            let inner = capsule(16.0, Vec3::new(a[0], a[1], 40.0));
            let f0 = random_forces(inner.len(), 6);
            spread(&mut ff, &mut s, &f0, &inner, &g, &params).unwrap();
            clear_spread(&mut ff, &mut s);
        }
        let rep = spread(&mut ff, &mut s, &forces, &pos, &g, &params).unwrap();
        for k in 0..3 {
            assert_eq!(rep.lost[k], total[k], "{rep:?}");
        }
        assert!(ff.iter().all(|f| f.iter().all(|&v| v == 0.0)));
        let field = |_: [usize; 3]| [1e-3, 2e-3, 3e-3];
        let src = FieldVelocity { geom: &g, field };
        let mut vel = vec![Vec3::ZERO; pos.len()];
        interpolate(&mut vel, &mut s, &src, &pos, &g, &params).unwrap();
        assert!(vel.iter().all(|v| *v == Vec3::ZERO), "{:?}", vel[0]);
    }
}

/// The split step's two halves: `advect_prepared` on the prepared positions moves the
/// markers exactly as `advect_markers` (the second preparation of the same positions is
/// skipped, session 14), evaluates no node again, and refuses positions that changed in
/// between instead of reading nodes that were never evaluated.
#[test]
fn prepared_advection_is_the_plain_one_and_refuses_moved_markers() {
    let g = tube16();
    let [ax, ay] = axis(&g);
    let mut fluid = Fluid::<f64>::new(g.clone(), FluidConfig::default()).unwrap();
    fluid.set_equilibrium(|x, y, z| {
        let (x, y, z) = (x as f64, y as f64, z as f64);
        [
            1e-3 * (0.2 * z).sin(),
            2e-3 * (0.1 * x).cos(),
            1e-2 + 1e-4 * y,
        ]
    });
    fluid.step([0.0, 0.0, 1e-6]);
    let src = FluidVelocity::new(&fluid, [0.0, 0.0, 1e-6]);
    let params = IbmParams::default();
    let start = capsule(16.0, Vec3::new(ax + 3.0, ay - 2.0, 40.0));
    let mut plain = start.clone();
    let mut s1 = Scratch::new(&g, start.len(), params.kernel);
    advect_markers(
        &mut plain,
        &mut s1,
        &src,
        &g,
        &params,
        1.0,
        Integrator::Rk4Linear,
    )
    .unwrap();
    let mut split = start.clone();
    let mut s2 = Scratch::new(&g, start.len(), params.kernel);
    let evaluated = prepare_advection(&split, &mut s2, &src, &g, &params).unwrap();
    assert!(evaluated > 1000, "{evaluated}");
    let r = advect_prepared(&mut split, &mut s2, &g, &params, 1.0, Integrator::Rk4Linear).unwrap();
    assert_eq!(r.nodes_evaluated, 0);
    for (a, b) in plain.iter().zip(&split) {
        for k in 0..3 {
            assert_eq!(a[k].to_bits(), b[k].to_bits());
        }
    }
    // Prepared at `start`, moved by 2 Δx before the second half: refused.
    let mut moved = start.clone();
    prepare_advection(&moved, &mut s2, &src, &g, &params).unwrap();
    moved.iter_mut().for_each(|p| p.z += 2.0);
    let err = advect_prepared(&mut moved, &mut s2, &g, &params, 1.0, Integrator::Rk4Linear);
    assert!(matches!(err, Err(IbmError::NotPrepared { .. })), "{err:?}");
}
