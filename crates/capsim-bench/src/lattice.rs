//! MLUPS of the fluid step.

use crate::stream::StreamResult;
use capsim_lattice::{Fluid, FluidConfig, Geometry, Real, SimdLevel};
use serde::Serialize;
use std::time::Instant;

/// One lattice measurement.
#[derive(Debug, Clone, Serialize)]
pub struct LatticeResult {
    /// Case name (`paper-d32`: capsule diameter 32 → tube D = 80, L = 160; `coarse-d12`).
    pub case: String,
    /// Tube radius (lattice units).
    pub radius: f64,
    /// Tube length (nodes).
    pub length: usize,
    /// Fluid nodes.
    pub fluid_nodes: usize,
    /// Box nodes (fluid + solid).
    pub box_nodes: usize,
    /// Wall links.
    pub wall_links: usize,
    /// "f32" or "f64".
    pub precision: String,
    /// Threads.
    pub threads: usize,
    /// "uniform", "relax-field" (per-node τ), "force-field" (per-node force), or a SIMD
    /// level for the instruction-set comparison.
    pub variant: String,
    /// SIMD level used.
    pub simd: SimdLevel,
    /// Steps timed.
    pub steps: u64,
    /// Wall seconds per step, mean over every timed step.
    pub seconds_per_step: f64,
    /// Million fluid-lattice updates per second, mean over every timed step.
    pub mlups: f64,
    /// Timed blocks, each at least [`BLOCK_SECONDS`] long (or the whole timing, if that
    /// is shorter, in quick mode).
    pub blocks: usize,
    /// Million fluid-lattice updates per second in the fastest block: the same statistic
    /// as the bandwidth's (STREAM reports the best of its trials, of about the same
    /// length), so that the two compare on a host whose speed swings from one moment to
    /// the next.
    pub mlups_best_block: f64,
    /// Bytes moved per fluid-node update by the sweep (2·19·sizeof(T), plus 4·sizeof(T)
    /// read for the per-node fields when present).
    pub bytes_per_update: usize,
    /// Memory held per box node (populations + fields), bytes.
    pub memory_per_node: usize,
    /// MLUPS the measured bandwidth allows (triad traffic incl. write-allocate).
    pub bandwidth_limit_mlups: f64,
    /// mlups_best_block / bandwidth_limit_mlups: best against best.
    pub roofline_fraction: f64,
    /// mlups / bandwidth_limit_mlups: the mean rate against the best bandwidth (the
    /// definition until session 11; lower on a noisy host).
    pub roofline_fraction_mean: f64,
}

/// Shortest timed block of the lattice, seconds: about a STREAM trial of the bandwidth
/// measurement (it moves 1 GiB, 27-55 ms on the project's machine).
pub const BLOCK_SECONDS: f64 = 0.04;

fn bytes_per_update<T: Real>(variant: &str) -> usize {
    let t = std::mem::size_of::<T>();
    2 * 19 * t
        + match variant {
            "relax-field" => t,
            "force-field" => 3 * t,
            _ => 0,
        }
}

#[allow(clippy::too_many_arguments)]
fn measure_one<T: Real>(
    case: &str,
    radius: f64,
    length: usize,
    threads: usize,
    variant: &str,
    simd: Option<SimdLevel>,
    min_seconds: f64,
    bw: &StreamResult,
) -> LatticeResult {
    let geom = Geometry::tube(radius, [0.3137, 0.2718], length).expect("bench geometry");
    let (fluid_nodes, box_nodes, wall_links) =
        (geom.fluid_count, geom.box_nodes(), geom.links.len());
    let mut fluid = Fluid::<T>::new(
        geom,
        FluidConfig {
            tau: 12.5,
            threads,
            ..Default::default()
        },
    )
    .expect("bench fluid");
    if let Some(s) = simd {
        fluid.set_simd(s);
    }
    match variant {
        "relax-field" => {
            fluid.enable_relaxation_field();
        }
        "force-field" => {
            fluid.enable_force_field();
        }
        _ => {}
    }
    let force = [0.0, 0.0, 1e-6];
    // Warm-up: page in, reach a flow.
    for _ in 0..4 {
        fluid.step(force);
    }
    // Blocks of an even number of steps (both parities of the AA pattern), each at least
    // BLOCK_SECONDS long, in one visit of the fluid's thread pool with its other workers kept
    // awake (`run_awake`, as `capsim run` steps a fluid).
    let pool = fluid.thread_pool();
    let (steps, best_block, blocks, secs) = capsim_lattice::run_awake(pool.as_deref(), || {
        let mut steps = 0u64;
        let mut best_block = f64::INFINITY;
        let mut blocks = 0;
        let start = Instant::now();
        while start.elapsed().as_secs_f64() < min_seconds || steps < 4 {
            let (t0, mut n) = (Instant::now(), 0u64);
            while t0.elapsed().as_secs_f64() < BLOCK_SECONDS.min(min_seconds) || n < 2 {
                fluid.step(force);
                fluid.step(force);
                n += 2;
            }
            best_block = best_block.min(t0.elapsed().as_secs_f64() / n as f64);
            steps += n;
            blocks += 1;
        }
        let secs = start.elapsed().as_secs_f64() / steps as f64;
        (steps, best_block, blocks, secs)
    });
    fluid.check(force).expect("bench run stays healthy");
    let mlups = fluid_nodes as f64 / secs / 1e6;
    let mlups_best_block = fluid_nodes as f64 / best_block / 1e6;
    let bpu = bytes_per_update::<T>(variant);
    let limit = bw.triad_traffic_gb_s * 1e9 / bpu as f64 / 1e6;
    LatticeResult {
        case: case.into(),
        radius,
        length,
        fluid_nodes,
        box_nodes,
        wall_links,
        precision: T::NAME.into(),
        threads,
        variant: variant.into(),
        simd: fluid.simd(),
        steps,
        seconds_per_step: secs,
        mlups,
        blocks,
        mlups_best_block,
        bytes_per_update: bpu,
        memory_per_node: fluid.bytes_per_node(),
        bandwidth_limit_mlups: limit,
        roofline_fraction: mlups_best_block / limit,
        roofline_fraction_mean: mlups / limit,
    }
}

