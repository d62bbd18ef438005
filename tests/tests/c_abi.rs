//! The checklist of shared/notes/fmi.md, driven through the real exported symbols of the
//! packaged FMU (dev profile): instantiate arguments, the state machine, value references,
//! bad inputs, step sizes, FMU state (same process and a second process), interleaved
//! instances, threads, reset, logging.

use capsim_fmu_tests::{callbacks, capsim_fmu, test_fmu, RawLog};
use fmi2_host::api::{self, fmi2Component, fmi2Error, fmi2OK};
use fmi2_host::{Fmu, Instance, StepOutcome};
use std::ffi::{c_char, CString};
use std::ptr::null;

/// A tiny capsim scene: resolution 6 (R = 7.5), L = 4 a0: a few thousand fluid nodes.
fn tiny(inst: &mut Instance) {
    inst.set_integer("resolution", 6).unwrap();
    inst.set_real("length_over_a0", 4.0).unwrap();
    inst.set_real("r0_over_R", 0.3).unwrap();
}

fn open() -> Fmu {
    Fmu::open(capsim_fmu()).unwrap()
}

fn started(fmu: &Fmu, name: &str) -> Instance {
    let mut i = fmu.instantiate(name, false).unwrap();
    tiny(&mut i);
    i.initialize(0.0, None).unwrap();
    i
}

const OUTPUTS: [&str; 6] = [
    "r_over_R",
    "D12",
    "x_over_R",
    "y_over_R",
    "z_over_R",
    "volume_error",
];

fn outputs(i: &mut Instance) -> Vec<u64> {
    OUTPUTS
        .iter()
        .map(|n| i.get_real(n).unwrap().to_bits())
        .collect()
}

fn c(s: &str) -> CString {
    CString::new(s).unwrap()
}

/// Raw fmi2Instantiate of the capsim FMU with the given arguments.
struct Raw {
    fmu: Fmu,
    log: Box<RawLog>,
}

impl Raw {
    fn new() -> Self {
        Self {
            fmu: open(),
            log: RawLog::new(),
        }
    }

    fn api(&self) -> &api::Fmi2Api {
        self.fmu.api()
    }

    fn guid(&self) -> CString {
        c(&self.fmu.model_description().guid)
    }

    fn instantiate(
        &self,
        name: *const c_char,
        ty: i32,
        guid: *const c_char,
        resource: *const c_char,
        with_callbacks: bool,
    ) -> fmi2Component {
        let cb = callbacks(self.log.env());
        let p = if with_callbacks {
            &cb as *const _
        } else {
            null()
        };
        // SAFETY: valid C strings or NULL, callbacks valid for the call.
        unsafe { (self.api().fmi2Instantiate)(name, ty, guid, resource, p, 0, 1) }
    }

    fn good(&self) -> fmi2Component {
        let (n, g) = (c("raw"), self.guid());
        let comp = self.instantiate(n.as_ptr(), api::fmi2CoSimulation, g.as_ptr(), null(), true);
        assert!(!comp.is_null(), "{}", self.log.text());
        comp
    }

    fn free(&self, comp: fmi2Component) {
        // SAFETY: a component from fmi2Instantiate (or NULL).
        unsafe { (self.api().fmi2FreeInstance)(comp) }
    }
}

#[test]
fn exports_exactly_the_34_functions_and_a_consistent_guid() {
    let fmu = open();
    let so = fmu
        .root()
        .join("binaries")
        .join(fmi2_host::platform_dir())
        .join("capsim.so");
    let out = std::process::Command::new("nm")
        .args(["-D", "--defined-only"])
        .arg(&so)
        .output();
    if let Ok(out) = out {
        let text = String::from_utf8_lossy(&out.stdout);
        let mut names: Vec<&str> = text
            .lines()
            .filter_map(|l| l.split_whitespace().nth(2))
            .collect();
        names.sort();
        let mut want: Vec<&str> = api::FMI2_FUNCTION_NAMES.to_vec();
        want.sort();
        assert_eq!(names, want, "exported dynamic symbols");
    }
    // The binary accepts the XML's GUID and refuses any other (checked below too).
    let g = fmu.model_description().guid.clone();
    let bytes = std::fs::read(&so).unwrap();
    assert!(bytes.windows(g.len()).any(|w| w == g.as_bytes()));
    // SAFETY: static strings.
    unsafe {
        assert_eq!(api::c_str_lossy((fmu.api().fmi2GetVersion)()), "2.0");
        assert_eq!(
            api::c_str_lossy((fmu.api().fmi2GetTypesPlatform)()),
            "default"
        );
    }
}

