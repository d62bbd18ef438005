//! `cargo xtask fmu [--test] [--dev]`: build the FMU's shared library and package it.
//!
//! Writes `<target>/fmu/capsim.fmu` (or `capsim_test.fmu` with `--test`; with `--dev`, the
//! dev-profile build used by the tests, in `<target>/fmu/dev/`), where `<target>` is
//! `$CARGO_TARGET_DIR` or `target/` of the workspace:
//! - `modelDescription.xml`, generated from the FMU crate's variable table;
//! - `binaries/linux64/<modelIdentifier>.so`, built with `cargo build --release` (or the dev
//!   profile with `--dev`);
//! - `documentation/index.html`: variables, units, how time is scaled, an fmpy example.
//!
//! The zip is written to a temporary file and renamed, so a concurrent reader never sees
//! half an FMU.

use anyhow::{bail, Context, Result};
use fmi2_export::{Causality, ModelInfo, Value};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("fmu") => {
            let test = args.iter().any(|a| a == "--test");
            let dev = args.iter().any(|a| a == "--dev");
            for a in &args[1..] {
                if a != "--test" && a != "--dev" {
                    bail!("unknown option {a:?}; usage: cargo xtask fmu [--test] [--dev]");
                }
            }
            let path = package(test, dev)?;
            println!("{}", path.display());
            Ok(())
        }
        _ => bail!("usage: cargo xtask fmu [--test] [--dev]"),
    }
}

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask/ sits in the workspace root")
        .to_path_buf()
}

fn target_dir(root: &Path) -> PathBuf {
    match std::env::var_os("CARGO_TARGET_DIR") {
        Some(d) => {
            let d = PathBuf::from(d);
            if d.is_absolute() {
                d
            } else {
                root.join(d)
            }
        }
        None => root.join("target"),
    }
}

fn package(test: bool, dev: bool) -> Result<PathBuf> {
    let root = workspace_root();
    let target = target_dir(&root);
    let (package, lib, info, xml): (&str, &str, &ModelInfo, String) = if test {
        (
            "capsim-test-fmu",
            "libcapsim_test.so",
            &capsim_test::INFO,
            capsim_test::model_description(""),
        )
    } else {
        (
            "capsim-fmu",
            "libcapsim.so",
            &capsim::INFO,
            capsim::model_description(""),
        )
    };
    let problems = info.problems();
    if !problems.is_empty() {
        bail!(
            "the variable table is inconsistent: {}",
            problems.join("; ")
        );
    }
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.current_dir(&root).args(["build", "-p", package]);
    if !dev {
        cmd.arg("--release");
    }
    let status = cmd.status().context("could not run cargo build")?;
    if !status.success() {
        bail!("cargo build -p {package} failed");
    }
    let so = target.join(if dev { "debug" } else { "release" }).join(lib);
    let binary = std::fs::read(&so).with_context(|| format!("reading {}", so.display()))?;
    // The binary must carry the GUID of the XML (both come from the same build of the crate).
    if !binary
        .windows(info.guid.len())
        .any(|w| w == info.guid.as_bytes())
    {
        bail!(
            "{} does not contain the GUID {} of modelDescription.xml: stale build?",
            so.display(),
            info.guid
        );
    }
    // Release FMUs go to <target>/fmu, dev-profile ones (the tests') to <target>/fmu/dev.
    let binary = stripped(&binary, &target).unwrap_or(binary);
    let out_dir = if dev {
        target.join("fmu").join("dev")
    } else {
        target.join("fmu")
    };
    std::fs::create_dir_all(&out_dir)?;
    let out = out_dir.join(format!("{}.fmu", info.model_identifier));
    let tmp = out_dir.join(format!(
        ".{}.fmu.{}.tmp",
        info.model_identifier,
        std::process::id()
    ));
    {
        let file = std::fs::File::create(&tmp)?;
        let mut zip = zip::ZipWriter::new(file);
        let opts = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Deflated)
            .unix_permissions(0o644);
        zip.start_file("modelDescription.xml", opts)?;
        zip.write_all(xml.as_bytes())?;
        zip.start_file(
            format!("binaries/linux64/{}.so", info.model_identifier),
            opts.unix_permissions(0o755),
        )?;
        zip.write_all(&binary)?;
        zip.start_file("documentation/index.html", opts)?;
        zip.write_all(documentation(info).as_bytes())?;
        zip.finish()?;
    }
    std::fs::rename(&tmp, &out)?;
    Ok(out)
}

/// The library without symbols and debug information (`strip --strip-unneeded`; the 34
/// exported functions stay), or None where `strip` is not available. A dev build shrinks
/// from about 10 MB to 1.4 MB, which matters to hosts that unpack the FMU for every run.
fn stripped(binary: &[u8], target: &Path) -> Option<Vec<u8>> {
    let tmp = target.join(format!("xtask-strip-{}.so", std::process::id()));
    std::fs::write(&tmp, binary).ok()?;
    let ok = Command::new("strip")
        .arg("--strip-unneeded")
        .arg(&tmp)
        .status()
        .ok()
        .is_some_and(|s| s.success());
    let out = if ok { std::fs::read(&tmp).ok() } else { None };
    let _ = std::fs::remove_file(&tmp);
    out
}

