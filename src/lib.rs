//! # horde
//!
//! A Horde (Sutton et al. 2011) is a crowd of *demons*: general value
//! functions, each learning online a prediction of the discounted sum of a
//! signal (its cumulant) from one shared stream of sensor readings. This
//! crate makes thousands of them cheap enough to be a robot's knowledge
//! backbone, and measures what their learning step costs an agent that has to
//! react in an environment that keeps moving.
//!
//! Data flows one way: sensors -> [`features`] -> [`horde`] (predictions,
//! learning). A demon is a [`question::Question`] (cumulant, continuation,
//! terminal value, target policy) plus a [`learn::Answer`] (learner, trace
//! decay, step size).
//!
//! ```
//! use horde::features::{TileCoderBuilder, TileGroup};
//! use horde::horde::{DemonSpec, Horde};
//! use horde::learn::{Answer, StepSize};
//! use horde::question::{Cumulant, Question};
//!
//! let coder = TileCoderBuilder::new(1, 8)
//!     .group(TileGroup::single(0, 0.0, 1.0, 10))
//!     .bias(true)
//!     .build()
//!     .unwrap();
//! let mut b = Horde::builder(coder);
//! let id = b
//!     .add(DemonSpec::new(
//!         "sensor 0, 10 steps ahead",
//!         Question::new(Cumulant::Sensor(0), 0.9),
//!         Answer::td(0.9, StepSize::PerActive(0.1)),
//!     ))
//!     .unwrap();
//! let mut horde = b.build().unwrap();
//! horde.start(&[0.5]).unwrap();
//! for t in 0..100 {
//!     horde.step(&[(t as f64 * 0.1).sin() * 0.5 + 0.5], false).unwrap();
//! }
//! assert!(horde.prediction(id).is_some_and(f64::is_finite));
//! ```
//!
//! ## Features
//!
//! With `default-features = false` the crate is the core: features,
//! questions, learners, the horde and its checkpoints, recorded sensor logs
//! and the evaluation of predictions on them ([`data`]), the clock, the
//! environments, control, schedules and the agent. `experiments` adds the
//! paper's experiments with their reports and figures, `bench` and `soak`;
//! `cli` (the default) adds the command line over them.

#![warn(missing_docs)]

pub mod agent;
pub mod checkpoint;
pub mod clock;
pub mod control;
pub mod data;
pub mod env;
pub mod error;
pub mod features;
pub mod horde;
pub mod learn;
pub mod preset;
pub mod question;
pub mod schedule;
pub mod stats;
pub mod system;
pub mod workload;

#[cfg(feature = "experiments")]
pub mod bench;
#[cfg(feature = "cli")]
pub mod cli;
#[cfg(feature = "experiments")]
pub mod experiment;
#[cfg(feature = "experiments")]
pub mod soak;

pub use error::{Error, Result};
pub use horde::{DemonId, DemonSpec, Horde, HordeBuilder, ReferenceHorde};
