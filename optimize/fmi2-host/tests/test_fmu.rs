//! fmi2-host against the analytic test FMU (`capsim_test`, packaged with
//! `cargo xtask fmu --test --dev` under the target directory this test runs in).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use fmi2_host::{Error, Fmi2Api, Fmu, InstanceOptions, StepOutcome, VarType};

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn target_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("CARGO_TARGET_DIR") {
        let d = PathBuf::from(d);
        return if d.is_absolute() {
            d
        } else {
            workspace_root().join(d)
        };
    }
    let exe = std::env::current_exe().unwrap();
    exe.ancestors().nth(3).unwrap().to_path_buf()
}

fn fmu_path() -> &'static PathBuf {
    static P: OnceLock<PathBuf> = OnceLock::new();
    P.get_or_init(|| {
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let out = Command::new(cargo)
            .current_dir(workspace_root())
            .env("CARGO_TARGET_DIR", target_dir())
            .args(["xtask", "fmu", "--test", "--dev"])
            .output()
            .expect("run cargo xtask");
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "cargo xtask fmu --test --dev failed:\n{stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        PathBuf::from(
            stdout
                .lines()
                .rev()
                .find(|l| l.ends_with(".fmu"))
                .unwrap()
                .trim(),
        )
    })
}

fn open() -> Fmu {
    Fmu::open(fmu_path()).expect("open the test FMU")
}

fn quiet() -> InstanceOptions {
    InstanceOptions {
        echo_log: false,
        ..InstanceOptions::default()
    }
}

/// T* of the analytic model.
fn t_star(a: f64, f: f64) -> f64 {
    let k = 1.0 + 0.8 * a * (-((f.log10() + 2.0) / 0.5).powi(2)).exp();
    (0.45f64 / 0.024).ln() / k
}

/// Run to t_end with step h; return (r_over_R, migration_time).
fn run(inst: &mut fmi2_host::Instance, t_end: f64, h: f64) -> (f64, f64) {
    let n = (t_end / h).round() as usize;
    for k in 0..n {
        assert_eq!(
            inst.do_step(k as f64 * h, h).unwrap(),
            StepOutcome::Completed
        );
    }
    (
        inst.get_real("r_over_R").unwrap(),
        inst.get_real("migration_time").unwrap(),
    )
}

#[test]
fn reads_the_model_description() {
    let fmu = open();
    let md = fmu.model_description();
    assert_eq!(md.fmi_version, "2.0");
    assert_eq!(md.co_simulation.model_identifier, "capsim_test");
    assert!(md.co_simulation.can_handle_variable_communication_step_size);
    assert!(md.co_simulation.can_get_and_set_fmu_state);
    assert!(md.co_simulation.can_serialize_fmu_state);
    let a = md.require("amplitude").unwrap();
    assert_eq!((a.var_type, a.start_f64()), (VarType::Real, Some(1.0)));
    assert_eq!(md.require("resolution").unwrap().var_type, VarType::Integer);
    assert_eq!(md.require("migrated").unwrap().var_type, VarType::Boolean);
    assert!(fmu.resource_uri().starts_with("file:///"));
    fmu.expect_guid(&md.guid).unwrap();
    let e = fmu.expect_guid("{not-it}").unwrap_err();
    assert!(
        matches!(e, Error::WrongGuid { .. }) && e.to_string().contains("{not-it}"),
        "{e}"
    );
    assert_eq!(fmu.api().version(), "2.0");
    assert_eq!(fmu.api().types_platform(), "default");
}

#[test]
fn runs_to_the_analytic_migration_time() {
    let fmu = open();
    let mut inst = fmu.instantiate_with("run", &quiet()).unwrap();
    inst.set_real("frequency", 0.01).unwrap();
    inst.set_integer("resolution", 8).unwrap();
    inst.initialize(0.0, Some(5.0)).unwrap();
    let (_, mt) = run(&mut inst, 3.0, 0.05);
    assert!((mt - t_star(1.0, 0.01)).abs() < 1e-9, "{mt}");
    assert!(inst.get_boolean("migrated").unwrap());
    assert!(!inst.get_boolean_status_terminated().unwrap());
    inst.terminate().unwrap();
}

#[test]
fn names_missing_variables_and_wrong_types() {
    let fmu = open();
    let mut inst = fmu.instantiate_with("names", &quiet()).unwrap();
    let e = inst.set_real("frequncy", 1.0).unwrap_err();
    assert!(matches!(e, Error::MissingVariable { .. }), "{e}");
    assert!(
        e.to_string().contains("\"frequncy\"") && e.to_string().contains("frequency"),
        "{e}"
    );
    let e = inst.get_integer("amplitude").unwrap_err();
    assert!(e.to_string().contains("of type Real"), "{e}");
    inst.set_number("resolution", 16.0).unwrap();
    assert!(inst.set_number("resolution", 16.5).is_err());
}

