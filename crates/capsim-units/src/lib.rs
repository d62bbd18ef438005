//! The one place where capsim converts between lattice, dimensionless and physical units.
//!
//! Kernels work in lattice units only: Δx = Δt = 1, reference density ρ0 = 1.
//! The tube scene of Takeishi & Rosti is fixed by the dimensionless numbers
//!
//! * confinement a0/R (capsule radius over tube radius),
//! * Reynolds number Re = ρ D Vmax / µ0 with D = 2R,
//! * capillary number Ca = µ0 γ̇m a0 / Gs with the mean shear rate γ̇m = Vmax / (4R),
//!
//! plus two numerical choices: the resolution N (lattice nodes per capsule diameter)
//! and the lattice velocity u = Vmax in lattice units (the main speed/accuracy knob:
//! the number of steps for a given γ̇m t scales as 1/u, the compressibility error as u²).
//!
//! With these (see `shared/notes/physics.md` §2):
//!
//! ```text
//! a0 = N/2,  R = a0/(a0/R),  ν = u·2R/Re,  τ = 3ν + 1/2,
//! |∇p0| = G0 = 4 ν u / R²   (body-force density, ρ0 = 1),
//! γ̇m = u/(4R),  Gs = ν γ̇m a0 / Ca,  γ̇m t = γ̇m · steps.
//! ```
#![warn(missing_docs)]

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Largest lattice velocity accepted: u = 0.1 is a Mach number u/cs = 0.17
/// (cs = 1/√3); compressibility errors grow as Ma², and Guo-forced TRT stays
/// accurate well below this bound.
pub const MACH_LIMIT_U: f64 = 0.1;

/// Smallest tube radius in lattice units that the solver accepts. Interpolated
/// bounce-back needs a few nodes across the radius to be second order; below
/// R = 4 the Poiseuille error exceeds 1 % (notes §3: 1.3e-2 at R = 4.5).
pub const MIN_TUBE_RADIUS: f64 = 4.0;

/// Largest relaxation time accepted. TRT keeps the wall location τ-independent,
/// but beyond τ ≈ 1000 the f32 non-equilibrium part (∝ τ) swamps the precision
/// of the equilibrium and the diffusive time scale R²/ν is below one step.
pub const MAX_TAU: f64 = 1000.0;

/// Lattice speed of sound squared, cs² = 1/3 (D3Q19).
pub const CS2: f64 = 1.0 / 3.0;

/// A setting that cannot work, naming the value and the allowed range.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum UnitsError {
    /// A parameter outside its allowed range.
    #[error("{name} = {value} is out of range: allowed {allowed}")]
    OutOfRange {
        /// Parameter name as the user writes it.
        name: &'static str,
        /// Offending value.
        value: f64,
        /// Allowed range in words.
        allowed: String,
    },
    /// The derived relaxation time is not usable.
    #[error(
        "relaxation time τ = {tau} (from ν = {nu}) is out of range: allowed 0.5 < τ ≤ {max}; \
         change the lattice velocity u or the resolution"
    )]
    Tau {
        /// Derived τ.
        tau: f64,
        /// Derived lattice viscosity.
        nu: f64,
        /// Upper bound.
        max: f64,
    },
    /// The tube is too small on the lattice.
    #[error(
        "tube radius R = {radius} lattice units is too small: allowed R ≥ {min}; \
         increase the resolution (nodes per capsule diameter)"
    )]
    TubeTooSmall {
        /// Derived radius.
        radius: f64,
        /// Lower bound.
        min: f64,
    },
}

fn check_range(
    name: &'static str,
    value: f64,
    lo: f64,
    hi: f64,
    lo_open: bool,
) -> Result<(), UnitsError> {
    let ok_lo = if lo_open { value > lo } else { value >= lo };
    if value.is_finite() && ok_lo && value <= hi {
        Ok(())
    } else {
        Err(UnitsError::OutOfRange {
            name,
            value,
            allowed: format!("{}{lo}, {hi}]", if lo_open { "(" } else { "[" }),
        })
    }
}