fn esc(s: &str) -> String {
    fmi2_export::vars::escape(s)
}

/// documentation/index.html from the variable table.
fn documentation(info: &ModelInfo) -> String {
    let mut rows = String::new();
    for v in info.variables {
        let (causality, variability) = (v.causality.as_str(), v.variability.as_str());
        let (ty, start) = match v.start {
            Value::Real(x) => ("Real", format!("{x}")),
            Value::Integer(x) => ("Integer", format!("{x}")),
            Value::Boolean(x) => ("Boolean", format!("{x}")),
        };
        let start = if v.causality == Causality::Output {
            "(calculated)".to_string()
        } else {
            start
        };
        let range = if v.min.is_some() || v.max.is_some() {
            v.range_text()
        } else {
            String::new()
        };
        rows.push_str(&format!(
            "<tr><td><code>{}</code></td><td>{causality}</td><td>{variability}</td><td>{ty}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>\n",
            esc(v.name),
            esc(&start),
            esc(v.unit.unwrap_or("")),
            esc(&range),
            esc(v.description)
        ));
    }
    let units: String = info
        .units
        .iter()
        .map(|u| {
            format!(
                "<li><code>{}</code>: {}</li>",
                esc(u.name),
                esc(u.description)
            )
        })
        .collect();
    let e = info.default_experiment;
    format!(
        r#"<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{name} FMU</title>
<style>body{{font-family:sans-serif;max-width:70em;margin:2em auto}}td,th{{border:1px solid #ccc;padding:.2em .5em}}table{{border-collapse:collapse}}</style>
</head><body>
<h1>{name} — FMI 2.0 co-simulation FMU</h1>
<p>{desc}</p>
<p>GUID <code>{guid}</code>, modelIdentifier <code>{id}</code>, platform linux64.</p>
<h2>Time</h2>
<p>The FMU's time is dimensionless: <b>γ̇m t</b>, time multiplied by the mean wall shear rate
γ̇m of the steady flow (unit <code>gamma_m_t</code>). A period of the pulsation lasts 1/f*
in these units. The default experiment runs from {start} to {stop} with communication step
{step}. The model advances in lattice steps (output <code>lattice_time_step</code>); a
communication point is reached to the nearest lattice step, so any sequence of step sizes
lands on the same lattice steps.</p>
<h2>Units</h2><ul>{units}</ul>
<h2>Variables</h2>
<table><tr><th>name</th><th>causality</th><th>variability</th><th>type</th><th>start</th><th>unit</th><th>range</th><th>description</th></tr>
{rows}</table>
<p>Setting a value outside its range, NaN or infinity returns fmi2Error with a message that
names the value and the range. Parameters (fixed) must be set before
fmi2ExitInitializationMode; the inputs <code>amplitude</code> and <code>frequency</code> may
change at any communication point (the phase of the pulsation stays continuous).</p>
<h2>Failures</h2>
<p>A diverging simulation (capsule at the wall, lattice speed too high, volume drift,
inverted triangles) makes fmi2DoStep return fmi2Discard with fmi2Terminated = true and
fmi2LastSuccessfulTime set; the log (category logStatusDiscard) says what happened and what to
change.</p>
<h2>Threads and reloading</h2>
<p><code>threads = 1</code> (default) never starts a thread. With <code>threads &gt; 1</code>
each loaded copy of the library uses one of the process's ~1000 TLS keys when it starts its
workers: hosts that load a fresh copy for every run (fmpy's <code>simulate_fmu</code>) can
run about a thousand such simulations per process.</p>
<h2>Example (fmpy)</h2>
<pre>
import numpy as np, fmpy
# amplitude 1 until gamma_m t = 5, then 2; frequency 0.01 throughout
u = np.array([(0.0, 1.0, 0.01), (5.0, 2.0, 0.01)],
             dtype=[('time', 'f8'), ('amplitude', 'f8'), ('frequency', 'f8')])
res = fmpy.simulate_fmu('{id}.fmu', stop_time=10.0, output_interval=0.1, input=u,
                        output=['r_over_R', 'D12', 'migration_time'],
                        start_values={{'resolution': 12, 'threads': 1}})
print(res['time'][-1], res['r_over_R'][-1], res['migration_time'][-1])
</pre>
</body></html>
"#,
        name = esc(info.model_name),
        desc = esc(info.description),
        guid = esc(info.guid),
        id = esc(info.model_identifier),
        start = e.start_time,
        stop = e.stop_time,
        step = e.step_size,
    )
}
