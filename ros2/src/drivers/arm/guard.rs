//! The arm's own check of every goal before it is published. The platform checks the command
//! (its step against the limit, its end against the workspace, from its odometry); the goal
//! the driver publishes is `base_from_hand * motion` with the hand from TF, so a TF that is
//! wrong would carry the goal anywhere. Here the goal is checked against the hand's settled
//! pose (where the last acknowledged motion left it; at start, the first valid TF):
//! - the goal must be within [`GOAL_MARGIN_M`] and [`GOAL_MARGIN_RAD`] of `settled * motion`
//!   (the hand in TF has not moved since it settled, beyond execution error);
//! - its step from the settled pose within the platform's step limit, plus the margin;
//! - its pose from home within the platform's workspace (radius, angle, box), plus the margin.

use acr_platform::PlatformLimits;
use nalgebra::Isometry3;

/// How far a goal may be from where the command takes the settled hand, and beyond the step and
/// workspace limits, metres: execution error and the hand's drift while still (TF noise) ...
pub const GOAL_MARGIN_M: f64 = 0.005;
/// ... and radians (0.5 degrees).
pub const GOAL_MARGIN_RAD: f64 = std::f64::consts::PI / 360.0;

/// The limits, home, and the settled hand.
#[derive(Clone, Debug)]
pub struct Guard {
    limits: PlatformLimits,
    /// `home_from_hand` when the agent started (the platform's odometry) ...
    home_from_start: Isometry3<f64>,
    /// ... and the hand's first valid TF pose: `base_from_home = start * home_from_start⁻¹`.
    start: Option<Isometry3<f64>>,
    /// Where the last acknowledged motion left the hand (or the first valid TF).
    settled: Option<Isometry3<f64>>,
}

impl Default for Guard {
    fn default() -> Self {
        Guard { limits: PlatformLimits::default(), home_from_start: Isometry3::identity(), start: None, settled: None }
    }
}

/// Millimetres and degrees of `iso`, for messages.
fn mm_deg(iso: &Isometry3<f64>) -> (f64, f64) {
    (iso.translation.vector.norm() * 1e3, iso.rotation.angle().to_degrees())
}

impl Guard {
    /// The platform's limits, and its odometry when the agent started.
    pub fn set_limits(&mut self, limits: PlatformLimits, home_from_hand: Isometry3<f64>) {
        self.limits = limits;
        self.home_from_start = home_from_hand;
    }

    /// The hand's first valid TF pose: the settled pose until a motion is acknowledged.
    pub fn anchor(&mut self, base_from_hand: &Isometry3<f64>) {
        self.start.get_or_insert(*base_from_hand);
        self.settled.get_or_insert(*base_from_hand);
    }

    /// Where a motion left the hand, by validated TF.
    pub fn settled_at(&mut self, base_from_hand: &Isometry3<f64>) {
        self.settled = Some(*base_from_hand);
    }

    /// The settled pose, if there is one.
    pub fn settled(&self) -> Option<Isometry3<f64>> {
        self.settled
    }

    /// The goal of `motion` from `hand` (validated TF now), if it is where the command takes the
    /// settled hand and within the limits.
    pub fn goal(&mut self, hand: &Isometry3<f64>, motion: &Isometry3<f64>) -> Result<Isometry3<f64>, String> {
        self.anchor(hand);
        let settled = self.settled.unwrap_or(*hand);
        let goal = hand * motion;
        let (mm, deg) = mm_deg(&((settled * motion).inverse() * goal));
        if mm > GOAL_MARGIN_M * 1e3 || deg > GOAL_MARGIN_RAD.to_degrees() {
            return Err(format!(
                "the goal from TF is {mm:.1} mm, {deg:.2} deg from where the motion takes the hand's settled pose \
                 (at most {:.1} mm, {:.2} deg): TF moved without a motion (a TF fault, or the arm was moved)",
                GOAL_MARGIN_M * 1e3,
                GOAL_MARGIN_RAD.to_degrees()
            ));
        }
        self.check(&goal)?;
        Ok(goal)
    }

