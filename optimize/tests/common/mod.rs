//! Locate (and build, if needed) the packaged FMUs for the integration tests.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

/// The workspace root.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("optimize/ sits in the workspace root")
        .to_path_buf()
}

/// The target directory this test runs under: $CARGO_TARGET_DIR, else derived from the
/// test executable (`<target>/<profile>/deps/<test>`).
pub fn target_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("CARGO_TARGET_DIR") {
        let d = PathBuf::from(d);
        return if d.is_absolute() {
            d
        } else {
            workspace_root().join(d)
        };
    }
    let exe = std::env::current_exe().expect("test executable path");
    exe.ancestors()
        .nth(3)
        .map(Path::to_path_buf)
        .unwrap_or_else(|| workspace_root().join("target"))
}

static PACKAGING: Mutex<()> = Mutex::new(());

/// Package an FMU with `cargo xtask fmu [--test] --dev` (the dev profile the tests are
/// built with, so nothing is compiled twice) under the same target directory, and return
/// the path xtask prints. Cargo makes it a no-op rebuild when nothing changed.
pub fn package_fmu(test: bool) -> PathBuf {
    let _guard = PACKAGING.lock().unwrap_or_else(|p| p.into_inner());
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.current_dir(workspace_root())
        .env("CARGO_TARGET_DIR", target_dir())
        .args(["xtask", "fmu", "--dev"]);
    if test {
        cmd.arg("--test");
    }
    let out = cmd
        .output()
        .expect("cannot run `cargo xtask fmu`; is cargo on PATH?");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "`cargo xtask fmu{} --dev` failed ({}):\n{}\n{}",
        if test { " --test" } else { "" },
        out.status,
        stdout,
        String::from_utf8_lossy(&out.stderr)
    );
    let path = PathBuf::from(
        stdout
            .lines()
            .rev()
            .find(|l| l.trim().ends_with(".fmu"))
            .expect("xtask prints the FMU path")
            .trim(),
    );
    assert!(
        path.is_file(),
        "xtask reported {} but it is not there",
        path.display()
    );
    path
}