#[test]
fn a_wrong_guid_fails_instantiation_with_the_fmus_reason() {
    let fmu = open();
    let e = fmu
        .instantiate_with(
            "guid",
            &InstanceOptions {
                guid: Some("{wrong %d %s 100%}".into()),
                ..quiet()
            },
        )
        .unwrap_err();
    let text = e.to_string();
    assert!(matches!(e, Error::InstantiateFailed { .. }), "{text}");
    assert!(text.contains("GUID"), "{text}");
    // The FMU escapes '%' for the printf-style logger; the C shim formats it back.
    assert!(text.contains("{wrong %d %s 100%}"), "{text}");
}

#[test]
fn an_illegal_call_names_the_call_and_carries_the_log() {
    let fmu = open();
    let mut inst = fmu.instantiate_with("illegal", &quiet()).unwrap();
    let e = inst.do_step(0.0, 0.1).unwrap_err();
    assert!(
        matches!(
            e,
            Error::CallFailed {
                call: "fmi2DoStep",
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("fmi2DoStep"), "{e}");
    assert!(!inst.log_messages().is_empty(), "the FMU logged why");
    let e = inst
        .set_debug_logging(true, &["noSuchCategory"])
        .unwrap_err();
    assert!(e.to_string().contains("fmi2SetDebugLogging"), "{e}");
}

#[test]
fn a_failed_step_is_a_discard_with_terminated_and_last_time() {
    let fmu = open();
    let mut inst = fmu.instantiate_with("discard", &quiet()).unwrap();
    inst.set_real("fail_above_frequency", 0.5).unwrap();
    inst.set_real("frequency", 1.0).unwrap();
    inst.initialize(0.0, None).unwrap();
    match inst.do_step(0.0, 0.05).unwrap() {
        StepOutcome::Discarded {
            terminated,
            last_successful_time,
        } => {
            assert!(terminated);
            assert_eq!(last_successful_time, Some(0.0));
        }
        o => panic!("expected a discard, got {o:?}"),
    }
    let log = inst.last_log_lines(5).join("\n");
    assert!(log.contains("fail_above_frequency"), "{log}");
}

#[test]
fn instances_move_between_threads_and_run_side_by_side() {
    let fmu = open();
    // Instantiate here, step on another thread, drop on a third.
    let mut inst = fmu.instantiate_with("moved", &quiet()).unwrap();
    inst.set_real("frequency", 0.01).unwrap();
    let inst = std::thread::spawn(move || {
        inst.initialize(0.0, None).unwrap();
        let (_, mt) = run(&mut inst, 3.0, 0.05);
        assert!((mt - t_star(1.0, 0.01)).abs() < 1e-9);
        inst
    })
    .join()
    .unwrap();
    std::thread::spawn(move || drop(inst)).join().unwrap();

    // Two instances interleaved with different inputs equal separate runs.
    let mut a = fmu.instantiate_with("a", &quiet()).unwrap();
    let mut b = fmu.instantiate_with("b", &quiet()).unwrap();
    a.set_real("frequency", 0.01).unwrap();
    b.set_real("frequency", 0.1).unwrap();
    b.set_real("amplitude", 4.0).unwrap();
    a.initialize(0.0, None).unwrap();
    b.initialize(0.0, None).unwrap();
    for k in 0..60 {
        let t = k as f64 * 0.05;
        a.do_step(t, 0.05).unwrap();
        b.do_step(t, 0.05).unwrap();
    }
    let ma = a.get_real("migration_time").unwrap();
    let mb = b.get_real("migration_time").unwrap();
    assert!((ma - t_star(1.0, 0.01)).abs() < 1e-9);
    assert!((mb - t_star(4.0, 0.1)).abs() < 1e-9);

    // One instance per thread in parallel, sharing the loaded library.
    let handles: Vec<_> = [0.001, 0.01, 0.1, 1.0]
        .into_iter()
        .map(|f| {
            let fmu = fmu.clone();
            std::thread::spawn(move || {
                let mut i = fmu.instantiate_with(&format!("f{f}"), &quiet()).unwrap();
                i.set_real("frequency", f).unwrap();
                i.initialize(0.0, None).unwrap();
                (f, run(&mut i, 3.0, 0.05).1)
            })
        })
        .collect();
    for h in handles {
        let (f, mt) = h.join().unwrap();
        assert!((mt - t_star(1.0, f)).abs() < 1e-9, "f = {f}");
    }
}

#[test]
fn fmu_state_round_trips_in_memory_and_serialized() {
    let fmu = open();
    let mut inst = fmu.instantiate_with("state", &quiet()).unwrap();
    inst.set_real("frequency", 0.02).unwrap();
    inst.initialize(0.0, None).unwrap();
    run(&mut inst, 0.5, 0.05);
    let s = inst.get_fmu_state().unwrap();
    let bytes = inst.serialize_fmu_state(&s).unwrap();
    let mut after = Vec::new();
    for k in 10..20 {
        inst.do_step(k as f64 * 0.05, 0.05).unwrap();
        after.push(inst.get_real("r_over_R").unwrap());
    }
    inst.set_fmu_state(&s).unwrap();
    for (k, want) in (10..20).zip(&after) {
        inst.do_step(k as f64 * 0.05, 0.05).unwrap();
        assert_eq!(inst.get_real("r_over_R").unwrap(), *want);
    }
    inst.free_fmu_state(s).unwrap();

    let mut other = fmu.instantiate_with("restored", &quiet()).unwrap();
    other.set_real("frequency", 0.02).unwrap();
    other.initialize(0.0, None).unwrap();
    let s2 = other.deserialize_fmu_state(&bytes).unwrap();
    other.set_fmu_state(&s2).unwrap();
    for (k, want) in (10..20).zip(&after) {
        other.do_step(k as f64 * 0.05, 0.05).unwrap();
        assert_eq!(other.get_real("r_over_R").unwrap(), *want);
    }
    // A state from another instance is refused by the wrapper; garbage by the FMU.
    assert!(matches!(inst.set_fmu_state(&s2), Err(Error::ForeignState)));
    assert!(other
        .deserialize_fmu_state(&bytes[..bytes.len() / 2])
        .is_err());
    // s2 is freed with `other`.
}

#[test]
fn reset_gives_a_fresh_run() {
    let fmu = open();
    let mut inst = fmu.instantiate_with("reset", &quiet()).unwrap();
    inst.initialize(0.0, None).unwrap();
    let first = run(&mut inst, 1.0, 0.05);
    inst.reset().unwrap();
    inst.initialize(0.0, None).unwrap();
    assert_eq!(run(&mut inst, 1.0, 0.05), first);
}

#[test]
fn the_raw_table_loads_a_library_and_names_missing_symbols() {
    let fmu = open();
    let so = fmu.root().join("binaries/linux64/capsim_test.so");
    let api = Fmi2Api::load(&so).unwrap();
    assert_eq!(api.version(), "2.0");
    assert_eq!(fmi2_host::api::FMI2_FUNCTION_NAMES.len(), 34);
    // NULL component: an error status, no crash.
    // SAFETY: the FMU must accept a NULL component (it returns fmi2Error).
    let s = unsafe { (api.fmi2Terminate)(std::ptr::null_mut()) };
    assert_eq!(s, fmi2_host::api::fmi2Error);
    // SAFETY: FreeInstance(NULL) is a no-op by the standard.
    unsafe { (api.fmi2FreeInstance)(std::ptr::null_mut()) };

    let e = Fmi2Api::load("libm.so.6").unwrap_err();
    assert!(
        matches!(
            e,
            Error::MissingSymbol {
                symbol: "fmi2GetTypesPlatform",
                ..
            }
        ),
        "{e}"
    );
    let e = Fmi2Api::load("/nonexistent/x.so").unwrap_err();
    assert!(matches!(e, Error::LoadLibrary { .. }), "{e}");
}

#[test]
fn opening_bad_files_says_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let not_zip = dir.path().join("x.fmu");
    std::fs::write(&not_zip, b"not a zip").unwrap();
    let e = Fmu::open(&not_zip).unwrap_err();
    assert!(e.to_string().contains("not a readable FMU"), "{e}");
    let e = Fmu::open(dir.path().join("missing.fmu")).unwrap_err();
    assert!(e.to_string().contains("cannot open FMU"), "{e}");
    // An unpacked directory without a binary.
    let unpacked = dir.path().join("u");
    std::fs::create_dir(&unpacked).unwrap();
    let xml = std::fs::read_to_string(open().root().join("modelDescription.xml")).unwrap();
    std::fs::write(unpacked.join("modelDescription.xml"), xml).unwrap();
    let e = Fmu::open(&unpacked).unwrap_err();
    assert!(
        matches!(e, Error::MissingBinary { .. }) && e.to_string().contains("capsim_test.so"),
        "{e}"
    );
}

#[test]
fn raw_calls_with_host_callbacks_collect_the_log() {
    use fmi2_host::api::{fmi2CoSimulation, fmi2Error, fmi2False};
    use std::ffi::CString;
    let fmu = open();
    let api = fmu.api();
    let cb = fmi2_host::HostCallbacks::new(false);
    let name = CString::new("raw").unwrap();
    let guid = CString::new(fmu.model_description().guid.clone()).unwrap();
    let res = CString::new(fmu.resource_uri()).unwrap();
    let c = {
        // A struct that dies right after the call: the FMU must have copied it.
        let functions = cb.functions();
        // SAFETY: valid strings and callbacks for the call.
        unsafe {
            (api.fmi2Instantiate)(
                name.as_ptr(),
                fmi2CoSimulation,
                guid.as_ptr(),
                res.as_ptr(),
                &functions,
                fmi2False,
                fmi2False,
            )
        }
    };
    assert!(!c.is_null());
    // SAFETY: a live component; DoStep before initialization is illegal, not UB.
    let s = unsafe { (api.fmi2DoStep)(c, 0.0, 0.1, fmi2False) };
    assert_eq!(s, fmi2Error);
    let log = cb.last(3).join("\n");
    assert!(log.contains("[raw]") && log.contains("fmi2DoStep"), "{log}");
    // SAFETY: freed once.
    unsafe { (api.fmi2FreeInstance)(c) };
}
