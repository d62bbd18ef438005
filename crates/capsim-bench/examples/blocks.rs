//! Noise-robust timing on a shared machine (the A/B runs of docs/performance.md, session 4): `blocks [R] [L] [blocks] [steps per block]`
//! (THREADS=n, F64=1 for f64, RELAX=1 for the per-node relaxation sweep). Prints the best and the median block, in wall-clock MLUPS
//! and (one thread) in MLUPS of the process's CPU time, which excludes time-sharing.
use capsim_lattice::*;
fn cpu_s() -> f64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut t) };
    t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
}
fn run<T: Real>(r: f64, l: usize, blocks: usize, steps: usize, threads: usize) {
    let geom = Geometry::tube(r, [0.3137, 0.2718], l).unwrap();
    let n = geom.fluid_count;
    let mut f = Fluid::<T>::new(
        geom,
        FluidConfig {
            tau: 12.5,
            threads,
            ..Default::default()
        },
    )
    .unwrap();
    if std::env::var("RELAX").is_ok_and(|v| v == "1") {
        // The per-node relaxation sweep (viscosity contrast), here with τ everywhere the same.
        let w = T::from_f64(1.0 / 12.5);
        f.enable_relaxation_field().iter_mut().for_each(|x| *x = w);
    }
    for _ in 0..6 {
        f.step([0.0, 0.0, 1e-6]);
    }
    let (mut wall, mut cpu) = (Vec::new(), Vec::new());
    for _ in 0..blocks {
        let (w0, c0) = (std::time::Instant::now(), cpu_s());
        for _ in 0..steps {
            f.step([0.0, 0.0, 1e-6]);
        }
        let (w, c) = (w0.elapsed().as_secs_f64(), cpu_s() - c0);
        wall.push((n * steps) as f64 / w / 1e6);
        cpu.push((n * steps * threads) as f64 / c / 1e6);
    }
    f.check([0.0, 0.0, 1e-6]).unwrap();
    let s = |v: &mut Vec<f64>| {
        v.sort_by(|a, b| b.partial_cmp(a).unwrap());
        (v[0], v[v.len() / 2])
    };
    let (wb, wm) = s(&mut wall);
    let (cb, cm) = s(&mut cpu);
    println!("{} t{threads} R{r}: wall best {wb:.1} median {wm:.1} | cpu best {cb:.1} median {cm:.1} MLUPS", T::NAME);
}
fn main() {
    let arg = |k: usize, d: f64| {
        std::env::args()
            .nth(k)
            .map_or(d, |s| s.parse::<f64>().unwrap())
    };
    let (r, l) = (arg(1, 40.0), arg(2, 160.0) as usize);
    let (blocks, steps) = (arg(3, 30.0) as usize, arg(4, 4.0) as usize);
    let threads = std::env::var("THREADS").map_or(1, |v| v.parse().unwrap());
    if std::env::var("F64").is_ok() {
        run::<f64>(r, l, blocks, steps, threads)
    } else {
        run::<f32>(r, l, blocks, steps, threads)
    }
}