#[test]
fn instantiate_checks_its_arguments() {
    let r = Raw::new();
    let (name, blank, guid, wrong) = (c("a"), c("  "), r.guid(), c("{not-the-guid}"));
    let cs = api::fmi2CoSimulation;
    // Refusals: NULL each time, with a logged reason.
    let cases: [(&str, *const c_char, i32, *const c_char); 6] = [
        ("wrong GUID", name.as_ptr(), cs, wrong.as_ptr()),
        ("NULL GUID", name.as_ptr(), cs, null()),
        ("NULL name", null(), cs, guid.as_ptr()),
        ("blank name", blank.as_ptr(), cs, guid.as_ptr()),
        (
            "model exchange",
            name.as_ptr(),
            api::fmi2ModelExchange,
            guid.as_ptr(),
        ),
        ("type 7", name.as_ptr(), 7, guid.as_ptr()),
    ];
    for (what, n, ty, g) in cases {
        let before = r.log.len();
        let comp = r.instantiate(n, ty, g, null(), true);
        assert!(comp.is_null(), "{what} must be refused");
        assert!(r.log.len() > before, "{what}: a reason must be logged");
    }
    let text = r.log.text();
    assert!(text.contains("GUID"), "{text}");
    assert!(text.contains("co-simulation"), "{text}");
    // Accepted: NULL callbacks, visible = 1, and every resourceLocation form.
    let comp = r.instantiate(name.as_ptr(), cs, guid.as_ptr(), null(), false);
    assert!(!comp.is_null());
    r.free(comp);
    for res in [
        "file:/tmp/x%20y/resources",
        "file:///tmp/x%20y/resources",
        "file:////tmp/x%20y/resources",
        "file://localhost/tmp/x%20y/resources",
        "file:///tmp/%C3%BC/resources",
        "http://example.com/resources",
    ] {
        let rl = c(res);
        let comp = r.instantiate(name.as_ptr(), cs, guid.as_ptr(), rl.as_ptr(), true);
        assert!(!comp.is_null(), "{res}");
        r.free(comp);
    }
    // visible = 1, NULL environment.
    let mut cb = callbacks(std::ptr::null_mut());
    cb.stepFinished = None;
    // SAFETY: valid arguments.
    let comp =
        unsafe { (r.api().fmi2Instantiate)(name.as_ptr(), cs, guid.as_ptr(), null(), &cb, 1, 0) };
    assert!(!comp.is_null());
    r.free(comp);
    // Two at once are distinct; FreeInstance(NULL) is a no-op.
    let (a, b) = (r.good(), r.good());
    assert_ne!(a, b);
    r.free(a);
    r.free(b);
    r.free(std::ptr::null_mut());
}

#[test]
fn callbacks_are_copied_and_messages_arrive_intact() {
    let r = Raw::new();
    let comp = {
        // The callbacks struct lives only during this block (a host may free it).
        let mut cb = Box::new(callbacks(r.log.env()));
        let (n, g) = (c("copied"), r.guid());
        // SAFETY: valid arguments.
        let comp = unsafe {
            (r.api().fmi2Instantiate)(
                n.as_ptr(),
                api::fmi2CoSimulation,
                g.as_ptr(),
                null(),
                &*cb,
                0,
                1,
            )
        };
        cb.logger = None;
        cb.componentEnvironment = std::ptr::null_mut();
        drop(cb);
        comp
    };
    assert!(!comp.is_null());
    let before = r.log.len();
    let cat = c("50%#ü category");
    let cats = [cat.as_ptr()];
    // SAFETY: one valid category string.
    let s = unsafe { (r.api().fmi2SetDebugLogging)(comp, 1, 1, cats.as_ptr()) };
    assert_eq!(s, fmi2Error, "an unknown category is an error");
    let text = r.log.text();
    assert!(r.log.len() > before);
    assert!(text.contains("50%#ü category"), "{text}");
    r.free(comp);
}

