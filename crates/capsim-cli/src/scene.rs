//! Scene files: one validated, documented parameter set per run, parsed from TOML with
//! unknown keys refused.
//!
//! A scene is a table of sections. Today there is one kind, `tube` (the pulsatile tube
//! of Takeishi & Rosti without a capsule); the coupled capsule (issue 3) adds an optional
//! `[capsule]` section and a `shear` kind. A scene without a capsule pays nothing for it:
//! the driver builds only what the scene names.
//!
//! ```toml
//! kind = "tube"
//! [tube]      # confinement = a0/R, length = L/a0, axis_offset
//! [flow]      # reynolds, amplitude A, frequency f* = f/γ̇m, initial
//! [numerics]  # resolution, lattice_velocity, precision, collision, magic, wall, threads
//! [run]       # end_time and output_interval in γ̇m t, check_interval in steps
//! ```
//!
//! Defaults are the paper's values (a0/R = 0.4, L = 10 a0, Re = 0.2, A = 1, f* = 0.01,
//! 32 nodes per capsule diameter); every key is documented in `docs/user-guide.md`.

use capsim_lattice::{Collision, WallRule};
use capsim_units::{TubeUnits, TubeUnitsInput, UnitsError, MACH_LIMIT_U, MAX_TAU, MIN_TUBE_RADIUS};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The built-in default scene (the same file as `scenes/default.toml`).
pub const DEFAULT_SCENE: &str = include_str!("../../../scenes/default.toml");

/// Fewest lattice steps per forcing period: below this the sinusoid is not resolved in
/// time (the phase advances more than 18° per step).
pub const MIN_STEPS_PER_PERIOD: f64 = 20.0;

/// A scene that cannot be read or cannot work, naming the key and the allowed range.
#[derive(Debug, Error)]
pub enum SceneError {
    /// The file is not valid TOML or has an unknown / mistyped key.
    #[error("scene {origin}: {message}")]
    Parse {
        /// File name or "built-in default".
        origin: String,
        /// The parser's message (it names the key and the line).
        message: String,
    },
    /// A value outside its allowed range.
    #[error("{key} = {value} is out of range: allowed {allowed}")]
    OutOfRange {
        /// Dotted key as written in the scene, e.g. `flow.reynolds`.
        key: &'static str,
        /// Offending value.
        value: f64,
        /// Allowed range in words.
        allowed: String,
    },
    /// A combination of values that cannot work.
    #[error("{key} = {value}: {message}")]
    Constraint {
        /// Dotted key to change.
        key: &'static str,
        /// Its value.
        value: f64,
        /// What is wrong and what to change.
        message: String,
    },
}

/// Scene kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum SceneKind {
    /// Pressure-driven (optionally pulsatile) flow in a periodic circular tube.
    #[default]
    Tube,
    /// One capsule in simple shear between two sliding walls (the validation scene of
    /// Ramanujan & Pozrikidis 1998); its parameters are in `[shear]`.
    Shear,
}

/// `[shear]`: the simple-shear validation scene (capsim-capsule's `ShearRun`), lattice
/// units. Defaults: `ShearRun::validation(8, 0.15)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShearSection {
    /// Capsule radius a (Δx). Range [3, 40].
    pub radius: f64,
    /// Capillary number µ γ̇ a / Gs. Range (0, 10].
    pub capillary: f64,
    /// `"neo-hookean"` (the reference data's law) or `"skalak"`.
    pub law: ShearLaw,
    /// Skalak C (with `law = "skalak"`). Range [0, 1e4].
    pub skalak_c: f64,
    /// Channel width H over a. Range [3, 40].
    pub width_over_a: f64,
    /// Periodic length in y and z over a. Range [3, 40].
    pub length_over_a: f64,
    /// Wall speed U (lattice units); γ̇ = 2U/H. Range (0, 0.1].
    pub wall_speed: f64,
    /// Relaxation time τ. Range (0.5, 100].
    pub tau: f64,
    /// Run length γ̇ t. Range (0, 100].
    pub end_strain: f64,
    /// Steady D12 = mean over the last `average_strain` of γ̇ t. Range (0, end_strain].
    pub average_strain: f64,
}

/// Membrane law of the shear scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ShearLaw {
    /// Neo-Hookean.
    NeoHookean,
    /// Skalak with `skalak_c`.
    Skalak,
}

