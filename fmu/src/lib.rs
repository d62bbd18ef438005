//! capsim as an FMI 2.0 co-simulation FMU (modelIdentifier `capsim`).
//!
//! The model is the coupled capsule-in-tube scene of `capsim-capsule` (Takeishi & Rosti):
//! inputs are the pulsation amplitude A = ∇p_amp/∇p0 and frequency f* = f/γ̇m, outputs the
//! capsule's radial position r/R and Taylor deformation D12. Time is dimensionless, γ̇m t
//! (γ̇m = the mean wall shear rate of the steady flow), declared as the unit `gamma_m_t`.
//!
//! One table, [`VARIABLES`], drives the get/set dispatch (through `fmi2-export`) and the
//! generated modelDescription.xml ([`model_description`]). The default parameters are the
//! coarse default scene (`scenes/default.toml`), except that the inputs start at the
//! issue's A = 1, f* = 0.01.
//!
//! Threads: `threads = 1` (the default) runs everything on the calling thread and never
//! spawns one; fmpy-style hosts that load a fresh copy of the library for every run survive
//! thousands of runs. `threads > 1` gives the instance its own worker pool; each loaded copy
//! of the library that starts threads uses up one of the process's TLS keys, so such a
//! process survives about a thousand reloads (docs/fmu.md).
#![warn(missing_docs)]

use capsim_capsule::{CapsuleInTube, CapsuleParams, CapsuleState, Integrator, Preset};
use fmi2_export::{
    Causality::{Input, Output, Parameter},
    DefaultExperiment, Fmi2Model, Log, ModelInfo, Unit, Values,
    Variability::{Continuous, Discrete, Fixed},
    Variable,
};
use serde::{Deserialize, Serialize};

/// The GUID compiled in by build.rs (a hash of the sources).
pub const GUID: &str = env!("CAPSIM_FMU_GUID");

/// Value references (per base type).
pub mod vr {
    /// Real: pulsation amplitude A (input).
    pub const AMPLITUDE: u32 = 0;
    /// Real: pulsation frequency f* (input).
    pub const FREQUENCY: u32 = 1;
    /// Real: r/R (output).
    pub const R_OVER_R: u32 = 2;
    /// Real: D12 (output).
    pub const D12: u32 = 3;
    /// Real: x/R (output).
    pub const X_OVER_R: u32 = 4;
    /// Real: y/R (output).
    pub const Y_OVER_R: u32 = 5;
    /// Real: z/R (output).
    pub const Z_OVER_R: u32 = 6;
    /// Real: volume error (output).
    pub const VOLUME_ERROR: u32 = 7;
    /// Real: area error (output).
    pub const AREA_ERROR: u32 = 8;
    /// Real: migration time (output).
    pub const MIGRATION_TIME: u32 = 9;
    /// Real: Ca.
    pub const CA: u32 = 20;
    /// Real: λ.
    pub const VISCOSITY_RATIO: u32 = 21;
    /// Real: a0/R.
    pub const CONFINEMENT: u32 = 22;
    /// Real: Re.
    pub const RE: u32 = 23;
    /// Real: r0/R.
    pub const R0_OVER_R: u32 = 24;
    /// Real: Skalak C.
    pub const SKALAK_C: u32 = 25;
    /// Real: bending modulus.
    pub const BENDING: u32 = 26;
    /// Real: L/a0.
    pub const LENGTH_OVER_A0: u32 = 27;
    /// Real: migration threshold.
    pub const MIGRATION_THRESHOLD: u32 = 28;
    /// Real: lattice velocity.
    pub const LATTICE_VELOCITY: u32 = 29;
    /// Integer: resolution.
    pub const RESOLUTION: u32 = 0;
    /// Integer: threads.
    pub const THREADS: u32 = 1;
    /// Integer: mesh level.
    pub const MESH_LEVEL: u32 = 2;
    /// Integer: lattice steps (output).
    pub const LATTICE_STEPS: u32 = 3;
    /// Integer: indicator interval.
    pub const INDICATOR_INTERVAL: u32 = 4;
    /// Integer: accuracy preset.
    pub const PRESET: u32 = 5;
    /// Integer: wall rule of the lattice (1 bouzidi, 2 halfway, 3 cli, 4 cli-plain).
    pub const WALL_RULE: u32 = 6;
    /// Integer: immersed-boundary kernel (1 peskin4, 2 roma3, 3 hat2).
    pub const KERNEL: u32 = 7;
    /// Integer: symmetry (0 auto, 1 whole tube, 2 mirrored half).
    pub const SYMMETRY: u32 = 8;
    /// Boolean: migrated (output).
    pub const MIGRATED: u32 = 0;
    /// Boolean: f64 populations.
    pub const DOUBLE_PRECISION: u32 = 1;
    /// Boolean: RK4 on the linearized frozen field (else explicit Euler).
    pub const RK4: u32 = 2;
}