/// The dimensionless description of a tube scene plus the numerical choices.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TubeUnitsInput {
    /// Lattice nodes per capsule diameter N = 2 a0 (paper: 32).
    pub nodes_per_diameter: f64,
    /// Confinement a0/R (paper: 0.4).
    pub confinement: f64,
    /// Reynolds number Re = ρ D Vmax / µ0 (paper: 0.2).
    pub reynolds: f64,
    /// Lattice velocity u = Vmax in lattice units (Δx/Δt).
    pub lattice_velocity: f64,
}

/// Derived lattice quantities of a tube scene (all in lattice units unless stated).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TubeUnits {
    /// The input this was derived from.
    pub input: TubeUnitsInput,
    /// Capsule radius a0 = N/2 \[Δx\].
    pub a0: f64,
    /// Tube radius R = a0 / (a0/R) \[Δx\].
    pub radius: f64,
    /// Kinematic viscosity ν = u·2R/Re [Δx²/Δt].
    pub nu: f64,
    /// BGK/TRT symmetric relaxation time τ = 3ν + 1/2 \[Δt\].
    pub tau: f64,
    /// Steady body-force density G0 = |∇p0| = 4 ν u / R² [ρ0 Δx/Δt²].
    pub body_force: f64,
    /// Mean shear rate γ̇m = u / (4R) [1/Δt].
    pub shear_rate: f64,
}

impl TubeUnits {
    /// Derive the lattice parameters, rejecting settings that cannot work.
    pub fn new(input: TubeUnitsInput) -> Result<Self, UnitsError> {
        check_range(
            "nodes_per_diameter",
            input.nodes_per_diameter,
            2.0,
            1024.0,
            false,
        )?;
        check_range("confinement", input.confinement, 0.0, 0.95, true)?;
        check_range("reynolds", input.reynolds, 0.0, 100.0, true)?;
        check_range(
            "lattice_velocity",
            input.lattice_velocity,
            0.0,
            MACH_LIMIT_U,
            true,
        )?;
        let a0 = input.nodes_per_diameter / 2.0;
        let radius = a0 / input.confinement;
        if radius < MIN_TUBE_RADIUS {
            return Err(UnitsError::TubeTooSmall {
                radius,
                min: MIN_TUBE_RADIUS,
            });
        }
        let u = input.lattice_velocity;
        let nu = tube_viscosity(u, radius, input.reynolds);
        let tau = tau_from_nu(nu);
        if !(tau > 0.5 && tau <= MAX_TAU) {
            return Err(UnitsError::Tau {
                tau,
                nu,
                max: MAX_TAU,
            });
        }
        Ok(Self {
            input,
            a0,
            radius,
            nu,
            tau,
            body_force: poiseuille_force_for_umax(u, radius, nu),
            shear_rate: u / (4.0 * radius),
        })
    }

    /// Dimensionless time γ̇m t after `steps` lattice steps.
    pub fn steps_to_gamma_t(&self, steps: f64) -> f64 {
        steps * self.shear_rate
    }

    /// Lattice steps needed to reach the dimensionless time γ̇m t.
    pub fn gamma_t_to_steps(&self, gamma_t: f64) -> f64 {
        gamma_t / self.shear_rate
    }

    /// Pulsation frequency in lattice units (cycles per step) from f* = f/γ̇m.
    pub fn frequency_lattice(&self, f_star: f64) -> f64 {
        f_star * self.shear_rate
    }

    /// Womersley number Wo = R √(ω/ν) for a dimensionless frequency f*.
    /// With ω = 2π f* γ̇m, ν = 2uR/Re one finds Wo² = π f* Re / 4 (checked in a test).
    pub fn womersley(&self, f_star: f64) -> f64 {
        let omega = 2.0 * std::f64::consts::PI * self.frequency_lattice(f_star);
        self.radius * (omega / self.nu).sqrt()
    }

    /// Kinetic lag ωτ = 2π f τ of the pulsation (f in cycles per step): the relaxation
    /// time τ must be short against the forcing period, or the lattice response lags
    /// and loses amplitude whatever the wall rule. Measured on Womersley flow (R = 16.5,
    /// `docs/validation.md`): ωτ = 0.015 → amplitude error 1e-3; ωτ = 0.11 → 6 % and
    /// 3.7°; ωτ ≈ 1 → tens of %. For the tube, ωτ ≈ 3π f* u²/Re: lower u to reduce it.
    pub fn omega_tau(&self, f_star: f64) -> f64 {
        2.0 * std::f64::consts::PI * self.frequency_lattice(f_star) * self.tau
    }

