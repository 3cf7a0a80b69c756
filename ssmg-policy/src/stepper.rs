//! A navigator stepped on a thread of its own, so that the caller's loop goes on while
//! a step waits for a model.
//!
//! A vision-language model takes 0.5 to 5 s an answer, and a step that asks one does
//! not return until it has. A robot's loop cannot wait that long: its sensors must be
//! read (or their queues overflow and its liveness checks fire), its status published,
//! and its base told to stop (a base holds the last twist it was sent). [`Stepper`]
//! runs each [`Navigator::step`] on a worker thread; the caller polls it and, while a
//! step is out, does the rest of its loop. The navigator waits for its answers: it
//! sees the robot as it was when the step began, and the caller holds the robot still
//! until the command comes back.

use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::{DriverObservation, Navigator, PolicyError, StepOutcome};

type Stepped = (Box<Navigator>, Result<StepOutcome, PolicyError>);

enum State {
    /// Between steps: the navigator is the caller's to read and change.
    Idle(Box<Navigator>),
    /// A step is out on its thread.
    Stepping {
        worker: JoinHandle<Stepped>,
        since: Instant,
    },
    /// A step panicked: the navigator went with it.
    Lost,
}

/// A [`Navigator`] whose steps run on a worker thread.
///
/// ```
/// # use ssmg_policy::{Stepper, Navigator};
/// # fn demo(nav: Navigator, obs: ssmg_policy::DriverObservation) -> Result<(), ssmg_policy::PolicyError> {
/// let mut stepper = Stepper::new(nav);
/// stepper.start(obs)?;
/// let outcome = loop {
///     if let Some(outcome) = stepper.poll() {
///         break outcome?;
///     }
///     // The robot's loop: read sensors, publish a status, send a zero twist.
///     std::thread::sleep(std::time::Duration::from_millis(1));
/// };
/// # let _ = outcome;
/// # Ok(())
/// # }
/// ```
pub struct Stepper {
    state: State,
}

impl std::fmt::Debug for Stepper {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let state = match &self.state {
            State::Idle(_) => "idle",
            State::Stepping { .. } => "stepping",
            State::Lost => "lost",
        };
        write!(f, "Stepper({state})")
    }
}

fn lost() -> PolicyError {
    PolicyError::Driver("the navigator was lost to a step that panicked".into())
}

impl Stepper {
    /// A stepper over `navigator`, idle.
    #[must_use]
    pub fn new(navigator: Navigator) -> Self {
        Self {
            state: State::Idle(Box::new(navigator)),
        }
    }

    /// The navigator between steps; `None` while a step is out (or after one panicked).
    pub fn navigator(&mut self) -> Option<&mut Navigator> {
        match &mut self.state {
            State::Idle(nav) => Some(nav),
            State::Stepping { .. } | State::Lost => None,
        }
    }

    /// How long the step that is out has been running; `None` between steps.
    #[must_use]
    pub fn stepping_for(&self) -> Option<Duration> {
        match &self.state {
            State::Stepping { since, .. } => Some(since.elapsed()),
            State::Idle(_) | State::Lost => None,
        }
    }

    /// Starts a step on `observation`. A step already out is an error, as is a
    /// navigator lost to a panic; the observation is dropped.
    pub fn start(&mut self, observation: DriverObservation) -> Result<(), PolicyError> {
        self.start_with(observation, Navigator::step)
    }

    /// Starts mapping `observation` without a goal ([`Navigator::map`]: its detector
    /// may be a slow model too), as [`Self::start`] does a step.
    pub fn start_mapping(&mut self, observation: DriverObservation) -> Result<(), PolicyError> {
        self.start_with(observation, Navigator::map)
    }

    fn start_with(
        &mut self,
        observation: DriverObservation,
        work: fn(&mut Navigator, &DriverObservation) -> Result<StepOutcome, PolicyError>,
    ) -> Result<(), PolicyError> {
        match std::mem::replace(&mut self.state, State::Lost) {
            State::Idle(mut nav) => {
                let worker = std::thread::Builder::new()
                    .name("ssmg-navigator-step".into())
                    .spawn(move || {
                        let out = work(&mut nav, &observation);
                        (nav, out)
                    })
                    .map_err(|e| PolicyError::Driver(format!("cannot start a step: {e}")))?;
                self.state = State::Stepping {
                    worker,
                    since: Instant::now(),
                };
                Ok(())
            }
            busy @ State::Stepping { .. } => {
                self.state = busy;
                Err(PolicyError::Driver("a step is already out".into()))
            }
            State::Lost => Err(lost()),
        }
    }

    /// The outcome of the step that was out, once it has finished (the navigator is
    /// then idle again); `None` while it runs or when none was started.
    pub fn poll(&mut self) -> Option<Result<StepOutcome, PolicyError>> {
        match &self.state {
            State::Stepping { worker, .. } if worker.is_finished() => Some(self.join()),
            _ => None,
        }
    }

    /// Waits for the step that is out and returns its outcome; `None` when none was.
    pub fn wait(&mut self) -> Option<Result<StepOutcome, PolicyError>> {
        match &self.state {
            State::Stepping { .. } => Some(self.join()),
            State::Idle(_) => None,
            State::Lost => Some(Err(lost())),
        }
    }

    fn join(&mut self) -> Result<StepOutcome, PolicyError> {
        let State::Stepping { worker, .. } = std::mem::replace(&mut self.state, State::Lost) else {
            return Err(lost());
        };
        match worker.join() {
            Ok((nav, out)) => {
                self.state = State::Idle(nav);
                out
            }
            Err(panic) => {
                let why = panic
                    .downcast_ref::<&str>()
                    .map(|s| (*s).to_owned())
                    .or_else(|| panic.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "no message".into());
                Err(PolicyError::Driver(format!(
                    "a navigator step panicked ({why}); the navigator is lost"
                )))
            }
        }
    }

    /// The navigator back, after waiting for a step that is out (its outcome is
    /// dropped); an error when a step panicked.
    pub fn into_navigator(mut self) -> Result<Navigator, PolicyError> {
        if let Some(Err(e)) = self.wait()
            && matches!(self.state, State::Lost)
        {
            return Err(e);
        }
        match self.state {
            State::Idle(nav) => Ok(*nav),
            State::Stepping { .. } | State::Lost => Err(lost()),
        }
    }
}