const D: CapsuleParams = default_params();

const fn default_params() -> CapsuleParams {
    // The coarse default scene (scenes/default.toml), written out as a constant.
    CapsuleParams {
        resolution: 12.0,
        confinement: 0.4,
        length_over_a0: 10.0,
        reynolds: 0.2,
        capillary: 1.2,
        viscosity_ratio: 1.0,
        skalak_c: 100.0,
        bending: 7.8e-3,
        r0_over_r: 0.45,
        amplitude: 1.0,
        frequency: 0.01,
        lattice_velocity: 0.02,
        mesh_level: 0,
        migration_threshold: 0.024,
        integrator: Integrator::Rk4Linear,
        kernel: capsim_capsule::Kernel::Peskin4,
        indicator_interval: 10,
        check_interval: 50,
        threads: 1,
        wall_repulsion_range: 1.0,
        wall_repulsion_strength: 10.0,
        collision: capsim_capsule::Collision::Trt { magic: 3.0 / 16.0 },
        wall: capsim_capsule::WallRule::Bouzidi,
        wall_interpolation: capsim_capsule::WallTreatment::WallVelocity,
        symmetry: capsim_capsule::Symmetry::Auto,
        marker_velocity: capsim_capsule::MarkerVelocity::PostStream,
    }
}