impl Default for ShearSection {
    fn default() -> Self {
        let v = capsim_capsule::shear::ShearRun::validation(8.0, 0.15);
        Self {
            radius: v.radius,
            capillary: v.capillary,
            law: ShearLaw::NeoHookean,
            skalak_c: 1.0,
            width_over_a: v.width_over_a,
            length_over_a: v.length_over_a,
            wall_speed: v.wall_speed,
            tau: v.tau,
            end_strain: v.end_strain,
            average_strain: v.average_strain,
        }
    }
}

impl ShearSection {
    /// Check every value; the run description.
    pub fn run(
        &self,
        threads: usize,
        collision: Collision,
    ) -> Result<capsim_capsule::shear::ShearRun, SceneError> {
        range("shear.radius", self.radius, 3.0, 40.0, Closed)?;
        range("shear.capillary", self.capillary, 0.0, 10.0, Open)?;
        range("shear.skalak_c", self.skalak_c, 0.0, 1e4, Closed)?;
        range("shear.width_over_a", self.width_over_a, 3.0, 40.0, Closed)?;
        range("shear.length_over_a", self.length_over_a, 3.0, 40.0, Closed)?;
        range("shear.wall_speed", self.wall_speed, 0.0, 0.1, Open)?;
        range("shear.tau", self.tau, 0.5, 100.0, Open)?;
        range("shear.end_strain", self.end_strain, 0.0, 100.0, Open)?;
        range(
            "shear.average_strain",
            self.average_strain,
            0.0,
            self.end_strain,
            Open,
        )?;
        Ok(capsim_capsule::shear::ShearRun {
            radius: self.radius,
            width_over_a: self.width_over_a,
            length_over_a: self.length_over_a,
            capillary: self.capillary,
            wall_speed: self.wall_speed,
            tau: self.tau,
            end_strain: self.end_strain,
            average_strain: self.average_strain,
            threads: threads.max(1),
            law: match self.law {
                ShearLaw::NeoHookean => capsim_membrane::Law::NeoHookean,
                ShearLaw::Skalak => capsim_membrane::Law::Skalak { c: self.skalak_c },
            },
            collision,
            marker_velocity: capsim_capsule::MarkerVelocity::default(),
        })
    }
}

/// A whole scene file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Scene kind (`"tube"`).
    #[serde(default)]
    pub kind: SceneKind,
    /// Free-text label recorded in the summary.
    #[serde(default)]
    pub name: String,
    /// Tube geometry.
    #[serde(default)]
    pub tube: TubeSection,
    /// Flow (dimensionless numbers and forcing).
    #[serde(default)]
    pub flow: FlowSection,
    /// Numerical choices.
    #[serde(default)]
    pub numerics: NumericsSection,
    /// Run length and output.
    #[serde(default)]
    pub run: RunSection,
    /// The capsule (absent: fluid-only scene; the fluid pays nothing for it).
    #[serde(default)]
    pub capsule: Option<CapsuleSection>,
    /// `[physical]`: the physical scales used only to label outputs (VTK coordinates in µm,
    /// times in s; `summary.json` → `physical`). Defaults: the paper's 8 µm capsule in
    /// plasma (µ0 = 1.2 mPa s, ρ = 1025 kg/m³). Keys `capsule_diameter_m`,
    /// `viscosity_pa_s`, `density_kg_m3`.
    #[serde(default)]
    pub physical: capsim_units::PhysicalScales,
    /// The shear scene (`kind = "shear"` only).
    #[serde(default)]
    pub shear: Option<ShearSection>,
}

