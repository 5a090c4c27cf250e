//! Campaigns: many seeds of several conditions, their statistics and plots.

pub mod plots;
pub mod stats;
