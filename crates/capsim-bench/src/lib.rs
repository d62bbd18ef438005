//! Measured speed of capsim: lattice updates per second against this machine's memory
//! bandwidth, measured by the same binary in the same run.
//!
//! * [`stream`]: STREAM-like copy / triad / in-place update kernels (rayon, first-touch
//!   initialisation by the same threads).
//! * [`lattice`]: MLUPS of the fluid step for the paper-size and a coarse tube, f32/f64,
//!   1 and 2 threads, plus the variants a scene may switch on (per-node τ and force).
//! * [`coupled`]: the capsule scene's coupled step against the fluid step alone (the
//!   non-fluid share), plain and split step order.
//!
//! MLUPS count fluid nodes only (solid nodes cost no update). The roofline fraction is
//! achieved MLUPS / (bandwidth / bytes per update), with the bandwidth of the triad
//! including its write-allocate traffic (what the memory actually moves) and the bytes of
//! the in-place AA pattern: 2 · 19 · sizeof(T) per fluid-node update.
#![warn(missing_docs)]

pub mod ab;
pub mod coupled;
pub mod lattice;
pub mod stream;

use serde::Serialize;

/// What to measure.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// Short run (CI smoke test): small lattices, few steps.
    pub quick: bool,
    /// Thread counts to measure.
    pub threads: Vec<usize>,
}

/// The measurements, serialized by `capsim bench --json`.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// Machine description (CPU model, cores, SIMD level used).
    pub machine: Machine,
    /// Memory bandwidth per thread count.
    pub bandwidth: Vec<stream::StreamResult>,
    /// Lattice runs.
    pub lattice: Vec<lattice::LatticeResult>,
    /// Membrane force evaluation cost (level 4, 5120 faces).
    pub membrane: MembraneBench,
    /// Coupled capsule step against the fluid step alone.
    pub coupled: Vec<coupled::CoupledResult>,
    /// The split step with the coupling options that trade accuracy for speed (capsule
    /// diameter 32; quick: 8), their errors in docs/accuracy.md.
    pub coupling_options: Vec<coupled::OptionResult>,
    /// What MLUPS count.
    pub notes: Vec<String>,
}

/// Host facts.
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    /// CPU model from /proc/cpuinfo.
    pub cpu: String,
    /// Logical CPUs available.
    pub cpus: usize,
    /// SIMD level of the lattice kernel.
    pub simd: capsim_lattice::SimdLevel,
}

/// Membrane benchmark.
#[derive(Debug, Clone, Serialize)]
pub struct MembraneBench {
    /// Icosphere level.
    pub level: u32,
    /// Seconds per full force evaluation (elastic + bending + volume).
    pub seconds_per_eval: f64,
    /// Nanoseconds per membrane node.
    pub ns_per_node: f64,
    /// Share of one coupled step at capsule diameter 32 (membrane / (membrane + fluid f32,
    /// 2 threads)), an estimate from these two rows (the `coupled` rows measure the step).
    pub share_of_step_d32: Option<f64>,
}

fn machine() -> Machine {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into());
    Machine {
        cpu,
        cpus: std::thread::available_parallelism().map_or(1, |n| n.get()),
        simd: capsim_lattice::SimdLevel::detect(),
    }
}

