//! STREAM-like memory bandwidth (McCalpin's copy and triad), run on a rayon pool.

use rayon::prelude::*;
use serde::Serialize;
use std::time::Instant;

/// Bandwidth for one thread count, in GB/s (1e9 bytes/s), best of the repeats.
#[derive(Debug, Clone, Serialize)]
pub struct StreamResult {
    /// Threads.
    pub threads: usize,
    /// Array length (f64 elements).
    pub elements: usize,
    /// c = a, as STREAM counts it (16 B/element).
    pub copy_gb_s: f64,
    /// a = b + s·c, as STREAM counts it (24 B/element).
    pub triad_gb_s: f64,
    /// Triad including the write-allocate read of a (32 B/element): what memory moves.
    pub triad_traffic_gb_s: f64,
    /// In-place a = s·a + b... read-modify-write of one array plus a read (24 B/element,
    /// no write-allocate): the access pattern of an in-place lattice.
    pub update_gb_s: f64,
}

/// Measure with `threads` threads. Arrays of 2^25 f64 (256 MiB each) — far beyond the
/// caches — or 2^20 in quick mode.
pub fn measure(threads: usize, quick: bool) -> StreamResult {
    let n: usize = if quick { 1 << 20 } else { 1 << 25 };
    // Trials per kernel: at least this many, and at least `min_seconds` of them: the 2 s
    // a lattice row is timed for, in trials of about a lattice block's length (a trial
    // moves 1 GiB, 27-55 ms on the project's machine; `lattice::BLOCK_SECONDS`), so that
    // the best trial and the best block had about as many chances at a quiet moment of
    // the host.
    let (reps, min_seconds) = if quick { (2, 0.0) } else { (6, 2.0) };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool");
    pool.install(|| {
        let chunk = n.div_ceil(threads * 4);
        // First touch by the threads that use the pages.
        let mut a = Vec::<f64>::with_capacity(n);
        let mut b = Vec::<f64>::with_capacity(n);
        let mut c = Vec::<f64>::with_capacity(n);
        unsafe {
            a.set_len(n);
            b.set_len(n);
            c.set_len(n);
        }
        a.par_chunks_mut(chunk).for_each(|x| x.fill(1.0));
        b.par_chunks_mut(chunk).for_each(|x| x.fill(2.0));
        c.par_chunks_mut(chunk).for_each(|x| x.fill(0.5));
        let best = |f: &mut dyn FnMut()| {
            let mut t = f64::INFINITY;
            let (start, mut k) = (Instant::now(), 0);
            while k < reps || start.elapsed().as_secs_f64() < min_seconds {
                let s = Instant::now();
                f();
                t = t.min(s.elapsed().as_secs_f64());
                k += 1;
            }
            t
        };
        let t_copy = best(&mut || {
            c.par_chunks_mut(chunk)
                .zip(a.par_chunks(chunk))
                .for_each(|(c, a)| c.copy_from_slice(a));
        });
        let s = 3.0;
        let t_triad = best(&mut || {
            a.par_chunks_mut(chunk)
                .zip(b.par_chunks(chunk).zip(c.par_chunks(chunk)))
                .for_each(|(a, (b, c))| {
                    for i in 0..a.len() {
                        a[i] = b[i] + s * c[i];
                    }
                });
        });
        let t_update = best(&mut || {
            a.par_chunks_mut(chunk)
                .zip(b.par_chunks(chunk))
                .for_each(|(a, b)| {
                    for i in 0..a.len() {
                        a[i] = 0.5 * a[i] + b[i];
                    }
                });
        });
        std::hint::black_box((&a, &b, &c));
        let gb = |bytes: f64, t: f64| bytes * n as f64 / t / 1e9;
        StreamResult {
            threads,
            elements: n,
            copy_gb_s: gb(16.0, t_copy),
            triad_gb_s: gb(24.0, t_triad),
            triad_traffic_gb_s: gb(32.0, t_triad),
            update_gb_s: gb(24.0, t_update),
        }
    })
}
