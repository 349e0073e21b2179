//! Per-camera memory over the [`Detector`]: frames arrive tagged by camera, each camera keeps
//! its own state, and two rules decide, before a batch runs, which frames go through extras and
//! heads whatever the gate says:
//!
//! - **hold** (hysteresis): after a frame that was dispatched with a detection scoring at least
//!   [`CameraPolicy::hold_score`], or whose gate probability is above
//!   [`CameraPolicy::hold_gate`], the camera's next [`CameraPolicy::hold`] frames are dispatched;
//! - **watchdog**: a camera skipped [`CameraPolicy::max_skip`] frames in a row has its next
//!   frame dispatched.
//!
//! Frame counts only, no clocks: the same frames give the same decisions. Each frame is
//! reported with its [`Reason`] and gate probability. The rules are [`CameraState`], usable
//! without a GPU (replaying recorded gate outputs); [`Cameras`] runs them over a detector,
//! passing the forced frames as [`RunOptions::also_dispatch`].
//!
//! A second gate (an early-exit cascade) adds a field to [`CameraPolicy`] (construct it with
//! `..Default::default()`) and a variant to [`Reason`] (non-exhaustive): forced frames go
//! through every gate, so the state and the detector call stay as they are.

use crate::detector::{Detector, Frame, GateMode, RunOptions, Timing};
use crate::error::{Error, Result};
use crate::preprocess::FrameSource;

/// The memory rules. `Default` is the policy chosen from the measurements in
/// docs/CAMERAS.md; [`CameraPolicy::off`] is the paper's frame-alone gate.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraPolicy {
    /// Frames a camera stays dispatched after a triggering frame (0: no hold).
    pub hold: u32,
    /// Detection score at or above which a dispatched frame triggers the hold (the display score).
    pub hold_score: f32,
    /// Gate probability above which a frame triggers the hold; not below the detector's gate
    /// threshold.
    pub hold_gate: f32,
    /// Most frames in a row a camera is skipped; the next one is dispatched (`None`: no watchdog).
    pub max_skip: Option<u32>,
}

impl Default for CameraPolicy {
    fn default() -> Self {
        CameraPolicy { hold: 2, hold_score: 0.5, hold_gate: 0.7, max_skip: Some(2) }
    }
}

impl CameraPolicy {
    /// No memory: every frame is judged alone (the paper's gate).
    pub fn off() -> Self {
        CameraPolicy { hold: 0, max_skip: None, ..Default::default() }
    }

    /// Check the values against a detector's gate threshold.
    pub fn validate(&self, gate_threshold: f32) -> Result<()> {
        let unit = |v: f32| v.is_finite() && (0.0..=1.0).contains(&v);
        if !unit(self.hold_score) {
            let reason = format!("{} is not in [0, 1]", self.hold_score);
            return Err(Error::InvalidOption { option: "hold_score", reason });
        }
        if !unit(self.hold_gate) || self.hold_gate < gate_threshold {
            let reason = format!("{} is not in [gate threshold {gate_threshold}, 1]", self.hold_gate);
            return Err(Error::InvalidOption { option: "hold_gate", reason });
        }
        Ok(())
    }
}

/// Why a frame went through extras and heads, or did not.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Reason {
    /// The gate dispatched it (or the detector runs ungated).
    Gate,
    /// The gate would have skipped it; a recent detection or confident gate held the camera.
    Hold,
    /// The gate would have skipped it; the camera had been skipped `max_skip` frames in a row.
    Watchdog,
    /// Skipped (or the frame failed).
    Skipped,
}

impl Reason {
    pub fn name(self) -> &'static str {
        match self {
            Reason::Gate => "gate",
            Reason::Hold => "hold",
            Reason::Watchdog => "watchdog",
            Reason::Skipped => "skipped",
        }
    }
}

/// What the detector made of one frame, as far as the memory rules care.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    /// The frame went through extras and heads.
    pub dispatched: bool,
    /// The gate alone would have dispatched it.
    pub gate_passed: bool,
    pub gate_prob: Option<f32>,
    /// Highest detection score (dispatched frames).
    pub best_score: Option<f32>,
}

impl Outcome {
    /// A frame that failed (bad pixels): not dispatched, nothing seen.
    pub const FAILED: Outcome = Outcome { dispatched: false, gate_passed: false, gate_prob: None, best_score: None };
}

/// One camera's memory: frame counts only.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CameraState {
    /// Frames recorded so far.
    pub frames: u64,
    /// Frames still held dispatched.
    pub hold_left: u32,
    /// Frames skipped in a row up to now.
    pub skipped_run: u32,
}

impl CameraState {
    /// What the rules force for this camera's next frame, known before the batch: `Hold`,
    /// `Watchdog`, or `None` (the gate decides).
    pub fn forced(&self, p: &CameraPolicy) -> Option<Reason> {
        if self.hold_left > 0 {
            Some(Reason::Hold)
        } else if p.max_skip.is_some_and(|m| self.skipped_run >= m) {
            Some(Reason::Watchdog)
        } else {
            None
        }
    }