/// Run the benchmarks.
pub fn run_bench(opts: &BenchOptions) -> BenchReport {
    let threads: Vec<usize> = if opts.threads.is_empty() {
        vec![1, 2]
    } else {
        opts.threads.clone()
    };
    let bandwidth: Vec<_> = threads
        .iter()
        .map(|&t| stream::measure(t, opts.quick))
        .collect();
    let lattice = lattice::measure_all(&threads, opts.quick, &bandwidth);
    let level = if opts.quick { 3 } else { 4 };
    let reps = if opts.quick { 3 } else { 50 };
    let secs = capsim_membrane::bench_force_eval(level, reps);
    let nodes = 10 * 4usize.pow(level) + 2;
    let fluid_step = lattice
        .iter()
        .find(|r| {
            r.case == "paper-d32"
                && r.precision == "f32"
                && r.threads == 2
                && r.variant == "uniform"
        })
        .map(|r| r.seconds_per_step);
    let coupled = coupled::measure_all(&threads, opts.quick);
    let most = threads.iter().copied().max().unwrap_or(1);
    let coupling_options = if opts.quick {
        coupled::measure_options(8.0, most, 10, 2)
    } else {
        coupled::measure_options(32.0, most, 20, 21)
    };
    BenchReport {
        machine: machine(),
        bandwidth,
        lattice,
        membrane: MembraneBench {
            level,
            seconds_per_eval: secs,
            ns_per_node: secs / nodes as f64 * 1e9,
            share_of_step_d32: fluid_step.map(|f| secs / (secs + f)),
        },
        coupled,
        coupling_options,
        notes: vec![
            "MLUPS count fluid nodes only; solid nodes of the bounding box are never updated.".into(),
            "bytes_per_update = 2·19·sizeof(T) (in-place AA pattern: each population read and written once); wall-link passes are extra and included in the timing.".into(),
            "roofline_fraction = best-block MLUPS / (best-trial triad bandwidth incl. write-allocate / bytes_per_update), both measured in this run, both the best of 2 s of windows of about 30-55 ms (lattice blocks of >= 40 ms, STREAM trials of 1 GiB: STREAM's own statistic, the best trial); roofline_fraction_mean uses the mean MLUPS of the whole timing instead.".into(),
            "The machine is a shared VM: repeats vary by ±20-30 %; compare rows of one run only.".into(),
            "Coupled rows: non-fluid share = 1 − (fluid step alone)/(coupled step), the fluid alone on the same lattice without a force field (the tube flow without the capsule; until session 16 the reference had a force field on every plane, which the split step reads only in its held planes), blocks of the five variants alternated, each block in one visit of its thread pool with the other worker kept awake (since session 21, as `capsim run` steps; before, every step visited the pool from outside); the median over the rounds, and for the split step also best block against best block (the host only slows blocks down, and a slow moment on the fluid's blocks hides the coupling in the medians). The last two columns split the split step's extra time into the split's sweeps with the held planes' force field (no coupling work) and the coupling beside the sweep.".into(),
        ],
    }
}

