//! `capsim-opt`: find the pulsation frequency f* that minimizes the capsule's migration
//! time T* by driving an FMI 2.0 co-simulation FMU, without linking any physics crate.
//!
//! - [`objective`]: what one simulation is asked ([`objective::SimRequest`]) and returns;
//!   the [`objective::Simulator`] trait, with a closure implementation for tests.
//! - [`fmu_sim`]: the simulator that runs an FMU through `fmi2-host` (one fresh instance
//!   per run; parallel runs share the loaded library).
//! - [`cache`]: the JSON-lines cache keyed by every input of a run.
//! - [`search`](mod@search): baseline T*_steady, the parallel log-spaced scan, argmin's BrentOpt in the
//!   best bracket, and the amplitude × frequency sweep.
//! - [`report`]: `evaluations.csv`, `result.json` and the SVG plots.
//!
//! The search never does I/O besides the cache; printing and progress belong to the
//! binary (an observer callback sees each evaluation as it finishes).
#![warn(missing_docs)]

pub mod cache;
pub mod fmu_sim;
pub mod objective;
pub mod report;
pub mod search;

pub use cache::Cache;
pub use objective::{FnSimulator, SimFailure, SimRequest, SimResult, Simulator};
pub use search::{
    search, sweep, EvalStatus, Evaluation, Evaluator, Phase, RunSettings, SearchConfig,
    SearchError, SearchResult, SweepConfig, SweepResult,
};
