//! The belief: a weighted particle set, its MAP (mode) estimate, its scatter,
//! and the Gaussian mixtures that scenarios sample initial beliefs from.

pub mod circular;
pub mod gaussian_mixture;
pub mod grid_mode;
pub mod map_estimate;
pub mod particle_belief;
pub mod planning_view;
pub mod pool;
pub mod summary;

pub use gaussian_mixture::GaussianMixture;
pub use map_estimate::MapEstimator;
pub use particle_belief::ParticleBelief;
pub use planning_view::planning_moments;
pub use summary::BeliefSummary;
