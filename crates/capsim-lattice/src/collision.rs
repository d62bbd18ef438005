//! Collision operators: two-relaxation-time (TRT) with Guo forcing; BGK is the
//! TRT special case ω− = ω+.
//!
//! With g_i = f_i − w_i (ρ0 = 1), δρ = Σ g_i, ρ = 1 + δρ, j = Σ c_i g_i and the body
//! force density F, the velocity is u = (j + F/2)/ρ (Guo, Zheng & Shi 2002, Phys. Rev.
//! E 65, 046308). For each pair (i, ī) with c_ī = −c_i the populations split into
//! symmetric and antisymmetric parts g± = (g_i ± g_ī)/2 with equilibria
//!
//! ```text
//! e+_i = w_i [δρ + ρ (9/2 (c_i·u)² − 3/2 u²)],   e−_i = 3 w_i ρ (c_i·u),
//! ```
//!
//! and the Guo source S_i = w_i [3 (c_i − u) + 9 (c_i·u) c_i]·F splits into
//! S+_i = w_i [9 (c_i·u)(c_i·F) − 3 u·F] and S−_i = 3 w_i (c_i·F). The TRT update
//! (Ginzburg, Verhaeghe & d'Humières 2008, Commun. Comput. Phys. 3, 427) is
//!
//! ```text
//! g*_i = g_i − ω+ (g+_i − e+_i) − ω− (g−_i − e−_i) + (1 − ω+/2) S+_i + (1 − ω−/2) S−_i.
//! ```
//!
//! ω+ = 1/τ sets the viscosity ν = (τ − 1/2)/3; ω− follows from the "magic"
//! parameter Λ = (1/ω+ − 1/2)(1/ω− − 1/2). Λ = 3/16 puts a halfway-bounce-back wall
//! exactly half-way for Poiseuille flow at any τ; BGK has Λ = (τ − 1/2)².

use crate::d3q19::Q;
use crate::real::Real;
use serde::{Deserialize, Serialize};

/// Choice of collision operator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Collision {
    /// Two-relaxation-time with the given magic parameter Λ (default 3/16).
    Trt {
        /// Λ = (τ+ − 1/2)(τ− − 1/2).
        magic: f64,
    },
    /// Single relaxation time (ω− = ω+), for comparison.
    Bgk,
}

impl Default for Collision {
    fn default() -> Self {
        Collision::Trt { magic: 3.0 / 16.0 }
    }
}

impl Collision {
    /// Relaxation rates (ω+, ω−) for the symmetric relaxation time τ.
    pub fn rates(&self, tau: f64) -> (f64, f64) {
        match *self {
            Collision::Bgk => (1.0 / tau, 1.0 / tau),
            Collision::Trt { magic } => (1.0 / tau, omega_minus(1.0 / tau, magic)),
        }
    }

    /// Λ for a given τ (BGK: (τ − 1/2)²).
    pub fn magic(&self, tau: f64) -> f64 {
        match *self {
            Collision::Bgk => (tau - 0.5) * (tau - 0.5),
            Collision::Trt { magic } => magic,
        }
    }
}

/// ω− from ω+ and Λ: 1/ω− = Λ/(1/ω+ − 1/2) + 1/2.
#[inline(always)]
pub fn omega_minus<T: Real>(omega_plus: T, magic: T) -> T {
    let half = T::from_f64(0.5);
    T::ONE / (magic / (T::ONE / omega_plus - half) + half)
}

/// Collide W lanes (nodes) at once, in place: `g[i][l]` is population i of lane l on
/// entry (pre-collision deviation) and on exit (post-collision deviation).
///
/// `force[a][l]` is the body-force density component a at lane l, `wp`/`wm` the
/// relaxation rates ω+ and ω− per lane. Written as independent per-lane scalar code
/// so that the compiler vectorizes across lanes (never across directions).
#[inline(always)]
pub fn collide_chunk<T: Real, const W: usize>(
    g: &mut [[T; W]; Q],
    force: &[[T; W]; 3],
    wp: &[T; W],
    wm: &[T; W],
) {
    collide_chunk_velocity(g, force, wp, wm, false);
}

/// [`collide_chunk`], returning the velocity of the collision, u = (j + F/2)/ρ per lane
/// (`[ux, uy, uz][lane]`, lattice units): the fluid velocity at the time of the
/// populations on entry, with the force acting then (Guo's forcing). The same arithmetic:
/// the populations on exit are those of [`collide_chunk`] bit for bit. With `axial` (a
/// constant at every call site, so the branches fold away) the force must be (0, 0, Fz) and
/// its x and y terms are left out: the same values up to the sign of an exact zero.
#[inline(always)]
pub fn collide_chunk_velocity<T: Real, const W: usize>(
    g: &mut [[T; W]; Q],
    force: &[[T; W]; 3],
    wp: &[T; W],
    wm: &[T; W],
    axial: bool,
) -> [[T; W]; 3] {
    collide_chunk_with::<T, W, false>(g, force, wp, wm, axial, &mut [T::ZERO; W])
}

