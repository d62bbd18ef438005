//! The box cache and the parallel passes change nothing: interpolation and RK4 are
//! bit-identical between 1 and 2 threads and to the plain per-marker sum (the pre-cache
//! algorithm, written out here as the reference).
#![allow(clippy::needless_range_loop)]

use capsim_ibm::stencil::{wall_velocity, OUTSIDE};
use capsim_ibm::*;
use capsim_lattice::{Fluid, FluidConfig, Geometry, Shape};
use capsim_membrane::{suggest_level, Mesh, Vec3};

/// U(X) = Σ u δ_h without any cache, separably: per support row (j, k) the fluid row sums
/// Σ_i φ_i u_i and Σ_i φ_i, added with the weight φ_j φ_k in row order (the wall part node
/// by node).
fn reference<S: VelocitySource>(src: &S, geom: &Geometry, params: &IbmParams, p: Vec3) -> Vec3 {
    let s = Stencil::new(params.kernel, geom, p);
    let (mut u, mut wall, mut fw) = ([0.0; 3], [0.0; 3], 0.0);
    for k in 0..s.width {
        for j in 0..s.width {
            let wjk = s.w[1][j] * s.w[2][k];
            let (mut ru, mut rw) = ([0.0; 3], 0.0);
            for i in 0..s.width {
                let w = s.w[0][i] * wjk;
                let n = s.index(geom, i, j, k);
                if n != OUTSIDE && geom.fluid[n] {
                    let v = src.velocity(n);
                    for a in 0..3 {
                        ru[a] += s.w[0][i] * v[a];
                    }
                    rw += s.w[0][i];
                } else if w > 0.0 {
                    let v = wall_velocity(geom, s.first[0] + i as i64);
                    for a in 0..3 {
                        wall[a] += w * v[a];
                    }
                }
            }
            for a in 0..3 {
                u[a] += wjk * ru[a];
            }
            fw += wjk * rw;
        }
    }
    let v = if fw == 0.0 {
        wall
    } else {
        match params.wall {
            WallTreatment::WallVelocity => [u[0] + wall[0], u[1] + wall[1], u[2] + wall[2]],
            WallTreatment::Renormalize => [u[0] / fw, u[1] / fw, u[2] / fw],
            WallTreatment::Image => unreachable!("the reference covers the other two rules"),
        }
    };
    Vec3::new(v[0], v[1], v[2])
}

fn bits(v: &[Vec3]) -> Vec<[u64; 3]> {
    v.iter()
        .map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
        .collect()
}

fn pool(t: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(t)
        .build()
        .unwrap()
}

/// Tube R = 12 (axis off the lattice), 40 nodes long, and the markers of a capsule of
/// diameter 12 centred at the axis plus (dx, dy), at height z.
fn tube_with_capsule(dx: f64, dy: f64, z: f64) -> (Geometry, Vec<Vec3>) {
    let g = Geometry::tube(12.0, [0.31, 0.27], 40).unwrap();
    let Shape::Tube { axis, .. } = g.shape else {
        unreachable!()
    };
    let m = Mesh::icosphere(suggest_level(12.0).unwrap(), 6.0).unwrap();
    let c = Vec3::new(axis[0] + dx, axis[1] + dy, z);
    let pos = m.reference.iter().map(|&p| p + c).collect();
    (g, pos)
}

