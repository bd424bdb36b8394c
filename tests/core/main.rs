//! The core against ground truth that shares none of the code under test:
//! the plain per-demon reference where the batched paths differ (rho != 1,
//! episode ends, freezing, every trace method), an Autostep written out from
//! its equations, and checkpoint round trips of random hordes.

#[path = "../common/mod.rs"]
mod common;

mod autostep_reference;
mod checkpoint_property;
mod containment;
mod off_policy_reference;
