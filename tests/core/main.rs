//! The core's tests, one module a topic: known results (closed forms, linear
//! solves, textbook equivalences, classic counterexamples) and the plain
//! per-demon reference where the batched paths differ (rho != 1, episode
//! ends, freezing, every trace method), checkpoints, presets, recorded logs
//! and validation. They need none of the crate's optional features.

#[path = "../common/mod.rs"]
mod common;

mod autostep;
mod autostep_reference;
mod baird;
mod checkpoint;
mod checkpoint_property;
mod containment;
mod data;
mod diagnostics;
mod gq_chain;
mod gtd_off_policy;
mod horde_matches_reference;
mod off_policy_horde;
mod off_policy_reference;
mod presets;
mod random_walk;
mod recorded;
mod sensor_policy;
mod td_fixed_point;
mod thread_independence;
mod tile_coding;
mod true_online_equivalence;
mod validation;