/// The variable table (XML order).
pub static VARIABLES: [Variable; 34] = [
    Variable::real("amplitude", vr::AMPLITUDE, Input, Continuous, D.amplitude,
        "Pulsation amplitude A = grad p_amp / grad p0 (dimensionless); may change mid-run, the phase stays continuous")
        .unit("1").range(0.0, 10.0),
    Variable::real("frequency", vr::FREQUENCY, Input, Continuous, D.frequency,
        "Pulsation frequency f* = f / shear rate (dimensionless); may change mid-run, the phase stays continuous")
        .unit("1").range(0.0, 100.0),
    Variable::real("r_over_R", vr::R_OVER_R, Output, Continuous, D.r0_over_r,
        "Radial position of the capsule centroid over the tube radius, r/R").unit("1"),
    Variable::real("D12", vr::D12, Output, Continuous, 0.0,
        "Taylor deformation D12 = (a1 - a3)/(a1 + a3) of the inertia ellipsoid").unit("1"),
    Variable::real("x_over_R", vr::X_OVER_R, Output, Continuous, D.r0_over_r,
        "Centroid x relative to the tube axis, over R").unit("1"),
    Variable::real("y_over_R", vr::Y_OVER_R, Output, Continuous, 0.0,
        "Centroid y relative to the tube axis, over R").unit("1"),
    Variable::real("z_over_R", vr::Z_OVER_R, Output, Continuous, 0.0,
        "Centroid z along the axis (unwrapped), over R").unit("1"),
    Variable::real("volume_error", vr::VOLUME_ERROR, Output, Continuous, 0.0,
        "Relative capsule volume error (V - V0)/V0").unit("1"),
    Variable::real("area_error", vr::AREA_ERROR, Output, Continuous, 0.0,
        "Relative membrane area change (A - A0)/A0").unit("1"),
    Variable::real("migration_time", vr::MIGRATION_TIME, Output, Discrete, -1.0,
        "Migration time T*: first time r/R falls to migration_threshold, interpolated between lattice steps (gamma_m t); -1 before")
        .unit("gamma_m_t"),
    Variable::real("Ca", vr::CA, Parameter, Fixed, D.capillary,
        "Capillary number Ca = mu0 shear_rate a0 / Gs").unit("1").range(1e-4, 1e3),
    Variable::real("viscosity_ratio", vr::VISCOSITY_RATIO, Parameter, Fixed, D.viscosity_ratio,
        "Viscosity ratio lambda = mu_inside / mu_outside (1: no indicator field, uniform tau)")
        .unit("1").range(0.01, 100.0),
    Variable::real("confinement", vr::CONFINEMENT, Parameter, Fixed, D.confinement,
        "Confinement a0/R (capsule radius over tube radius)").unit("1").range(0.05, 0.8),
    Variable::real("Re", vr::RE, Parameter, Fixed, D.reynolds,
        "Reynolds number Re = rho D Vmax / mu0").unit("1").range(1e-3, 50.0),
    Variable::real("r0_over_R", vr::R0_OVER_R, Parameter, Fixed, D.r0_over_r,
        "Initial radial position r0/R of the capsule centre (must leave the capsule inside the tube)")
        .unit("1").range(0.0, 0.95),
    Variable::real("skalak_C", vr::SKALAK_C, Parameter, Fixed, D.skalak_c,
        "Skalak area-dilatation parameter C").unit("1").range(0.0, 1e4),
    Variable::real("bending", vr::BENDING, Parameter, Fixed, D.bending,
        "Bending modulus kb / (a0^2 Gs) (0: no bending)").unit("1").range(0.0, 10.0),
    Variable::real("length_over_a0", vr::LENGTH_OVER_A0, Parameter, Fixed, D.length_over_a0,
        "Periodic tube length L / a0").unit("1").range(2.0, 100.0),
    Variable::real("migration_threshold", vr::MIGRATION_THRESHOLD, Parameter, Fixed,
        D.migration_threshold, "r/R below which the capsule counts as migrated")
        .unit("1").range(1e-4, 0.5),
    Variable::real("lattice_velocity", vr::LATTICE_VELOCITY, Parameter, Fixed, D.lattice_velocity,
        "Lattice velocity u = Vmax (lattice units; 0 = automatic choice under the Mach, stiffness and tau limits)")
        .unit("1").range(0.0, 0.1),
    Variable::integer("resolution", vr::RESOLUTION, Parameter, Fixed, 12,
        "Lattice nodes per capsule diameter (paper: 32; cost grows as resolution^4)").range(4.0, 64.0),
    Variable::integer("threads", vr::THREADS, Parameter, Fixed, 1,
        "Worker threads of this instance (1: no thread is ever spawned)").range(1.0, 256.0),
    Variable::integer("mesh_level", vr::MESH_LEVEL, Parameter, Fixed, 0,
        "Icosphere level of the membrane mesh (0: from the resolution, edge about one lattice spacing)")
        .range(0.0, 6.0),
    Variable::integer("lattice_steps", vr::LATTICE_STEPS, Output, Discrete, 0,
        "Lattice time steps taken"),
    Variable::integer("indicator_interval", vr::INDICATOR_INTERVAL, Parameter, Fixed, 10,
        "Steps between updates of the inside/outside indicator (viscosity_ratio != 1 only)")
        .range(1.0, 1000.0),
    Variable::integer("preset", vr::PRESET, Parameter, Fixed, 0,
        "Accuracy preset: 0 = custom (the parameters as set), 1 = fast (resolution 8, Euler), 2 = balanced (resolution 12, RK4: the defaults), 3 = fine (resolution 16, RK4, u = 0.01); a preset overrides resolution, lattice_velocity, rk4 and double_precision (docs/accuracy.md gives each one's error and cost)")
        .range(0.0, 3.0),
    Variable::integer("wall_rule", vr::WALL_RULE, Parameter, Fixed, 1,
        "Tube-wall rule of the lattice: 1 = bouzidi (interpolated bounce-back, the default), 2 = halfway bounce-back (robust when the membrane comes within about 2 lattice spacings of the wall: the paper's start r0/R = 0.55 needs it, with lattice_velocity <= 0.01 at resolution 12), 3 = cli, 4 = cli-plain (docs/fluid.md, docs/coupling.md)")
        .range(1.0, 4.0),
    Variable::integer("kernel", vr::KERNEL, Parameter, Fixed, 1,
        "Immersed-boundary kernel: 1 = Peskin 4-point (the paper's, the default), 2 = Roma 3-point (at resolution 12 it gives the near-axis lift rate of Peskin's at resolution 24, and T* = 12.85 at lattice_velocity = 0.01 against 10.80: docs/accuracy.md), 3 = 2-point hat (blows up in the default scene); presets keep it")
        .range(1.0, 3.0),
    Variable::integer("symmetry", vr::SYMMETRY, Parameter, Fixed, 0,
        "Lattice domain: 0 = automatic (the half tube with a mirror plane through the axis and the capsule centre wherever the axis lies on a lattice row, i.e. an integer radius: resolutions that are multiples of 4 at a0/R = 0.4; else the whole tube), 1 = the whole tube, 2 = the mirrored half (an error if the axis lies between rows). The half gives the whole tube's values to round-off (r/R within 2e-10 in f32) at about 0.6 of the cost (docs/performance.md)")
        .range(0.0, 2.0),
    Variable::boolean("migrated", vr::MIGRATED, Output, Discrete, false,
        "True once r/R has fallen to migration_threshold"),
    Variable::boolean("double_precision", vr::DOUBLE_PRECISION, Parameter, Fixed, false,
        "f64 lattice populations (default f32, storing f - w)"),
    Variable::boolean("rk4", vr::RK4, Parameter, Fixed, true,
        "Membrane nodes advanced with the paper's RK4 (on the frozen field linearized about each node: T* within 4e-6 of four-stage interpolation); false: explicit Euler (T* -0.6 %)"),
    Variable::real("gamma_t", 30, Output, Continuous, 0.0,
        "Model time reached, gamma_m t (equals the communication point up to one lattice step)")
        .unit("gamma_m_t"),
    Variable::real("lattice_time_step", 31, Output, Discrete, 0.0,
        "One lattice time step in gamma_m t (the resolution of the model's clock)")
        .unit("gamma_m_t"),
];

