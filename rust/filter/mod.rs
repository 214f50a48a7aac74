//! The closed loop's estimator and plant: the particle filter, its resampling
//! schemes, and the simulated true system.

pub(crate) mod kernels;
pub mod particle_filter;
pub mod resampling;
pub mod simulator;

pub use particle_filter::{FilterSettings, ParticleFilter, UpdateReport};
pub use resampling::{resample_indices, resample_indices_into, ResamplingScheme};
pub use simulator::TrueSystem;
