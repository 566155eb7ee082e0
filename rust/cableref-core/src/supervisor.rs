//! The one place that decides stop or go in the look-and-move loop (paper section 4.3: the loop
//! runs until every error is below its threshold; beyond the paper, it also stops on the
//! iteration budget, on divergence, on a stall, on the overall timeout and on a correction that
//! would leave the envelope).
//!
//! Every way a run ends is a [`RunStatus`], listed here once. The orchestration (Python: it
//! measures, moves and waits) asks the supervisor at each gate of an iteration and reports what
//! happened outside the decision (an [`Incident`]: the pattern lost, a stop requested, a plan
//! refused by the limits, a lost link ...); the supervisor says which status that ends the run
//! with. Per iteration, [`Supervisor::decide`] says continue, converged, max_iterations, stalled or
//! diverged, checked in this order:
//!
//! 1. converged: the strategy found every error below its threshold;
//! 2. max_iterations: the budget of corrections is spent;
//! 3. the divergence watch is updated (the error of the phase being corrected, see [`Phase`]);
//! 4. stalled: neither the orientation nor the position error reached a new best in
//!    `stall_iterations` corrections (each tracked on its own: while the paper's strategy works
//!    on the orientation, the position error stays where it is, and that is no stall);
//! 5. diverged: the phase's error grew `divergence_iterations` times in a row, each time above
//!    [`DIVERGENCE_FLOOR`] thresholds.
//!
//! Before a correction is sent, [`Supervisor::check_envelope`] bounds its total from the start
//! pose (`max_total_correction_mm` / `_deg` of a cell), and before each iteration
//! [`Supervisor::timed_out`] checks the overall timeout.

use crate::correction::Step;
use crate::rotation::{log, pose_parts, Pose};

/// How a referencing run ended: converged, or one of the safety stops, or ended from outside the
/// decision. The log's `status` is [`RunStatus::label`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RunStatus {
    /// Every error below its threshold.
    Converged,
    /// The budget of corrections spent.
    MaxIterations,
    /// No new best error in `stall_iterations` corrections.
    Stalled,
    /// The phase's error grew `divergence_iterations` times in a row (the loop returns to the
    /// start pose).
    Diverged,
    /// Not converged within the overall timeout.
    Timeout,
    /// A measurement failed (the pattern lost, too few frames).
    PatternLost,
    /// A correction refused before sending: its trajectory leaves the cable or workspace limits.
    Limits,
    /// A correction refused before sending: its total from the start pose leaves the envelope.
    Envelope,
    /// A lost link or device (the PLC, the camera).
    LinkLost,
    /// Ctrl-C or SIGTERM.
    Interrupted,
    /// Any other exception.
    Error,
    /// A stop requested from outside (the live view's HALT).
    Halted,
    /// The first correction planned and checked, nothing sent.
    DryRun,
    /// A move refused when the operator was asked.
    Declined,
    /// The pose never held still within the sensor's noise after a move (settle mode `still`).
    NotStill,
}

impl RunStatus {
    /// Every status, in the order above.
    pub const ALL: [RunStatus; 15] = [
        RunStatus::Converged,
        RunStatus::MaxIterations,
        RunStatus::Stalled,
        RunStatus::Diverged,
        RunStatus::Timeout,
        RunStatus::PatternLost,
        RunStatus::Limits,
        RunStatus::Envelope,
        RunStatus::LinkLost,
        RunStatus::Interrupted,
        RunStatus::Error,
        RunStatus::Halted,
        RunStatus::DryRun,
        RunStatus::Declined,
        RunStatus::NotStill,
    ];

    /// The status as the log, the JSON and the reports spell it.
    pub fn label(self) -> &'static str {
        match self {
            RunStatus::Converged => "converged",
            RunStatus::MaxIterations => "max_iterations",
            RunStatus::Stalled => "stalled",
            RunStatus::Diverged => "diverged",
            RunStatus::Timeout => "timeout",
            RunStatus::PatternLost => "pattern_lost",
            RunStatus::Limits => "limits",
            RunStatus::Envelope => "envelope",
            RunStatus::LinkLost => "link_lost",
            RunStatus::Interrupted => "interrupted",
            RunStatus::Error => "error",
            RunStatus::Halted => "halted",
            RunStatus::DryRun => "dry_run",
            RunStatus::Declined => "declined",
            RunStatus::NotStill => "not_still",
        }
    }

    /// The status of a label (as read back from a log); `None` for an unknown one.
    pub fn from_label(label: &str) -> Option<RunStatus> {
        RunStatus::ALL.into_iter().find(|s| s.label() == label)
    }
}