impl BenchReport {
    /// The report as Markdown tables (what `docs/performance.md` shows).
    pub fn markdown(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let m = &self.machine;
        let _ = writeln!(
            s,
            "Machine: {} ({} logical CPUs), lattice kernel SIMD level {:?}.\n",
            m.cpu, m.cpus, m.simd
        );
        let _ = writeln!(s, "### Memory bandwidth (same binary, same run)\n");
        table_head(&mut s, "| threads | copy GB/s | triad GB/s (STREAM count) | triad traffic incl. write-allocate GB/s | in-place update GB/s |");
        for b in &self.bandwidth {
            let _ = writeln!(
                s,
                "| {} | {:.1} | {:.1} | {:.1} | {:.1} |",
                b.threads, b.copy_gb_s, b.triad_gb_s, b.triad_traffic_gb_s, b.update_gb_s
            );
        }
        let _ = writeln!(
            s,
            "\n### Lattice (MLUPS = million fluid-node updates per second)\n"
        );
        table_head(&mut s, "| case | fluid nodes | wall links | precision | threads | variant | SIMD | MLUPS mean | MLUPS best block | bytes/update | bandwidth limit MLUPS | roofline fraction (best) | roofline fraction (mean) | memory/box node B |");
        for l in &self.lattice {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {:?} | {:.1} | {:.1} | {} | {:.0} | {:.2} | {:.2} | {} |",
                l.case,
                l.fluid_nodes,
                l.wall_links,
                l.precision,
                l.threads,
                l.variant,
                l.simd,
                l.mlups,
                l.mlups_best_block,
                l.bytes_per_update,
                l.bandwidth_limit_mlups,
                l.roofline_fraction,
                l.roofline_fraction_mean,
                l.memory_per_node
            );
        }
        let mb = &self.membrane;
        let _ = writeln!(
            s,
            "\n### Membrane\n\nOne force evaluation (elastic + bending + volume) at icosphere level {}: {:.3} ms, {:.0} ns per node{}.\n",
            mb.level,
            mb.seconds_per_eval * 1e3,
            mb.ns_per_node,
            mb.share_of_step_d32
                .map(|f| format!("; estimated share of a coupled step at capsule diameter 32 (f32, 2 threads): {:.1} %", 100.0 * f))
                .unwrap_or_default()
        );
        let _ = writeln!(
            s,
            "### Coupled step (capsule scene, f32, rk4-linear; blocks alternated, median and best block)\n"
        );
        table_head(&mut s, "| capsule diameter | markers | lattice | fluid nodes | threads | fluid step alone (no force field) ms | fluid with a force field everywhere ms | split sweeps without coupling ms | coupled, plain ms | coupled, split ms | non-fluid share plain | non-fluid share split | fluid alone, best block ms | split, best block ms | non-fluid share split, best blocks | non-fluid share split, paired rounds: median (quartiles) | the same against the field-everywhere reference of sessions 12–16 | split structure and held planes' field, paired ms | coupling beside the sweep, paired ms |");
        for c in &self.coupled {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.1} % | {:.1} % | {:.2} | {:.2} | {:.1} % | {:.1} % ({:.1}–{:.1} %) | {:.1} % | {:.3} | {:.3} |",
                c.resolution,
                c.markers,
                c.lattice,
                c.fluid_nodes,
                c.threads,
                c.fluid_ms,
                c.fluid_field_ms,
                c.split_nop_ms,
                c.plain_ms,
                c.split_ms,
                100.0 * c.share_plain,
                100.0 * c.share_split,
                c.fluid_best_ms,
                c.split_best_ms,
                100.0 * c.share_split_best,
                100.0 * c.share_split_paired,
                100.0 * c.share_split_paired_quartiles[0],
                100.0 * c.share_split_paired_quartiles[1],
                100.0 * c.share_split_paired_field_reference,
                c.split_structure_ms,
                c.coupling_cost_ms
            );
        }
        if let Some(o) = self.coupling_options.first() {
            let _ = writeln!(
                s,
                "\n### Coupling options (capsule diameter {}, {} threads, split step; {} rounds, each option's blocks alternated with the fluid alone's)\n",
                o.resolution, o.threads, o.rounds
            );
            table_head(&mut s, "| option | split step ms | non-fluid share, paired rounds: median (quartiles) | against the default, paired ms |");
            for o in &self.coupling_options {
                let _ = writeln!(
                    s,
                    "| {} | {:.2} | {:.1} % ({:.1}–{:.1} %) | {:+.3} |",
                    o.option,
                    o.split_ms,
                    100.0 * o.share_split_paired,
                    100.0 * o.share_split_paired_quartiles[0],
                    100.0 * o.share_split_paired_quartiles[1],
                    o.against_default_ms
                );
            }
        }
        let _ = writeln!(s);
        for n in &self.notes {
            let _ = writeln!(s, "- {n}");
        }
        s
    }
}

/// A markdown table's header row and its separator, with as many columns as the header.
fn table_head(s: &mut String, header: &str) {
    use std::fmt::Write;
    let columns = header.matches('|').count().saturating_sub(1);
    let _ = writeln!(s, "{header}");
    let _ = writeln!(s, "|{}", "---|".repeat(columns));
}

#[cfg(test)]
mod tests {
    /// The separator has one cell per header cell (session 17 printed a 19-cell separator
    /// under the 14-cell lattice header).
    #[test]
    fn table_separator_matches_the_header() {
        let mut s = String::new();
        super::table_head(&mut s, "| a | b | c |");
        assert_eq!(s, "| a | b | c |\n|---|---|---|\n");
    }
}