/// [`collide_chunk_velocity`], also writing the density ρ = 1 + Σ g_i of each lane's
/// collision into `rho` (the divergence screen fused into the sweep reads both). The same
/// arithmetic.
#[inline(always)]
pub fn collide_chunk_moments<T: Real, const W: usize>(
    g: &mut [[T; W]; Q],
    force: &[[T; W]; 3],
    wp: &[T; W],
    wm: &[T; W],
    axial: bool,
    rho: &mut [T; W],
) -> [[T; W]; 3] {
    collide_chunk_with::<T, W, true>(g, force, wp, wm, axial, rho)
}

/// The body of [`collide_chunk_velocity`]; with `RHO` it also stores each lane's density in
/// `rho_out` (a compile-time choice: the sweep without the screen has no store at all;
/// session 22 measured the fluid step 5-8 % slower in one binary with a store that the
/// optimizer was left to remove).
#[inline(always)]
fn collide_chunk_with<T: Real, const W: usize, const RHO: bool>(
    g: &mut [[T; W]; Q],
    force: &[[T; W]; 3],
    wp: &[T; W],
    wm: &[T; W],
    axial: bool,
    rho_out: &mut [T; W],
) -> [[T; W]; 3] {
    let mut u_out = [[T::ZERO; W]; 3];
    let c = |x: f64| T::from_f64(x);
    let (w0, w1, w2) = (c(1.0 / 3.0), c(1.0 / 18.0), c(1.0 / 36.0));
    let (half, three, nine_half, three_half, nine) = (c(0.5), c(3.0), c(4.5), c(1.5), c(9.0));
    for l in 0..W {
        // Sums and differences of the nine pairs (i, i + 1) of opposite directions: the
        // moments and the pair updates below share them. The density is summed as a tree
        // (a short dependency chain; every lane is independent).
        let sum: [T; 9] = std::array::from_fn(|k| g[2 * k + 1][l] + g[2 * k + 2][l]);
        let dif: [T; 9] = std::array::from_fn(|k| g[2 * k + 1][l] - g[2 * k + 2][l]);
        let drho = g[0][l]
            + (((sum[0] + sum[1]) + (sum[2] + sum[3]))
                + ((sum[4] + sum[5]) + (sum[6] + sum[7]))
                + sum[8]);
        // c of the pairs: 1 (±x), 3 (±y), 5 (±z), 7 (x+y), 9 (x−y), 11 (x+z), 13 (x−z),
        // 15 (y+z), 17 (y−z).
        let jx = (dif[0] + dif[3]) + (dif[4] + dif[5]) + dif[6];
        let jy = (dif[1] + dif[3]) - (dif[4] - dif[7]) + dif[8];
        let jz = (dif[2] + dif[5]) - (dif[6] - dif[7]) - dif[8];
        let (fx, fy, fz) = (force[0][l], force[1][l], force[2][l]);
        let rho = T::ONE + drho;
        if RHO {
            rho_out[l] = rho;
        }
        let inv_rho = T::ONE / rho;
        let (ux, uy) = if axial {
            (jx * inv_rho, jy * inv_rho)
        } else {
            ((jx + half * fx) * inv_rho, (jy + half * fy) * inv_rho)
        };
        let uz = (jz + half * fz) * inv_rho;
        u_out[0][l] = ux;
        u_out[1][l] = uy;
        u_out[2][l] = uz;
        let usq = ux * ux + uy * uy + uz * uz;
        let uf = if axial {
            uz * fz
        } else {
            ux * fx + uy * fy + uz * fz
        };
        let omp = wp[l];
        let omm = wm[l];
        let sp_fac = T::ONE - half * omp;
        let sm_fac = T::ONE - half * omm;
        // The textbook pair update (reference test below), with c·u = cu, c·F = cf,
        //   e± = w (base + 9/2 ρ cu²) / 3 w ρ cu,  s± = w (9 cu cf − 3 u·F) / 3 w cf,
        //   Δ+ = (1 − ω+/2) s+ − ω+ (g+ − e+),  Δ− = (1 − ω−/2) s− − ω− (g− − e−),
        // is regrouped so that the terms without cu, cf or g are computed once per node:
        //   Δ+ = w k0 + cu (w q cu + 9 w (1 − ω+/2) cf) − ω+/2 (g_i + g_j),
        //   Δ− = 3 w (1 − ω−/2) cf + w t cu − ω−/2 (g_i − g_j),
        // with k0 = ω+ base − 3 (1 − ω+/2) u·F, q = 9/2 ω+ ρ, t = 3 ω− ρ: the same
        // algebra in 18 operations per pair instead of 32 (round-off differs at the last bit).
        let base = drho - three_half * rho * usq;
        let k0 = omp * base - three * sp_fac * uf;
        let q = nine_half * omp * rho;
        let t = three * omm * rho;
        let (hp, hm) = (half * omp, half * omm);
        let (rs, ss) = (nine * sp_fac, three * sm_fac);
        // Per weight class: [w k0, w q, 9 w (1 − ω+/2), 3 w (1 − ω−/2), w t].
        let class = |w: T| [w * k0, w * q, w * rs, w * ss, w * t];
        let (c1, c2) = (class(w1), class(w2));
        // Rest population: g0 − ω+ (g0 − w0 base) + (1 − ω+/2)(−3 w0 u·F).
        g[0][l] = g[0][l] - omp * g[0][l] + w0 * k0;
        macro_rules! pair {
            ($k:expr, $c:expr, $cu:expr, $cf:expr) => {{
                let [pw, qw, rw, sw, tw] = $c;
                let cu = $cu;
                let cf = $cf;
                let dp = pw + cu * (qw * cu + rw * cf) - hp * sum[$k];
                let dm = sw * cf + tw * cu - hm * dif[$k];
                g[2 * $k + 1][l] += dp + dm;
                g[2 * $k + 2][l] += dp - dm;
            }};
            // c·F = 0 (a pair normal to an axial force).
            ($k:expr, $c:expr, $cu:expr) => {{
                let [pw, qw, _, _, tw] = $c;
                let cu = $cu;
                let dp = pw + cu * (qw * cu) - hp * sum[$k];
                let dm = tw * cu - hm * dif[$k];
                g[2 * $k + 1][l] += dp + dm;
                g[2 * $k + 2][l] += dp - dm;
            }};
        }
        if axial {
            pair!(0, c1, ux);
            pair!(1, c1, uy);
            pair!(2, c1, uz, fz);
            pair!(3, c2, ux + uy);
            pair!(4, c2, ux - uy);
            pair!(5, c2, ux + uz, fz);
            pair!(6, c2, ux - uz, -fz);
            pair!(7, c2, uy + uz, fz);
            pair!(8, c2, uy - uz, -fz);
        } else {
            pair!(0, c1, ux, fx);
            pair!(1, c1, uy, fy);
            pair!(2, c1, uz, fz);
            pair!(3, c2, ux + uy, fx + fy);
            pair!(4, c2, ux - uy, fx - fy);
            pair!(5, c2, ux + uz, fx + fz);
            pair!(6, c2, ux - uz, fx - fz);
            pair!(7, c2, uy + uz, fy + fz);
            pair!(8, c2, uy - uz, fy - fz);
        }
    }
    u_out
}

