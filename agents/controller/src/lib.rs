//! The acr controller: relocalization strategies as state machines over estimates ([`strategy`],
//! acr-dx with hand-eye calibration from its own motions via [`hand_eye`], saved per rig by
//! [`profile`]), the job loop that drives one over a rig's I/O with the safety rules ([`job`]), and
//! a geometry model of camera, hand-eye transform and estimator to test and benchmark both ([`model`]).

pub mod hand_eye;
pub mod job;
pub mod model;
pub mod profile;
pub mod strategy;

pub use hand_eye::{solve_hand_eye, HandEyeError, HandEyeEstimate, HandEyeLimits, MotionPair};
pub use job::{predict, run_job, EstimateFailure, IoError, IterationRecord, JobConfig, JobReport, RigIo};
pub use profile::{config_dir, load_profile, profile_path, save_profile, ProfileError};
pub use strategy::{
    clip_motion, strategy_by_name, AcrB, AcrD, AcrDx, AcrH, Decision, HandEyeStatus, Observation, StopReason, Strategy,
    StrategyConfig, StrategyError, STRATEGY_NAMES,
};