/// `[capsule]`: the membrane and its start (defaults: the paper's values).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CapsuleSection {
    /// Ca = µ0 γ̇m a0 / Gs; paper 1.2. Range [1e-4, 1e3].
    pub capillary: f64,
    /// Viscosity ratio λ = µ1/µ0; paper 1 (λ ≠ 1 switches on the indicator). [0.01, 100].
    pub viscosity_ratio: f64,
    /// Skalak area coefficient C; paper 100. [0, 1e4].
    pub skalak_c: f64,
    /// Bending modulus kc/(a0² Gs); paper 7.8e-3 (0 = no bending, skipped). [0, 10].
    pub bending: f64,
    /// Initial radial position r0/R; paper 0.55. [0, 1 − a0/R).
    pub r0_over_r: f64,
    /// Icosphere level (0 = from the resolution).
    pub mesh_level: u32,
    /// Migration threshold on r/R; default 0.024 (6 % of a0 at a0/R = 0.4).
    pub migration_threshold: f64,
    /// Interpolation near the wall: "wall-velocity" (default), "renormalize" or "image".
    pub wall_interpolation: capsim_ibm::WallTreatment,
    /// Marker integrator: "rk4-linear" (default: the paper's RK4 on the field linearized
    /// about each marker, one interpolation per step), "rk4" (four interpolations) or "euler".
    pub integrator: capsim_ibm::Integrator,
    /// Which fluid velocity moves the markers: "post-stream" (default: the moments of the
    /// populations after the step) or "collision" (the velocity the step's collision used,
    /// stored by the sweep: a 3–6 % faster step, T* 6.8 % shorter at resolution 12 and
    /// 2.1 % at 16; docs/accuracy.md, "Which velocity moves the markers").
    pub marker_velocity: capsim_capsule::MarkerVelocity,
    /// Immersed-boundary kernel: "peskin4" (default, the paper's), "roma3" or "hat2". Roma's
    /// 3-point kernel at resolution 12 gives the near-axis lift of Peskin's at 24
    /// (docs/accuracy.md, session 7).
    pub kernel: capsim_ibm::Kernel,
    /// Range of the wall repulsion on membrane nodes (Δx; 0 = off).
    pub wall_repulsion_range: f64,
    /// Strength of the wall repulsion (units of Gs·Δx).
    pub wall_repulsion_strength: f64,
    /// Steps between updates of the inside/outside indicator when λ ≠ 1 (≥ 1).
    pub indicator_interval: u32,
}

impl Default for CapsuleSection {
    fn default() -> Self {
        let p = capsim_capsule::CapsuleParams::default();
        Self {
            capillary: p.capillary,
            viscosity_ratio: p.viscosity_ratio,
            skalak_c: p.skalak_c,
            bending: p.bending,
            r0_over_r: p.r0_over_r,
            mesh_level: p.mesh_level,
            migration_threshold: p.migration_threshold,
            integrator: p.integrator,
            marker_velocity: p.marker_velocity,
            kernel: p.kernel,
            wall_interpolation: p.wall_interpolation,
            wall_repulsion_range: p.wall_repulsion_range,
            wall_repulsion_strength: p.wall_repulsion_strength,
            indicator_interval: p.indicator_interval,
        }
    }
}

/// `[tube]`: the geometry in units of the capsule radius a0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TubeSection {
    /// Confinement a0/R (capsule radius over tube radius); paper 0.4. Range (0, 0.95].
    pub confinement: f64,
    /// Periodic tube length L/a0; paper 10. Range [1, 100].
    pub length: f64,
    /// Offset of the tube axis from a lattice node, fractions of Δx, each in [0, 1).
    pub axis_offset: [f64; 2],
}

impl Default for TubeSection {
    fn default() -> Self {
        Self {
            confinement: 0.4,
            length: 10.0,
            axis_offset: [0.0, 0.0],
        }
    }
}

/// Initial state of the fluid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Initial {
    /// At rest.
    Rest,
    /// The exact steady Hagen–Poiseuille profile of the mean force G0.
    Poiseuille,
}

/// `[flow]`: Re and the pulsatile pressure gradient G(t) = G0 [1 + A sin φ], φ' = 2π f.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FlowSection {
    /// Reynolds number Re = ρ D Vmax/µ0; paper 0.2. Range (0, 100].
    pub reynolds: f64,
    /// Pulsation amplitude A = ∇p_amp/∇p0; paper 1 (0 = steady flow). Range [0, 10].
    pub amplitude: f64,
    /// Dimensionless frequency f* = f/γ̇m; paper optimum 0.01. Range [0, 1000].
    pub frequency: f64,
    /// Initial state: `"poiseuille"` (steady profile of G0) or `"rest"`.
    pub initial: Initial,
}

impl Default for FlowSection {
    fn default() -> Self {
        Self {
            reynolds: 0.2,
            amplitude: 1.0,
            frequency: 0.01,
            initial: Initial::Poiseuille,
        }
    }
}

/// Storage precision of the populations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// Single precision (populations stored as f − w).
    F32,
    /// Double precision.
    F64,
}

/// Collision operator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CollisionKind {
    /// Two-relaxation-time with magic parameter `numerics.magic`.
    Trt,
    /// Single relaxation time (for comparison).
    Bgk,
}