/// Value reference of `gamma_t` (Real output).
const VR_GAMMA_T: u32 = 30;
/// Value reference of `lattice_time_step` (Real output).
const VR_DT: u32 = 31;

static UNITS: [Unit; 2] = [
    Unit {
        name: "1",
        description: "dimensionless",
    },
    Unit {
        name: "gamma_m_t",
        description: "dimensionless time: time times the mean wall shear rate of the steady flow",
    },
];

/// The model description.
pub static INFO: ModelInfo = ModelInfo {
    model_name: "capsim",
    model_identifier: "capsim",
    guid: GUID,
    description: "Elastic capsule (model red blood cell) in a pulsatile tube flow: D3Q19 lattice Boltzmann, immersed boundary, Skalak membrane with bending (Takeishi & Rosti). Time is gamma_m t.",
    version: env!("CARGO_PKG_VERSION"),
    generation_tool: concat!("capsim ", env!("CARGO_PKG_VERSION"), " (fmi2-export)"),
    units: &UNITS,
    log_categories: &fmi2_export::STANDARD_LOG_CATEGORIES,
    default_experiment: DefaultExperiment {
        start_time: 0.0,
        stop_time: 10.0,
        step_size: 0.05,
    },
    variables: &VARIABLES,
};

/// modelDescription.xml of this FMU.
pub fn model_description(generation_date: &str) -> String {
    fmi2_export::vars::model_description(&INFO, generation_date)
}

/// The simulation, in the precision chosen by `double_precision`.
pub enum Sim {
    /// f32 populations.
    F32(CapsuleInTube<f32>),
    /// f64 populations.
    F64(CapsuleInTube<f64>),
}

