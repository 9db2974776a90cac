//! The one episode runner: a closed loop stepped to its end (converged or stopped), the step
//! budget, an interrupt or a robot error, with every step handed to observers (the MCAP
//! recorder, the progress bar, a live view). Generic over the loop, so over the robot behind
//! it (the kinematic simulation, a driver of a real or fake controller).

use anyhow::Result;
use std::sync::atomic::{AtomicBool, Ordering};
use vservo_vision::Frame;

/// A closed loop that advances one control period per [`step_on_frame`](Episode::step_on_frame).
pub trait Episode {
    /// What one step did (a row of `steps.csv`).
    type Record;
    /// The frame the next step processes (`None`: the step keeps the current features, e.g.
    /// step 0, whose features come from the trackers' initialisation).
    fn next_frame(&mut self) -> Result<Option<Frame>>;
    /// One control period on `frame`.
    fn step_on_frame(&mut self, frame: Option<&Frame>) -> Result<Self::Record>;
    /// Steps done so far.
    fn steps_done(&self) -> usize;
    /// True when the loop has nothing left to do (converged, or every robot stopped).
    fn finished(&self) -> bool;
    /// Command every robot to rest (best effort: at the end, and after a robot error).
    fn stop_robots(&mut self);
}

/// Sees every step as it happens.
pub trait StepObserver<R> {
    /// Step `step` processed `frame` and did `record`.
    fn on_step(&mut self, step: usize, frame: Option<&Frame>, record: &R) -> Result<()>;
}

impl<R> StepObserver<R> for indicatif::ProgressBar {
    fn on_step(&mut self, _: usize, _: Option<&Frame>, _: &R) -> Result<()> {
        self.inc(1);
        Ok(())
    }
}

/// How an episode ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum EpisodeEnd {
    /// [`Episode::finished`] held.
    Finished,
    /// The step budget ran out.
    BudgetExhausted(usize),
    /// The interrupt flag was raised (Ctrl-C).
    Interrupted,
    /// A step failed (with [`EpisodeLimits::errors_end_the_run`]); the message.
    RobotError(String),
}

/// When an episode must end besides [`Episode::finished`].
#[derive(Debug, Clone, Copy)]
pub struct EpisodeLimits<'a> {
    /// Step budget.
    pub max_steps: usize,
    /// Raised by Ctrl-C: the loop ends before its next step.
    pub interrupt: Option<&'a AtomicBool>,
    /// A failing step ends the run with [`EpisodeEnd::RobotError`] (robots stopped) instead of
    /// returning the error: for loops on drivers, whose errors are the robot's.
    pub errors_end_the_run: bool,
}

/// Step `ep` until it ends; every step goes to `observers` in order. The robots are commanded
/// to rest at the end, however it ended.
pub fn run<E: Episode>(
    ep: &mut E,
    limits: EpisodeLimits<'_>,
    observers: &mut [&mut dyn StepObserver<E::Record>],
) -> Result<(Vec<E::Record>, EpisodeEnd)> {
    let mut records = Vec::new();
    let end = loop {
        if limits.interrupt.is_some_and(|f| f.load(Ordering::SeqCst)) {
            break EpisodeEnd::Interrupted;
        }
        let step = ep.steps_done();
        let stepped = ep
            .next_frame()
            .and_then(|f| ep.step_on_frame(f.as_ref()).map(|r| (f, r)));
        let (frame, rec) = match stepped {
            Ok(x) => x,
            Err(e) if limits.errors_end_the_run => {
                ep.stop_robots();
                break EpisodeEnd::RobotError(format!("{e:#}"));
            }
            Err(e) => {
                ep.stop_robots();
                return Err(e);
            }
        };
        for o in observers.iter_mut() {
            o.on_step(step, frame.as_ref(), &rec)?;
        }
        records.push(rec);
        if ep.finished() {
            break EpisodeEnd::Finished;
        }
        if ep.steps_done() >= limits.max_steps {
            break EpisodeEnd::BudgetExhausted(limits.max_steps);
        }
    };
    ep.stop_robots();
    Ok((records, end))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Counts to `goal`; fails at step `fail_at`.
    struct Counter {
        n: usize,
        goal: usize,
        fail_at: Option<usize>,
        stopped: bool,
    }

    impl Episode for Counter {
        type Record = usize;
        fn next_frame(&mut self) -> Result<Option<Frame>> {
            Ok(None)
        }
        fn step_on_frame(&mut self, _: Option<&Frame>) -> Result<usize> {
            if Some(self.n) == self.fail_at {
                anyhow::bail!("link down");
            }
            self.n += 1;
            Ok(self.n)
        }
        fn steps_done(&self) -> usize {
            self.n
        }
        fn finished(&self) -> bool {
            self.n >= self.goal
        }
        fn stop_robots(&mut self) {
            self.stopped = true;
        }
    }

    struct Seen(Vec<usize>);
    impl StepObserver<usize> for Seen {
        fn on_step(&mut self, step: usize, _: Option<&Frame>, r: &usize) -> Result<()> {
            assert_eq!(step + 1, *r);
            self.0.push(*r);
            Ok(())
        }
    }

    fn counter(goal: usize, fail_at: Option<usize>) -> Counter {
        Counter {
            n: 0,
            goal,
            fail_at,
            stopped: false,
        }
    }

    #[test]
    fn ends_finished_budget_interrupted_or_on_error() {
        let limits = |max_steps, errors_end_the_run| EpisodeLimits {
            max_steps,
            interrupt: None,
            errors_end_the_run,
        };
        let mut seen = Seen(Vec::new());
        let mut c = counter(3, None);
        let (r, end) = run(&mut c, limits(10, false), &mut [&mut seen]).unwrap();
        assert_eq!((r, end), (vec![1, 2, 3], EpisodeEnd::Finished));
        assert_eq!(seen.0, vec![1, 2, 3]);
        assert!(c.stopped);

        let (r, end) = run(&mut counter(30, None), limits(4, false), &mut []).unwrap();
        assert_eq!((r.len(), end), (4, EpisodeEnd::BudgetExhausted(4)));

        let flag = AtomicBool::new(true);
        let l = EpisodeLimits {
            interrupt: Some(&flag),
            ..limits(4, false)
        };
        let (r, end) = run(&mut counter(30, None), l, &mut []).unwrap();
        assert_eq!((r.len(), end), (0, EpisodeEnd::Interrupted));

        let mut c = counter(30, Some(2));
        let (r, end) = run(&mut c, limits(10, true), &mut []).unwrap();
        assert_eq!(
            (r.len(), end),
            (2, EpisodeEnd::RobotError("link down".into()))
        );
        assert!(c.stopped);
        let mut c = counter(30, Some(2));
        assert!(run(&mut c, limits(10, false), &mut []).is_err());
        assert!(c.stopped);
    }
}
