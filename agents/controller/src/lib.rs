//! The acr controller: relocalization strategies as state machines over estimates ([`strategy`]),
//! the job loop that drives one over a rig's I/O with the safety rules ([`job`]), and a geometry
//! model of camera, hand-eye transform and estimator to test and benchmark both ([`model`]).

pub mod job;
pub mod model;
pub mod strategy;

pub use job::{run_job, EstimateFailure, IoError, IterationRecord, JobConfig, JobReport, RigIo};
pub use strategy::{
    clip_motion, strategy_by_name, AcrB, AcrD, AcrH, Decision, Observation, StopReason, Strategy, StrategyConfig,
    StrategyError, STRATEGY_NAMES,
};