/// `[numerics]`: resolution, lattice velocity and solver options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NumericsSection {
    /// Lattice nodes per capsule diameter N = 2 a0; paper 32. Range [4, 512].
    pub resolution: f64,
    /// Lattice velocity u = Vmax in Δx/Δt (speed/accuracy knob). Range (0, 0.1].
    pub lattice_velocity: f64,
    /// `"f32"` or `"f64"`.
    pub precision: Precision,
    /// `"trt"` or `"bgk"`.
    pub collision: CollisionKind,
    /// TRT magic parameter Λ (3/16 puts walls exactly half-way). Range (0, 100].
    pub magic: f64,
    /// Wall rule: `"bouzidi"` (default), `"cli"`, `"cli-plain"`, `"bouzidi-plain"` or `"halfway"`.
    pub wall: WallRule,
    /// Worker threads; 0 = all available cores. Range [0, 256].
    pub threads: usize,
    /// Tube scenes: the lattice domain, `"auto"` (default: the half tube with a mirror plane
    /// through the axis and the capsule centre wherever the axis lies on a lattice row, i.e.
    /// an integer radius; the whole tube otherwise), `"none"` (the whole tube) or
    /// `"mirror-y"` (the half, an error otherwise). The half gives the whole tube's values to
    /// round-off at about 0.6 of the cost (docs/performance.md).
    pub symmetry: capsim_capsule::Symmetry,
    /// Accuracy preset (`"fast"`, `"balanced"`, `"fine"`; docs/accuracy.md): sets
    /// `resolution`, `lattice_velocity`, `precision` and `capsule.integrator`, which the scene
    /// must then leave out.
    pub preset: Option<capsim_capsule::Preset>,
}

impl Default for NumericsSection {
    fn default() -> Self {
        Self {
            resolution: 32.0,
            lattice_velocity: 0.02,
            precision: Precision::F32,
            collision: CollisionKind::Trt,
            magic: 3.0 / 16.0,
            wall: WallRule::default(),
            threads: 0,
            symmetry: capsim_capsule::Symmetry::Auto,
            preset: None,
        }
    }
}

impl NumericsSection {
    /// The lattice collision operator.
    pub fn collision(&self) -> Collision {
        match self.collision {
            CollisionKind::Trt => Collision::Trt { magic: self.magic },
            CollisionKind::Bgk => Collision::Bgk,
        }
    }
}

/// `[run]`: how long and how often to write.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunSection {
    /// End time in γ̇m t. Range (0, 100000].
    pub end_time: f64,
    /// Interval between samples in `timeseries.csv`, in γ̇m t (rounded to whole steps,
    /// at least one). Range (0, 100000].
    pub output_interval: f64,
    /// Steps between divergence checks. Range [1, 1000000].
    pub check_interval: u64,
    /// Interval between VTK snapshots of the membrane (`.vtp` + one `.pvd`), in γ̇m t;
    /// 0 = none. Capsule scenes only.
    pub vtk_interval: f64,
    /// Also write the fluid (`.vti`: velocity, density, fluid mask, local viscosity when
    /// λ ≠ 1) at every VTK snapshot. About 17 B per lattice box node and snapshot (1 MB at
    /// resolution 12, 14 MB at the paper's 32).
    pub vtk_fluid: bool,
}

impl Default for RunSection {
    fn default() -> Self {
        Self {
            end_time: 50.0,
            output_interval: 0.5,
            check_interval: 100,
            vtk_interval: 0.0,
            vtk_fluid: false,
        }
    }
}

/// The constraint closest to its limit, as printed at start and kept in the summary.
#[derive(Debug, Clone, Serialize)]
pub struct Constraint {
    /// Short name.
    pub name: &'static str,
    /// The value now.
    pub value: f64,
    /// Its limit.
    pub limit: f64,
    /// How much of the allowed range is used (1 = at the limit).
    pub utilisation: f64,
    /// What the constraint is.
    pub description: &'static str,
}

