//! The rhythmic kind's closed loop: [`RhythmicStepper`] carries the cycle's phase and the
//! robot's offset from the cycle (crate docs, "Rhythmic kind").

use crate::cycle::{check_rhythm, offset, Cycle, Rhythm};
use crate::error::check_finite;
use crate::params::GenerateOptions;
use crate::rhythmic::RhythmicPrimitive;
use crate::{Error, Result};

/// Closed-loop execution of a [`RhythmicPrimitive`] ([`RhythmicPrimitive::stepper_with`]): it
/// carries the phase `theta` and the offset `e` of the robot from the cycle (scaled units, about
/// the centre). Each step takes the measured state `y`; at the first step, or when `y` is farther
/// than `relift_tolerance` times the cycle's extent from the last command (a push), the offset
/// is re-estimated, `e = y - a x*(theta)` (the first step also estimates the phase, as
/// [`RhythmicPrimitive::generate_with`] does for a start); otherwise it is corrected by the tracking
/// error, `e += y - command` (zero when the robot followed). Then
/// `theta += h`, `e <- rho^h e`, command `= c' + scale (a x*(theta) + e)`: the phase runs on
/// (the neutral direction of the cycle) and a push decays at `rho` per demo sample, so the robot
/// is back on the cycle, in phase with the unpushed motion, within `settle_cycles` periods up
/// to `settle_residual`. Without disturbance it reproduces [`RhythmicPrimitive::generate_with`] from
/// the first observation.
#[derive(Debug, Clone)]
pub struct RhythmicStepper {
    cycle: Cycle,
    /// The state rows of the cycle's modes (`m .. m + n`).
    rows: std::ops::Range<usize>,
    centre: Vec<f64>,
    scale: f64,
    amplitude: f64,
    /// The given phase (radians) of the first observation, or `None`: estimated.
    phase: Option<f64>,
    phase_grid: usize,
    h: f64,
    /// `rho^h`: the offset's decay per control step.
    decay: f64,
    /// Re-estimation threshold (scaled units).
    tolerance: f64,
    theta: f64,
    offset: Vec<f64>,
    /// The last command (scaled, about the centre).
    command: Vec<f64>,
    steps: usize,
    relifts: usize,
}

impl RhythmicStepper {
    /// Demo samples per control step, `h`.
    #[must_use]
    pub fn step_ratio(&self) -> f64 {
        self.h
    }

    /// How many steps re-estimated the offset from the measurement (the first always does).
    #[must_use]
    pub fn relifts(&self) -> usize {
        self.relifts
    }

    /// Steps taken so far.
    #[must_use]
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// The current phase, demo samples (that of the last command).
    #[must_use]
    pub fn phase(&self) -> f64 {
        self.theta
    }

    /// [`RhythmicStepper::step_into`] returning a new vector.
    ///
    /// # Errors
    /// As [`RhythmicStepper::step_into`].
    pub fn step(&mut self, observed: &[f64]) -> Result<Vec<f64>> {
        let mut out = vec![0.0; self.centre.len()];
        self.step_into(observed, &mut out)?;
        Ok(out)
    }

    /// Takes the measured state (user units) and writes the next commanded state into `out`
    /// (see [`RhythmicStepper`]).
    ///
    /// # Errors
    /// [`Error::WrongLength`], [`Error::NonFinite`] for a bad observation; [`Error::Diverged`].
    ///
    /// # Panics
    /// If `out` is not `n` long (caller bug).
    #[track_caller]
    pub fn step_into(&mut self, observed: &[f64], out: &mut [f64]) -> Result<()> {
        let n = self.centre.len();
        assert_eq!(
            out.len(),
            n,
            "RhythmicStepper::step_into: out has the wrong length"
        );
        if observed.len() != n {
            return Err(Error::WrongLength {
                what: "observed state",
                got: observed.len(),
                expected: n,
            });
        }
        check_finite("observed state", observed)?;
        let (a, c) = (self.amplitude, self.scale);
        let y: Vec<f64> = (0..n).map(|i| (observed[i] - self.centre[i]) / c).collect();
        if self.steps == 0 {
            self.theta = match self.phase {
                Some(ph) => ph / self.cycle.omega(),
                None => {
                    let ya: Vec<f64> = y.iter().map(|v| v / a).collect();
                    self.cycle
                        .nearest_phase(self.rows.clone(), self.phase_grid, &ya)
                        .1
                }
            };
        }
        let gap = (0..n)
            .map(|i| (y[i] - self.command[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        if self.steps == 0 || gap > self.tolerance {
            self.offset = offset(&self.cycle, self.rows.clone(), self.theta, &y, a);
            self.relifts += 1;
        } else {
            for ((o, yi), ci) in self.offset.iter_mut().zip(&y).zip(&self.command) {
                *o += yi - ci;
            }
        }
        self.theta += self.h;
        let mut xc = vec![0.0; n];
        self.cycle.series(self.theta, self.rows.clone(), &mut xc);
        for i in 0..n {
            self.offset[i] *= self.decay;
            self.command[i] = a * xc[i] + self.offset[i];
            out[i] = self.centre[i] + c * self.command[i];
        }
        self.steps += 1;
        if out.iter().any(|v| !v.is_finite()) {
            return Err(Error::Diverged {
                what: "commanded state",
                sample: self.steps,
            });
        }
        Ok(())
    }
}

impl RhythmicPrimitive {
    /// [`RhythmicPrimitive::stepper_with`] with [`Rhythm::default`].
    ///
    /// # Errors
    /// As [`RhythmicPrimitive::stepper_with`].
    pub fn stepper(&self, opts: &GenerateOptions) -> Result<RhythmicStepper> {
        self.stepper_with(opts, &Rhythm::default())
    }

    /// The closed-loop stepper ([`RhythmicStepper`]) at time scale `opts.tau` and control
    /// period `opts.dt`, about the centre `opts.goal` (`None`: the demo's), with the cycle
    /// scaled by `rhythm.amplitude`; the first observation's phase is `rhythm.phase` if given,
    /// else estimated. `opts.start` and `opts.samples` are ignored (the first observation is the
    /// start).
    ///
    /// # Errors
    /// As [`RhythmicPrimitive::generate_with`] for bad options.
    pub fn stepper_with(&self, opts: &GenerateOptions, rhythm: &Rhythm) -> Result<RhythmicStepper> {
        check_rhythm(rhythm)?;
        let l = self.lifting();
        let h = l.step_ratio(opts.tau, opts.dt)?;
        let centre = self.checked_centre(opts.goal.as_deref())?;
        let n = l.state_dim();
        let c = l.params().scale_factor;
        let cy = self.cycle();
        Ok(RhythmicStepper {
            cycle: cy.clone(),
            rows: self.state_rows(),
            centre,
            scale: c,
            amplitude: rhythm.amplitude,
            phase: rhythm.phase,
            phase_grid: l.params().cycle.phase_grid,
            h,
            decay: cy.rho().powf(h),
            tolerance: l.params().relift_tolerance * l.extent() / c,
            theta: 0.0,
            offset: vec![0.0; n],
            command: vec![0.0; n],
            steps: 0,
            relifts: 0,
        })
    }
}