/// The saved state of [`Sim`].
#[derive(Clone, Serialize, Deserialize)]
pub enum SimState {
    /// f32.
    F32(CapsuleState<f32>),
    /// f64.
    F64(CapsuleState<f64>),
}

macro_rules! on_sim {
    ($s:expr, $v:ident => $e:expr) => {
        match $s {
            Sim::F32($v) => $e,
            Sim::F64($v) => $e,
        }
    };
}

/// The FMU model.
pub struct Capsim {
    sim: Sim,
    /// (A, f*) in force now.
    pulsation: (f64, f64),
}

/// The preset chosen by the `preset` parameter (None: custom).
pub fn preset_of(values: &Values) -> Option<Preset> {
    match values.integer(vr::PRESET) {
        1 => Some(Preset::Fast),
        2 => Some(Preset::Balanced),
        3 => Some(Preset::Fine),
        _ => None,
    }
}

/// Whether the populations are f64 (the `double_precision` parameter or the preset's).
pub fn double_precision(values: &Values) -> bool {
    match preset_of(values) {
        Some(p) => p.settings().double_precision,
        None => values.boolean(vr::DOUBLE_PRECISION),
    }
}

/// The scene parameters from the variable values.
pub fn params_from(values: &Values) -> CapsuleParams {
    let p = custom_params(values);
    match preset_of(values) {
        Some(preset) => preset.apply(p),
        None => p,
    }
}

/// The lattice wall rule for the `wall_rule` parameter (its range, 1–4, is checked by the
/// export layer before a value is accepted; anything else maps to the default).
pub fn wall_rule_of(code: i32) -> capsim_capsule::WallRule {
    use capsim_capsule::WallRule;
    match code {
        2 => WallRule::Halfway,
        3 => WallRule::Cli,
        4 => WallRule::CliPlain,
        _ => WallRule::Bouzidi,
    }
}

/// The immersed-boundary kernel for the `kernel` parameter (its range, 1–3, is checked by
/// the export layer before a value is accepted; anything else maps to the default).
pub fn kernel_of(code: i32) -> capsim_capsule::Kernel {
    use capsim_capsule::Kernel;
    match code {
        2 => Kernel::Roma3,
        3 => Kernel::Hat2,
        _ => Kernel::Peskin4,
    }
}

/// The lattice domain for the `symmetry` parameter (its range, 0–2, is checked by the
/// export layer before a value is accepted; anything else maps to the default).
pub fn symmetry_of(code: i32) -> capsim_capsule::Symmetry {
    use capsim_capsule::Symmetry;
    match code {
        1 => Symmetry::None,
        2 => Symmetry::MirrorY,
        _ => Symmetry::Auto,
    }
}

fn custom_params(values: &Values) -> CapsuleParams {
    CapsuleParams {
        resolution: values.integer(vr::RESOLUTION) as f64,
        confinement: values.real(vr::CONFINEMENT),
        length_over_a0: values.real(vr::LENGTH_OVER_A0),
        reynolds: values.real(vr::RE),
        capillary: values.real(vr::CA),
        viscosity_ratio: values.real(vr::VISCOSITY_RATIO),
        skalak_c: values.real(vr::SKALAK_C),
        bending: values.real(vr::BENDING),
        r0_over_r: values.real(vr::R0_OVER_R),
        amplitude: values.real(vr::AMPLITUDE),
        frequency: values.real(vr::FREQUENCY),
        lattice_velocity: values.real(vr::LATTICE_VELOCITY),
        mesh_level: values.integer(vr::MESH_LEVEL) as u32,
        migration_threshold: values.real(vr::MIGRATION_THRESHOLD),
        integrator: if values.boolean(vr::RK4) {
            Integrator::Rk4Linear
        } else {
            Integrator::Euler
        },
        indicator_interval: values.integer(vr::INDICATOR_INTERVAL) as u32,
        threads: values.integer(vr::THREADS).max(1) as usize,
        wall: wall_rule_of(values.integer(vr::WALL_RULE)),
        kernel: kernel_of(values.integer(vr::KERNEL)),
        symmetry: symmetry_of(values.integer(vr::SYMMETRY)),
        ..D
    }
}