#[test]
fn bit_identical_across_threads_and_to_the_plain_sum() {
    // Capsule close to the wall (support reaches solid nodes), wrapped across the periodic
    // seam along z.
    let (g, pos) = tube_with_capsule(5.3, -0.3, 1.7);
    let mut fluid: Fluid<f32> = Fluid::new(g.clone(), FluidConfig::default()).unwrap();
    fluid.set_equilibrium(|x, y, z| {
        let (x, y, z) = (x as f64, y as f64, z as f64);
        [
            1e-3 * (0.3 * y).sin(),
            -2e-3 * (0.2 * z).cos(),
            1e-2 * (1.0 + 0.1 * x - 0.01 * x * y),
        ]
    });
    for _ in 0..3 {
        fluid.step([0.0, 0.0, 1e-5]);
    }
    let src = FluidVelocity::new(&fluid, [0.0, 0.0, 1e-5]);
    for wall in [WallTreatment::WallVelocity, WallTreatment::Renormalize] {
        for kernel in [Kernel::Peskin4, Kernel::Roma3, Kernel::Hat2] {
            let params = IbmParams { kernel, wall };
            let want: Vec<Vec3> = pos
                .iter()
                .map(|&p| reference(&src, &g, &params, p))
                .collect();
            let mut runs = Vec::new();
            for t in [1, 2] {
                pool(t).install(|| {
                    let mut s = Scratch::new(&g, pos.len(), kernel);
                    let mut u = vec![Vec3::ZERO; pos.len()];
                    let r = interpolate(&mut u, &mut s, &src, &pos, &g, &params).unwrap();
                    assert!(r.markers_near_wall > 0, "{r:?}");
                    assert_eq!(bits(&u), bits(&want), "{params:?}, {t} threads");
                    // Twice in a row (the box is kept), then RK4.
                    interpolate(&mut u, &mut s, &src, &pos, &g, &params).unwrap();
                    assert_eq!(bits(&u), bits(&want));
                    let mut x = pos.clone();
                    advect_markers(&mut x, &mut s, &src, &g, &params, 1.0, Integrator::Rk4)
                        .unwrap();
                    runs.push(x);
                });
            }
            assert_eq!(
                bits(&runs[0]),
                bits(&runs[1]),
                "{params:?}: RK4 1 vs 2 threads"
            );
            // RK4 from the reference interpolation.
            let mut k: Vec<Vec<Vec3>> = vec![want.clone()];
            for c in [0.5, 0.5, 1.0] {
                let probe: Vec<Vec3> = pos
                    .iter()
                    .zip(k.last().unwrap())
                    .map(|(&x, &v)| x + v * c)
                    .collect();
                k.push(
                    probe
                        .iter()
                        .map(|&p| reference(&src, &g, &params, p))
                        .collect(),
                );
            }
            let x: Vec<Vec3> = (0..pos.len())
                .map(|i| {
                    let inc = k[0][i] + (k[1][i] + k[2][i]) * 2.0 + k[3][i];
                    pos[i] + inc * (1.0 / 6.0)
                })
                .collect();
            assert_eq!(bits(&runs[0]), bits(&x), "{params:?}: RK4 vs the plain sum");
        }
    }
}

/// The serial spreading of the original implementation: marker by marker, f32 additions.
fn reference_spread(
    ff: &mut [Vec<f32>; 3],
    forces: &[Vec3],
    positions: &[Vec3],
    geom: &Geometry,
    params: &IbmParams,
) {
    for (&f, &p) in forces.iter().zip(positions) {
        let s = Stencil::new(params.kernel, geom, p);
        let wsum = s.fluid_weight(geom);
        if wsum <= 0.0 {
            continue;
        }
        let g = [f.x / wsum, f.y / wsum, f.z / wsum];
        for k in 0..s.width {
            for j in 0..s.width {
                let wjk = s.w[1][j] * s.w[2][k];
                for i in 0..s.width {
                    let n = s.index(geom, i, j, k);
                    if n == OUTSIDE || !geom.fluid[n] {
                        continue;
                    }
                    let w = s.w[0][i] * wjk;
                    for a in 0..3 {
                        ff[a][n] += (g[a] * w) as f32;
                    }
                }
            }
        }
    }
}