/// Everything derived from a valid scene.
#[derive(Debug, Clone, Serialize)]
pub struct Plan {
    /// Lattice parameters from the one unit converter.
    pub units: TubeUnits,
    /// Tube length in lattice nodes, nz = round(L/a0 · a0).
    pub nz: usize,
    /// Total steps, round(end_time / γ̇m).
    pub steps: u64,
    /// Steps between samples.
    pub output_steps: u64,
    /// Steps between divergence checks.
    pub check_steps: u64,
    /// Forcing frequency in cycles per step, f* γ̇m.
    pub frequency_per_step: f64,
    /// Steps per forcing period (None for steady forcing).
    pub steps_per_period: Option<f64>,
    /// Womersley number R √(ω/ν) (None for steady forcing).
    pub womersley: Option<f64>,
    /// Peak centreline lattice speed expected in the quasi-steady limit, u (1 + A).
    pub peak_lattice_speed: f64,
    /// Threads the run uses.
    pub threads: usize,
    /// All constraints with their use of the allowed range, most limiting first.
    pub constraints: Vec<Constraint>,
}

impl Scene {
    /// Parse a scene from TOML text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Scene, SceneError> {
        let parse_error = |message: String| SceneError::Parse {
            origin: origin.to_string(),
            message,
        };
        let mut scene: Scene =
            toml::from_str(text).map_err(|e| parse_error(e.to_string().trim_end().to_string()))?;
        if let Some(preset) = scene.numerics.preset {
            // The preset owns these keys: a scene that also sets one is ambiguous.
            let table: toml::Table =
                toml::from_str(text).map_err(|e| parse_error(e.to_string()))?;
            let has = |section: &str, key: &str| {
                table
                    .get(section)
                    .and_then(|s| s.as_table())
                    .is_some_and(|s| s.contains_key(key))
            };
            for (section, key) in [
                ("numerics", "resolution"),
                ("numerics", "lattice_velocity"),
                ("numerics", "precision"),
                ("capsule", "integrator"),
            ] {
                if has(section, key) {
                    return Err(parse_error(format!(
                        "numerics.preset = \"{}\" sets {section}.{key}: remove one of the two",
                        preset.name()
                    )));
                }
            }
            let p = preset.settings();
            scene.numerics.resolution = p.resolution;
            scene.numerics.lattice_velocity = p.lattice_velocity;
            scene.numerics.precision = if p.double_precision {
                Precision::F64
            } else {
                Precision::F32
            };
            if let Some(c) = scene.capsule.as_mut() {
                c.integrator = p.integrator;
            }
        }
        Ok(scene)
    }

    /// The built-in default scene.
    pub fn builtin_default() -> Scene {
        Scene::parse(DEFAULT_SCENE, "built-in default").expect("scenes/default.toml is valid")
    }

    /// Whether the forcing oscillates (A > 0 and f* > 0).
    pub fn is_pulsatile(&self) -> bool {
        self.flow.amplitude > 0.0 && self.flow.frequency > 0.0
    }

    /// Check every value and derive the lattice parameters.
    pub fn plan(&self) -> Result<Plan, SceneError> {
        let t = &self.tube;
        let f = &self.flow;
        let n = &self.numerics;
        let r = &self.run;
        range("tube.confinement", t.confinement, 0.0, 0.95, Open)?;
        range("tube.length", t.length, 1.0, 100.0, Closed)?;
        for o in t.axis_offset {
            range_half_open("tube.axis_offset", o, 0.0, 1.0)?;
        }
        range("flow.reynolds", f.reynolds, 0.0, 100.0, Open)?;
        range("flow.amplitude", f.amplitude, 0.0, 10.0, Closed)?;
        range("flow.frequency", f.frequency, 0.0, 1000.0, Closed)?;
        range("numerics.resolution", n.resolution, 4.0, 512.0, Closed)?;
        range(
            "numerics.lattice_velocity",
            n.lattice_velocity,
            0.0,
            MACH_LIMIT_U,
            Open,
        )?;
        range("numerics.magic", n.magic, 0.0, 100.0, Open)?;
        if let Err(capsim_units::UnitsError::OutOfRange {
            name,
            value,
            allowed,
        }) = self.physical.validate()
        {
            let key = match name {
                "capsule_diameter_m" => "physical.capsule_diameter_m",
                "viscosity_pa_s" => "physical.viscosity_pa_s",
                _ => "physical.density_kg_m3",
            };
            return Err(SceneError::OutOfRange {
                key,
                value,
                allowed,
            });
        }
        range("numerics.threads", n.threads as f64, 0.0, 256.0, Closed)?;
        if n.symmetry == capsim_capsule::Symmetry::MirrorY
            && (self.kind == SceneKind::Shear || self.capsule.is_none())
        {
            return Err(SceneError::Constraint {
                key: "numerics.symmetry",
                value: 2.0,
                message: "\"mirror-y\" applies to tube scenes with a capsule (the mirror plane \
                          runs through the axis and the capsule's centre); remove it here"
                    .into(),
            });
        }
        range("run.end_time", r.end_time, 0.0, 1.0e5, Open)?;
        range("run.output_interval", r.output_interval, 0.0, 1.0e5, Open)?;
        if !(r.vtk_interval.is_finite() && (0.0..=1.0e5).contains(&r.vtk_interval)) {
            return Err(SceneError::OutOfRange {
                key: "run.vtk_interval",
                value: r.vtk_interval,
                allowed: "[0, 1e5] (0 = no VTK output)".into(),
            });
        }
        range(
            "run.check_interval",
            r.check_interval as f64,
            1.0,
            1.0e6,
            Closed,
        )?;

        let units = TubeUnits::new(TubeUnitsInput {
            nodes_per_diameter: n.resolution,
            confinement: t.confinement,
            reynolds: f.reynolds,
            lattice_velocity: n.lattice_velocity,
        })
        .map_err(|e| self.units_error(e))?;

        let peak = n.lattice_velocity * (1.0 + f.amplitude);
        if peak > MACH_LIMIT_U {
            return Err(SceneError::Constraint {
                key: "numerics.lattice_velocity",
                value: n.lattice_velocity,
                message: format!(
                    "the peak centreline speed u (1 + A) = {peak} exceeds the Mach limit \
                     {MACH_LIMIT_U}; allowed u ≤ {:.4} for flow.amplitude = {}",
                    MACH_LIMIT_U / (1.0 + f.amplitude),
                    f.amplitude
                ),
            });
        }
        let frequency_per_step = units.frequency_lattice(f.frequency);
        let (steps_per_period, womersley) = if self.is_pulsatile() {
            let spp = 1.0 / frequency_per_step;
            if spp < MIN_STEPS_PER_PERIOD {
                return Err(SceneError::Constraint {
                    key: "flow.frequency",
                    value: f.frequency,
                    message: format!(
                        "one forcing period is {spp:.1} lattice steps; allowed ≥ \
                         {MIN_STEPS_PER_PERIOD}, i.e. flow.frequency ≤ {:.4} at this \
                         resolution and lattice velocity",
                        1.0 / (MIN_STEPS_PER_PERIOD * units.shear_rate)
                    ),
                });
            }
            (Some(spp), Some(units.womersley(f.frequency)))
        } else {
            (None, None)
        };
        let steps_f = units.gamma_t_to_steps(r.end_time).round();
        if steps_f > 1.0e12 {
            return Err(SceneError::Constraint {
                key: "run.end_time",
                value: r.end_time,
                message: format!("needs {steps_f:.3e} lattice steps; allowed ≤ 1e12"),
            });
        }
        let steps = (steps_f as u64).max(1);
        let output_steps = (units.gamma_t_to_steps(r.output_interval).round() as u64).max(1);
        let nz = (t.length * units.a0).round().max(1.0) as usize;
        let threads = if n.threads == 0 {
            std::thread::available_parallelism().map_or(1, |p| p.get())
        } else {
            n.threads
        };
        let mut constraints = vec![
            Constraint {
                name: "mach",
                value: peak,
                limit: MACH_LIMIT_U,
                utilisation: peak / MACH_LIMIT_U,
                description: "peak lattice speed u (1 + A) ≤ 0.1 (Mach 0.17)",
            },
            Constraint {
                name: "tau",
                value: units.tau,
                limit: MAX_TAU,
                utilisation: units.tau / MAX_TAU,
                description: "relaxation time τ = 3ν + 1/2 ≤ 1000",
            },
            Constraint {
                name: "tube_radius",
                value: units.radius,
                limit: MIN_TUBE_RADIUS,
                utilisation: MIN_TUBE_RADIUS / units.radius,
                description: "tube radius R ≥ 4 lattice units",
            },
        ];
        if let Some(spp) = steps_per_period {
            constraints.push(Constraint {
                name: "steps_per_period",
                value: spp,
                limit: MIN_STEPS_PER_PERIOD,
                utilisation: MIN_STEPS_PER_PERIOD / spp,
                description: "forcing period ≥ 20 lattice steps",
            });
        }
        constraints.sort_by(|a, b| b.utilisation.total_cmp(&a.utilisation));
        Ok(Plan {
            units,
            nz,
            steps,
            output_steps,
            check_steps: r.check_interval,
            frequency_per_step,
            steps_per_period,
            womersley,
            peak_lattice_speed: peak,
            threads,
            constraints,
        })
    }

    /// Name the scene key behind a unit-converter error.
    fn units_error(&self, e: UnitsError) -> SceneError {
        match e {
            UnitsError::OutOfRange {
                name,
                value,
                allowed,
            } => SceneError::OutOfRange {
                key: scene_key(name),
                value,
                allowed,
            },
            UnitsError::Tau { tau, nu, max } => SceneError::Constraint {
                key: "numerics.lattice_velocity",
                value: self.numerics.lattice_velocity,
                message: format!(
                    "gives ν = {nu:.4} and relaxation time τ = {tau:.4}, allowed 0.5 < τ ≤ \
                     {max}; lower numerics.lattice_velocity or numerics.resolution, or raise \
                     flow.reynolds"
                ),
            },
            UnitsError::TubeTooSmall { radius, min } => SceneError::Constraint {
                key: "numerics.resolution",
                value: self.numerics.resolution,
                message: format!(
                    "gives a tube radius R = {radius} lattice units; allowed R ≥ {min}, i.e. \
                     numerics.resolution ≥ {} at tube.confinement = {}",
                    2.0 * min * self.tube.confinement,
                    self.tube.confinement
                ),
            },
        }
    }
}