#[test]
fn logging_on_is_respected() {
    let fmu = open();
    let mut quiet = fmu.instantiate("quiet", false).unwrap();
    tiny(&mut quiet);
    quiet.initialize(0.0, None).unwrap();
    assert!(
        quiet.log_messages().is_empty(),
        "loggingOn = 0: no info messages, got {:?}",
        quiet.log_messages()
    );
    let mut loud = fmu.instantiate("loud", true).unwrap();
    tiny(&mut loud);
    loud.initialize(0.0, None).unwrap();
    let text: Vec<String> = loud
        .log_messages()
        .iter()
        .map(|m| m.message.clone())
        .collect();
    assert!(
        text.iter().any(|m| m.contains("capsule scene")),
        "loggingOn = 1: the setup is logged, got {text:?}"
    );
    // Errors are always reported, even with logging off.
    let before = quiet.log_messages().len();
    assert!(
        quiet.set_real("Ca", 2.0).is_err(),
        "fixed parameter after init"
    );
    assert!(quiet.log_messages().len() > before);
}

#[test]
fn illegal_calls_are_errors_with_a_reason_and_reset_recovers() {
    let r = Raw::new();
    let a = r.api();
    let vr = [0u32];
    let mut x = [0.0f64];
    // Each case: a fresh instance, calls to reach a state, then one illegal call.
    type Call = Box<dyn Fn(&api::Fmi2Api, fmi2Component) -> i32>;
    let step: Call = Box::new(|a, c| unsafe { (a.fmi2DoStep)(c, 0.0, 0.01, 1) });
    let exit: Call = Box::new(|a, c| unsafe { (a.fmi2ExitInitializationMode)(c) });
    let enter: Call = Box::new(|a, c| unsafe { (a.fmi2EnterInitializationMode)(c) });
    let setup: Call = Box::new(|a, c| unsafe { (a.fmi2SetupExperiment)(c, 0, 0.0, 0.0, 0, 0.0) });
    let terminate: Call = Box::new(|a, c| unsafe { (a.fmi2Terminate)(c) });
    let cancel: Call = Box::new(|a, c| unsafe { (a.fmi2CancelStep)(c) });
    let get: Call = Box::new(move |a, c| unsafe {
        let mut y = [0.0f64];
        (a.fmi2GetReal)(c, [2u32].as_ptr(), 1, y.as_mut_ptr())
    });
    let cases: Vec<(&str, Vec<&Call>, &Call)> = vec![
        ("DoStep before initialization", vec![], &step),
        ("ExitInitializationMode before Enter", vec![], &exit),
        ("GetReal while instantiated", vec![], &get),
        ("Terminate while instantiated", vec![], &terminate),
        (
            "SetupExperiment in initialization mode",
            vec![&enter],
            &setup,
        ),
        ("DoStep in initialization mode", vec![&enter], &step),
        ("EnterInitializationMode twice", vec![&enter], &enter),
        ("CancelStep (synchronous steps)", vec![&enter], &cancel),
    ];
    for (what, before, illegal) in cases {
        let comp = r.good();
        for b in before {
            assert_eq!(b(a, comp), fmi2OK, "{what}: setup call");
        }
        let n = r.log.len();
        assert_eq!(illegal(a, comp), fmi2Error, "{what}");
        assert!(r.log.len() > n, "{what}: a reason is logged");
        // Now in the error state: even a legal-looking call is refused…
        assert_eq!(enter(a, comp), fmi2Error, "{what}: error state");
        // …but reset makes the instance usable again.
        // SAFETY: a live component.
        assert_eq!(unsafe { (a.fmi2Reset)(comp) }, fmi2OK);
        assert_eq!(enter(a, comp), fmi2OK, "{what}: usable after reset");
        r.free(comp);
    }
    // NULL component: Error, never a crash.
    // SAFETY: NULL is handled.
    unsafe {
        assert_eq!((a.fmi2DoStep)(std::ptr::null_mut(), 0.0, 0.1, 1), fmi2Error);
        assert_eq!(
            (a.fmi2GetReal)(std::ptr::null_mut(), vr.as_ptr(), 1, x.as_mut_ptr()),
            fmi2Error
        );
        assert_eq!((a.fmi2Terminate)(std::ptr::null_mut()), fmi2Error);
    }
}