/// What the orchestration reports: an event outside the per-iteration decision.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Incident {
    /// A stop was requested (checked before every step, during the settle and the window).
    StopRequested,
    /// The measurement failed (the pattern lost, too few good frames).
    PatternLost,
    /// The pose never held still after a move (settle mode `still`).
    NotStill,
    /// The correction's trajectory was refused by the limits before anything was sent.
    PlanRefused,
    /// A dry run: the first correction was planned and checked; nothing is sent.
    DryRunPlanned,
    /// The operator declined the move.
    Declined,
    /// A link or device failed (an exception of the device class).
    LinkLost,
    /// Ctrl-C or SIGTERM.
    Interrupted,
    /// Any other exception.
    Error,
}

impl Incident {
    /// The status this incident ends a run with.
    pub fn status(self) -> RunStatus {
        match self {
            Incident::StopRequested => RunStatus::Halted,
            Incident::PatternLost => RunStatus::PatternLost,
            Incident::NotStill => RunStatus::NotStill,
            Incident::PlanRefused => RunStatus::Limits,
            Incident::DryRunPlanned => RunStatus::DryRun,
            Incident::Declined => RunStatus::Declined,
            Incident::LinkLost => RunStatus::LinkLost,
            Incident::Interrupted => RunStatus::Interrupted,
            Incident::Error => RunStatus::Error,
        }
    }
}

/// A correction whose total from the start pose is past the envelope: which bound, how far the
/// pose is from the start (m or rad) and the bound (same unit).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EnvelopeBreach {
    Position { distance_m: f64, limit_m: f64 },
    Orientation { angle_rad: f64, limit_rad: f64 },
}

/// Wobbles of the error at the measurement's floor (up to this many thresholds) are not
/// divergence: they end as a stall.
pub const DIVERGENCE_FLOOR: f64 = 3.0;

/// The budgets and bounds of the loop (from `[procedure]` of a cell file).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopRules {
    /// Corrections allowed before giving up.
    pub max_iterations: usize,
    /// Growths in a row of the phase's error that make a divergence.
    pub divergence_iterations: usize,
    /// Corrections without a new best error (orientation or position) that make a stall.
    pub stall_iterations: usize,
    /// The overall time budget of a run (s).
    pub timeout_s: f64,
    /// The largest distance of a commanded position from the start pose (m).
    pub max_total_correction_m: f64,
    /// The largest angle of a commanded orientation from the start pose (rad).
    pub max_total_correction_rad: f64,
}

impl StopRules {
    /// The budgets of the iterations alone, with no timeout and no envelope.
    pub fn iterations(
        max_iterations: usize,
        divergence_iterations: usize,
        stall_iterations: usize,
    ) -> StopRules {
        StopRules {
            max_iterations,
            divergence_iterations,
            stall_iterations,
            timeout_s: f64::INFINITY,
            max_total_correction_m: f64::INFINITY,
            max_total_correction_rad: f64::INFINITY,
        }
    }
}

/// What a step corrects, and so which error the divergence watch follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// An elementary rotation, or a twist without translation (geodesic): rotating about P moves
    /// P' by the lever arm, and that position error is the next phase's, not divergence. The
    /// orientation error is watched.
    Rotate,
    /// A translation: the position error is watched.
    Translate,
    /// A 6-DOF twist: the larger of both errors is watched.
    Twist,
}

impl Phase {
    /// The phase of a step; `None` for [`Step::Converged`].
    pub fn of(step: &Step) -> Option<Phase> {
        match step {
            Step::Converged => None,
            Step::Rotate { .. } => Some(Phase::Rotate),
            Step::Translate { .. } => Some(Phase::Translate),
            Step::Twist { delta, .. } => Some(if delta.iter().any(|v| *v != 0.0) {
                Phase::Twist
            } else {
                Phase::Rotate
            }),
        }
    }
}

/// The decision for one iteration (the run's status unless it is `Continue`: [`Verdict::status`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// Make the move.
    Continue,
    Converged,
    MaxIterations,
    /// No new best in `stall_iterations` corrections; the best errors seen (thresholds).
    Stalled {
        best_orientation: f64,
        best_position: f64,
    },
    /// The phase's error grew `growing` times in a row.
    Diverged {
        growing: usize,
    },
}