    /// Membrane shear modulus Gs = ν γ̇m a0 / Ca in lattice units [ρ0 Δx³/Δt²].
    pub fn shear_modulus(&self, capillary: f64) -> Result<f64, UnitsError> {
        check_range("Ca", capillary, 0.0, 1.0e3, true)?;
        Ok(self.nu * self.shear_rate * self.a0 / capillary)
    }

    /// Convert to physical units given physical scales.
    pub fn physical(&self, scales: PhysicalScales) -> Result<PhysicalUnits, UnitsError> {
        scales.validate()?;
        let dx = scales.capsule_diameter_m / self.input.nodes_per_diameter;
        let tube_diameter_m = 2.0 * self.radius * dx;
        // Re = ρ D Vmax / µ → Vmax.
        let vmax =
            self.input.reynolds * scales.viscosity_pa_s / (scales.density_kg_m3 * tube_diameter_m);
        let dt = self.input.lattice_velocity * dx / vmax;
        Ok(PhysicalUnits {
            dx_m: dx,
            dt_s: dt,
            vmax_m_s: vmax,
            shear_rate_per_s: vmax / (4.0 * self.radius * dx),
            tube_diameter_m,
        })
    }
}

/// Kinematic viscosity ν = u · 2R / Re of a tube scene (lattice units): Re is built on the
/// centreline velocity Vmax = u (Δx/Δt) and the tube diameter 2R (Δx), as in
/// [`TubeUnits::new`].
pub fn tube_viscosity(lattice_velocity: f64, radius: f64, reynolds: f64) -> f64 {
    lattice_velocity * 2.0 * radius / reynolds
}

/// τ = 3ν + 1/2 (lattice units, cs² = 1/3).
pub fn tau_from_nu(nu: f64) -> f64 {
    nu / CS2 + 0.5
}

/// ν = (τ − 1/2)/3 (lattice units).
pub fn nu_from_tau(tau: f64) -> f64 {
    (tau - 0.5) * CS2
}

/// Body-force density G that gives the Hagen–Poiseuille centreline velocity
/// `umax` in a tube of radius `radius`: u_max = G R² / (4 ν) (ρ0 = 1).
pub fn poiseuille_force_for_umax(umax: f64, radius: f64, nu: f64) -> f64 {
    4.0 * nu * umax / (radius * radius)
}

/// Physical scales used only to print physical units (never by kernels).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PhysicalScales {
    /// Capsule diameter d0 \[m\] (paper: 8 µm).
    pub capsule_diameter_m: f64,
    /// Suspending-fluid dynamic viscosity µ0 [Pa s] (plasma ≈ 1.2 mPa s).
    pub viscosity_pa_s: f64,
    /// Fluid density ρ [kg/m³].
    pub density_kg_m3: f64,
}

impl Default for PhysicalScales {
    fn default() -> Self {
        Self {
            capsule_diameter_m: 8.0e-6,
            viscosity_pa_s: 1.2e-3,
            density_kg_m3: 1025.0,
        }
    }
}

impl PhysicalScales {
    /// Check every scale against its range; the error names the bad one.
    pub fn validate(&self) -> Result<(), UnitsError> {
        check_range(
            "capsule_diameter_m",
            self.capsule_diameter_m,
            0.0,
            1.0,
            true,
        )?;
        check_range("viscosity_pa_s", self.viscosity_pa_s, 0.0, 1.0e3, true)?;
        check_range("density_kg_m3", self.density_kg_m3, 0.0, 1.0e5, true)
    }
}