/// `symmetry` takes 0–2; the mirrored half (2) of a tube whose axis lies between lattice rows
/// (resolution 6: R = 7.5) fails at initialization with the reason, and 0 (automatic) runs the
/// same scene on the whole tube.
#[test]
fn symmetry_codes_and_the_mirror_plane_condition() {
    let fmu = open();
    let mut i = fmu.instantiate("symmetry", false).unwrap();
    tiny(&mut i);
    assert!(i.set_integer("symmetry", 3).is_err());
    i.reset().unwrap();
    tiny(&mut i);
    assert!(i.set_integer("symmetry", -1).is_err());
    i.reset().unwrap();
    tiny(&mut i);
    i.set_integer("symmetry", 2).unwrap();
    let err = i.initialize(0.0, None).unwrap_err().to_string();
    let logs: Vec<String> = i.log_messages().iter().map(|m| m.message.clone()).collect();
    assert!(
        logs.iter()
            .any(|m| m.contains("mirror symmetry") && m.contains("8.5")),
        "{err} / {logs:?}"
    );
    // Automatic: the whole tube at R = 7.5, the half at R = 10 (resolution 8); the setup
    // message says which.
    for (resolution, domain) in [(6, "the whole tube"), (8, "the half tube")] {
        let mut auto = fmu.instantiate("symmetry-auto", true).unwrap();
        tiny(&mut auto);
        auto.set_integer("resolution", resolution).unwrap();
        auto.set_integer("symmetry", 0).unwrap();
        auto.initialize(0.0, None).unwrap();
        auto.do_step(0.0, 0.05).unwrap();
        assert!(auto.get_real("r_over_R").unwrap().is_finite());
        let text: Vec<String> = auto
            .log_messages()
            .iter()
            .map(|m| m.message.clone())
            .collect();
        assert!(
            text.iter()
                .any(|m| m.contains("capsule scene") && m.contains(domain)),
            "resolution {resolution}: {text:?}"
        );
    }
}

#[test]
fn membrane_stiffer_than_the_lattice_fluid_is_an_error_at_initialization() {
    // Resolution 12, steady, u = 0.06: τ = 27.5, M = 30 above its limit 12 (it blows up at
    // step 104 when forced, docs/hard-cases.md). Refused at fmi2ExitInitializationMode with fmi2Error
    // and a message that names M; u = 0 (automatic) then initializes.
    let fmu = open();
    let mut i = fmu.instantiate("stiff", false).unwrap();
    i.set_integer("resolution", 12).unwrap();
    i.set_real("amplitude", 0.0).unwrap(); // steady: the Mach limit u (1 + A) ≤ 0.1 holds
    i.set_real("lattice_velocity", 0.06).unwrap();
    let err = i.initialize(0.0, None).unwrap_err().to_string();
    let logs: Vec<String> = i.log_messages().iter().map(|m| m.message.clone()).collect();
    assert!(
        logs.iter()
            // M = 30.004 here (docs/hard-cases.md), shown with two decimals.
            .any(|m| m.contains("membrane–lattice stiffness M") && m.contains("= 30.00 ")),
        "{err} / {logs:?}"
    );
    i.reset().unwrap();
    i.set_integer("resolution", 12).unwrap();
    i.set_real("lattice_velocity", 0.0).unwrap();
    i.initialize(0.0, None).unwrap();
}