/// All lattice measurements: paper size and coarse, f32/f64, each thread count; then at
/// paper size, f32, the most threads: the per-node-field variants and the SIMD levels.
pub fn measure_all(threads: &[usize], quick: bool, bw: &[StreamResult]) -> Vec<LatticeResult> {
    let secs = if quick { 0.05 } else { 2.0 };
    // Paper: capsule diameter 32 → a0 = 16, R = 40 (a0/R = 0.4), L = 10 a0 = 160.
    let cases: &[(&str, f64, usize)] = if quick {
        &[("coarse-d8", 10.0, 40)]
    } else {
        &[("paper-d32", 40.0, 160), ("coarse-d12", 15.0, 60)]
    };
    let bw_for = |t: usize| bw.iter().find(|b| b.threads == t).unwrap_or(&bw[0]);
    let mut out = Vec::new();
    for &(case, r, l) in cases {
        for &t in threads {
            out.push(measure_one::<f32>(
                case,
                r,
                l,
                t,
                "uniform",
                None,
                secs,
                bw_for(t),
            ));
            out.push(measure_one::<f64>(
                case,
                r,
                l,
                t,
                "uniform",
                None,
                secs,
                bw_for(t),
            ));
        }
    }
    let (case, r, l) = cases[0];
    let t = *threads.iter().max().unwrap_or(&1);
    for v in ["relax-field", "force-field"] {
        out.push(measure_one::<f32>(case, r, l, t, v, None, secs, bw_for(t)));
    }
    for s in [SimdLevel::Avx2, SimdLevel::Baseline] {
        let name = match s {
            SimdLevel::Avx2 => "simd-avx2",
            _ => "simd-baseline",
        };
        out.push(measure_one::<f32>(
            case,
            r,
            l,
            t,
            name,
            Some(s),
            secs,
            bw_for(t),
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One quick row: its statistics are consistent with each other, whatever the host did.
    /// The mean time per step averages the blocks' times (plus the loop between them), so
    /// the best block is never slower than the mean, and the two roofline fractions share
    /// the bandwidth limit.
    #[test]
    fn best_block_and_mean_are_consistent() {
        let bw = StreamResult {
            threads: 1,
            elements: 0,
            copy_gb_s: 10.0,
            triad_gb_s: 12.0,
            triad_traffic_gb_s: 16.0,
            update_gb_s: 12.0,
        };
        let r = measure_one::<f32>("t", 6.0, 12, 1, "uniform", None, 0.05, &bw);
        assert_eq!(r.bytes_per_update, 152);
        assert!(
            r.steps >= 4 && r.steps.is_multiple_of(2),
            "steps {}",
            r.steps
        );
        assert!(
            r.blocks >= 1 && r.blocks as u64 <= r.steps / 2,
            "blocks {}",
            r.blocks
        );
        assert!(r.mlups > 0.0 && r.mlups_best_block >= r.mlups, "{r:?}");
        // 16 GB/s over 152 B per update: 105.26 MLUPS.
        assert!((r.bandwidth_limit_mlups - 16e9 / 152.0 / 1e6).abs() < 1e-9);
        let ratio = r.roofline_fraction / r.roofline_fraction_mean;
        assert!(
            (ratio - r.mlups_best_block / r.mlups).abs() < 1e-12,
            "{r:?}"
        );
    }
}