#[test]
fn spreading_is_bit_identical_across_threads_and_to_the_serial_sum() {
    // A capsule across the periodic z seam and near the tube wall, so that slabs split its
    // support and some weights are renormalized.
    let geom = Geometry::tube(12.0, [0.31, 0.27], 23).unwrap();
    let Shape::Tube { axis, .. } = geom.shape else {
        unreachable!()
    };
    let mesh = Mesh::icosphere(suggest_level(8.0).unwrap(), 4.0).unwrap();
    let c = Vec3::new(axis[0] + 7.3, axis[1], 0.7);
    let pos: Vec<Vec3> = mesh.reference.iter().map(|&p| p + c).collect();
    let forces: Vec<Vec3> = pos
        .iter()
        .enumerate()
        .map(|(k, p)| Vec3::new((k as f64 * 0.37).sin(), p.y * 1e-2, (k as f64).cos() * 1e-3))
        .collect();
    for kernel in [Kernel::Peskin4, Kernel::Roma3, Kernel::Hat2] {
        let params = IbmParams {
            kernel,
            ..IbmParams::default()
        };
        let n = geom.box_nodes();
        let mut want: [Vec<f32>; 3] = std::array::from_fn(|_| vec![0.0; n]);
        reference_spread(&mut want, &forces, &pos, &geom, &params);
        let run = |threads: usize| {
            let mut ff: [Vec<f32>; 3] = std::array::from_fn(|_| vec![0.0; n]);
            let mut s = Scratch::new(&geom, pos.len(), kernel);
            // Twice, with a clear in between: the touched set must zero the first spread.
            for _ in 0..2 {
                clear_spread(&mut ff, &mut s);
                let mut go = || spread(&mut ff, &mut s, &forces, &pos, &geom, &params).unwrap();
                let rep = if threads == 0 {
                    go()
                } else {
                    pool(threads).install(go)
                };
                assert!(
                    rep.renormalized > 0,
                    "{kernel:?}: the capsule touches the wall"
                );
            }
            let touched = s.touched_nodes();
            (ff, touched)
        };
        let (serial, touched) = run(0);
        for a in 0..3 {
            let same = serial[a]
                .iter()
                .zip(&want[a])
                .all(|(x, y)| x.to_bits() == y.to_bits());
            assert!(
                same,
                "{kernel:?}: component {a} differs from the serial reference"
            );
        }
        let nonzero = (0..n)
            .filter(|&i| (0..3).any(|a| serial[a][i] != 0.0))
            .count();
        assert!(
            touched >= nonzero,
            "{kernel:?}: {touched} touched < {nonzero} written"
        );
        for threads in [1, 2, 3] {
            let (ff, t) = run(threads);
            assert_eq!(t, touched, "{kernel:?}, {threads} threads");
            for a in 0..3 {
                let same = ff[a]
                    .iter()
                    .zip(&serial[a])
                    .all(|(x, y)| x.to_bits() == y.to_bits());
                assert!(same, "{kernel:?}, {threads} threads: component {a} differs");
            }
        }
    }
}

/// The interpolation visits markers in a spatial order that it re-sorts every few calls, when
/// the box changes and when the marker count changes: none of it may change a value. A
/// reversed, then shortened marker list, interpolated more often than the refresh period,
/// gives the reference for every marker, bit for bit, on 1 and 2 threads.
#[test]
fn visiting_order_changes_no_value() {
    // Across the periodic seam along z, so that the sort key wraps; markers reversed.
    let (g, mut pos) = tube_with_capsule(1.1, 0.4, 39.2);
    pos.reverse();
    let reversed = pos.clone();
    let mut fluid: Fluid<f64> = Fluid::new(g.clone(), FluidConfig::default()).unwrap();
    fluid.set_equilibrium(|x, y, z| {
        let (x, y, z) = (x as f64, y as f64, z as f64);
        [
            1e-3 * (0.3 * y).sin(),
            2e-3 * (0.2 * z).cos(),
            1e-2 + 1e-4 * x * y,
        ]
    });
    let src = FluidVelocity::new(&fluid, [0.0; 3]);
    let params = IbmParams::default();
    for t in [1, 2] {
        pool(t).install(|| {
            let mut s = Scratch::new(&g, pos.len(), params.kernel);
            for call in 0..40 {
                if call == 20 {
                    pos.truncate(pos.len() - 7);
                }
                let want: Vec<Vec3> = pos
                    .iter()
                    .map(|&p| reference(&src, &g, &params, p))
                    .collect();
                let mut u = vec![Vec3::ZERO; pos.len()];
                interpolate(&mut u, &mut s, &src, &pos, &g, &params).unwrap();
                assert_eq!(bits(&u), bits(&want), "call {call}, {t} threads");
            }
        });
        pos = reversed.clone();
    }
}