    /// Record the next frame's outcome (`forced` is what [`CameraState::forced`] said before
    /// it ran) and return its reason. A failed frame counts as skipped and keeps the hold.
    pub fn record(&mut self, p: &CameraPolicy, forced: Option<Reason>, o: Outcome) -> Reason {
        self.frames += 1;
        let reason = match (o.dispatched, o.gate_passed, forced) {
            (false, _, _) => Reason::Skipped,
            (true, false, Some(r)) => r,
            (true, _, _) => Reason::Gate,
        };
        self.skipped_run = if o.dispatched { 0 } else { self.skipped_run.saturating_add(1) };
        let seen = o.dispatched && o.best_score.is_some_and(|s| s >= p.hold_score);
        if seen || o.gate_prob.is_some_and(|g| g > p.hold_gate) {
            self.hold_left = p.hold;
        } else if o.dispatched {
            self.hold_left = self.hold_left.saturating_sub(1);
        }
        reason
    }
}

/// One camera's frame of a [`Cameras::step`].
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct CameraFrame {
    pub camera: usize,
    /// The frame's position in its camera's stream (0, 1, ...).
    pub index: u64,
    pub reason: Reason,
    pub gate_prob: Option<f32>,
    pub frame: Frame,
}

/// Everything one step produced.
#[derive(Debug)]
pub struct StepReport {
    /// Per input frame, in input order: its result or why it could not be processed.
    pub frames: Vec<Result<CameraFrame>>,
    pub timing: Timing,
}

/// A fixed set of cameras over one detector, each with its own [`CameraState`].
#[derive(Debug)]
pub struct Cameras<'d> {
    det: &'d Detector,
    policy: CameraPolicy,
    states: Vec<CameraState>,
}

impl<'d> Cameras<'d> {
    /// `count` cameras, numbered 0..count, over `det` (its gate threshold bounds `hold_gate`).
    pub fn new(det: &'d Detector, count: usize, policy: CameraPolicy) -> Result<Self> {
        if count == 0 {
            return Err(Error::InvalidOption { option: "cameras", reason: "must be at least 1".into() });
        }
        policy.validate(det.gate_threshold())?;
        Ok(Cameras { det, policy, states: vec![CameraState::default(); count] })
    }

    pub fn policy(&self) -> &CameraPolicy {
        &self.policy
    }

    pub fn state(&self, camera: usize) -> Option<&CameraState> {
        self.states.get(camera)
    }

    /// Run one frame per listed camera (`cameras[i]` took `images[i]`; each camera at most
    /// once) as one detector call. Unknown or repeated cameras fail the whole step before any
    /// GPU work; a bad image fails alone and counts as a skipped frame of its camera.
    pub fn step<I: FrameSource>(&mut self, cameras: &[usize], images: &[I]) -> Result<StepReport> {
        self.check(cameras, images.len())?;
        let forced: Vec<Option<Reason>> = cameras.iter().map(|&c| self.states[c].forced(&self.policy)).collect();
        let flags: Vec<bool> = forced.iter().map(Option::is_some).collect();
        let ro = RunOptions { also_dispatch: Some(&flags), ..Default::default() };
        let report = self.det.run_with(images, &ro)?;
        let gated = self.det.options().gate == GateMode::Gated;
        let threshold = self.det.gate_threshold();
        // A frame passes the gates when it passes both: a forced frame the early gate would
        // have stopped went on for its hold or watchdog, whatever the gate after it says.
        let early = self.det.has_early_gate().then(|| self.det.early_gate_threshold());
        let passes = |f: &crate::Frame| {
            let early_ok = early.is_none_or(|t| f.early_gate_prob.is_some_and(|e| e > t));
            early_ok && f.gate_prob.is_some_and(|p| p > threshold)
        };
        let mut frames = Vec::with_capacity(images.len());
        for ((&c, f), r) in cameras.iter().zip(forced).zip(report.frames) {
            let state = &mut self.states[c];
            let index = state.frames;
            frames.push(r.map(|frame| {
                let o = Outcome {
                    dispatched: frame.dispatched,
                    gate_passed: !gated || passes(&frame),
                    gate_prob: frame.gate_prob,
                    best_score: frame.detections.iter().map(|d| d.score).reduce(f32::max),
                };
                let reason = state.record(&self.policy, f, o);
                CameraFrame { camera: c, index, reason, gate_prob: frame.gate_prob, frame }
            }));
            if matches!(frames.last(), Some(Err(_))) {
                state.record(&self.policy, f, Outcome::FAILED);
            }
        }
        Ok(StepReport { frames, timing: report.timing })
    }

