//! The belief cost (the paper's eq. (main Problem_1) objective), its
//! derivatives, and the state-penalty hook used for obstacles.

pub mod belief_cost;
mod box_grid;
mod lagrangian_check;
pub mod obstacle;
pub mod penalty;

pub use belief_cost::{predicted_spread, BeliefCost, BeliefMoments, Trajectory};
pub use obstacle::{Combination, ObstaclePenalty};
pub use penalty::StatePenalty;