#[test]
fn a_pulsatile_run_past_the_peak_stiffness_is_warned_in_the_log() {
    // Resolution 12, A = 2, f* = 0.5, u = 0.025: M (1 + A) = 15.6, above the warning level 12
    // (it blows up at the first forcing peak, docs/hard-cases.md, session 12). It initializes
    // (a warning, not a refusal) and the log carries a Warning that names M (1 + A). The
    // defaults (A = 1, u = 0.02: 6.7) carry none until the amplitude is raised to 4 between
    // two steps (16.7).
    let warnings = |i: &Instance| -> Vec<String> {
        i.log_messages()
            .iter()
            .filter(|m| m.status == Some(fmi2_host::Status::Warning))
            .map(|m| m.message.clone())
            .collect()
    };
    let fmu = open();
    let mut i = fmu.instantiate("peak", true).unwrap();
    i.set_integer("resolution", 12).unwrap();
    i.set_real("amplitude", 2.0).unwrap();
    i.set_real("frequency", 0.5).unwrap();
    i.set_real("lattice_velocity", 0.025).unwrap();
    i.initialize(0.0, None).unwrap();
    let w = warnings(&i);
    assert!(w.iter().any(|m| m.contains("M (1 + A) = 15.6")), "{w:?}");
    let mut calm = fmu.instantiate("calm", true).unwrap();
    calm.set_integer("resolution", 12).unwrap();
    calm.initialize(0.0, None).unwrap();
    assert!(warnings(&calm).is_empty(), "{:?}", warnings(&calm));
    calm.do_step(0.0, 0.002).unwrap();
    calm.set_real("amplitude", 4.0).unwrap();
    calm.do_step(0.002, 0.002).unwrap();
    let w = warnings(&calm);
    assert!(w.iter().any(|m| m.contains("M (1 + A) = 16.7")), "{w:?}");
}

#[test]
fn value_references_and_bad_values() {
    let fmu = open();
    let mut i = fmu.instantiate("values", false).unwrap();
    tiny(&mut i);
    let (a, comp) = (i.api() as *const api::Fmi2Api, i.raw_component());
    // SAFETY: the api outlives these calls (held by `i`).
    let a = unsafe { &*a };
    unsafe {
        // nvr = 0 with NULL arrays is fine.
        assert_eq!((a.fmi2SetReal)(comp, null(), 0, null()), fmi2OK);
        // Unknown value references.
        assert_eq!(
            (a.fmi2SetReal)(comp, [999u32].as_ptr(), 1, [1.0].as_ptr()),
            fmi2Error
        );
    }
    i.reset().unwrap();
    tiny(&mut i);
    for (name, bad) in [
        ("frequency", f64::NAN),
        ("frequency", f64::INFINITY),
        ("frequency", -0.01),
        ("amplitude", 1e6),
        ("Ca", -1.0),
        ("viscosity_ratio", 0.0),
        ("r0_over_R", 0.99),
    ] {
        let err = i.set_real(name, bad).unwrap_err().to_string();
        let logs: Vec<String> = i.log_messages().iter().map(|m| m.message.clone()).collect();
        assert!(
            logs.iter()
                .any(|m| m.contains(name) && m.contains("allowed")),
            "{name} = {bad}: {err} / {logs:?}"
        );
        i.reset().unwrap();
        tiny(&mut i);
    }
    assert!(i.set_integer("resolution", 2).is_err());
    // wall_rule codes 1–4 only.
    assert!(i.set_integer("wall_rule", 0).is_err());
    assert!(i.set_integer("wall_rule", 5).is_err());
    i.reset().unwrap();
    tiny(&mut i);
    i.set_integer("wall_rule", 2).unwrap();
    i.reset().unwrap();
    // kernel codes 1–3 only.
    tiny(&mut i);
    assert!(i.set_integer("kernel", 0).is_err());
    assert!(i.set_integer("kernel", 4).is_err());
    i.reset().unwrap();
    tiny(&mut i);
    i.set_integer("kernel", 2).unwrap();
    i.reset().unwrap();
    // Inputs never set: the XML start values.
    tiny(&mut i);
    i.initialize(0.0, None).unwrap();
    assert_eq!(i.get_real("amplitude").unwrap(), 1.0);
    assert_eq!(i.get_real("frequency").unwrap(), 0.01);
    assert_eq!(i.get_real("migration_time").unwrap(), -1.0);
    assert!(!i.get_boolean("migrated").unwrap());
    // Outputs cannot be set; fixed parameters not after initialization.
    assert!(i.set_real("r_over_R", 0.1).is_err());
    i.reset().unwrap();
    tiny(&mut i);
    i.initialize(0.0, None).unwrap();
    assert!(i.set_real("Ca", 0.5).is_err());
    i.reset().unwrap();
    tiny(&mut i);
    i.initialize(0.0, None).unwrap();
    // Inputs can change mid-run.
    i.set_real("amplitude", 2.0).unwrap();
    assert_eq!(i.do_step(0.0, 0.01).unwrap(), StepOutcome::Completed);
}