impl Verdict {
    /// The status the run ends with; `None` for `Continue`.
    pub fn status(&self) -> Option<RunStatus> {
        match self {
            Verdict::Continue => None,
            Verdict::Converged => Some(RunStatus::Converged),
            Verdict::MaxIterations => Some(RunStatus::MaxIterations),
            Verdict::Stalled { .. } => Some(RunStatus::Stalled),
            Verdict::Diverged { .. } => Some(RunStatus::Diverged),
        }
    }
}

// Python's max(a, b) and min(a, b), kept exactly (NaN included): the first unless the second is
// strictly larger (smaller).
fn first_unless_larger(a: f64, b: f64) -> f64 {
    if b > a {
        b
    } else {
        a
    }
}

fn first_unless_smaller(a: f64, b: f64) -> f64 {
    if b < a {
        b
    } else {
        a
    }
}

/// The state of the stop/go decision over one referencing run.
#[derive(Debug, Clone, PartialEq)]
pub struct Supervisor {
    pub rules: StopRules,
    last: Option<(Phase, f64)>,
    growing: usize,
    best: (f64, f64),
    best_at: usize,
}

impl Supervisor {
    pub fn new(rules: StopRules) -> Supervisor {
        Supervisor {
            rules,
            last: None,
            growing: 0,
            best: (f64::INFINITY, f64::INFINITY),
            best_at: 0,
        }
    }

    /// Decide on iteration `iteration` (the corrections made so far) with the `step` the strategy
    /// chose and the largest `orientation` and `position` errors in units of their thresholds.
    pub fn decide(
        &mut self,
        iteration: usize,
        step: &Step,
        orientation: f64,
        position: f64,
    ) -> Verdict {
        let Some(phase) = Phase::of(step) else {
            return Verdict::Converged;
        };
        if iteration >= self.rules.max_iterations {
            return Verdict::MaxIterations;
        }
        let growing = self.watch(phase, orientation, position);
        if orientation < self.best.0 || position < self.best.1 {
            self.best = (
                first_unless_smaller(orientation, self.best.0),
                first_unless_smaller(position, self.best.1),
            );
            self.best_at = iteration;
        } else if iteration.saturating_sub(self.best_at) >= self.rules.stall_iterations {
            return Verdict::Stalled {
                best_orientation: self.best.0,
                best_position: self.best.1,
            };
        }
        if growing >= self.rules.divergence_iterations {
            return Verdict::Diverged { growing };
        }
        Verdict::Continue
    }

    /// Whether the run has used up its time (`elapsed_s` since it started; strictly past
    /// `timeout_s`).
    pub fn timed_out(&self, elapsed_s: f64) -> bool {
        elapsed_s > self.rules.timeout_s
    }

    /// The status an incident ends the run with.
    pub fn on_incident(&self, incident: Incident) -> RunStatus {
        incident.status()
    }

    /// Whether a commanded `pose` stays within the envelope around the run's `start` pose: the
    /// distance of its position, then the geodesic angle of its orientation (status `Envelope`
    /// when not).
    pub fn check_envelope(&self, start: &Pose, pose: &Pose) -> Option<EnvelopeBreach> {
        let (r0, rot0) = pose_parts(start);
        let (r, rot) = pose_parts(pose);
        let distance_m = (r - r0).norm();
        if distance_m > self.rules.max_total_correction_m {
            return Some(EnvelopeBreach::Position {
                distance_m,
                limit_m: self.rules.max_total_correction_m,
            });
        }
        let angle_rad = log(&(rot * rot0.inverse())).norm();
        if angle_rad > self.rules.max_total_correction_rad {
            return Some(EnvelopeBreach::Orientation {
                angle_rad,
                limit_rad: self.rules.max_total_correction_rad,
            });
        }
        None
    }

    /// Record one decision's phase with the errors it was made on; returns how many times in a
    /// row the phase's error grew (above the floor).
    fn watch(&mut self, phase: Phase, orientation: f64, position: f64) -> usize {
        let metric = match phase {
            Phase::Rotate => orientation,
            Phase::Translate => position,
            Phase::Twist => first_unless_larger(orientation, position),
        };
        let grew = matches!(self.last, Some((p, m)) if p == phase && metric > m && metric > DIVERGENCE_FLOOR);
        self.growing = if grew { self.growing + 1 } else { 0 };
        self.last = Some((phase, metric));
        self.growing
    }

    /// How many times in a row the watched error grew, as of the last decision.
    pub fn growing(&self) -> usize {
        self.growing
    }

