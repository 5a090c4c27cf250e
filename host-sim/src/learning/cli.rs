//! The `host-sim` subcommands of the learning tasks, in one place for `main`: `demos`,
//! `train`, `table` and `plot` of the CubeSat fixture ([`super::cubesat::cli`]) and
//! `guides` of the library of guides ([`super::guides::cli`]).

pub use super::cubesat::cli::{
    DemosArgs, InitKind, PlotArgs, Space, TableArgs, TrainArgs, demos, plot, table, train,
};
pub use super::guides::cli::{DemonstratorArgs, ExportFormat, GuidesArgs, GuidesCommand, guides};