#[test]
fn do_step_arguments_are_checked() {
    let fmu = open();
    for (t, h, what) in [
        (0.0, 0.0, "h = 0"),
        (0.0, -0.1, "h < 0"),
        (0.0, f64::NAN, "h NaN"),
        (0.5, 0.1, "wrong communication point"),
        (f64::NAN, 0.1, "t NaN"),
    ] {
        let mut i = started(&fmu, "steps");
        assert!(i.do_step(t, h).is_err(), "{what}");
    }
    // Stop time: a step past it is an error; none defined works.
    let mut i = fmu.instantiate("stop", false).unwrap();
    tiny(&mut i);
    i.initialize(0.0, Some(0.02)).unwrap();
    assert!(i.do_step(0.0, 0.02).is_ok());
    assert!(i.do_step(0.02, 0.01).is_err());
}

#[test]
fn variable_and_noisy_step_sizes_match_a_fixed_step_run() {
    let fmu = open();
    let mut fixed = started(&fmu, "fixed");
    let mut t = 0.0;
    for _ in 0..8 {
        fixed.do_step(t, 0.005).unwrap();
        t += 0.005;
    }
    let mut varied = started(&fmu, "varied");
    let mut t = 0.0;
    for h in [
        0.005000000000000001,
        0.0149999999,
        0.002,
        0.018,
        0.0000000001,
    ] {
        varied.do_step(t, h).unwrap();
        t += h;
    }
    assert!((t - 0.04).abs() < 1e-9);
    assert_eq!(outputs(&mut fixed), outputs(&mut varied));
    assert_eq!(
        fixed.get_integer("lattice_steps").unwrap(),
        varied.get_integer("lattice_steps").unwrap()
    );
}

fn run(i: &mut Instance, t0: f64, steps: usize, h: f64) -> f64 {
    let mut t = t0;
    for _ in 0..steps {
        assert_eq!(i.do_step(t, h).unwrap(), StepOutcome::Completed);
        t += h;
    }
    t
}