    fn check(&self, cameras: &[usize], images: usize) -> Result<()> {
        if cameras.len() != images {
            let reason = format!("{} camera tags for {images} images", cameras.len());
            return Err(Error::InvalidOption { option: "cameras", reason });
        }
        let mut seen = vec![false; self.states.len()];
        for &c in cameras {
            match seen.get_mut(c) {
                None => return Err(Error::UnknownCamera { camera: c, cameras: self.states.len() }),
                Some(true) => return Err(Error::DuplicateCamera { camera: c }),
                Some(s) => *s = true,
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Drive one camera through gate decisions (`true`: the gate dispatches, with a detection
    /// scoring 0.9) and return the reasons.
    fn replay(p: &CameraPolicy, gate: &[bool]) -> Vec<Reason> {
        let mut s = CameraState::default();
        gate.iter()
            .map(|&g| {
                let f = s.forced(p);
                let dispatched = g || f.is_some();
                let o = Outcome { dispatched, gate_passed: g, gate_prob: Some(0.5), best_score: g.then_some(0.9) };
                s.record(p, f, o)
            })
            .collect()
    }

    #[test]
    fn hold_lasts_exactly_hold_frames() {
        for hold in [0u32, 1, 3, 7] {
            let p = CameraPolicy { hold, max_skip: None, ..Default::default() };
            let mut gate = vec![true];
            gate.extend([false; 12]);
            let r = replay(&p, &gate);
            assert_eq!(r[0], Reason::Gate);
            let held = r[1..].iter().take_while(|&&x| x == Reason::Hold).count();
            assert_eq!(held, hold as usize, "hold {hold}: {r:?}");
            assert!(r[1 + held..].iter().all(|&x| x == Reason::Skipped), "hold {hold}: {r:?}");
        }
    }

    #[test]
    fn held_frames_without_detection_do_not_extend_the_hold() {
        // Held frames see nothing (best_score None): the hold runs out after `hold` frames.
        let p = CameraPolicy { hold: 2, max_skip: None, ..Default::default() };
        assert_eq!(
            replay(&p, &[true, false, false, false, true, false, false, false]),
            [
                Reason::Gate,
                Reason::Hold,
                Reason::Hold,
                Reason::Skipped,
                Reason::Gate,
                Reason::Hold,
                Reason::Hold,
                Reason::Skipped
            ]
        );
    }

    #[test]
    fn confident_gate_triggers_the_hold_and_weak_detections_do_not() {
        let p = CameraPolicy { hold: 1, hold_score: 0.5, hold_gate: 0.8, max_skip: None };
        let mut s = CameraState::default();
        let o = |dispatched, prob, score| Outcome {
            dispatched,
            gate_passed: dispatched,
            gate_prob: Some(prob),
            best_score: score,
        };
        s.record(&p, None, o(true, 0.6, Some(0.49)));
        assert_eq!(s.forced(&p), None, "score 0.49 < hold_score");
        s.record(&p, None, o(true, 0.6, Some(0.5)));
        assert_eq!(s.forced(&p), Some(Reason::Hold), "score at hold_score triggers");
        s.record(&p, Some(Reason::Hold), o(true, 0.1, None));
        assert_eq!(s.forced(&p), None);
        s.record(&p, None, o(true, 0.81, None));
        assert_eq!(s.forced(&p), Some(Reason::Hold), "gate above hold_gate triggers");
    }

    #[test]
    fn watchdog_fires_at_max_skip_plus_one() {
        for m in [0u32, 1, 2, 5] {
            let p = CameraPolicy { hold: 0, max_skip: Some(m), ..Default::default() };
            let r = replay(&p, &[false; 20]);
            for (i, x) in r.iter().enumerate() {
                let want = if (i + 1) % (m as usize + 1) == 0 { Reason::Watchdog } else { Reason::Skipped };
                assert_eq!(*x, want, "max_skip {m}, frame {i}: {r:?}");
            }
        }
    }

    #[test]
    fn gate_reason_wins_over_forced() {
        let p = CameraPolicy { hold: 2, max_skip: Some(1), ..Default::default() };
        // Held frames the gate dispatches anyway are the gate's.
        assert_eq!(
            replay(&p, &[true, true, false, false, false]),
            [Reason::Gate, Reason::Gate, Reason::Hold, Reason::Hold, Reason::Skipped]
        );
    }

    #[test]
    fn failed_frames_count_as_skipped_and_keep_the_hold() {
        let p = CameraPolicy { hold: 1, max_skip: Some(2), ..Default::default() };
        let mut s = CameraState::default();
        s.record(&p, None, Outcome { dispatched: true, gate_passed: true, gate_prob: None, best_score: Some(0.9) });
        assert_eq!(s.record(&p, Some(Reason::Hold), Outcome::FAILED), Reason::Skipped);
        assert_eq!((s.hold_left, s.skipped_run), (1, 1));
    }

    #[test]
    fn policy_values_are_checked() {
        let ok = CameraPolicy::default();
        assert!(ok.validate(0.5).is_ok());
        for (bad, option) in [
            (CameraPolicy { hold_score: 1.5, ..ok.clone() }, "hold_score"),
            (CameraPolicy { hold_score: f32::NAN, ..ok.clone() }, "hold_score"),
            (CameraPolicy { hold_gate: 0.3, ..ok.clone() }, "hold_gate"),
            (CameraPolicy { hold_gate: -0.1, ..ok.clone() }, "hold_gate"),
        ] {
            match bad.validate(0.5) {
                Err(Error::InvalidOption { option: o, .. }) => assert_eq!(o, option),
                other => panic!("{bad:?}: {other:?}"),
            }
        }
    }
}
