//! The D3Q19 velocity set.
//!
//! ```text
//!  index  c_i           weight      index  c_i            weight
//!   0   ( 0, 0, 0)       1/3
//!   1   (+1, 0, 0)       1/18        2   (-1, 0, 0)      1/18
//!   3   ( 0,+1, 0)       1/18        4   ( 0,-1, 0)      1/18
//!   5   ( 0, 0,+1)       1/18        6   ( 0, 0,-1)      1/18
//!   7   (+1,+1, 0)       1/36        8   (-1,-1, 0)      1/36
//!   9   (+1,-1, 0)       1/36       10   (-1,+1, 0)      1/36
//!  11   (+1, 0,+1)       1/36       12   (-1, 0,-1)      1/36
//!  13   (+1, 0,-1)       1/36       14   (-1, 0,+1)      1/36
//!  15   ( 0,+1,+1)       1/36       16   ( 0,-1,-1)      1/36
//!  17   ( 0,+1,-1)       1/36       18   ( 0,-1,+1)      1/36
//!
//!              y                 edges in the x–y plane:
//!              ^                    10   3   7
//!              |                      \  |  /
//!              +---> x              2 -- 0 -- 1
//!             /                       /  |  \
//!            z (tube axis)           8   4   9
//! ```
//!
//! Odd indices and the following even index are opposite: `opposite(i)` is
//! `i + 1` for odd `i` and `i - 1` for even `i > 0`. The lattice speed of sound
//! is cs² = 1/3.

/// Number of discrete velocities.
pub const Q: usize = 19;

/// Discrete velocities c_i (lattice units).
pub const C: [[i32; 3]; Q] = [
    [0, 0, 0],
    [1, 0, 0],
    [-1, 0, 0],
    [0, 1, 0],
    [0, -1, 0],
    [0, 0, 1],
    [0, 0, -1],
    [1, 1, 0],
    [-1, -1, 0],
    [1, -1, 0],
    [-1, 1, 0],
    [1, 0, 1],
    [-1, 0, -1],
    [1, 0, -1],
    [-1, 0, 1],
    [0, 1, 1],
    [0, -1, -1],
    [0, 1, -1],
    [0, -1, 1],
];

/// Lattice weights w_i.
pub const W: [f64; Q] = [
    1.0 / 3.0,
    1.0 / 18.0,
    1.0 / 18.0,
    1.0 / 18.0,
    1.0 / 18.0,
    1.0 / 18.0,
    1.0 / 18.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
];

/// Index of the velocity opposite to `i` (c_opp = −c_i).
#[inline(always)]
pub const fn opposite(i: usize) -> usize {
    if i == 0 {
        0
    } else if i % 2 == 1 {
        i + 1
    } else {
        i - 1
    }
}

/// Index of the velocity c_i reflected across a plane normal to y: (c_x, −c_y, c_z).
pub fn mirror_y(i: usize) -> usize {
    let c = C[i];
    (0..Q)
        .find(|&k| C[k] == [c[0], -c[1], c[2]])
        .expect("D3Q19 is symmetric under y → −y")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_sum_to_one_and_are_isotropic() {
        let s: f64 = W.iter().sum();
        assert!((s - 1.0).abs() < 1e-15);
        // Σ w c_a c_b = cs² δ_ab; Σ w c_a = 0; fourth moment Σ w c_a² c_b² = cs⁴ (a ≠ b).
        for a in 0..3 {
            let m1: f64 = (0..Q).map(|i| W[i] * C[i][a] as f64).sum();
            assert!(m1.abs() < 1e-15);
            for b in 0..3 {
                let m2: f64 = (0..Q).map(|i| W[i] * (C[i][a] * C[i][b]) as f64).sum();
                let expect = if a == b { 1.0 / 3.0 } else { 0.0 };
                assert!((m2 - expect).abs() < 1e-15, "a={a} b={b} m2={m2}");
                if a != b {
                    let m4: f64 = (0..Q)
                        .map(|i| W[i] * ((C[i][a] * C[i][a] * C[i][b] * C[i][b]) as f64))
                        .sum();
                    assert!((m4 - 1.0 / 9.0).abs() < 1e-15);
                }
            }
            let m4aa: f64 = (0..Q).map(|i| W[i] * (C[i][a].pow(4)) as f64).sum();
            assert!((m4aa - 3.0 / 9.0).abs() < 1e-15);
        }
    }

    #[test]
    fn opposites_are_opposite() {
        for i in 0..Q {
            let o = opposite(i);
            assert_eq!(opposite(o), i);
            for a in 0..3 {
                assert_eq!(C[o][a], -C[i][a]);
            }
            assert_eq!(W[o], W[i]);
        }
    }
}
