//! Tests of what the `cli` feature adds over the core: the command line, the
//! experiments and their figures, the agent's schedules on the wall-clock
//! tasks, soaks and the no-panic sweeps over mutated input.

#[path = "../common/mod.rs"]
mod common;

mod agent_checkpoint;
mod agent_schedules;
mod cli;
mod cli_args;
mod control_learners;
mod data_cli;
mod env_tasks;
mod figures;
mod no_panic;
mod reproduce;
mod soak;