    /// Whether `goal` is within the step limit from the settled pose and inside the workspace
    /// (each with the margin). Without a settled pose nothing is allowed.
    pub fn check(&self, goal: &Isometry3<f64>) -> Result<(), String> {
        let (Some(settled), Some(start)) = (self.settled, self.start) else {
            return Err("the hand's pose is not known yet (no valid TF since the start)".into());
        };
        let l = &self.limits;
        let (mm, deg) = mm_deg(&(settled.inverse() * goal));
        if mm > (l.max_step_m + GOAL_MARGIN_M) * 1e3 || deg > (l.max_step_rad + GOAL_MARGIN_RAD).to_degrees() {
            return Err(format!(
                "the goal is {mm:.1} mm, {deg:.2} deg from the hand's settled pose: beyond the step limit \
                 ({:.1} mm, {:.2} deg)",
                l.max_step_m * 1e3,
                l.max_step_rad.to_degrees()
            ));
        }
        let home_from_goal = (start * self.home_from_start.inverse()).inverse() * goal;
        let (mm, deg) = mm_deg(&home_from_goal);
        if mm > (l.workspace_radius_m + GOAL_MARGIN_M) * 1e3
            || deg > (l.workspace_angle_rad + GOAL_MARGIN_RAD).to_degrees()
        {
            return Err(format!(
                "the goal is {mm:.1} mm, {deg:.2} deg from home: outside the workspace ({:.1} mm, {:.2} deg)",
                l.workspace_radius_m * 1e3,
                l.workspace_angle_rad.to_degrees()
            ));
        }
        if let Some(half) = l.workspace_box_m {
            for (i, axis) in ['x', 'y', 'z'].into_iter().enumerate() {
                let position = home_from_goal.translation.vector[i];
                if position.abs() > half[i] + GOAL_MARGIN_M {
                    return Err(format!(
                        "the goal is at {axis} = {:.1} mm from home: outside the workspace box (±{:.1} mm)",
                        position * 1e3,
                        half[i] * 1e3
                    ));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn start() -> Isometry3<f64> {
        Isometry3::new(Vector3::new(0.4, 0.1, 0.3), Vector3::new(0.0, 3.0, 0.0))
    }

    #[test]
    fn a_hand_that_moved_without_a_motion_sends_nothing() {
        let mut guard = Guard::default();
        guard.anchor(&start());
        let mm = Isometry3::translation(0.001, 0.0, 0.0);
        assert!(guard.goal(&start(), &mm).is_ok());
        let off = Isometry3::translation(0.5, 0.0, 0.0) * start();
        let why = guard.goal(&off, &mm).expect_err("TF 0.5 m off");
        assert!(why.contains("500.0 mm"), "{why}");
        assert!(why.contains("TF moved without a motion"), "{why}");
        // Within execution error of the settled pose: the goal follows TF.
        let near = Isometry3::translation(0.0005, 0.0, 0.0) * start();
        let goal = guard.goal(&near, &mm).unwrap();
        assert!((goal.translation.vector - (near * mm).translation.vector).norm() < 1e-12);
    }

    /// Steps of `step_m` along the hand's x from the start, each settled, until one is refused.
    fn walk(guard: &mut Guard, step_m: f64, steps: usize) -> Result<(), String> {
        guard.anchor(&start());
        let mut hand = start();
        for _ in 0..steps {
            hand = guard.goal(&hand, &Isometry3::translation(step_m, 0.0, 0.0))?;
            guard.settled_at(&hand);
        }
        Ok(())
    }

    fn limited(limits: PlatformLimits, home_from_start: Isometry3<f64>) -> Guard {
        let mut guard = Guard::default();
        guard.set_limits(limits, home_from_start);
        guard
    }

    #[test]
    fn a_goal_beyond_the_step_or_the_workspace_is_refused() {
        let d = PlatformLimits::default;
        let mut guard = limited(PlatformLimits { max_step_m: 0.01, ..d() }, Isometry3::identity());
        assert!(guard.check(&start()).unwrap_err().contains("not known yet"));
        let step = walk(&mut guard, 0.02, 1).unwrap_err();
        assert!(step.contains("step limit") && step.contains("20.0 mm"), "{step}");
        let radius =
            || limited(PlatformLimits { max_step_m: 0.02, workspace_radius_m: 0.03, ..d() }, Isometry3::identity());
        assert_eq!(walk(&mut radius(), 0.015, 2), Ok(()));
        let far = walk(&mut radius(), 0.015, 3).unwrap_err();
        assert!(far.contains("outside the workspace") && far.contains("45.0 mm"), "{far}");
        let boxed =
            || limited(PlatformLimits { workspace_box_m: Some([0.02, 0.5, 0.5]), ..d() }, Isometry3::identity());
        assert_eq!(walk(&mut boxed(), 0.01, 2), Ok(()));
        let outside = walk(&mut boxed(), 0.01, 3).unwrap_err();
        assert!(outside.contains("workspace box") && outside.contains("x = 30.0 mm"), "{outside}");
        // The odometry at start shifts home: a hand that started 25 mm from home may go 10 mm.
        let shifted =
            || limited(PlatformLimits { workspace_radius_m: 0.03, ..d() }, Isometry3::translation(0.025, 0.0, 0.0));
        assert_eq!(walk(&mut shifted(), 0.009, 1), Ok(()));
        assert!(walk(&mut shifted(), 0.015, 1).unwrap_err().contains("workspace"));
    }
}
