//! Compiles the variadic logger shim (`src/logger.c`): stable Rust cannot define a
//! C-variadic function, and FMI 2.0's `fmi2CallbackLogger` is printf-style variadic.

fn main() {
    println!("cargo:rerun-if-changed=src/logger.c");
    cc::Build::new()
        .file("src/logger.c")
        .warnings(true)
        .compile("fmi2_host_logger");
}