#[test]
fn fmu_state_round_trip_in_process_and_serialized() {
    let fmu = open();
    let mut i = started(&fmu, "state");
    let t = run(&mut i, 0.0, 3, 0.01);
    let s = i.get_fmu_state().unwrap();
    let t2 = run(&mut i, t, 3, 0.01);
    let want = outputs(&mut i);
    i.set_fmu_state(&s).unwrap();
    run(&mut i, t, 3, 0.01);
    assert_eq!(outputs(&mut i), want, "get → step → set → step");
    // Serialized, into a fresh instance (after reset) of the same process.
    let bytes = i.serialize_fmu_state(&s).unwrap();
    let mut j = fmu.instantiate("restored", false).unwrap();
    let s2 = j.deserialize_fmu_state(&bytes).unwrap();
    j.set_fmu_state(&s2).unwrap();
    let t3 = run(&mut j, t, 3, 0.01);
    assert_eq!(t3, t2);
    assert_eq!(outputs(&mut j), want, "serialize → deserialize → continue");
    // Corrupted bytes are refused with a reason, never a crash.
    let mut k = fmu.instantiate("garbage", false).unwrap();
    let mut flipped = bytes.clone();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0x55;
    for (what, b) in [
        ("truncated", bytes[..bytes.len() - 7].to_vec()),
        ("garbage", b"not a state at all, just bytes".to_vec()),
        ("empty", Vec::new()),
        ("flipped", flipped),
    ] {
        assert!(k.deserialize_fmu_state(&b).is_err(), "{what}");
        k.reset().unwrap();
    }
    // A state of another FMU (the test FMU) is refused by GUID.
    let other = Fmu::open(test_fmu()).unwrap();
    let mut o = other.instantiate("other", false).unwrap();
    o.initialize(0.0, None).unwrap();
    let os = o.get_fmu_state().unwrap();
    let ob = o.serialize_fmu_state(&os).unwrap();
    assert!(k.deserialize_fmu_state(&ob).is_err());
    let logs: Vec<String> = k.log_messages().iter().map(|m| m.message.clone()).collect();
    assert!(logs.iter().any(|m| m.contains("another FMU")), "{logs:?}");
}

/// The second process of `fmu_state_continues_in_another_process`: reads a state file,
/// continues 3 steps, prints the outputs' bits.
#[test]
#[ignore = "run by fmu_state_continues_in_another_process as a child process"]
fn child_continue_from_state_file() {
    let Ok(path) = std::env::var("CAPSIM_STATE_FILE") else {
        return;
    };
    let bytes = std::fs::read(&path).unwrap();
    let fmu = open();
    let mut i = fmu.instantiate("child", false).unwrap();
    let s = i.deserialize_fmu_state(&bytes).unwrap();
    i.set_fmu_state(&s).unwrap();
    let t: f64 = std::env::var("CAPSIM_STATE_TIME").unwrap().parse().unwrap();
    run(&mut i, t, 3, 0.01);
    println!("OUTPUTS {:?}", outputs(&mut i));
}

#[test]
fn fmu_state_continues_in_another_process() {
    let fmu = open();
    let mut i = started(&fmu, "parent");
    let t = run(&mut i, 0.0, 2, 0.01);
    let s = i.get_fmu_state().unwrap();
    let bytes = i.serialize_fmu_state(&s).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("state.bin");
    std::fs::write(&file, &bytes).unwrap();
    run(&mut i, t, 3, 0.01);
    let want = format!("OUTPUTS {:?}", outputs(&mut i));
    let out = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--ignored",
            "--exact",
            "child_continue_from_state_file",
            "--nocapture",
        ])
        .env("CAPSIM_STATE_FILE", &file)
        .env("CAPSIM_STATE_TIME", format!("{t:?}"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains(&want),
        "child printed:\n{text}\nwanted {want}"
    );
}

#[test]
fn interleaved_instances_equal_separate_runs_and_threads_may_hop() {
    let fmu = open();
    let setup = |name: &str, a: f64| {
        let mut i = fmu.instantiate(name, false).unwrap();
        tiny(&mut i);
        i.set_real("amplitude", a).unwrap();
        i.set_real("frequency", 2.0).unwrap();
        i.initialize(0.0, None).unwrap();
        i
    };
    let (mut x, mut y) = (setup("x", 0.0), setup("y", 2.0));
    let mut t = 0.0;
    for _ in 0..4 {
        x.do_step(t, 0.01).unwrap();
        y.do_step(t, 0.01).unwrap();
        t += 0.01;
    }
    let (ox, oy) = (outputs(&mut x), outputs(&mut y));
    assert_ne!(ox, oy, "different inputs give different outputs");
    let mut sx = setup("sx", 0.0);
    run(&mut sx, 0.0, 4, 0.01);
    assert_eq!(outputs(&mut sx), ox);
    // Instantiate here, step on thread B, free on thread C; and one per thread at once.
    let mut hop = setup("hop", 2.0);
    let hop = std::thread::spawn(move || {
        run(&mut hop, 0.0, 4, 0.01);
        hop
    })
    .join()
    .unwrap();
    let got = std::thread::spawn(move || {
        let mut hop = hop;
        let o = outputs(&mut hop);
        drop(hop);
        o
    })
    .join()
    .unwrap();
    assert_eq!(got, oy);
    let fmu2 = open();
    std::thread::scope(|s| {
        let hs: Vec<_> = [0.0, 2.0]
            .into_iter()
            .map(|a| {
                let fmu2 = &fmu2;
                s.spawn(move || {
                    let mut i = fmu2.instantiate("par", false).unwrap();
                    tiny(&mut i);
                    i.set_real("amplitude", a).unwrap();
                    i.set_real("frequency", 2.0).unwrap();
                    i.initialize(0.0, None).unwrap();
                    run(&mut i, 0.0, 4, 0.01);
                    outputs(&mut i)
                })
            })
            .collect();
        let r: Vec<Vec<u64>> = hs.into_iter().map(|h| h.join().unwrap()).collect();
        assert_eq!(r[0], ox);
        assert_eq!(r[1], oy);
    });
}