/// Density deviation δρ, momentum j = Σ c_i g_i of one node's populations.
#[inline]
pub fn moments(g: &[f64; Q]) -> (f64, [f64; 3]) {
    let mut drho = 0.0;
    let mut j = [0.0; 3];
    for i in 0..Q {
        drho += g[i];
        for a in 0..3 {
            j[a] += crate::d3q19::C[i][a] as f64 * g[i];
        }
    }
    (drho, j)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::d3q19::{C, W};

    /// Reference TRT + Guo in the textbook form, one node, f64, written independently.
    fn reference(g: &[f64; Q], f: [f64; 3], omp: f64, omm: f64) -> [f64; Q] {
        let (drho, j) = moments(g);
        let rho = 1.0 + drho;
        let u: Vec<f64> = (0..3).map(|a| (j[a] + 0.5 * f[a]) / rho).collect();
        let usq: f64 = u.iter().map(|x| x * x).sum();
        let feq = |i: usize| {
            let cu: f64 = (0..3).map(|a| C[i][a] as f64 * u[a]).sum();
            W[i] * rho * (1.0 + 3.0 * cu + 4.5 * cu * cu - 1.5 * usq) - W[i]
        };
        let src = |i: usize| {
            let cu: f64 = (0..3).map(|a| C[i][a] as f64 * u[a]).sum();
            (0..3)
                .map(|a| W[i] * (3.0 * (C[i][a] as f64 - u[a]) + 9.0 * cu * C[i][a] as f64) * f[a])
                .sum::<f64>()
        };
        let mut out = [0.0; Q];
        for i in 0..Q {
            let o = crate::d3q19::opposite(i);
            let gp = 0.5 * (g[i] + g[o]);
            let gm = 0.5 * (g[i] - g[o]);
            let ep = 0.5 * (feq(i) + feq(o));
            let em = 0.5 * (feq(i) - feq(o));
            let sp = 0.5 * (src(i) + src(o));
            let sm = 0.5 * (src(i) - src(o));
            out[i] = g[i] - omp * (gp - ep) - omm * (gm - em)
                + (1.0 - 0.5 * omp) * sp
                + (1.0 - 0.5 * omm) * sm;
        }
        out
    }

    #[test]
    fn chunk_matches_textbook_trt_guo() {
        let mut g = [[0.0f64; 4]; Q];
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 1e-2
        };
        for row in g.iter_mut() {
            for v in row.iter_mut() {
                *v = rnd();
            }
        }
        let force = [
            [1e-4, -2e-5, 3e-5, 0.0],
            [2e-5; 4],
            [-1e-4, 0.0, 5e-5, 1e-6],
        ];
        let wp = [1.0 / 0.8, 1.0 / 5.0, 1.0 / 20.0, 1.9];
        let (mut wm, mut refs) = ([0.0; 4], Vec::new());
        for l in 0..4 {
            wm[l] = omega_minus(wp[l], 3.0 / 16.0);
            let gl: [f64; Q] = std::array::from_fn(|i| g[i][l]);
            refs.push(reference(
                &gl,
                [force[0][l], force[1][l], force[2][l]],
                wp[l],
                wm[l],
            ));
        }
        collide_chunk(&mut g, &force, &wp, &wm);
        for l in 0..4 {
            for i in 0..Q {
                assert!((g[i][l] - refs[l][i]).abs() < 1e-16, "lane {l} dir {i}");
            }
        }
    }

    #[test]
    fn axial_variant_gives_the_general_values() {
        // F = (0, 0, Fz): the axial collision leaves out the x and y force terms, which are
        // exact zeros; the values are the general ones (== also equates +0 and −0, the only
        // possible difference), in f64 and f32.
        let mut seed = 99u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 1e-2
        };
        let g64: [[f64; 8]; Q] = std::array::from_fn(|_| std::array::from_fn(|_| rnd()));
        let wp = [1.0 / 0.8, 1.0 / 5.0, 1.0 / 20.0, 1.9, 1.0, 0.1, 1.5, 0.05];
        let wm = wp.map(|w| omega_minus(w, 3.0 / 16.0));
        let fz = [1e-4, -2e-5, 3e-7, 0.0, 1e-6, 5e-5, -1e-4, 2e-6];
        let force = [[0.0; 8], [0.0; 8], fz];
        let (mut a, mut b) = (g64, g64);
        let ua = collide_chunk_velocity(&mut a, &force, &wp, &wm, false);
        let ub = collide_chunk_velocity(&mut b, &force, &wp, &wm, true);
        assert_eq!(a, b);
        assert_eq!(ua, ub);
        let g32: [[f32; 8]; Q] = g64.map(|r| r.map(|v| v as f32));
        let (f32w, f32m) = (wp.map(|v| v as f32), wm.map(|v| v as f32));
        let force32 = force.map(|r| r.map(|v| v as f32));
        let (mut a, mut b) = (g32, g32);
        collide_chunk_velocity(&mut a, &force32, &f32w, &f32m, false);
        collide_chunk_velocity(&mut b, &force32, &f32w, &f32m, true);
        assert_eq!(a, b);
    }

    #[test]
    fn collision_conserves_mass_and_adds_force_momentum() {
        // Σ g* = Σ g (mass); Σ c g* = Σ c g + F (momentum, Guo with u = (j + F/2)/ρ).
        let mut g = [[0.0f64; 1]; Q];
        for (i, row) in g.iter_mut().enumerate() {
            row[0] = 1e-3 * ((i * 7 % 5) as f64 - 2.0);
        }
        let before: [f64; Q] = std::array::from_fn(|i| g[i][0]);
        let f = [1e-4, -3e-5, 2e-5];
        let force = [[f[0]], [f[1]], [f[2]]];
        collide_chunk(
            &mut g,
            &force,
            &[1.0 / 3.7],
            &[omega_minus(1.0 / 3.7, 0.1875)],
        );
        let after: [f64; Q] = std::array::from_fn(|i| g[i][0]);
        let (m0, j0) = moments(&before);
        let (m1, j1) = moments(&after);
        assert!((m1 - m0).abs() < 1e-17);
        for a in 0..3 {
            assert!((j1[a] - j0[a] - f[a]).abs() < 1e-17, "a={a}");
        }
    }

    #[test]
    fn magic_parameter_round_trips() {
        let tau = 7.3;
        let (wp, wm) = Collision::default().rates(tau);
        let lambda = (1.0 / wp - 0.5) * (1.0 / wm - 0.5);
        assert!((lambda - 3.0 / 16.0).abs() < 1e-14);
        let (bp, bm) = Collision::Bgk.rates(tau);
        assert_eq!(bp, bm);
        assert!((Collision::Bgk.magic(tau) - 6.8 * 6.8).abs() < 1e-12);
    }
}
