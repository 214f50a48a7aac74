//! The comparison method: Platt's convex receding-horizon planner (WAFR
//! 2012), "Problem 1", as the paper compares against it (its Table I).

pub mod platt;

pub use platt::{PlattModel, PlattPlanner, PlattSettings, PlattSolution, PlattStatus};