impl Capsim {
    fn write_outputs(&mut self, values: &mut Values) -> Result<(), String> {
        let (obs, steps, mig, dt) = on_sim!(&mut self.sim, s => {
            let o = s.observe().map_err(|e| e.to_string())?;
            (o, s.steps(), s.migration_time(), s.units().steps_to_gamma_t(1.0))
        });
        values.set_real(vr::R_OVER_R, obs.r_over_r);
        values.set_real(vr::D12, obs.d12);
        values.set_real(vr::X_OVER_R, obs.centroid_over_r[0]);
        values.set_real(vr::Y_OVER_R, obs.centroid_over_r[1]);
        values.set_real(vr::Z_OVER_R, obs.centroid_over_r[2]);
        values.set_real(vr::VOLUME_ERROR, obs.volume_error);
        values.set_real(vr::AREA_ERROR, obs.area_error);
        values.set_real(vr::MIGRATION_TIME, mig.unwrap_or(-1.0));
        values.set_boolean(vr::MIGRATED, mig.is_some());
        values.set_integer(vr::LATTICE_STEPS, steps.min(i32::MAX as u64) as i32);
        values.set_real(VR_GAMMA_T, obs.gamma_t);
        values.set_real(VR_DT, dt);
        Ok(())
    }

    fn build(values: &Values, log: &Log) -> Result<Sim, String> {
        let mut p = params_from(values);
        if p.lattice_velocity == 0.0 {
            let c = capsim_capsule::choose_lattice_velocity(&p).map_err(|e| e.to_string())?;
            log.info(&format!(
                "lattice velocity chosen automatically: u = {:.5} (limited by {})",
                c.lattice_velocity, c.limited_by
            ));
            p.lattice_velocity = c.lattice_velocity;
        }
        let sim = if double_precision(values) {
            Sim::F64(CapsuleInTube::new(p).map_err(|e| e.to_string())?)
        } else {
            Sim::F32(CapsuleInTube::new(p).map_err(|e| e.to_string())?)
        };
        on_sim!(&sim, s => {
            let u = s.units();
            log.info(&format!(
                "capsule scene: resolution {}, R = {:.2}, tau = {:.4}, u = {:.5}, one lattice step = {:.3e} gamma_m t, {} fluid nodes on {}, {} membrane nodes, {} thread(s)",
                p.resolution, u.radius, u.tau, p.lattice_velocity,
                u.steps_to_gamma_t(1.0), s.fluid_nodes(),
                if s.fluid().geometry().mirror_y.is_some() {
                    "the half tube (mirror plane through the axis; parameter symmetry)"
                } else {
                    "the whole tube"
                },
                s.positions().len(), p.threads
            ));
            if let Some(w) = s.stability_warning() {
                log.warning(&w);
            }
        });
        Ok(sim)
    }
}

impl Fmi2Model for Capsim {
    type State = (SimState, (f64, f64));