    /// The best orientation and position errors seen (thresholds; infinite before any).
    pub fn best(&self) -> (f64, f64) {
        self.best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    const RULES: StopRules = StopRules {
        max_iterations: 30,
        divergence_iterations: 3,
        stall_iterations: 10,
        timeout_s: f64::INFINITY,
        max_total_correction_m: f64::INFINITY,
        max_total_correction_rad: f64::INFINITY,
    };

    fn rot() -> Step {
        Step::Rotate {
            axis: 0,
            angle: 0.01,
        }
    }
    fn tr() -> Step {
        Step::Translate {
            delta: Vector3::new(1e-3, 0.0, 0.0),
        }
    }
    fn twist(delta: f64) -> Step {
        Step::Twist {
            delta: Vector3::new(delta, 0.0, 0.0),
            rotvec: Vector3::new(0.0, 0.0, 0.01),
        }
    }

    #[test]
    fn converged_comes_first() {
        let mut s = Supervisor::new(StopRules {
            max_iterations: 0,
            ..RULES
        });
        assert_eq!(s.decide(5, &Step::Converged, 0.5, 0.5), Verdict::Converged);
        assert_eq!(s.decide(5, &rot(), 0.5, 0.5), Verdict::MaxIterations);
    }

    #[test]
    fn max_iterations_before_the_watch() {
        let mut s = Supervisor::new(RULES);
        assert_eq!(s.decide(29, &tr(), 1.0, 50.0), Verdict::Continue);
        assert_eq!(s.decide(30, &tr(), 1.0, 80.0), Verdict::MaxIterations);
        // the refused iteration did not count as a growth
        assert_eq!(s.growing(), 0);
    }

    #[test]
    fn divergence_watches_the_phase_above_the_floor() {
        let mut s = Supervisor::new(RULES);
        let v: Vec<_> = [40.0, 80.0, 120.0, 160.0]
            .iter()
            .enumerate()
            .map(|(i, p)| s.decide(i, &tr(), 0.5, *p))
            .collect();
        assert_eq!(v[..3], [Verdict::Continue; 3]);
        assert_eq!(v[3], Verdict::Diverged { growing: 3 });
        // below the floor a growing error is a wobble, not divergence
        let mut s = Supervisor::new(RULES);
        for (i, p) in [1.0, 1.5, 2.0, 2.5, 2.9].iter().enumerate() {
            assert_eq!(s.decide(i, &tr(), 0.5, *p), Verdict::Continue);
            assert_eq!(s.growing(), 0);
        }
        // a change of phase restarts the count
        let mut s = Supervisor::new(RULES);
        s.decide(0, &tr(), 50.0, 40.0);
        s.decide(1, &tr(), 50.0, 80.0);
        s.decide(2, &rot(), 60.0, 90.0);
        assert_eq!(s.growing(), 0);
    }

    #[test]
    fn a_twist_without_translation_is_the_rotate_phase() {
        // geodesic: pure rotations while the lever arm drags the position error up
        let mut s = Supervisor::new(RULES);
        for (i, (a, p)) in [(300.0, 0.0), (200.0, 90.0), (100.0, 180.0)]
            .into_iter()
            .enumerate()
        {
            assert_eq!(s.decide(i, &twist(0.0), a, p), Verdict::Continue);
            assert_eq!(s.growing(), 0);
        }
        // and an elementary rotation continues that phase: the orientation growing is divergence
        let got: Vec<_> = [150.0, 200.0, 260.0]
            .into_iter()
            .enumerate()
            .map(|(i, a)| {
                let step = if i == 1 { rot() } else { twist(0.0) };
                s.decide(3 + i, &step, a, 0.0);
                s.growing()
            })
            .collect();
        assert_eq!(got, [1, 2, 3]);
        // a 6-DOF twist watches the larger of both errors; -0.0 is no translation
        let mut s = Supervisor::new(RULES);
        let got: Vec<_> = [(5.0, 50.0), (60.0, 4.0), (70.0, 2.0)]
            .into_iter()
            .enumerate()
            .map(|(i, (a, p))| {
                s.decide(i, &twist(1e-3), a, p);
                s.growing()
            })
            .collect();
        assert_eq!(got, [0, 1, 2]);
        assert_eq!(Phase::of(&twist(-0.0)), Some(Phase::Rotate));
        assert_eq!(Phase::of(&twist(f64::NAN)), Some(Phase::Twist));
        assert_eq!(Phase::of(&Step::Converged), None);
    }

    #[test]
    fn stall_when_neither_error_improves() {
        let mut s = Supervisor::new(StopRules {
            stall_iterations: 3,
            ..RULES
        });
        assert_eq!(s.decide(0, &tr(), 2.0, 2.0), Verdict::Continue);
        // the orientation alone improving is progress
        assert_eq!(s.decide(1, &tr(), 1.0, 2.5), Verdict::Continue);
        assert_eq!(s.best(), (1.0, 2.0));
        assert_eq!(s.decide(2, &tr(), 1.5, 2.5), Verdict::Continue);
        assert_eq!(s.decide(3, &tr(), 1.5, 2.0), Verdict::Continue);
        assert_eq!(
            s.decide(4, &tr(), 1.0, 2.1),
            Verdict::Stalled {
                best_orientation: 1.0,
                best_position: 2.0
            }
        );
    }

    #[test]
    fn stall_is_checked_before_divergence() {
        // growing above the floor without any new best: both rules fire on the same iteration,
        // and the stall (checked first) wins
        let mut s = Supervisor::new(StopRules {
            stall_iterations: 3,
            ..RULES
        });
        assert_eq!(s.decide(0, &tr(), 1.0, 10.0), Verdict::Continue);
        assert_eq!(s.decide(1, &tr(), 1.0, 20.0), Verdict::Continue);
        assert_eq!(s.decide(2, &tr(), 1.0, 30.0), Verdict::Continue);
        assert!(matches!(
            s.decide(3, &tr(), 1.0, 40.0),
            Verdict::Stalled { .. }
        ));
        let mut s = Supervisor::new(RULES);
        for (i, p) in [10.0, 20.0, 30.0].into_iter().enumerate() {
            s.decide(i, &tr(), 1.0, p);
        }
        assert_eq!(
            s.decide(3, &tr(), 1.0, 40.0),
            Verdict::Diverged { growing: 3 }
        );
    }

    #[test]
    fn every_status_has_one_label() {
        let labels: std::collections::HashSet<_> =
            RunStatus::ALL.iter().map(|s| s.label()).collect();
        assert_eq!(labels.len(), RunStatus::ALL.len());
        for s in RunStatus::ALL {
            assert_eq!(RunStatus::from_label(s.label()), Some(s));
        }
        assert_eq!(RunStatus::from_label("continue"), None);
        assert_eq!(Verdict::Continue.status(), None);
        assert_eq!(
            Verdict::Diverged { growing: 3 }.status(),
            Some(RunStatus::Diverged)
        );
    }

    #[test]
    fn the_timeout_is_strictly_past_the_budget() {
        let s = Supervisor::new(StopRules {
            timeout_s: 60.0,
            ..RULES
        });
        assert!(!s.timed_out(60.0));
        assert!(s.timed_out(60.000001));
        assert!(!Supervisor::new(RULES).timed_out(1e300));
    }

    #[test]
    fn incidents_end_with_their_status() {
        let s = Supervisor::new(RULES);
        assert_eq!(s.on_incident(Incident::StopRequested), RunStatus::Halted);
        assert_eq!(s.on_incident(Incident::PlanRefused), RunStatus::Limits);
        assert_eq!(s.on_incident(Incident::LinkLost), RunStatus::LinkLost);
        assert_eq!(s.on_incident(Incident::DryRunPlanned), RunStatus::DryRun);
    }

    #[test]
    fn the_envelope_bounds_position_then_orientation() {
        let s = Supervisor::new(StopRules {
            max_total_correction_m: 0.02,
            max_total_correction_rad: 2f64.to_radians(),
            ..RULES
        });
        let start: Pose = [1.0, 2.0, 3.0, 0.1, -0.2, 0.3];
        let mut p = start;
        p[0] += 0.019;
        p[5] += 1.9f64.to_radians();
        assert_eq!(s.check_envelope(&start, &p), None);
        p[1] += 0.01; // sqrt(0.019^2 + 0.01^2) = 0.02147 m
        match s.check_envelope(&start, &p) {
            Some(EnvelopeBreach::Position {
                distance_m,
                limit_m,
            }) => {
                assert!((distance_m - 0.0214709).abs() < 1e-6 && limit_m == 0.02)
            }
            other => panic!("{other:?}"),
        }
        let mut q = start;
        q[4] += 2.1f64.to_radians();
        match s.check_envelope(&start, &q) {
            Some(EnvelopeBreach::Orientation { angle_rad, .. }) => {
                assert!((angle_rad.to_degrees() - 2.1).abs() < 1e-9)
            }
            other => panic!("{other:?}"),
        }
    }
}
