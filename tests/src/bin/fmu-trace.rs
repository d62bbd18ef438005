//! `fmu-trace FMU`: the cross-host scenario of tests/fmu_hosts.py, run through the Rust host
//! (fmi2-host): the tiny scene, A = 1 then 2 from γ̇m t = 0.05, 10 steps of 0.01. Prints
//! the final outputs as `name value` lines (Rust's shortest round-trip formatting).

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args().nth(1).ok_or("usage: fmu-trace FMU")?;
    let fmu = fmi2_host::Fmu::open(path)?;
    let mut i = fmu.instantiate("rust", false)?;
    i.set_integer("resolution", 6)?;
    i.set_real("length_over_a0", 4.0)?;
    i.set_real("r0_over_R", 0.3)?;
    i.set_real("frequency", 2.0)?;
    i.initialize(0.0, Some(0.1))?;
    let h = 0.01;
    for k in 0..10 {
        let t = k as f64 * h;
        i.set_real("amplitude", if k < 5 { 1.0 } else { 2.0 })?;
        i.do_step(t, h)?;
    }
    for name in [
        "r_over_R",
        "D12",
        "x_over_R",
        "y_over_R",
        "z_over_R",
        "volume_error",
    ] {
        println!("{name} {:?}", i.get_real(name)?);
    }
    Ok(())
}
