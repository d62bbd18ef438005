fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let r = capsim_bench::run_bench(&capsim_bench::BenchOptions {
        quick,
        threads: vec![1, 2],
    });
    for b in &r.bandwidth {
        println!("{b:?}");
    }
    for l in &r.lattice {
        println!(
            "{:10} {} t{} {:14} {:?}: {:7.1} MLUPS (best block {:7.1})  limit {:6.1}  frac {:.2} (mean {:.2})  steps {}",
            l.case,
            l.precision,
            l.threads,
            l.variant,
            l.simd,
            l.mlups,
            l.mlups_best_block,
            l.bandwidth_limit_mlups,
            l.roofline_fraction,
            l.roofline_fraction_mean,
            l.steps
        );
    }
    println!("{:?}", r.membrane);
}
