//! Compiles the FMU's GUID in: a name-based UUID from the FMU crate's version and the sources
//! of the FMU, its export layer and the physics crates. The same sources give the same GUID
//! (so `cargo xtask fmu` and the binary agree in every profile); any change gives a new one,
//! so a modelDescription.xml and a binary of different builds never pass for each other.
use std::path::Path;

fn fnv(seed: u64, bytes: &[u8]) -> u64 {
    let mut h = seed;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

fn collect(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            if p.file_name().is_some_and(|n| n != "target") {
                collect(&p, out);
            }
        } else if p.extension().is_some_and(|x| x == "rs" || x == "toml") {
            out.push(p);
        }
    }
}

fn main() {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    let root = here.parent().expect("fmu/ sits in the workspace root");
    let mut files = Vec::new();
    for d in ["fmu/src", "fmu/fmi2-export/src", "crates"] {
        collect(&root.join(d), &mut files);
        println!("cargo:rerun-if-changed={}", root.join(d).display());
    }
    files.push(here.join("Cargo.toml"));
    files.sort();
    let (mut a, mut b) = (0xcbf2_9ce4_8422_2325u64, 0x8422_2325_cbf2_9ce4u64);
    let version = std::env::var("CARGO_PKG_VERSION").unwrap_or_default();
    a = fnv(a, version.as_bytes());
    b = fnv(b, version.as_bytes());
    for f in &files {
        let rel = f
            .strip_prefix(root)
            .unwrap_or(f)
            .to_string_lossy()
            .replace('\\', "/");
        let data = std::fs::read(f).unwrap_or_default();
        a = fnv(fnv(a, rel.as_bytes()), &data);
        b = fnv(fnv(b, &data), rel.as_bytes());
    }
    // UUID version 8 (custom), variant 10.
    let a = (a & !0xf000) | 0x8000;
    let b = (b & 0x3fff_ffff_ffff_ffff) | 0x8000_0000_0000_0000;
    let guid = format!(
        "{{{:08x}-{:04x}-{:04x}-{:04x}-{:012x}}}",
        a >> 32,
        (a >> 16) & 0xffff,
        a & 0xffff,
        b >> 48,
        b & 0xffff_ffff_ffff
    );
    println!("cargo:rustc-env=CAPSIM_FMU_GUID={guid}");
}