#[test]
fn reset_gives_a_bit_identical_rerun() {
    let fmu = open();
    let mut i = started(&fmu, "reset");
    i.set_real("amplitude", 3.0).unwrap();
    run(&mut i, 0.0, 4, 0.01);
    let first = outputs(&mut i);
    i.reset().unwrap();
    tiny(&mut i);
    i.initialize(0.0, None).unwrap();
    i.set_real("amplitude", 3.0).unwrap();
    run(&mut i, 0.0, 4, 0.01);
    assert_eq!(outputs(&mut i), first);
}

#[test]
fn solver_failure_is_discard_with_terminated_and_last_successful_time() {
    let fmu = open();
    let mut i = started(&fmu, "fail");
    let t = run(&mut i, 0.0, 2, 0.01);
    // u·(1 + A) above the Mach limit: the step is refused by the model.
    i.set_real("amplitude", 9.0).unwrap();
    match i.do_step(t, 0.01).unwrap() {
        StepOutcome::Discarded {
            terminated,
            last_successful_time,
        } => {
            assert!(terminated);
            assert_eq!(last_successful_time, Some(t));
        }
        other => panic!("expected Discard, got {other:?}"),
    }
    let logs: Vec<String> = i.log_messages().iter().map(|m| m.message.clone()).collect();
    assert!(logs.iter().any(|m| m.contains("Mach")), "{logs:?}");
    // After the failure: outputs readable and finite, terminate allowed, stepping refused.
    assert!(i.get_real("r_over_R").unwrap().is_finite());
    i.terminate().unwrap();
    assert!(i.do_step(t, 0.01).is_err());
}

#[test]
fn capsule_at_the_wall_stops_with_discard_and_advice() {
    // The paper's start (r0/R = 0.55) at a coarse resolution: the membrane reaches the wall.
    let fmu = open();
    let mut i = fmu.instantiate("wall", false).unwrap();
    i.set_integer("resolution", 8).unwrap();
    i.set_real("length_over_a0", 4.0).unwrap();
    i.set_real("r0_over_R", 0.55).unwrap();
    i.initialize(0.0, None).unwrap();
    let mut t = 0.0;
    let mut outcome = StepOutcome::Completed;
    while t < 5.0 && outcome == StepOutcome::Completed {
        outcome = i.do_step(t, 0.05).unwrap();
        t += 0.05;
    }
    assert!(
        matches!(
            outcome,
            StepOutcome::Discarded {
                terminated: true,
                ..
            }
        ),
        "expected a stop at the wall before γ̇m t = 5, got {outcome:?} at {t}"
    );
    let logs: Vec<String> = i.log_messages().iter().map(|m| m.message.clone()).collect();
    assert!(logs.iter().any(|m| m.contains("wall")), "{logs:?}");
    // The advice names the remedy and the FMU parameter that selects it.
    assert!(logs.iter().any(|m| m.contains("wall_rule = 2")), "{logs:?}");
}