/// Lattice spacing, time step and velocity scale in SI units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PhysicalUnits {
    /// Lattice spacing Δx \[m\].
    pub dx_m: f64,
    /// Time step Δt \[s\].
    pub dt_s: f64,
    /// Centreline velocity of the unperturbed flow Vmax [m/s].
    pub vmax_m_s: f64,
    /// Mean shear rate γ̇m [1/s].
    pub shear_rate_per_s: f64,
    /// Tube diameter D \[m\].
    pub tube_diameter_m: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper(u: f64) -> TubeUnitsInput {
        TubeUnitsInput {
            nodes_per_diameter: 32.0,
            confinement: 0.4,
            reynolds: 0.2,
            lattice_velocity: u,
        }
    }

    #[test]
    fn paper_numbers_match_notes() {
        // notes/performance.md: u = 0.02, N = 32 → τ = 24.5; u = 0.01 → 12.5.
        let t = TubeUnits::new(paper(0.02)).unwrap();
        assert_eq!(t.radius, 40.0);
        assert!((t.tau - 24.5).abs() < 1e-12);
        assert!((TubeUnits::new(paper(0.01)).unwrap().tau - 12.5).abs() < 1e-12);
        // u_max from the force, R and ν closes the loop exactly.
        let umax = t.body_force * t.radius * t.radius / (4.0 * t.nu);
        assert!((umax - 0.02).abs() < 1e-15);
        // γ̇m t = 100 at u = 0.02 takes 4R·100/u = 0.8 M steps.
        assert!((t.gamma_t_to_steps(100.0) - 0.8e6).abs() < 1e-6);
    }

    #[test]
    fn womersley_from_frequency() {
        // Wo² = ω R²/ν with ω = 2π f* u/(4R), ν = 2uR/Re ⇒ Wo² = π f* Re / 4.
        let t = TubeUnits::new(paper(0.02)).unwrap();
        let wo = t.womersley(5.0);
        assert!((wo * wo - std::f64::consts::PI * 5.0 * 0.2 / 4.0).abs() < 1e-12);
    }

    #[test]
    fn kinetic_lag_follows_its_closed_form() {
        // ωτ = 2π f* u/(4R) · (6uR/Re + 1/2) ≈ 3π f* u²/Re for τ ≫ 1/2.
        let t = TubeUnits::new(paper(0.02)).unwrap();
        let approx = 3.0 * std::f64::consts::PI * 5.0 * 0.02 * 0.02 / 0.2;
        // Exactly: ωτ = approx · (1 + (1/2)/(τ − 1/2)).
        assert!((t.omega_tau(5.0) / approx - 1.0 - 0.5 / (t.tau - 0.5)).abs() < 1e-12);
        // The paper's highest frequency at u = 0.02 sits near 0.1.
        assert!(
            (t.omega_tau(5.0) - 0.0962).abs() < 1e-3,
            "{}",
            t.omega_tau(5.0)
        );
    }

    #[test]
    fn rejects_bad_settings_with_named_values() {
        let e = TubeUnits::new(paper(0.2)).unwrap_err();
        assert!(e.to_string().contains("lattice_velocity = 0.2"), "{e}");
        let mut p = paper(0.02);
        p.nodes_per_diameter = 2.0;
        assert!(matches!(
            TubeUnits::new(p),
            Err(UnitsError::TubeTooSmall { .. })
        ));
        let mut p = paper(0.02);
        p.reynolds = -1.0;
        assert!(TubeUnits::new(p)
            .unwrap_err()
            .to_string()
            .contains("reynolds"));
        let mut p = paper(0.02);
        p.reynolds = 1e-5; // ν huge → τ beyond the bound
        assert!(matches!(TubeUnits::new(p), Err(UnitsError::Tau { .. })));
        let mut p = paper(0.02);
        p.confinement = f64::NAN;
        assert!(TubeUnits::new(p).is_err());
    }

    #[test]
    fn physical_units_reproduce_reynolds() {
        let t = TubeUnits::new(paper(0.02)).unwrap();
        let s = PhysicalScales::default();
        let p = t.physical(s).unwrap();
        assert!((p.dx_m - 0.25e-6).abs() < 1e-18); // paper: 250 nm
        let re = s.density_kg_m3 * p.tube_diameter_m * p.vmax_m_s / s.viscosity_pa_s;
        assert!((re - 0.2).abs() < 1e-12);
        // Lattice velocity = Vmax Δt/Δx.
        assert!((p.vmax_m_s * p.dt_s / p.dx_m - 0.02).abs() < 1e-14);
    }
}