fn scene_key(units_name: &str) -> &'static str {
    match units_name {
        "nodes_per_diameter" => "numerics.resolution",
        "confinement" => "tube.confinement",
        "reynolds" => "flow.reynolds",
        "lattice_velocity" => "numerics.lattice_velocity",
        _ => "scene",
    }
}

#[derive(Clone, Copy)]
enum Bound {
    Open,
    Closed,
}
use Bound::{Closed, Open};

/// `value` in (lo, hi] (Open) or [lo, hi] (Closed), finite.
fn range(key: &'static str, value: f64, lo: f64, hi: f64, lower: Bound) -> Result<(), SceneError> {
    let ok_lo = match lower {
        Open => value > lo,
        Closed => value >= lo,
    };
    if value.is_finite() && ok_lo && value <= hi {
        return Ok(());
    }
    let open = matches!(lower, Open);
    Err(SceneError::OutOfRange {
        key,
        value,
        allowed: format!("{}{lo}, {hi}]", if open { "(" } else { "[" }),
    })
}

/// `value` in [lo, hi).
fn range_half_open(key: &'static str, value: f64, lo: f64, hi: f64) -> Result<(), SceneError> {
    if value.is_finite() && value >= lo && value < hi {
        return Ok(());
    }
    Err(SceneError::OutOfRange {
        key,
        value,
        allowed: format!("[{lo}, {hi})"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_default_is_valid_and_coarse() {
        let s = Scene::builtin_default();
        let p = s.plan().unwrap();
        assert!(s.numerics.resolution < 32.0);
        assert!(p.steps > 0 && p.output_steps > 0);
    }

    #[test]
    fn empty_scene_is_the_paper() {
        let s = Scene::parse("", "empty").unwrap();
        assert_eq!(s, Scene::default());
        let p = s.plan().unwrap();
        assert_eq!(p.units.radius, 40.0);
        assert_eq!(p.nz, 160);
        // Wo² = π f* Re / 4.
        let wo = p.womersley.unwrap();
        assert!((wo * wo - std::f64::consts::PI * 0.01 * 0.2 / 4.0).abs() < 1e-12);
    }

    #[test]
    fn capsule_kernel_is_a_scene_key() {
        assert_eq!(
            Scene::default().capsule.unwrap_or_default().kernel,
            capsim_ibm::Kernel::Peskin4
        );
        let s = Scene::parse("[capsule]\nkernel = \"roma3\"\n", "t").unwrap();
        assert_eq!(s.capsule.unwrap().kernel, capsim_ibm::Kernel::Roma3);
        let e = Scene::parse("[capsule]\nkernel = \"roma4\"\n", "t").unwrap_err();
        assert!(e.to_string().contains("roma4"), "{e}");
    }

    #[test]
    fn marker_velocity_is_a_scene_key() {
        use capsim_capsule::MarkerVelocity;
        let s = Scene::parse("[capsule]\nr0_over_r = 0.4\n", "t").unwrap();
        assert_eq!(
            s.capsule.unwrap().marker_velocity,
            MarkerVelocity::PostStream
        );
        let s = Scene::parse("[capsule]\nmarker_velocity = \"collision\"\n", "t").unwrap();
        assert_eq!(
            s.capsule.unwrap().marker_velocity,
            MarkerVelocity::Collision
        );
        let e = Scene::parse("[capsule]\nmarker_velocity = \"stored\"\n", "t").unwrap_err();
        assert!(e.to_string().contains("stored"), "{e}");
    }

    #[test]
    fn symmetry_is_a_scene_key() {
        use capsim_capsule::Symmetry;
        assert_eq!(Scene::default().numerics.symmetry, Symmetry::Auto);
        let s = Scene::parse("[numerics]\nsymmetry = \"none\"\n", "t").unwrap();
        assert_eq!(s.numerics.symmetry, Symmetry::None);
        let s = Scene::parse("[numerics]\nsymmetry = \"mirror-y\"\n", "t").unwrap();
        assert_eq!(s.numerics.symmetry, Symmetry::MirrorY);
        let e = Scene::parse("[numerics]\nsymmetry = \"half\"\n", "t").unwrap_err();
        assert!(e.to_string().contains("half"), "{e}");
        // Where there is no capsule (or a shear scene) there is no mirror plane to take.
        let s = Scene::parse(
            "[numerics]\nsymmetry = \"mirror-y\"\n[capsule]\nr0_over_r = 0.4\n",
            "t",
        )
        .unwrap();
        assert!(s.plan().is_ok());
        let mut fluid_only = s.clone();
        fluid_only.capsule = None;
        let e = fluid_only.plan().unwrap_err().to_string();
        assert!(
            e.contains("numerics.symmetry") && e.contains("capsule"),
            "{e}"
        );
    }

    #[test]
    fn unknown_key_is_named() {
        let e = Scene::parse("[flow]\nreynold = 0.2\n", "t").unwrap_err();
        assert!(e.to_string().contains("reynold"), "{e}");
        let e = Scene::parse("colour = 1\n", "t").unwrap_err();
        assert!(e.to_string().contains("colour"), "{e}");
    }

    #[test]
    fn physical_section_is_checked_and_names_its_key() {
        let s = Scene::parse("[physical]\ncapsule_diameter_m = 1e-5\n", "t").unwrap();
        assert_eq!(s.physical.capsule_diameter_m, 1e-5);
        assert_eq!(s.physical.viscosity_pa_s, 1.2e-3); // the other keys keep their defaults
        s.plan().unwrap();
        let s = Scene::parse("[physical]\nviscosity_pa_s = -1\n", "t").unwrap();
        let e = s.plan().unwrap_err().to_string();
        assert!(e.contains("physical.viscosity_pa_s = -1"), "{e}");
        let e = Scene::parse("[physical]\nviscosity = 1\n", "t").unwrap_err();
        assert!(e.to_string().contains("viscosity"), "{e}");
    }

    #[test]
    fn out_of_range_names_key_value_and_range() {
        let s = Scene::parse("[flow]\nreynolds = -1\n", "t").unwrap();
        let e = s.plan().unwrap_err().to_string();
        assert!(
            e.contains("flow.reynolds = -1") && e.contains("(0, 100]"),
            "{e}"
        );
        let s = Scene::parse("[numerics]\nresolution = 2\n", "t").unwrap();
        let e = s.plan().unwrap_err().to_string();
        assert!(
            e.contains("numerics.resolution = 2") && e.contains("[4, 512]"),
            "{e}"
        );
        // Resolution in range but tube too small for the confinement.
        let s = Scene::parse("[numerics]\nresolution = 6\n[tube]\nconfinement = 0.9", "t").unwrap();
        let e = s.plan().unwrap_err().to_string();
        assert!(
            e.contains("numerics.resolution = 6") && e.contains("R ≥ 4"),
            "{e}"
        );
        // Peak speed above the Mach limit.
        let s = Scene::parse("[numerics]\nlattice_velocity = 0.08\n", "t").unwrap();
        let e = s.plan().unwrap_err().to_string();
        assert!(e.contains("numerics.lattice_velocity = 0.08"), "{e}");
        // Forcing period shorter than 20 steps.
        let s = Scene::parse("[flow]\nfrequency = 900\n", "t").unwrap();
        let e = s.plan().unwrap_err().to_string();
        assert!(e.contains("flow.frequency = 900"), "{e}");
    }
}
