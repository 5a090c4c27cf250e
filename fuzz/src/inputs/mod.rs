//! Inputs of the structured targets, one module per target.

pub mod guide_table;
pub mod node;
pub mod table_receiver;