    fn info() -> &'static ModelInfo {
        &INFO
    }

    fn initial_outputs(values: &mut Values) {
        let r0 = values.real(vr::R0_OVER_R);
        values.set_real(vr::R_OVER_R, r0);
        values.set_real(vr::X_OVER_R, r0);
        values.set_real(vr::Y_OVER_R, 0.0);
        values.set_real(
            vr::Z_OVER_R,
            0.5 * values.real(vr::LENGTH_OVER_A0) * values.real(vr::CONFINEMENT),
        );
        values.set_real(vr::D12, 0.0);
        values.set_real(vr::VOLUME_ERROR, 0.0);
        values.set_real(vr::AREA_ERROR, 0.0);
        values.set_real(vr::MIGRATION_TIME, -1.0);
        values.set_boolean(vr::MIGRATED, false);
        values.set_integer(vr::LATTICE_STEPS, 0);
        values.set_real(VR_GAMMA_T, 0.0);
    }

    fn new(values: &mut Values, log: &Log) -> Result<Self, String> {
        let sim = Self::build(values, log)?;
        let mut m = Self {
            sim,
            pulsation: (values.real(vr::AMPLITUDE), values.real(vr::FREQUENCY)),
        };
        m.write_outputs(values)?;
        Ok(m)
    }

    fn do_step(&mut self, values: &mut Values, t: f64, h: f64, log: &Log) -> Result<(), String> {
        let pulsation = (values.real(vr::AMPLITUDE), values.real(vr::FREQUENCY));
        if pulsation != self.pulsation {
            on_sim!(&mut self.sim, s => s.set_pulsation(pulsation.0, pulsation.1))
                .map_err(|e| e.to_string())?;
            let amplitude_changed = pulsation.0 != self.pulsation.0;
            self.pulsation = pulsation;
            // A new amplitude may bring the run into the range where pulsatile runs blew up
            // at a forcing peak (a warning: such runs also ran). A new frequency alone does
            // not change M (1 + A).
            if amplitude_changed {
                if let Some(w) = on_sim!(&self.sim, s => s.stability_warning()) {
                    log.warning(&w);
                }
            }
        }
        on_sim!(&mut self.sim, s => {
            // The lattice clock: the step count that reaches t + h (rounded), so that any
            // sequence of communication steps lands on the same lattice steps.
            let target = s.units().gamma_t_to_steps(t + h).round().max(0.0) as u64;
            s.advance(target.saturating_sub(s.steps()))
                .map_err(|e| e.to_string())?;
        });
        self.write_outputs(values)
    }

    fn save(&self) -> Self::State {
        let s = match &self.sim {
            Sim::F32(s) => SimState::F32(s.save_state()),
            Sim::F64(s) => SimState::F64(s.save_state()),
        };
        (s, self.pulsation)
    }

    fn restore(&mut self, state: &Self::State, _values: &Values) -> Result<(), String> {
        match (&mut self.sim, &state.0) {
            (Sim::F32(s), SimState::F32(st)) => s.restore_state(st).map_err(|e| e.to_string())?,
            (Sim::F64(s), SimState::F64(st)) => s.restore_state(st).map_err(|e| e.to_string())?,
            _ => return Err("the saved state has another precision".into()),
        }
        self.pulsation = state.1;
        Ok(())
    }

    fn from_state(state: &Self::State, values: &Values, _log: &Log) -> Result<Self, String> {
        let threads = values.integer(vr::THREADS).max(1) as usize;
        let sim = match &state.0 {
            SimState::F32(st) => {
                Sim::F32(CapsuleInTube::from_state(st, threads).map_err(|e| e.to_string())?)
            }
            SimState::F64(st) => {
                Sim::F64(CapsuleInTube::from_state(st, threads).map_err(|e| e.to_string())?)
            }
        };
        Ok(Self {
            sim,
            pulsation: state.1,
        })
    }
}

fmi2_export::export_fmi2!(Capsim);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_is_consistent_and_matches_the_default_scene() {
        assert_eq!(INFO.problems(), Vec::<String>::new());
        let p = params_from(&Values::start(&INFO));
        assert_eq!(p, D);
        assert_eq!(p.resolution, 12.0);
        // The balanced preset is the default settings.
        let mut v = Values::start(&INFO);
        v.set_integer(vr::PRESET, 2);
        assert_eq!(params_from(&v), D);
        v.set_integer(vr::PRESET, 1);
        assert_eq!(params_from(&v).resolution, 8.0);
        assert_eq!(params_from(&v).integrator, Integrator::Euler);
    }

    #[test]
    fn const_defaults_are_the_capsule_defaults_with_the_fmu_start() {
        // D is a const copy (the static table needs const starts): it may differ from
        // CapsuleParams::default() only in the FMU's documented starts.
        assert_eq!(
            D,
            CapsuleParams {
                r0_over_r: 0.45,
                amplitude: 1.0,
                frequency: 0.01,
                lattice_velocity: 0.02,
                ..CapsuleParams::default()
            }
        );
    }

    #[test]
    fn guid_is_a_braced_uuid() {
        assert_eq!(GUID.len(), 38, "{GUID}");
        assert!(GUID.starts_with('{') && GUID.ends_with('}'));
    }
}
